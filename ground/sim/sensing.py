"""What a real UAV's sensors and autopilot would report instead of the simulator's truth.

Pure and seeded (no I/O, no clock of its own): the caller hands in the true state
and the time, and gets back what the autopilot would have put in its messages.  The
same seed and the same sequence of calls give the same readings; each quantity draws
from its own generator, so asking for attitude at another rate does not change the
GPS error.

``UavSensing(cfg, seed)`` models, with ``cfg`` a ``ground.sim.scenario.SensingConfig``
(the scenario's ``[sensing]`` table; units in each key's name):

* attitude (ATTITUDE): true roll, pitch, yaw + a constant bias (roll/pitch: a tilt
  of ``attitude_bias_deg`` in a direction drawn from the seed; yaw:
  ``yaw_bias_deg`` with a drawn sign) + white noise of ``attitude_noise_deg`` (1
  sigma, per reading).  A reading reaches the ground ``attitude_latency_s`` after
  the instant it describes (its time_boot_ms still says that instant).
* altitude (LOCAL_POSITION_NED z): a barometer -- true height + a drift (first-order
  Gauss-Markov: ``baro_drift_m`` 1 sigma, correlation time ``baro_drift_tau_s``) +
  white noise ``baro_noise_m``.
* horizontal position (LOCAL_POSITION_NED x, y): GPS -- true position + a smooth
  second-order Gauss-Markov error per axis (``gps_sigma_m``, ``gps_tau_s``: the
  slowly wandering metre-level error of an uncorrected receiver, ``GaussMarkov2``) +
  white noise ``gps_noise_m``;
  velocity + white noise ``velocity_noise_m_s``.
* the video latency (``video_latency_s``: a range, one value drawn per seed), the
  delay from a frame's exposure to its arrival at the ground station; the session is
  not told it.

A real autopilot flies on its own estimate: levelling its biased attitude leaves the
airframe tilted by minus the bias, and holding its barometric altitude leaves the
true height off by the drift.  ``autopilot_target(...)`` turns a commanded attitude
and altitude into what the airframe then really tracks, for the simulated vehicle's
inner loop.

``Gimbal(lag_s, noise_deg, seed)``: a two-axis stabilising camera gimbal.  Its joints
follow the airframe's roll and pitch through a first-order lag of ``lag_s``, so the
camera stays level except for ``lag_s`` times the body rates; it reports the camera's
own attitude with white noise ``noise_deg``.  That is what MAVLink's
GIMBAL_DEVICE_ATTITUDE_STATUS (id 285, common.xml) carries: a quaternion whose roll and
pitch are relative to the horizon when GIMBAL_DEVICE_FLAGS_ROLL_LOCK / PITCH_LOCK are
set ("generally the default with a stabilizing gimbal"), its yaw in the vehicle or
earth frame by GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME / _IN_EARTH_FRAME; the message
spec suggests a low rate (e.g. 5 Hz).  Older ArduPilot gimbals send MOUNT_ORIENTATION
(roll, pitch, yaw in degrees, earth frame) instead.

Angles in rad, positions in m (ENU, ``ground.core.frames``), times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ground.core.frames import wrap_angle


class GaussMarkov:
    """First-order Gauss-Markov process: stationary, 1 sigma ``sigma``, correlation
    time ``tau_s``; sampled exactly at any (increasing) times.

    x(t + dt) = a x(t) + sigma sqrt(1 - a^2) w,  a = exp(-dt / tau), w ~ N(0, 1),
    so its variance stays sigma^2 whatever the sampling; it starts from a draw of
    that stationary distribution.
    """

    __slots__ = ("sigma", "tau", "rng", "x", "t")

    def __init__(self, sigma: float, tau_s: float, rng: np.random.Generator):
        if sigma < 0.0 or tau_s <= 0.0:
            raise ValueError("a Gauss-Markov process needs sigma >= 0 and tau > 0")
        self.sigma, self.tau, self.rng = float(sigma), float(tau_s), rng
        self.x = self.sigma * float(rng.standard_normal())
        self.t: float | None = None

    def at(self, t: float) -> float:
        """The process at time ``t`` (s); a time before the last one returns the last value."""
        if self.t is None:
            self.t = t
        elif t > self.t:
            a = math.exp(-(t - self.t) / self.tau)
            self.x = a * self.x + self.sigma * math.sqrt(1.0 - a * a) * float(
                self.rng.standard_normal())
            self.t = t
        return self.x


class GaussMarkov2:
    """Second-order (critically damped) Gauss-Markov process: stationary 1 sigma
    ``sigma``, correlation time ``tau_s``, and -- unlike the first-order one -- smooth:

        e'' + 2 w e' + w^2 e = q n(t),   w = 1 / tau,  q = 2 sigma w^1.5,

    so var(e) = sigma^2 and var(e') = (sigma w)^2.  The standard model of the slowly
    wandering error of an uncorrected GPS fix as an autopilot's EKF outputs it: metres
    over minutes, centimetres from one reading to the next (a first-order process
    would jump by sigma sqrt(2 dt / tau) at every reading).  Integrated by
    Euler-Maruyama in sub-steps of at most tau / 50.
    """

    __slots__ = ("sigma", "w", "q", "rng", "x", "v", "t")

    def __init__(self, sigma: float, tau_s: float, rng: np.random.Generator):
        if sigma < 0.0 or tau_s <= 0.0:
            raise ValueError("a Gauss-Markov process needs sigma >= 0 and tau > 0")
        self.sigma, self.w, self.rng = float(sigma), 1.0 / float(tau_s), rng
        self.q = 2.0 * self.sigma * self.w ** 1.5
        self.x = self.sigma * float(rng.standard_normal())
        self.v = self.sigma * self.w * float(rng.standard_normal())
        self.t: float | None = None

    def at(self, t: float) -> float:
        """The process at time ``t`` (s); a time before the last one returns the last value."""
        if self.t is None:
            self.t = t
        elif t > self.t:
            dt = t - self.t
            n = max(1, math.ceil(dt * self.w * 50.0))
            h = dt / n
            w, q, sq = self.w, self.q, math.sqrt(h)
            for z in self.rng.standard_normal(n):
                a = -w * w * self.x - 2.0 * w * self.v
                self.x += self.v * h
                self.v += a * h + q * sq * float(z)
            self.t = t
        return self.x


@dataclass(frozen=True)
class PositionReading:
    """A reported position (m, ENU; z from the barometer) and velocity (m/s)."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


def _streams(seed: int, n: int) -> list[np.random.Generator]:
    # One independent generator per quantity, all from the one seed.
    return [np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), 8]).spawn(n)]


class UavSensing:
    """The sensor-error model of one run; see the module docstring."""

    def __init__(self, cfg: Any, seed: int = 0):
        self.cfg = cfg
        rng_bias, rng_att, rng_baro, rng_gx, rng_gy, rng_white, rng_lat = _streams(seed, 7)
        d = math.radians
        direction = float(rng_bias.uniform(-math.pi, math.pi))
        tilt = d(cfg.attitude_bias_deg)
        self.bias = (tilt * math.cos(direction), tilt * math.sin(direction),
                     d(cfg.yaw_bias_deg) * (1.0 if rng_bias.random() < 0.5 else -1.0))
        self._att_noise = d(cfg.attitude_noise_deg)
        self._rng_att = rng_att
        self._rng_white = rng_white
        self.baro_drift = GaussMarkov(cfg.baro_drift_m, cfg.baro_drift_tau_s, rng_baro)
        self.gps_x = GaussMarkov2(cfg.gps_sigma_m, cfg.gps_tau_s, rng_gx)
        self.gps_y = GaussMarkov2(cfg.gps_sigma_m, cfg.gps_tau_s, rng_gy)
        lo, hi = cfg.video_latency_s
        self.video_latency_s = float(lo if hi <= lo else rng_lat.uniform(lo, hi))
        self.attitude_latency_s = float(cfg.attitude_latency_s)

    def attitude(self, t: float, roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
        """The reported (roll, pitch, yaw) of the true attitude at ``t`` (rad)."""
        n = self._rng_att.standard_normal(3) * self._att_noise if self._att_noise > 0 else (0, 0, 0)
        return (roll + self.bias[0] + float(n[0]), pitch + self.bias[1] + float(n[1]),
                wrap_angle(yaw + self.bias[2] + float(n[2])))

    def position(self, t: float, position: tuple[float, float, float],
                 velocity: tuple[float, float, float]) -> PositionReading:
        """The reported position and velocity of the true ones at ``t``."""
        c = self.cfg
        w = self._rng_white.standard_normal(6)
        return PositionReading(
            position[0] + self.gps_x.at(t) + c.gps_noise_m * float(w[0]),
            position[1] + self.gps_y.at(t) + c.gps_noise_m * float(w[1]),
            position[2] + self.baro_drift.at(t) + c.baro_noise_m * float(w[2]),
            velocity[0] + c.velocity_noise_m_s * float(w[3]),
            velocity[1] + c.velocity_noise_m_s * float(w[4]),
            velocity[2] + c.velocity_noise_m_s * float(w[5]))

    def autopilot_target(self, t: float, roll: float, pitch: float, yaw: float,
                         z: float) -> tuple[float, float, float, float]:
        """What the airframe tracks when its autopilot is told (roll, pitch, yaw, z):
        the autopilot levels its own (biased) estimate and holds its barometric altitude."""
        return (roll - self.bias[0], pitch - self.bias[1], yaw - self.bias[2],
                z - self.baro_drift.at(t))


class Gimbal:
    """A two-axis stabilising gimbal under the UAV; see the module docstring.

    ``step(dt, body_roll, body_pitch)`` advances its joints; ``camera_tilt`` is the
    camera's true (roll, pitch) in the earth frame, ``report()`` what the gimbal says.
    """

    def __init__(self, lag_s: float = 0.02, noise_deg: float = 0.0, seed: int = 0):
        if lag_s < 0.0:
            raise ValueError("gimbal lag must be >= 0 s")
        self.lag = float(lag_s)
        self.noise = math.radians(noise_deg)
        self.rng = _streams(seed, 8)[7]
        self.joint = [0.0, 0.0]
        self.body = (0.0, 0.0)

    def step(self, dt: float, body_roll: float, body_pitch: float) -> None:
        # Exact discretisation of the first-order lag over dt (stable for any dt).
        a = math.exp(-dt / self.lag) if self.lag > 0 else 0.0
        self.body = (body_roll, body_pitch)
        self.joint[0] = a * self.joint[0] + (1.0 - a) * body_roll
        self.joint[1] = a * self.joint[1] + (1.0 - a) * body_pitch

    @property
    def camera_tilt(self) -> tuple[float, float]:
        """The camera's true roll and pitch (rad, earth frame): what the joints missed
        (composed additively: the residual is a small angle)."""
        return self.body[0] - self.joint[0], self.body[1] - self.joint[1]

    def report(self) -> tuple[float, float]:
        """The camera's roll and pitch as the gimbal reports them (rad)."""
        r, p = self.camera_tilt
        if self.noise > 0:
            n = self.rng.standard_normal(2) * self.noise
            return r + float(n[0]), p + float(n[1])
        return r, p


def sensing_enabled(scenario: Any, path: str) -> bool:
    """Whether a run through ``path`` ("inprocess" or "mavlink") gets the sensing
    errors: the scenario's ``sensing.model`` ("errors", "truth", or "auto" = errors
    through MAVLink only, so the in-process run stays the truth-fed reference)."""
    model = scenario.sensing.model
    if model == "auto":
        return path == "mavlink"
    return model == "errors"
