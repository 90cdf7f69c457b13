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
``HeightSample``              the height above the take-off ground: the
                              position's z, or without a position (no GPS)
                              the barometer or a rangefinder
============================  ==============================================

Everything here is in ``ground.core.frames`` conventions: ENU world (m), FLU body, ZYX
Euler angles (rad), times in seconds on the session clock (a MAVLink backend maps
time_boot_ms onto it).  The NED/FRD conversion belongs in the MAVLink adapter only.

The link keeps a short history of attitude and position samples, so the session can
ask for the attitude at a video frame's capture time (``attitude_at``): frames arrive
late, and de-rotating a detection by the attitude of another instant is an error of
z * delta-tilt on the ground.

A vehicle without GPS (the paper's setting) reports no horizontal position at all:
``latest_position`` stays None, or goes stale when the fix is lost
(``position_fresh``), while the height (``height_at``, ``latest_height``) still
comes from its barometer or rangefinder; the session then places the UAV by its own
video (``ground.mission.session``).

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
from collections import deque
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
class HeightSample:
    """UAV height above the take-off ground ``z`` (m, up) and its rate ``vz`` (m/s, up)
    at ``t``; ``source``: what measured it (a position report, a barometer, a
    rangefinder)."""

    t: float
    z: float
    vz: float = 0.0
    source: str = "position"


#: A horizontal position older than this (s) is no position: the fix was lost.
POSITION_STALE_S = 1.0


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


def _interpolate_attitude(h: _History, t: float, smooth_s: float = 0.0) -> AttitudeSample:
    if smooth_s > 0.0 and h.times:
        i0 = bisect.bisect_left(h.times, t - 3.0 * smooth_s)
        i1 = bisect.bisect_right(h.times, t + 3.0 * smooth_s)
        if i1 - i0 >= 2:
            ref = h.items[i0].yaw
            sw = sr = sp = sy = 0.0
            for k in range(i0, i1):
                w = math.exp(-0.5 * ((h.times[k] - t) / smooth_s) ** 2)
                s = h.items[k]
                sw += w
                sr += w * s.roll
                sp += w * s.pitch
                sy += w * wrap_angle(s.yaw - ref)
            return AttitudeSample(t, sr / sw, sp / sw, wrap_angle(ref + sy / sw))
    a, b, f = h.around(t)
    if f == 0.0:
        return a
    return AttitudeSample(t, a.roll + (b.roll - a.roll) * f, a.pitch + (b.pitch - a.pitch) * f,
                          wrap_angle(a.yaw + wrap_angle(b.yaw - a.yaw) * f))


class UavLink(ABC):
    """A connection to a UAV (simulated or an autopilot); see the module docstring.

    ``history_s``: how many seconds of samples are kept for ``attitude_at`` /
    ``position_at`` (longer than the video latency plus the span the video latency
    estimator looks at, ``ground.core.latency``).
    """

    #: False for a camera with no vehicle under it (``FixedCameraLink``): the session
    #: then skips the take-off and sends no attitude commands.
    flies = True

    def __init__(self, history_s: float = 4.0):
        self._att = _History(history_s, "attitude")
        self._pos = _History(history_s, "position")
        self._gim = _History(history_s, "gimbal attitude")
        self._hgt = _History(history_s, "height")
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
        h = self.latest_height
        yaw = att.yaw if att is not None else 0.0
        if z is None:
            z = h.z if h is not None else 0.0
        self.send_attitude_target(t, 0.0, 0.0, yaw, z)

    def _push_attitude(self, s: AttitudeSample) -> None:
        self._att.push(s.t, s)
        self.counters["attitude"] += 1

    def _push_gimbal(self, s: AttitudeSample) -> None:
        """A gimbal attitude report (the camera's attitude in the earth frame, e.g.
        GIMBAL_DEVICE_ATTITUDE_STATUS or MOUNT_ORIENTATION)."""
        self._gim.push(s.t, s)
        self.counters["gimbal"] = self.counters.get("gimbal", 0) + 1

    def _push_position(self, s: PositionSample, height: bool = True) -> None:
        """A position report; its z is also the height unless ``height`` is False (a
        backend that takes the height from elsewhere)."""
        self._pos.push(s.t, s)
        self.counters["position"] += 1
        if height:
            self._hgt.push(s.t, HeightSample(s.t, s.z, s.vz, "position"))

    def _push_height(self, s: HeightSample) -> None:
        """A height without a horizontal position (barometer, rangefinder)."""
        self._hgt.push(s.t, s)
        self.counters["height"] = self.counters.get("height", 0) + 1

    @property
    def latest_attitude(self) -> AttitudeSample | None:
        return self._att.latest()

    @property
    def latest_position(self) -> PositionSample | None:
        return self._pos.latest()

    @property
    def latest_height(self) -> HeightSample | None:
        return self._hgt.latest()

    def position_fresh(self, now: float, max_age_s: float = POSITION_STALE_S) -> bool:
        """Whether the vehicle has reported a horizontal position in the last
        ``max_age_s`` (s) before session time ``now``: False without GPS, or once the
        fix is lost (a position history clamps at its last sample, which must then not
        be flown on)."""
        p = self._pos.latest()
        return p is not None and now - p.t <= max_age_s

    def height_at(self, t: float) -> float:
        """Height above the take-off ground (m) at ``t``, interpolated; clamped at the
        ends.  Raises ``LinkError`` before the first report."""
        a, b, f = self._hgt.around(t)
        return a.z + (b.z - a.z) * f

    def attitude_at(self, t: float, smooth_s: float = 0.0) -> AttitudeSample:
        """Attitude interpolated at time ``t`` (yaw through the wrap); clamped at the ends.

        ``smooth_s`` > 0: the Gaussian-weighted mean (1 sigma ``smooth_s``) of the
        samples around ``t``, on both sides -- for a video frame 100-200 ms old the
        later samples are already in, so the reports' noise can be averaged without
        delaying them.  Raises ``LinkError`` when the UAV has sent no attitude yet.
        """
        return _interpolate_attitude(self._att, t, smooth_s)

    def gimbal_attitude_at(self, t: float, smooth_s: float = 0.0) -> AttitudeSample:
        """The camera gimbal's reported attitude (earth frame) at ``t``, as
        ``attitude_at``; raises ``LinkError`` when the UAV reports no gimbal."""
        return _interpolate_attitude(self._gim, t, smooth_s)

    def attitude_history(self, gimbal: bool = False) -> tuple[list[float], list[float], list[float]]:
        """The kept attitude samples (or the gimbal's) as (times s, roll rad, pitch rad)."""
        h = self._gim if gimbal else self._att
        return (list(h.times), [a.roll for a in h.items], [a.pitch for a in h.items])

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

    ``sensing``: None reports the simulator's exact state at every step (the
    truth-fed reference); a ``ground.sim.sensing.UavSensing`` reports what a real
    autopilot would -- its errors, at its stream rates (``cfg.attitude_hz``,
    ``cfg.position_hz``), each reading stamped with the instant it describes (as
    time_boot_ms does) but delivered ``attitude_latency_s`` later -- and commands go
    to the airframe through its ``autopilot_target`` (the autopilot flies on its own
    biased estimate).  ``gimbal``: a ``ground.sim.sensing.Gimbal`` (stepped by the
    runner) whose camera attitude is reported with the attitude.  ``gps``: False
    reports no horizontal position, only the height (the barometer's, with the sensing
    model's errors), as a GPS-denied autopilot does; it may be switched at any time
    (a fix lost in flight).
    """

    def __init__(self, world: Any, history_s: float = 4.0, sensing: Any = None,
                 gimbal: Any = None, position_error: Any = None, gps: bool = True):
        super().__init__(history_s)
        self.gps = bool(gps)
        # position_error(t) -> (ex, ey) m added to the reported horizontal position (a
        # GPS error model), or None for the true position.
        self.position_error = position_error
        from ground.sim.autopilot import SimFlightController

        quad = getattr(world, "uav", world)  # a World holds its quadcopter as .uav
        if not hasattr(quad, "command") or not hasattr(quad, "attitude"):
            raise TypeError("SimUavLink needs a World (or Quadcopter) with .command and .attitude")
        self.quad = quad
        self.fc = SimFlightController(quad)
        self.sensing = sensing
        self.gimbal = gimbal
        self._new = 0
        self._t = 0.0
        self._t_last: float | None = None
        self._action: str | None = None
        self._next_att = self._next_pos = -math.inf
        self._queue: deque[tuple[float, Any]] = deque()

    def sample(self, t: float) -> None:
        """Record the quadcopter's state at simulated time ``t`` (s); the simulated
        autopilot's outer loop then runs for the next step."""
        if self._t_last is not None and t > self._t_last:
            self.fc.update(t - self._t_last)
        self._t_last = t
        self._t = t
        roll, pitch, yaw = (float(a) for a in self.quad.attitude)
        pos = tuple(float(p) for p in self.quad.position)
        if self.position_error is not None:
            # a GPS error model: position_error(t) -> (ex, ey) m
            ex, ey = self.position_error(t)
            pos = (pos[0] + ex, pos[1] + ey, pos[2])
        vel = tuple(float(v) for v in self.quad.velocity)
        sn = self.sensing
        if sn is None:
            self._push_attitude(AttitudeSample(t, roll, pitch, yaw))
            if self.gps:
                self._push_position(PositionSample(t, *pos, *vel))
            else:
                self._push_height(HeightSample(t, pos[2], vel[2], "baro"))
            if self.gimbal is not None:
                self._push_gimbal(AttitudeSample(t, *self.gimbal.camera_tilt, yaw))
            self._new += 1
            return
        arrive = t + sn.attitude_latency_s
        if t >= self._next_att - 1e-9:
            self._next_att = max(self._next_att + 1.0 / sn.cfg.attitude_hz, t)
            r, p, y = sn.attitude(t, roll, pitch, yaw)
            self._queue.append((arrive, AttitudeSample(t, r, p, y)))
            if self.gimbal is not None:
                gr, gp = self.gimbal.report()
                self._queue.append((arrive, ("gimbal", AttitudeSample(t, gr, gp, y))))
        if t >= self._next_pos - 1e-9:
            self._next_pos = max(self._next_pos + 1.0 / sn.cfg.position_hz, t)
            m = sn.position(t, pos, vel)
            self._queue.append((arrive, PositionSample(t, m.x, m.y, m.z, m.vx, m.vy, m.vz)
                                if self.gps else HeightSample(t, m.z, m.vz, "baro")))
        while self._queue and self._queue[0][0] <= t + 1e-9:
            item = self._queue.popleft()[1]
            if isinstance(item, AttitudeSample):
                self._push_attitude(item)
            elif isinstance(item, PositionSample):
                self._push_position(item)
            elif isinstance(item, HeightSample):
                self._push_height(item)
            else:
                self._push_gimbal(item[1])
            self._new += 1

    def poll(self, now: float) -> int:
        n, self._new = self._new, 0
        return n

    def _send_target(self, target: AttitudeTarget) -> None:
        if self._action is not None:
            return  # handed to the autopilot's own mode
        r, p, y, z = target.roll, target.pitch, target.yaw, target.z
        if self.sensing is not None:
            r, p, y, z = self.sensing.autopilot_target(self._t, r, p, y, z)
        self.fc.attitude(r, p, y, z=z)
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
