"""Double exponential smoothing (DES): the paper's eq. 16-17, Holt's two-parameter form.

    S_n = gamma m_n + (1 - gamma)(S_{n-1} + b_{n-1})          (data smoothing)
    b_n = lambda (S_n - S_{n-1}) + (1 - lambda) b_{n-1}        (trend smoothing)
    S_1 = m_1,  b_1 = m_2 - m_1                                 (initial values)

Starting the recursion at n = 2 from S_1 = m_1, b_1 = m_2 - m_1 gives S_2 = m_2 and
b_2 = m_2 - m_1 whatever gamma and lambda are, so both classes below take the second
measurement as S and the first difference as b, and run the recursion from the third.
Prediction h steps ahead: S_n + h b_n.

``DES`` / ``AngleDES``: per-step filters (the paper's form; trend in units per
sample).  ``AngleDES`` wraps the innovation m - (S + b) and the level difference to
(-pi, pi], so a heading crossing +-pi is smoothed through the crossing instead of
swinging the long way round; its values are wrapped.

``DESBank``: the four channels the paper smooths -- d (m), alpha (rad, wrapped),
x_rc and y_rc (R_c in the level frame, m) -- with per-channel gamma and lambda, on
real timestamps.  The trend is kept per second, b = (per-step trend) / dt, so with a
constant frame interval it is exactly the paper's filter, and with an irregular one
(dropped or late frames) the prediction S + b dt to the next frame's time stays
right.  ``predict_to(t)`` extrapolates to any time, which runs the 50 Hz control
from slower video.  A frame without a measurement is simply not fed: the bank
predicts through the gap, and declares the track lost once no measurement has come
for ``lost_after`` seconds; the next measurement after that starts a fresh track
(a stale trend must not be extrapolated across a long gap).

Plain Python floats and ``__slots__``: one 4-channel update is a few dozen float
operations and no allocation besides the floats themselves (``agc bench des``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ground.errors import ConfigError
from ground.core.frames import PI as _PI
from ground.core.frames import wrap_angle as _wrap


def _check(name: str, gamma: float, lam: float) -> tuple[float, float]:
    try:
        g, lm = float(gamma), float(lam)
    except (TypeError, ValueError):
        raise ConfigError(f"DES parameters for {name} must be numbers, got "
                          f"gamma={gamma!r}, lambda={lam!r}") from None
    if not 0.0 < g <= 1.0:
        raise ConfigError(f"DES gamma for {name} must be in (0, 1] (1 = no smoothing), got {g}")
    if not 0.0 <= lm <= 1.0:
        raise ConfigError(f"DES lambda for {name} must be in [0, 1], got {lm}")
    return g, lm


class DES:
    """One channel of the paper's DES, per sample (``trend`` in units per sample)."""

    __slots__ = ("gamma", "lam", "value", "trend", "n")

    def __init__(self, gamma: float, lam: float):
        self.gamma, self.lam = _check("a channel", gamma, lam)
        self.reset()

    def reset(self) -> None:
        """Forget the history; the next measurement is m_1 again."""
        self.value = 0.0
        self.trend = 0.0
        self.n = 0

    def update(self, m: float) -> float:
        """Feed measurement m_n; return the smoothed value S_n."""
        n = self.n
        if n >= 2:
            prev = self.value
            s = self.gamma * m + (1.0 - self.gamma) * (prev + self.trend)
            self.trend = self.lam * (s - prev) + (1.0 - self.lam) * self.trend
            self.value = s
        elif n == 1:
            self.trend = m - self.value
            self.value = m
            self.n = 2
        else:
            self.value = m
            self.trend = 0.0
            self.n = 1
        return self.value

    def predict(self, steps: float = 1.0) -> float:
        """S_n + steps * b_n: the value ``steps`` samples (any real number) ahead."""
        return self.value + steps * self.trend


class AngleDES(DES):
    """DES of an angle (rad): wrapped innovation, wrapped values in (-pi, pi]."""

    __slots__ = ()

    def update(self, m: float) -> float:
        n = self.n
        if n >= 2:
            prev = self.value
            pred = prev + self.trend
            s = _wrap(pred + self.gamma * _wrap(m - pred))
            self.trend = self.lam * _wrap(s - prev) + (1.0 - self.lam) * self.trend
            self.value = s
        elif n == 1:
            self.trend = _wrap(m - self.value)
            self.value = _wrap(m)
            self.n = 2
        else:
            self.value = _wrap(m)
            self.trend = 0.0
            self.n = 1
        return self.value

    def predict(self, steps: float = 1.0) -> float:
        return _wrap(self.value + steps * self.trend)


@dataclass(frozen=True)
class DESParams:
    """Per-channel (gamma, lambda) of a ``DESBank`` and its loss timeout (s).

    Defaults: the values ``agc bench des`` finds by grid search on its training signal
    (30 fps with jitter and dropped frames, manoeuvring channels, noise 5 mm / 0.02 rad;
    see ``ground.bench.des``), rounded.  Noisier measurements want a smaller gamma.
    """

    d: tuple[float, float] = (0.4, 0.4)
    alpha: tuple[float, float] = (0.4, 0.45)
    x_rc: tuple[float, float] = (0.4, 0.5)
    y_rc: tuple[float, float] = (0.4, 0.5)
    lost_after: float = 0.5


CHANNELS = ("d", "alpha", "x_rc", "y_rc")


class DESBank:
    """Time-based DES of (d, alpha, x_rc, y_rc); alpha is an angle channel.

    ``params``: a ``DESParams`` (or None for the defaults).  Units: d, x_rc, y_rc in
    metres (x_rc, y_rc = R_c in the level frame, i.e. the servo error e), alpha in
    rad; times in seconds on any monotonic clock; trends per second.
    """

    __slots__ = ("gd", "ld", "ga", "la", "gx", "lx", "gy", "ly", "lost_after",
                 "sd", "bd", "sa", "ba", "sx", "bx", "sy", "by", "n", "t_meas", "now")

    def __init__(self, params: DESParams | None = None):
        p = params if params is not None else DESParams()
        self.gd, self.ld = _check("d", *p.d)
        self.ga, self.la = _check("alpha", *p.alpha)
        self.gx, self.lx = _check("x_rc", *p.x_rc)
        self.gy, self.ly = _check("y_rc", *p.y_rc)
        try:
            lost_after = float(p.lost_after)
        except (TypeError, ValueError):
            raise ConfigError(f"DES lost_after must be a number of seconds, got {p.lost_after!r}") from None
        if not lost_after > 0.0:
            raise ConfigError(f"DES lost_after must be > 0 s, got {lost_after}")
        self.lost_after = lost_after
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next measurement starts it again (S_1 = m_1)."""
        self.sd = self.bd = self.sa = self.ba = 0.0
        self.sx = self.bx = self.sy = self.by = 0.0
        self.n = 0
        self.t_meas = -math.inf
        self.now = -math.inf

    def update(self, t: float, d: float, alpha: float, x_rc: float, y_rc: float) -> bool:
        """Feed the measurements of a frame captured at time ``t`` (s).

        Returns False (and changes nothing) for a frame not newer than the last one
        (a duplicate or out-of-order timestamp); True otherwise.
        """
        dt = t - self.t_meas
        if self.n < 2 or not 0.0 < dt <= self.lost_after:
            return self._start(t, dt, d, alpha, x_rc, y_rc)
        # Error-correction form of eq. 16-17 (same numbers, fewer operations):
        #   P = S + b dt;  S' = P + gamma (m - P);  b' = b + lambda ((S' - S)/dt - b).
        k = 1.0 / dt
        s0 = self.sd
        b = self.bd
        s = s0 + b * dt
        s += self.gd * (d - s)
        self.bd = b + self.ld * ((s - s0) * k - b)
        self.sd = s
        s0 = self.sx
        b = self.bx
        s = s0 + b * dt
        s += self.gx * (x_rc - s)
        self.bx = b + self.lx * ((s - s0) * k - b)
        self.sx = s
        s0 = self.sy
        b = self.by
        s = s0 + b * dt
        s += self.gy * (y_rc - s)
        self.by = b + self.ly * ((s - s0) * k - b)
        self.sy = s
        # The angle channel: wrapped innovation, wrapped level and level difference.
        # The range test skips fmod in the usual case (already inside (-pi, pi]).
        s0 = self.sa
        b = self.ba
        p = s0 + b * dt
        inn = alpha - p
        if not -_PI < inn <= _PI:
            inn = _wrap(inn)
        s = p + self.ga * inn
        if not -_PI < s <= _PI:
            s = _wrap(s)
        ds = s - s0
        if not -_PI < ds <= _PI:
            ds = _wrap(ds)
        self.ba = b + self.la * (ds * k - b)
        self.sa = s
        self.t_meas = t
        if t > self.now:
            self.now = t
        return True

    def _start(self, t: float, dt: float, d: float, alpha: float, x_rc: float,
               y_rc: float) -> bool:
        # The first two measurements of a track, and frames out of order.
        if self.n == 0 or dt > self.lost_after:
            # m_1: a new track (the first one, or after a loss).
            self.sd, self.sa, self.sx, self.sy = d, _wrap(alpha), x_rc, y_rc
            self.bd = self.ba = self.bx = self.by = 0.0
            self.n = 1
        elif dt <= 0.0:
            return False
        else:
            # m_2: S = m_2, b = (m_2 - m_1) per second (see the module docstring).
            k = 1.0 / dt
            self.bd = (d - self.sd) * k
            self.ba = _wrap(alpha - self.sa) * k
            self.bx = (x_rc - self.sx) * k
            self.by = (y_rc - self.sy) * k
            self.sd, self.sa, self.sx, self.sy = d, _wrap(alpha), x_rc, y_rc
            self.n = 2
        self.t_meas = t
        if t > self.now:
            self.now = t
        return True

    @property
    def initialised(self) -> bool:
        """True once a measurement has been fed since the last reset."""
        return self.n > 0

    def is_lost(self, t: float) -> bool:
        """True when no measurement came for more than ``lost_after`` s before ``t``."""
        return self.n == 0 or t - self.t_meas > self.lost_after

    @property
    def lost(self) -> bool:
        """``is_lost`` at the latest time the bank has seen (update or predict_to)."""
        return self.is_lost(self.now)

    def predict_to(self, t: float) -> tuple[float, float, float, float] | None:
        """(d, alpha, x_rc, y_rc) extrapolated to time ``t`` (s), or None when lost.

        S + b (t - t_meas) per channel, alpha wrapped.  None when there has been no
        measurement yet or none for more than ``lost_after`` s: the caller must stop
        acting on the track rather than extrapolate a stale trend.
        """
        if t > self.now:
            self.now = t
        if self.is_lost(t):
            return None
        h = t - self.t_meas
        return (self.sd + self.bd * h, _wrap(self.sa + self.ba * h),
                self.sx + self.bx * h, self.sy + self.by * h)

    @property
    def value(self) -> tuple[float, float, float, float]:
        """Smoothed (d, alpha, x_rc, y_rc) at the last measurement's time."""
        return (self.sd, self.sa, self.sx, self.sy)

    @property
    def trend(self) -> tuple[float, float, float, float]:
        """Trends per second (m/s, rad/s, m/s, m/s); (x_rc, y_rc) rates are the servo's e_dot."""
        return (self.bd, self.ba, self.bx, self.by)

    @property
    def e_dot(self) -> tuple[float, float]:
        """The servo law's error rate: the R_c trend in the level frame (m/s)."""
        return (self.bx, self.by)
