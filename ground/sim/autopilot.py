"""The simulated autopilot's outer modes, above the quadcopter's attitude/altitude loop.

``ground.sim.quad.Quadcopter`` is the airframe with its inner loop (attitude and
altitude PD).  A real autopilot has more: a velocity loop, position hold, land and
return-to-launch.  ``SimFlightController`` is that layer, written once and used by
both UAV backends of the simulator -- ``SimUavLink`` (in process) and the simulated
MAVLink vehicle (``ground.sim.mavlink_vehicle``) -- so both fly the same way.

Modes (``mode``):

* ``attitude``: roll, pitch, yaw (rad, ``ground.core.frames``) and either an altitude
  ``z`` (m), a climb rate (m/s, integrated into the altitude target, as ArduCopter's
  guided angle control does with SET_ATTITUDE_TARGET's climb-rate thrust), or a
  normalised collective thrust in [0, 1] (PX4's SET_ATTITUDE_TARGET; 1 = all rotors
  at omega_max);
* ``velocity``: ENU velocity (m/s) with yaw; the horizontal velocity loop makes a
  desired acceleration ``vel_gain * (v_d - v)`` and tilts for it (the servo law's
  tilt-from-acceleration, ``ground.core.servo.servo_law``), the vertical one
  integrates vz into the altitude target;
* ``hold``: hold the position where the mode was entered (the velocity loop on a
  position error);
* ``land``: hold x, y and descend at ``land_speed`` (m/s) to the ground, then disarm;
* ``rtl``: climb to at least ``rtl_altitude``, fly to home at ``rtl_speed``, land;
* ``level``: roll = pitch = 0 at the current altitude target (a guided timeout).

Units: SI, ENU world, rad.  ``update(dt)`` applies the mode to the quadcopter; call it
before each dynamics step.
"""

from __future__ import annotations

import math

from ground.core.frames import world_to_level_xy
from ground.core.servo import ServoGains, servo_law

MODES = ("attitude", "velocity", "hold", "land", "rtl", "level")


class SimFlightController:
    """Outer flight modes of the simulated autopilot (see the module docstring)."""

    def __init__(self, quad, *, vel_gain: float = 1.5, pos_gain: float = 0.8,
                 land_speed: float = 0.5, rtl_speed: float = 2.0, rtl_altitude: float = 5.0,
                 max_tilt: float = math.radians(25.0)):
        self.quad = quad
        self.vel_gain = float(vel_gain)
        self.pos_gain = float(pos_gain)
        self.land_speed = float(land_speed)
        self.rtl_speed = float(rtl_speed)
        self.rtl_altitude = float(rtl_altitude)
        self._vel_gains = ServoGains(k1=0.0, k2=self.vel_gain, max_tilt=max_tilt)
        self.home = (quad.x, quad.y)
        self.mode = "attitude"
        self.armed = True
        self.roll = self.pitch = 0.0
        self.yaw = quad.psi
        self.z_target = quad.z_d
        self.climb: float | None = None
        self.thrust: float | None = None
        self.v = (0.0, 0.0)
        self.hold_xy = (quad.x, quad.y)

    # -- setting the mode -------------------------------------------------------------
    def attitude(self, roll: float, pitch: float, yaw: float, *, z: float | None = None,
                 climb: float | None = None, thrust: float | None = None) -> None:
        """Attitude target with an altitude (m), a climb rate (m/s) or a thrust (0..1)."""
        self.mode = "attitude"
        self.roll, self.pitch, self.yaw = float(roll), float(pitch), float(yaw)
        self.climb = climb
        self.thrust = None if thrust is None else min(1.0, max(0.0, float(thrust)))
        if z is not None:
            self.z_target = float(z)

    def velocity(self, vx: float, vy: float, yaw: float, *, vz: float | None = None,
                 z: float | None = None) -> None:
        """ENU velocity target (m/s) with yaw (rad); vertical by ``vz`` or altitude ``z``."""
        self.mode = "velocity"
        self.v = (float(vx), float(vy))
        self.yaw = float(yaw)
        self.thrust = None
        self.climb = vz
        if z is not None:
            self.z_target = float(z)

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown flight mode {mode!r}")
        if mode in ("hold", "land"):
            self.hold_xy = (self.quad.x, self.quad.y)
        if mode in ("hold", "land", "rtl", "level"):
            self.thrust = None
            self.climb = None
            self.z_target = self.quad.z if mode != "level" else self.z_target
            self.yaw = self.quad.psi
        self.mode = mode

    # -- the loop ---------------------------------------------------------------------
    LEASH_M = 1.0

    def _integrate_climb(self, dt: float) -> None:
        """A climb rate moves the altitude target, kept within a leash of the actual
        altitude (as a position controller limits its target), so it cannot run ahead."""
        z = self.quad.z
        zt = self.z_target + self.climb * dt
        self.z_target = max(0.0, min(z + self.LEASH_M, max(z - self.LEASH_M, zt)))

    def _tilt_for_velocity(self, vx_d: float, vy_d: float) -> tuple[float, float]:
        q = self.quad
        ex, ey = world_to_level_xy(vx_d - q.vx, vy_d - q.vy, q.psi)
        return servo_law((0.0, 0.0), (ex, ey), self._vel_gains)

    def _toward(self, x: float, y: float, vmax: float) -> tuple[float, float]:
        q = self.quad
        vx, vy = self.pos_gain * (x - q.x), self.pos_gain * (y - q.y)
        n = math.hypot(vx, vy)
        if n > vmax:
            vx, vy = vx * vmax / n, vy * vmax / n
        return vx, vy

    def update(self, dt: float) -> None:
        """Apply the mode to the quadcopter for the next ``dt`` seconds."""
        q = self.quad
        if not self.armed:
            q.command_thrust(0.0, 0.0, q.psi, 0.0)
            return
        m = self.mode
        if m == "attitude":
            if self.thrust is not None:
                q.command_thrust(self.roll, self.pitch, self.yaw, self.thrust)
                return
            if self.climb is not None:
                self._integrate_climb(dt)
            q.command(self.roll, self.pitch, self.yaw, self.z_target)
            return
        if m == "level":
            q.command(0.0, 0.0, self.yaw, self.z_target)
            return
        if m == "velocity":
            vx, vy = self.v
        elif m == "hold":
            vx, vy = self._toward(*self.hold_xy, vmax=1.0)
        elif m == "land":
            vx, vy = self._toward(*self.hold_xy, vmax=1.0)
            self.z_target = max(-0.5, self.z_target - self.land_speed * dt)
        else:  # rtl: climb, go home, land
            hx, hy = self.home
            far = math.hypot(hx - q.x, hy - q.y) > 0.5
            if far and q.z < self.rtl_altitude - 0.3:
                vx, vy = 0.0, 0.0
                self.z_target = max(self.z_target, self.rtl_altitude)
            elif far:
                vx, vy = self._toward(hx, hy, self.rtl_speed)
            else:
                self.hold_xy = (hx, hy)
                self.mode = "land"
                vx, vy = self._toward(hx, hy, 1.0)
        if m == "velocity" and self.climb is not None:
            self._integrate_climb(dt)
        roll, pitch = self._tilt_for_velocity(vx, vy)
        q.command(roll, pitch, self.yaw, self.z_target)
        if self.mode == "land" and q.z <= 0.0 and self.z_target <= 0.0:
            self.armed = False  # landed: the autopilot disarms
