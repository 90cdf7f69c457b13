"""The UAV link: desired attitude and altitude out, attitude and position back.

``UavLink`` is the small interface the session talks to, shaped after the MAVLink
messages a real autopilot speaks, so a pymavlink backend is a thin adapter:

============================  ==============================================
this interface                MAVLink
============================  ==============================================
``send_attitude_target``      SET_ATTITUDE_TARGET (quaternion of roll,
                              pitch, yaw; thrust or climb from the altitude
                              loop; body rates ignored)
``send_velocity_target``      SET_POSITION_TARGET_LOCAL_NED (velocity and
                              yaw; position and acceleration ignored)
``start_flight``              mode change, arming, take-off
``action("hold"|"land"|       the autopilot's own hold (LOITER / AUTO.LOITER),
"rtl")``                      LAND, RTL modes
``health``                    HEARTBEAT age and mode, SYS_STATUS battery
``AttitudeSample``            ATTITUDE (time_boot_ms, roll, pitch, yaw)
``PositionSample``            LOCAL_POSITION_NED (time_boot_ms, x, y, z,
                              vx, vy, vz), converted to ENU
============================  ==============================================

Everything here is in ``ground.core.frames`` conventions: ENU world (m), FLU body, ZYX
Euler angles (rad), times in seconds on the session clock (a MAVLink backend maps
time_boot_ms onto it).  The NED/FRD conversion belongs in the MAVLink adapter only.

The link keeps a short history of attitude and position samples, so the session can
ask for the attitude at a video frame's capture time (``attitude_at``): frames arrive
late, and de-rotating a detection by the attitude of another instant is an error of
z * delta-tilt on the ground.

``SimUavLink(world)`` is the in-process backend for the simulator: the sim runner
calls ``sample(t)`` after each dynamics step (an autopilot streaming ATTITUDE and
LOCAL_POSITION_NED at that rate), and commands go to the simulated autopilot
(``ground.sim.autopilot.SimFlightController``) over the quadcopter's inner
attitude/altitude controller.  ``ground.links.mavlink.MavlinkUavLink`` is the
pymavlink backend (ArduPilot, PX4, and the simulator's MAVLink vehicle).
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from ground.errors import LinkError
from ground.core.frames import wrap_angle


@dataclass(frozen=True)
class AttitudeSample:
    """UAV attitude at time ``t`` (s): roll, pitch, yaw in rad (``ground.core.frames``)."""

    t: float
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class PositionSample:
    """UAV position (m, ENU; z = height above the ground) and velocity (m/s) at ``t``."""

    t: float
    x: float
    y: float
    z: float
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0


@dataclass(frozen=True)
class AttitudeTarget:
    """A command: desired roll, pitch, yaw (rad) and altitude ``z`` (m above ground)."""

    t: float
    roll: float
    pitch: float
    yaw: float
    z: float


@dataclass(frozen=True)
class VelocityTarget:
    """A command: desired ENU velocity (m/s), yaw (rad) and altitude ``z`` (m) to hold."""

    t: float
    vx: float
    vy: float
    yaw: float
    z: float


@dataclass(frozen=True)
class UavHealth:
    """What the session checks every tick (see ``Session`` failsafes).

    ``heartbeat_age_s``: session seconds since the vehicle last said it is alive (0 for
    an in-process vehicle); ``in_commanded_mode``: False once the vehicle left the mode
    the link put it in (a pilot took over, or the autopilot's own failsafe);
    ``mode``: its mode's name; ``battery_pct``: remaining charge (%), None if unknown.
    """

    heartbeat_age_s: float = 0.0
    in_commanded_mode: bool = True
    mode: str = "sim"
    armed: bool = True
    battery_pct: float | None = None
    text: str = ""


ACTIONS = ("hold", "land", "rtl")


class _History:
    """Time-ordered samples of ``what`` (attitude, position) kept for ``span`` seconds,
    looked up by time."""

    __slots__ = ("span", "what", "times", "items")

    def __init__(self, span: float, what: str):
        self.span = span
        self.what = what
        self.times: list[float] = []
        self.items: list[Any] = []

    def push(self, t: float, item: Any) -> None:
        if self.times and t <= self.times[-1]:
            if t == self.times[-1]:
                self.items[-1] = item
            return  # an out-of-order sample (a late radio packet) is dropped
        self.times.append(t)
        self.items.append(item)
        # Trim in blocks: cheap amortised, and the history never grows unbounded.
        if len(self.times) > 64 and self.times[0] < t - 2.0 * self.span:
            cut = bisect.bisect_left(self.times, t - self.span)
            del self.times[:cut]
            del self.items[:cut]

    def around(self, t: float) -> tuple[Any, Any, float]:
        """(before, after, fraction) bracketing t; clamps outside the kept span.

        Raises ``LinkError`` when the UAV has sent no sample yet.
        """
        if not self.times:
            raise LinkError(f"the UAV has not reported its {self.what} yet; is the link up?")
        i = bisect.bisect_left(self.times, t)
        if i <= 0:
            return self.items[0], self.items[0], 0.0
        if i >= len(self.times):
            return self.items[-1], self.items[-1], 0.0
        t0, t1 = self.times[i - 1], self.times[i]
        return self.items[i - 1], self.items[i], (t - t0) / (t1 - t0)

    def latest(self) -> Any:
        return self.items[-1] if self.items else None


class UavLink(ABC):
    """A connection to a UAV (simulated or an autopilot); see the module docstring.

    ``history_s``: how many seconds of samples are kept for ``attitude_at`` /
    ``position_at`` (longer than the video latency).
    """

    #: False for a camera with no vehicle under it (``FixedCameraLink``): the session
    #: then skips the take-off and sends no attitude commands.
    flies = True

    def __init__(self, history_s: float = 2.0):
        self._att = _History(history_s, "attitude")
        self._pos = _History(history_s, "position")
        self.counters: dict[str, int] = {"attitude": 0, "position": 0, "commands": 0}
        self.last_command: AttitudeTarget | VelocityTarget | None = None

    # -- what a backend implements ---------------------------------------------------
    @abstractmethod
    def poll(self, now: float) -> int:
        """Take in what the UAV sent up to session time ``now``; return how many samples."""

    @abstractmethod
    def _send_target(self, target: AttitudeTarget) -> None:
        """Send one attitude/altitude command to the UAV."""

    def _send_velocity(self, target: VelocityTarget) -> None:
        """Send one velocity/altitude command (backends with a velocity loop)."""
        raise LinkError(f"{type(self).__name__} does not take velocity targets")

    def start_flight(self, t: float, altitude: float, pump: Any = None) -> None:
        """Bring the UAV to the state where targets fly it (modes, arming, take-off).

        ``altitude`` (m) is the hover altitude; ``pump()`` lets the peers run while
        waiting and returns the session time.  The in-process backend needs nothing.
        """

    def action(self, name: str, t: float, pump: Any = None) -> None:
        """Hand the UAV to the autopilot's own ``hold``, ``land`` or ``rtl``; the link
        stops sending targets afterwards."""
        raise LinkError(f"{type(self).__name__} has no autopilot action {name!r}")

    def health(self, now: float) -> UavHealth:
        """The vehicle's liveness, mode and battery at session time ``now``."""
        return UavHealth()

    def close(self) -> None:
        """Release the connection (the session levels the UAV before)."""

    # -- the common part ---------------------------------------------------------------
    def send_attitude_target(self, t: float, roll: float, pitch: float, yaw: float,
                             z: float) -> None:
        """Command desired roll, pitch, yaw (rad) and altitude z (m) at session time t."""
        for name, v in (("roll", roll), ("pitch", pitch), ("yaw", yaw), ("z", z)):
            if not math.isfinite(v):
                raise ValueError(f"UAV command {name} is not finite: {v!r}")
        target = AttitudeTarget(t, roll, pitch, yaw, z)
        self._send_target(target)
        self.last_command = target
        self.counters["commands"] += 1

    def send_velocity_target(self, t: float, vx: float, vy: float, yaw: float,
                             z: float) -> None:
        """Command an ENU velocity (m/s), yaw (rad) and the altitude z (m) to hold."""
        for name, v in (("vx", vx), ("vy", vy), ("yaw", yaw), ("z", z)):
            if not math.isfinite(v):
                raise ValueError(f"UAV command {name} is not finite: {v!r}")
        target = VelocityTarget(t, vx, vy, yaw, z)
        self._send_velocity(target)
        self.last_command = target
        self.counters["commands"] += 1

    def hover(self, t: float, z: float | None = None) -> None:
        """Level hover: roll = pitch = 0, the current yaw, altitude ``z`` (or the current one)."""
        att = self.latest_attitude
        pos = self.latest_position
        yaw = att.yaw if att is not None else 0.0
        if z is None:
            z = pos.z if pos is not None else 0.0
        self.send_attitude_target(t, 0.0, 0.0, yaw, z)

    def _push_attitude(self, s: AttitudeSample) -> None:
        self._att.push(s.t, s)
        self.counters["attitude"] += 1

    def _push_position(self, s: PositionSample) -> None:
        self._pos.push(s.t, s)
        self.counters["position"] += 1

    @property
    def latest_attitude(self) -> AttitudeSample | None:
        return self._att.latest()

    @property
    def latest_position(self) -> PositionSample | None:
        return self._pos.latest()

    def attitude_at(self, t: float) -> AttitudeSample:
        """Attitude interpolated at time ``t`` (yaw through the wrap); clamped at the ends.

        Raises ``LinkError`` when the UAV has sent no attitude yet.
        """
        a, b, f = self._att.around(t)
        if f == 0.0:
            return a
        return AttitudeSample(t, a.roll + (b.roll - a.roll) * f,
                              a.pitch + (b.pitch - a.pitch) * f,
                              wrap_angle(a.yaw + wrap_angle(b.yaw - a.yaw) * f))

    def position_at(self, t: float) -> PositionSample:
        """Position interpolated at ``t``; raises ``LinkError`` before the first report."""
        a, b, f = self._pos.around(t)
        if f == 0.0:
            return a
        lerp = lambda p, q: p + (q - p) * f  # noqa: E731
        return PositionSample(t, lerp(a.x, b.x), lerp(a.y, b.y), lerp(a.z, b.z),
                              lerp(a.vx, b.vx), lerp(a.vy, b.vy), lerp(a.vz, b.vz))

    def __enter__(self) -> "UavLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimUavLink(UavLink):
    """The simulated quadcopter of a ``ground.sim.world.World``, in process.

    ``quad``: the world's quadcopter (``.attitude``, ``.position``, ``.velocity``,
    ``.command(roll_d, pitch_d, yaw_d, z_d)``); pass the world itself and its
    quadcopter is found.  The sim runner calls ``sample(t)`` after each dynamics step.
    """

    def __init__(self, world: Any, history_s: float = 2.0):
        super().__init__(history_s)
        from ground.sim.autopilot import SimFlightController

        quad = getattr(world, "uav", world)  # a World holds its quadcopter as .uav
        if not hasattr(quad, "command") or not hasattr(quad, "attitude"):
            raise TypeError("SimUavLink needs a World (or Quadcopter) with .command and .attitude")
        self.quad = quad
        self.fc = SimFlightController(quad)
        self._new = 0
        self._t_last: float | None = None
        self._action: str | None = None

    def sample(self, t: float) -> None:
        """Record the quadcopter's state at simulated time ``t`` (s); the simulated
        autopilot's outer loop then runs for the next step."""
        if self._t_last is not None and t > self._t_last:
            self.fc.update(t - self._t_last)
        self._t_last = t
        roll, pitch, yaw = self.quad.attitude
        px, py, pz = self.quad.position
        vx, vy, vz = self.quad.velocity
        self._push_attitude(AttitudeSample(t, float(roll), float(pitch), float(yaw)))
        self._push_position(PositionSample(t, float(px), float(py), float(pz),
                                           float(vx), float(vy), float(vz)))
        self._new += 1

    def poll(self, now: float) -> int:
        n, self._new = self._new, 0
        return n

    def _send_target(self, target: AttitudeTarget) -> None:
        if self._action is not None:
            return  # handed to the autopilot's own mode
        self.fc.attitude(target.roll, target.pitch, target.yaw, z=target.z)
        self.fc.update(0.0)  # the inner loop takes the target at once

    def _send_velocity(self, target: VelocityTarget) -> None:
        if self._action is not None:
            return
        self.fc.velocity(target.vx, target.vy, target.yaw, z=target.z)
        self.fc.update(0.0)

    def action(self, name: str, t: float, pump: Any = None) -> None:
        if name not in ACTIONS:
            raise LinkError(f"unknown UAV action {name!r}: use one of {', '.join(ACTIONS)}")
        self._action = name
        self.fc.set_mode(name)
        self.fc.update(0.0)


class FixedCameraLink(UavLink):
    """No UAV (``agc run --uav none``): a hand-held or mast-mounted camera looking
    straight down, the session driving the UGV only.

    It reports, at every ``poll``, a level attitude with yaw 0 at the ENU origin: the
    world frame of such a run is the camera's level frame (x towards the image's top
    edge, y towards its left edge, origin below the camera; ``ground.core.frames``), and
    waypoints are given in it.  ``height`` (m): the camera's height above the markers'
    plane when known (a mast); 0 leaves the pose to take it from the markers' known
    spacing in every frame (``ground.core.pose``).  Commands have no vehicle to go to:
    ``flies`` is False and the session sends none.
    """

    flies = False

    def __init__(self, height: float = 0.0, history_s: float = 2.0):
        super().__init__(history_s)
        if not height >= 0.0:
            raise ValueError(f"camera height must be >= 0 m, got {height!r}")
        self.height = float(height)

    def describe(self) -> str:
        return "none (fixed camera)"

    def poll(self, now: float) -> int:
        self._push_attitude(AttitudeSample(now, 0.0, 0.0, 0.0))
        self._push_position(PositionSample(now, 0.0, 0.0, self.height))
        return 1

    def _send_target(self, target: AttitudeTarget) -> None:
        raise LinkError("a fixed camera has no vehicle to command")
