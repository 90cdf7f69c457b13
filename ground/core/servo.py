"""The UAV visual servo: the paper's PD law (eq. 20-23) to desired roll and pitch.

    e      = R_c relative to the UAV's nadir, level frame (m)   (eq. 20, tilt-compensated)
    a      = K1 e + K2 e_dot                                    (m/s^2, eq. 22)
    u      = (m / U1) a = a / g                                 (U1 = m g at hover)
    |u|   <= sin(max_tilt)                                      (clamp before asin)
    phi_d  = asin(-u_y),  theta_d = asin(u_x / cos(phi_d))      (eq. 23, psi = 0)

Signs are those of ``ground.core.frames`` (the paper's model): positive pitch accelerates
the UAV forward (+x), positive roll accelerates it to the right (-y).  So a UGV ahead
of the nadir gives a positive pitch, a UGV to the left a negative roll.  The clamp
limits the magnitude of the horizontal thrust fraction, keeping its direction; then
the thrust vector's tilt from vertical, acos(cos phi cos theta), is at most max_tilt.

``e`` must be tilt-compensated (``CameraModel.pixel_to_level`` with the attitude at
the frame's time): a camera fixed under the UAV shifts the image by about z tan(tilt)
in the direction that enlarges the error, which fed back raw makes the PD law a
limit cycle (tests/math/test_servo_closed_loop.py shows both behaviours).  ``e_dot``
is the DES trend of e (``DESBank.e_dot``), m/s.

``PointMassUav`` is the small horizontal model used by those tests and by benchmarks:
the paper's translational dynamics at U1 = m g with a first-order attitude loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ground.errors import ConfigError


@dataclass(frozen=True)
class ServoGains:
    """PD gains (K1 in 1/s^2, K2 in 1/s), tilt limit (rad) and gravity (m/s^2)."""

    k1: float = 1.5
    k2: float = 3.0
    max_tilt: float = math.radians(20.0)
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "max_tilt", "g"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"servo gain {name} must be a finite number, got {v!r}")
        if self.k1 < 0.0 or self.k2 < 0.0:
            raise ConfigError(f"servo gains K1, K2 must be >= 0, got K1={self.k1}, K2={self.k2}")
        if not 0.0 < self.max_tilt < math.pi / 2:
            raise ConfigError(f"servo max_tilt must be in (0, 90) degrees, got "
                              f"{math.degrees(self.max_tilt):.1f}")
        if not self.g > 0.0:
            raise ConfigError(f"servo g must be > 0 m/s^2, got {self.g}")


DEFAULT_GAINS = ServoGains()


def thrust_direction(e_xy: tuple[float, float], e_dot_xy: tuple[float, float],
                     gains: ServoGains = DEFAULT_GAINS) -> tuple[float, float]:
    """(u_x, u_y): the clamped horizontal thrust fraction of eq. 22 (dimensionless)."""
    ex, ey = e_xy
    vx, vy = e_dot_xy
    if not all(math.isfinite(c) for c in (ex, ey, vx, vy)):
        raise ValueError(f"servo input is not finite: e={e_xy!r}, e_dot={e_dot_xy!r}")
    inv_g = 1.0 / gains.g
    ux = (gains.k1 * ex + gains.k2 * vx) * inv_g
    uy = (gains.k1 * ey + gains.k2 * vy) * inv_g
    limit = math.sin(gains.max_tilt)
    mag = math.hypot(ux, uy)
    if mag > limit:
        scale = limit / mag
        ux *= scale
        uy *= scale
    return ux, uy


def servo_law(e_xy: tuple[float, float], e_dot_xy: tuple[float, float],
              gains: ServoGains = DEFAULT_GAINS) -> tuple[float, float]:
    """Desired (roll_d, pitch_d) in rad from the level-frame error (m) and its rate (m/s).

    Yaw is held (psi_d = 0) and altitude is held by the autopilot; see the module
    docstring for the equations and signs.  Raises ValueError on non-finite input.
    """
    ux, uy = thrust_direction(e_xy, e_dot_xy, gains)
    roll = math.asin(-uy)
    # |u| <= sin(max_tilt) < 1 keeps the ratio inside asin's domain; min() guards rounding.
    pitch = math.asin(max(-1.0, min(1.0, ux / math.cos(roll))))
    return roll, pitch


def velocity_servo(e_xy: tuple[float, float], e_dot_xy: tuple[float, float],
                   v_uav_xy: tuple[float, float], gain: float = 0.8,
                   v_max: float = 2.0) -> tuple[float, float]:
    """Desired UAV velocity (m/s, level frame) for a vehicle with its own velocity loop.

    The UGV's offset ``e`` (m) from the nadir changes at ``e_dot = v_ugv - v_uav``, so
    the UGV moves at ``e_dot + v_uav``; the UAV is asked for that velocity plus
    ``gain * e`` (1/s), which makes ``e`` decay with time constant 1/gain.  The
    magnitude is limited to ``v_max``.  Raises ValueError on non-finite input.
    """
    vals = (*e_xy, *e_dot_xy, *v_uav_xy)
    if not all(math.isfinite(c) for c in vals):
        raise ValueError(f"velocity servo input is not finite: {vals!r}")
    vx = v_uav_xy[0] + e_dot_xy[0] + gain * e_xy[0]
    vy = v_uav_xy[1] + e_dot_xy[1] + gain * e_xy[1]
    n = math.hypot(vx, vy)
    if n > v_max:
        vx, vy = vx * v_max / n, vy * v_max / n
    return vx, vy


def tilt_of(roll: float, pitch: float) -> float:
    """Angle (rad) between the thrust axis and the vertical for a roll and pitch."""
    return math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))


class PointMassUav:
    """Horizontal point-mass UAV with a first-order attitude loop (yaw 0, altitude held).

    Position ``x``, ``y`` (m) and velocity ``vx``, ``vy`` (m/s) in a level, yaw-aligned
    frame; ``roll``, ``pitch`` (rad) follow their commands with time constant
    ``tau`` (s).  Acceleration is the paper's model at U1 = m g:
    a_x = g cos(roll) sin(pitch), a_y = -g sin(roll).
    """

    __slots__ = ("x", "y", "vx", "vy", "roll", "pitch", "tau", "g")

    def __init__(self, x: float = 0.0, y: float = 0.0, tau: float = 0.1, g: float = 9.81):
        if not tau > 0.0:
            raise ValueError(f"attitude time constant must be > 0 s, got {tau}")
        self.x, self.y = float(x), float(y)
        self.vx = self.vy = 0.0
        self.roll = self.pitch = 0.0
        self.tau = float(tau)
        self.g = float(g)

    def step(self, dt: float, roll_d: float, pitch_d: float) -> None:
        """Advance ``dt`` seconds holding the commands (exact first-order attitude step)."""
        k = 1.0 - math.exp(-dt / self.tau)
        self.roll += (roll_d - self.roll) * k
        self.pitch += (pitch_d - self.pitch) * k
        ax = self.g * math.cos(self.roll) * math.sin(self.pitch)
        ay = -self.g * math.sin(self.roll)
        # Semi-implicit Euler: stable for the stiff-ish loop at the small steps used.
        self.vx += ax * dt
        self.vy += ay * dt
        self.x += self.vx * dt
        self.y += self.vy * dt
