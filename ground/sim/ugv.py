"""The simulated UGV: a differential-drive (unicycle) robot with lagging wheel speeds.

World frame ENU (m), yaw CCW from +x (rad), as in ``ground.core.frames``.  The pose
(x, y) is the axle centre, where the red marker R_c sits; the blue marker R_h is
``marker_spacing`` ahead on the centre line.

Wheel speeds are ground speeds of the wheel rims (m/s, positive forward).  Each wheel
follows its command through a first-order lag ``tau`` (the motor and drive), after
the command is clamped to the drive's limit ``vmax``.  Optional slip scales each
wheel's ground speed by (1 + slip * N(0, 1)) per step, drawn from a seeded rng.

Kinematics:  u = (v_R + v_L) / 2,  r = (v_R - v_L) / track_width  (r > 0 turns left).

The hot path is plain float math (this runs hundreds of times faster than real time).
"""

from __future__ import annotations

import math
import random

from ground.core.frames import wrap_angle


class DiffDrive:
    """Differential-drive robot.

    ``x``, ``y`` (m, ENU), ``yaw`` (rad, CCW), ``v_left``/``v_right`` (actual wheel
    speeds, m/s), ``cmd_left``/``cmd_right`` (last clamped commands, m/s).
    """

    def __init__(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, *,
                 track_width: float = 0.2, wheel_radius: float = 0.035,
                 tau: float = 0.05, vmax: float = 0.5, slip: float = 0.0,
                 marker_spacing: float = 0.2, seed: int | None = 0):
        if track_width <= 0 or wheel_radius <= 0 or vmax <= 0 or tau < 0 or slip < 0:
            raise ValueError("track_width, wheel_radius and vmax must be > 0, tau and slip >= 0")
        self.x, self.y, self.yaw = float(x), float(y), wrap_angle(float(yaw))
        self.track_width = float(track_width)
        self.wheel_radius = float(wheel_radius)
        self.tau = float(tau)
        self.vmax = float(vmax)
        self.slip = float(slip)
        self.marker_spacing = float(marker_spacing)
        self.v_left = self.v_right = 0.0
        self.cmd_left = self.cmd_right = 0.0
        self.distance = 0.0          # odometer of the axle centre (m)
        self._rng = random.Random(seed)
        self._lag_dt = -1.0
        self._lag_k = 1.0
        self._lag_m = 0.0

    @classmethod
    def from_scenario(cls, sc, seed: int | None = 0) -> "DiffDrive":
        """The UGV of a ``ground.sim.scenario.Scenario`` at its start pose."""
        u = sc.ugv
        return cls(u.start[0], u.start[1], u.yaw, track_width=u.track_width,
                   wheel_radius=u.wheel_radius, tau=u.wheel_lag_s, vmax=u.max_wheel_speed,
                   slip=sc.noise.wheel_slip, marker_spacing=u.marker_spacing, seed=seed)

    def command(self, v_left: float, v_right: float) -> None:
        """Set the wheel speed commands (m/s), clamped to +-vmax (the drive's limit)."""
        vm = self.vmax
        self.cmd_left = vm if v_left > vm else (-vm if v_left < -vm else float(v_left))
        self.cmd_right = vm if v_right > vm else (-vm if v_right < -vm else float(v_right))

    def stop(self) -> None:
        """Command both wheels to zero (they still coast down through the lag)."""
        self.cmd_left = self.cmd_right = 0.0

    def step(self, dt: float) -> None:
        """Advance by ``dt`` seconds (exact first-order lag; pose on the arc of the
        step's mean wheel speeds, exact for constant speeds)."""
        if dt <= 0.0:
            return
        if dt != self._lag_dt:
            self._lag_dt = dt
            self._lag_k = 1.0 - math.exp(-dt / self.tau) if self.tau > 0.0 else 1.0
            # mean of the exponential response over the step, as a fraction of the gap
            self._lag_m = self.tau / dt * self._lag_k if self.tau > 0.0 else 0.0
        k, km = self._lag_k, self._lag_m
        cl, cr = self.cmd_left, self.cmd_right
        vl0, vr0 = self.v_left, self.v_right
        self.v_left = vl0 + (cl - vl0) * k
        self.v_right = vr0 + (cr - vr0) * k
        # The pose integrates each wheel's exact mean speed over the step.
        gl = cl - (cl - vl0) * km
        gr = cr - (cr - vr0) * km
        if self.slip > 0.0:
            g = self._rng.gauss
            gl *= 1.0 + self.slip * g(0.0, 1.0)
            gr *= 1.0 + self.slip * g(0.0, 1.0)
        u = 0.5 * (gr + gl)
        w = (gr - gl) / self.track_width
        yaw = self.yaw
        dth = w * dt
        if -1e-9 < dth < 1e-9:
            c = u * dt
            self.x += c * math.cos(yaw + 0.5 * dth)
            self.y += c * math.sin(yaw + 0.5 * dth)
        else:
            rad = u / w
            yaw1 = yaw + dth
            self.x += rad * (math.sin(yaw1) - math.sin(yaw))
            self.y -= rad * (math.cos(yaw1) - math.cos(yaw))
        yaw += dth
        if yaw > math.pi or yaw <= -math.pi:
            yaw = wrap_angle(yaw)
        self.yaw = yaw
        self.distance += abs(u) * dt

    # ------------------------------------------------------------------ read-outs
    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw): axle centre (m, ENU) and heading (rad, CCW)."""
        return (self.x, self.y, self.yaw)

    @property
    def speed(self) -> float:
        """Forward speed u of the axle centre (m/s)."""
        return 0.5 * (self.v_left + self.v_right)

    @property
    def yaw_rate(self) -> float:
        """Yaw rate r (rad/s, CCW positive)."""
        return (self.v_right - self.v_left) / self.track_width

    @property
    def wheel_omega(self) -> tuple[float, float]:
        """Wheel angular speeds (rad/s), left and right."""
        return self.v_left / self.wheel_radius, self.v_right / self.wheel_radius

    def markers(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """World positions (m) of R_c (axle centre) and R_h (``marker_spacing`` ahead)."""
        s = self.marker_spacing
        return (self.x, self.y), (self.x + s * math.cos(self.yaw), self.y + s * math.sin(self.yaw))

    def state(self) -> tuple[float, ...]:
        """Everything that evolves, for determinism checks and records."""
        return (self.x, self.y, self.yaw, self.v_left, self.v_right, self.cmd_left, self.cmd_right)
