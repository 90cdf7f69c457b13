"""The ground session: ONE loop for simulated and real runs.

Each control tick (50 Hz, the paper's real-time interrupt) the session

1. takes in what the UAV link reported (attitude, position; kept with timestamps)
   and what the UGV sent (TELEMETRY, ACK);
2. takes the newest video frame, if one arrived: marker tracking (``tracker``), then
   the pose in the level frame, de-rotated by the UAV's roll and pitch *at the
   frame's capture time* (``UavLink.attitude_at``; ``compensate=False`` skips the
   de-rotation, for the comparison), then d and alpha to the current waypoint, and
   feeds the DES filters;
3. sends the UGV a SETPOINT (d, alpha), the DES prediction to the tick's time (so
   50 Hz setpoints come from 30 fps video; flagged ``SP_PREDICTED`` when no new
   frame came this tick);
4. sends the UAV the servo law's desired roll and pitch (PD on the UGV's level-frame
   offset from the nadir and its DES trend), with yaw held and the hover altitude.

Waypoints are points on the ground, in the visual ground frame G
(``ground.core.groundframe``): video frames with pixels are registered to a
reference of the ground texture (the UGV masked out) and give the UAV's pose in G,
fused with its reported velocity and yaw -- at ``ground_frame_params.register_hz``
(3 a second by default, sooner when the UAV moves or turns; every frame when no
velocity is reported), the frames between carried by the reported motion (the loop
itself, tracking and servo, needs no registration); a waypoint w is placed in the level frame
of the frame being processed through that pose, w_level = R(-yaw_G) (w - p_G), so it
stays on the ground point it was given for while the UAV drifts and turns, whatever
its GPS says.  Waypoint files (ENU metres) are in G: G is set up on the first good
frame aligned with the UAV's reported ENU position and yaw.  A click
becomes a G point through the camera model, the attitude and altitude of the clicked
frame's capture time and that frame's pose in G (``frame_pose``).  When
registration is lost (featureless ground, blur, repetitive texture, large motion)
the pose falls back to the reported position (through the G <-> ENU offset the
ground frame keeps), with a warning in the record; with ``ground_frame=False``, or
frames without pixels (the simulator's dynamics-only mode), the reported position is
used directly: w_level = R(-yaw) (w_enu - p_uav).  d and alpha are then computed
between the UGV's markers and that point, both in the level frame.

Without GPS (the paper's setting: ArduCopter in GUIDED_NOGPS, servoed by the video
alone) the UAV link reports attitude and height (barometer or rangefinder:
``UavLink.height_at``) but no horizontal position, and a position that stops coming
(a fix lost) counts as none after ``ground.links.uav.POSITION_STALE_S``.  The session
then places the UAV by its video:

* G is set up on the first good frame after the take-off, at the origin, with the
  compass yaw; the first time the UGV is seen after that (before it was sent a
  SETPOINT, so it still stands at ``SessionConfig.ugv_start``), G is moved so that
  its markers sit on that start: nadir = start - R(yaw) rc_level
  (``GroundFrame.translate``).  G is then the session's frame and the route, given
  from the UGV's start, lands on the ground it was planned on, whatever the UAV
  drifted while climbing; until then no waypoint is placed (the UGV waits);
* the UAV's position and velocity are the ground frame's: its registered poses, and their slope over the last
  0.4 s for the velocity (``ground.core.groundframe.visual_velocity``), carried to
  the tick with the UAV's own acceleration from its attitude (as the servo error is);
  every frame is registered (nothing else carries the pose between frames).  That is
  what the take-off hold, the brake when the UGV is lost, the tilt-bias estimate and
  the recorded ``/uav/pose`` use;
* with neither (featureless ground, the ground frame off), the take-off and the
  brake are a level attitude (the autopilot's own ALT_HOLD-like behaviour), and a
  waypoint that cannot be placed holds the UGV, with one warning in the record.

Waypoint sequencing (decided here, documented for users): the next waypoint is sent
when the DES-smoothed d has stayed at or below ``reach_distance`` (the scenario's
``route.reach_distance``, > L since d -> L), with |alpha| <= ``reach_alpha``, for
``reach_hold_s`` seconds.  The angle condition matters for a waypoint straight
behind the UGV: the law backs up onto it (alpha ~ pi), and d passes below the
tolerance before the UGV has crossed it and turned to face it.  The
UGV's own report is not used: the firmware only knows d and alpha, so "reached" is a
ground-side decision, as in the paper, where the operator clicks the next waypoint
when the UGV has reached the last one.

Phases: ``takeoff`` (climb to the hover altitude, level), ``acquire`` (hover until
the UGV is tracked), ``track`` (the loop above), ``paused`` (see below), ``stop``.
The orderly stop -- STOP to the UGV, a level hover to the UAV, the record closed with
its summary -- happens at the end of the route, at the duration limit, on Ctrl-C and
on any error; the error is then re-raised.  At the end of the route the UAV is also
handed to the autopilot's own hold (``end_action``, "hold": LOITER / AUTO.LOITER), so
it stays over the stopped UGV and waits for the operator.

UAV output (``uav_output``): "attitude" sends the paper's servo law (roll, pitch);
"velocity" sends ``ground.core.servo.velocity_servo``'s velocity for autopilots whose
own velocity loop should do the work (altitude held by the link).

UAV failsafes, checked every tick from ``UavLink.health`` (nothing here leaves the UGV
driving):

* no fresh UAV attitude for ``uav_stale_s`` (0.5 s) while tracking -> STOP to the UGV
  and a level hold, until the attitude stream is back;
* the vehicle's heartbeat silent for ``heartbeat_silence_s`` (2 s) -> STOP to the UGV
  and the session *pauses* (phase ``paused``, the UGV held stopped, the UAV still asked to
  hold level); when heartbeats return it resumes at ``acquire`` (same waypoint);
* the UGV lost in the video -> at once the UAV holds level at zero velocity (the
  brake), the UGV gets STOP; after ``lost_abort_s`` the ``lost_action``: "abort"
  (the session ends with an error, the UAV levelled), or the autopilot's "hold",
  "land" or "rtl" (the session ends with that reason);
* the vehicle leaves the mode the link put it in (a pilot took over, or the
  autopilot's own failsafe) -> the session stops commanding the UAV (``release``),
  stops the UGV and ends, saying which mode the vehicle is in now;
* battery at or below ``battery_warn_pct`` -> one warning; at or below
  ``battery_action_pct`` -> STOP to the UGV, the ``battery_action`` ("land", "rtl"
  or "hold"), and the session ends.

Time comes from a ``Clock``: ``WallClock`` for real runs; the simulator's clock
advances the simulated world in lockstep (``ground.sim.rig``), so the same
loop runs deterministically and faster than real time.
"""

from __future__ import annotations

import bisect
import math
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Protocol

from ground.core.camera import CameraModel
from ground.core.clicks import FramePose
from ground.core.des import DESBank, DESParams
from ground.errors import AgcError, LinkError, ProtocolMismatch
from ground.core.frames import level_to_world_xy, world_to_level_xy
from ground.core.groundframe import VISION, GroundFrame, GroundFrameParams, Report
from ground.links.uav import PositionSample, UavLink
from ground.links.ugv import UgvLink
from ground.core.pose import MARKER_SPACING_M, PoseEstimator, alpha_d
from ground.core.servo import ServoGains, servo_law, velocity_servo
from ground.mission.operator import OperatorCommand, OperatorError
from ground.core.tiltbias import tilt_acceleration
from protocol import messages as pm


#: The window (s) of registered frames whose line gives a UAV without GPS its position
#: and velocity (ground.core.groundframe.visual_velocity): long enough to average the
#: registration's wobble (the de-rotation by an attitude a few ms off, at tilt rates of
#: a hover, moves the pose by centimetres at the 3-5 Hz of the attitude loop), and the
#: half-window's lag is carried by the attitude (Session._uav_motion).
VISUAL_VELOCITY_WINDOW_S = 0.6
#: The keep-in-view limit lets a marker this close (px) to the image border, never
#: closer, while the UAV tilts towards the UGV (Session._keep_in_view): more than the
#: radius of a marker's blob at the hover height, so the tracker still sees it whole.
VIEW_EDGE_PX = 8.0
#: Without GPS the ground frame starts during the climb, from this height (m).
GROUND_FRAME_MIN_CLIMB_M = 1.5
#: ... and is dead-reckoned on the attitude for this long (s) after the last good one.
VISUAL_DEAD_RECKONING_S = 2.0


# ------------------------------------------------------------------------------ edges

@dataclass
class Frame:
    """One video frame: capture time ``t`` (s, session clock), BGR ``image`` or, in the
    simulator's dynamics-only mode, a ready ``detection`` instead (no pixels drawn)."""

    t: float
    image: Any = None
    detection: Any = None
    index: int = 0


class VideoSource(Protocol):
    """Where frames come from: ``read(now)`` returns the newest frame that has arrived
    by session time ``now`` and was not returned before, or None."""

    def read(self, now: float) -> Frame | None: ...


class Clock(Protocol):
    """The session's time base (s).  A clock may set ``lockstep = True`` (the
    simulator's): the session then waits for its background work at fixed points
    instead of taking it when done, so runs are reproducible."""

    def now(self) -> float: ...

    def wait_until(self, t: float) -> None: ...

    def pump(self) -> float:
        """Let the peers run a little (waiting for an answer); return the new time."""
        ...


class CaptureVideo:
    """A live video source (``ground.vision.source.VideoSource``: a camera index, a
    file or a stream URL) read on a thread, for real runs.

    The thread keeps only the newest frame (a control loop wants the latest view,
    not a backlog); its capture time is taken on ``clock`` when the frame was
    grabbed, minus ``latency_s`` (the camera-to-ground-station delay, to be measured
    for a given radio link), so ``UavLink.attitude_at`` finds the attitude of the
    instant the picture was taken.  A file is read at its own frame rate.
    """

    def __init__(self, source: str, clock: "Clock", latency_s: float = 0.0):
        import threading

        from ground.vision.source import VideoSource as _Capture

        self._cap = _Capture(source)
        self.clock = clock
        self.latency = float(latency_s)
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._returned = -1
        self.error: Exception | None = None
        self.ended = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="agc-video", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = self.clock.now()
        try:
            for index, t_file, image in self._cap.frames():
                if self._stop:
                    break
                if self._cap.kind == "file":
                    # Pace a file to its timestamps, as if it were live.
                    ahead = t0 + t_file - self.clock.now()
                    if ahead > 0:
                        time.sleep(ahead)
                t = self.clock.now() - self.latency
                with self._lock:
                    self._latest = Frame(t, image=image, index=index)
        except Exception as exc:  # noqa: BLE001 - handed to the session's thread
            self.error = exc
        finally:
            self.ended = True

    def read(self, now: float) -> Frame | None:
        if self.error is not None:
            raise self.error
        with self._lock:
            f = self._latest
        if f is None or f.index == self._returned:
            return None
        self._returned = f.index
        return f

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        self._cap.close()


class WallClock:
    """Real time (``time.monotonic``), for runs with real robots."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0:
            time.sleep(dt)

    def pump(self) -> float:
        time.sleep(0.005)
        return self.now()


# ------------------------------------------------------------------------------ config

@dataclass
class SessionConfig:
    """Everything the loop needs besides its edges (SI units).

    ``L`` (m) and ``K`` (1/s): the UGV law's parameters, sent to the board in CONFIG
    with ``vmax`` (m/s), ``accel`` (m/s^2), ``link_timeout`` (s) and ``telem_hz``.
    ``gains``: the UAV servo's PD gains and tilt limit.  ``des``: DES parameters of
    the servo channels (x_rc, y_rc) and of the waypoint channels (d, alpha).
    ``hover_altitude`` (m); ``yaw`` (rad) to hold, None = the UAV's yaw at start.
    ``compensate``: de-rotate detections by roll and pitch; ``attitude_at_capture``:
    use the attitude at the frame's capture time (False: the latest one; both
    switches exist for the comparisons).  ``view_margin_px``: the keep-in-view tilt
    limit's margin (< 0 disables it).  ``start_at``: begin the loop at this clock
    time (the simulator's: so the run does not depend on how many round trips the
    handshake took).  ``open_route``: the route may start empty and grows with the
    operator's waypoints; at its end the UGV waits for more instead of the session
    ending.  ``start_held``: the UGV waits for the operator's ``start`` command.
    ``gimbal``: the camera is on a stabilising gimbal; detections
    are de-rotated by the gimbal's reported attitude (``UavLink.gimbal_attitude_at``)
    instead of the airframe's.  ``video_delay_s``: how long before its stamp a frame
    was taken (s; what the video source did not already take off); with
    ``estimate_latency`` the session measures it in flight (``ground.core.latency``:
    the delay that makes the de-rotated marker track smoothest) and uses its estimate
    from the moment it is trusted.
    ``ground_frame``: anchor waypoints in the visual ground frame (``ground_frame_params``
    tunes it, its ``register_hz`` is how often a frame is registered; False: from the
    UAV's reported position only).  ``ground_frame_worker``: register on a worker
    thread (OpenCV releases the GIL), off the control path: a frame's registration
    runs while the loop goes on and is applied to that frame when the next frame
    comes in, before the next frame's waypoint is placed.  On the wall clock the loop
    never waits for it: a frame that comes in while it still runs is placed with the
    prediction alone (not registered, not carried), and the registration is applied
    when done; the simulator's lockstep clock (``clock.lockstep``) waits for it
    instead, so its runs stay deterministic.  False: registered at the end of the
    frame's tick, after its SETPOINT.
    ``ugv_start``: where the UGV stands when the session starts (m, the session's
    frame; the point the route was placed from).  A UAV that reports no horizontal
    position (no GPS) is placed by it until the ground frame is set up: the UGV has
    not moved yet, so the UAV's nadir is ``ugv_start`` minus the markers' offset in
    the frame (see "Without GPS" in the module docstring).
    """

    waypoints: list[tuple[float, float]]
    camera: CameraModel
    marker_spacing: float = MARKER_SPACING_M
    L: float = 0.15
    K: float = 0.1
    vmax: float = 0.5
    accel: float = 0.0
    link_timeout: float = 0.1
    telem_hz: float = 10.0
    gains: ServoGains = field(default_factory=ServoGains)
    des: DESParams = field(default_factory=DESParams)
    hover_altitude: float = 3.0
    yaw: float | None = None
    reach_distance: float = 0.25
    reach_hold_s: float = 0.5
    reach_alpha: float = 0.25
    control_hz: float = 50.0
    compensate: bool = True
    configure_ugv: bool = True
    takeoff_timeout_s: float = 20.0
    takeoff_fraction: float = 0.95
    acquire_timeout_s: float = 10.0
    lost_abort_s: float = 10.0
    duration_s: float = 600.0
    settle_s: float = 3.0
    image_hz: float = 2.0
    view_margin_px: float = 24.0
    link_silence_s: float = 2.0
    attitude_at_capture: bool = True
    start_at: float | None = None
    uav_output: str = "attitude"
    velocity_gain: float = 0.8
    velocity_max: float = 2.0
    lost_action: str = "abort"
    heartbeat_silence_s: float = 2.0
    uav_stale_s: float = 0.5
    battery_warn_pct: float = 30.0
    battery_action_pct: float = 20.0
    battery_action: str = "land"
    end_action: str | None = "hold"
    record_wire: bool = True
    open_route: bool = False
    start_held: bool = False
    gimbal: bool = False
    predict_uav_motion: bool = True
    attitude_smooth_s: float = 0.0
    estimate_tilt_bias: bool = False
    video_delay_s: float = 0.0
    estimate_latency: bool = False
    ground_frame: bool = True
    ground_frame_params: GroundFrameParams | None = None
    ground_frame_worker: bool = True
    ugv_start: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not self.waypoints and not self.open_route:
            raise AgcError("the route has no waypoints: give at least one (ENU, m)")
        if self.reach_distance <= self.L:
            raise AgcError(f"reach_distance ({self.reach_distance} m) must exceed L "
                           f"({self.L} m): d converges to L, never below it")
        if not self.control_hz > 0:
            raise AgcError("control_hz must be > 0")
        if self.uav_output not in ("attitude", "velocity"):
            raise AgcError(f"uav_output must be attitude or velocity, not {self.uav_output!r}")
        if self.lost_action not in ("abort", "hold", "land", "rtl"):
            raise AgcError(f"lost_action must be abort, hold, land or rtl, not "
                           f"{self.lost_action!r}")
        if self.battery_action not in ("hold", "land", "rtl"):
            raise AgcError(f"battery_action must be hold, land or rtl, not "
                           f"{self.battery_action!r}")
        if self.end_action not in (None, "hold", "land", "rtl"):
            raise AgcError(f"end_action must be hold, land, rtl or none, not "
                           f"{self.end_action!r}")


@dataclass
class SessionResult:
    """What a run did; ``summary`` holds the figures also written into the record."""

    reason: str
    waypoints_reached: int
    waypoints_total: int
    duration_s: float
    frames: int
    frames_detected: int
    summary: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------ session

TAKEOFF, ACQUIRE, TRACK, PAUSED, STOPPED = "takeoff", "acquire", "track", "paused", "stop"
# Operator holds of the UGV (Session.hold) and UAV tasks (Session.uav_task).
HELD_READY, HELD_PAUSED, HELD_ESTOP = "ready", "paused", "estop"
LINKS_RECORD_S = 1.0   # /session/links period (s of session time)
LAND, RTL = "land", "rtl"


class Session:
    """The session loop; ``run()`` until the route ends (see the module docstring).

    ``record``: a ``ground.infra.record.Recorder`` or None; the session closes it.
    ``on_tick``: optional ``callable(session, t)`` after each tick (progress bars,
    the simulator's truth recording).  ``on_frame``: optional
    ``callable(session, frame)`` after each video frame was processed (the HMI's
    video; ``last_detection`` holds its detection).  Both run on the loop's thread
    and must not block.  ``post(cmd)`` takes operator commands from any thread.
    """

    def __init__(self, config: SessionConfig, video: VideoSource, tracker: Any,
                 ugv: UgvLink, uav: UavLink, clock: Clock, record: Any = None,
                 on_tick: Callable[["Session", float], None] | None = None,
                 meta: dict[str, Any] | None = None):
        self.cfg = config
        self.video, self.tracker = video, tracker
        self.ugv, self.uav, self.clock = ugv, uav, clock
        self.rec = record
        self.on_tick = on_tick
        self.meta = dict(meta or {})
        self.estimator = PoseEstimator(config.camera, config.marker_spacing)
        self.ground = GroundFrame(config.camera, config.ground_frame_params) \
            if config.ground_frame else None
        self.ground_pose = None
        self._pending_ground: tuple | None = None
        # A registration running on the worker: (job, future of GroundFrame.measure);
        # waited for on a lockstep clock (deterministic runs), never on the wall clock.
        self._ground_job: tuple | None = None
        self._ground_pool: Any = None
        self._ground_wait = bool(getattr(clock, "lockstep", False))
        self.ground_skipped = 0
        # Two banks: the servo channels are continuous over the whole run, while d and
        # alpha belong to one waypoint and start afresh when it changes.
        self.des_servo = DESBank(config.des)
        self.des_wp = DESBank(config.des)
        self.phase = TAKEOFF
        self.t_phase = 0.0
        self.wp_index = 0
        self.reached = 0
        self._reach_since: float | None = None
        self._yaw = config.yaw
        self._hold_at: tuple[float, float] | None = None
        self._hold_src = ""          # what _hold_at was measured by (reported, vision)
        self._bias_t = -math.inf     # the last visual-velocity instant fed to the bias
        self._unplaced_warned = False
        self._anchored = False       # no GPS: G moved onto the UGV's start (_anchor_ground)
        self._fresh = False
        self._lost_since: float | None = None
        self._last_image_t = -math.inf
        self._pending_image: Frame | None = None
        self.frames = 0
        self.frames_detected = 0
        self.ticks = 0
        self._next_links = -math.inf
        self.view_limited = 0
        self._last_rx = 0.0
        self.last_pose = None
        self.last_setpoint: tuple[float, float] | None = None
        self.stop_reason = ""
        self.t = 0.0
        self.t_start = 0.0
        self._uav_released = False   # a pilot or an autopilot action has the UAV
        self._battery_warned = False
        self._pause_reason = ""
        # The route as it is now (the operator edits it); cfg.waypoints stays the plan.
        self.route: list[tuple[float, float]] = [(float(w[0]), float(w[1]))
                                                 for w in config.waypoints]
        # Bumped whenever the current waypoint changes (next one, moved, deleted): the
        # wire's wp_id tells the board it is a new target.
        self._wp_serial = 0
        # Operator commands from other threads; deque append/popleft are atomic.
        self._inbox: deque[OperatorCommand] = deque()
        self.hold: str | None = HELD_READY if config.start_held else None
        self.uav_task: str | None = None
        self._operator_stop = False
        self._held_mode, self._held_at, self._held_sp = -1, -math.inf, -1
        self.on_frame: Callable[["Session", Frame], None] | None = None
        self.last_detection: Any = None
        self.last_mode = ""
        self.video_delay = float(config.video_delay_s)
        self.tilt_bias = (0.0, 0.0)
        self._bias_est = None
        if config.estimate_tilt_bias:
            from ground.core.tiltbias import TiltBiasEstimator

            self._bias_est = TiltBiasEstimator(window_s=10.0)
        self.latency = None
        if config.estimate_latency:
            from ground.core.latency import LatencyEstimator

            self.latency = LatencyEstimator(config.camera)
        if record is not None and config.record_wire:
            ugv.tap = self._tap

    # -- recording helpers ----------------------------------------------------------
    def _tap(self, direction: str, data: bytes) -> None:
        self.rec.write("/ugv/wire", self.t, {"t": self.t, "dir": direction, "hex": data.hex()})

    def _log(self, msg: str, level: str = "info") -> None:
        if self.rec is not None:
            self.rec.log(self.t, msg, level)

    def _set_phase(self, phase: str, reason: str) -> None:
        self.phase = phase
        self.t_phase = self.t
        if self.rec is not None:
            self.rec.write("/session/phase", self.t, {"t": self.t, "phase": phase,
                                                      "reason": reason})
            self._log(f"phase {phase}: {reason}")

    @property
    def waypoint(self) -> tuple[float, float] | None:
        """The current waypoint (m, ENU), None when the route is empty or done (an
        open route waiting for the operator)."""
        if self.wp_index < len(self.route):
            return self.route[self.wp_index]
        if self.cfg.open_route or not self.route:
            return None
        return self.route[-1]

    @property
    def wp_id(self) -> int:
        # The wire's waypoint id is 4 bits (it wraps); the board only compares it.
        return self._wp_serial & 0x0F

    def _waypoint_event(self, event: str, reason: str, index: int | None = None,
                        source: dict[str, Any] | None = None) -> None:
        i = self.wp_index if index is None else index
        if i >= len(self.route):
            return
        x, y = self.route[i]
        if self.rec is not None:
            row = {"t": self.t, "index": i, "wp_id": self.wp_id, "x": x, "y": y,
                   "event": event, "reason": reason}
            if source:
                row["source"] = source
            self.rec.write("/session/waypoint", self.t, row)
        self._log(f"waypoint {i + 1}/{len(self.route)} ({x:.2f}, {y:.2f}) {event}: {reason}")

    # -- operator commands -------------------------------------------------------------
    def post(self, cmd: OperatorCommand) -> None:
        """Queue an operator command (any thread); it is applied at the next tick."""
        if not isinstance(cmd, OperatorCommand):
            raise OperatorError(f"post() takes an OperatorCommand, got {type(cmd).__name__}")
        self._inbox.append(cmd)

    def frame_pose(self, t: float) -> FramePose:
        """The camera's pose at session time ``t`` in the session's ground frame (the
        visual ground frame's pose of that frame when there is one, else the UAV's
        reported position and yaw): what a click on a frame captured at ``t``
        is placed with (``ground.core.clicks``).  Without a reported altitude (a fixed
        camera of unknown height) z is the one the markers' spacing last gave."""
        att = self.uav.attitude_at(t)
        pos = self._reported_at(t)
        z = self._height(t)
        if not z > 0.05 and self.last_pose is not None:
            z = self.last_pose.z   # no altitude reported: the one the markers gave
        gf = self.ground
        if self._awaiting_anchor(pos):
            raise AgcError("cannot place a point of this frame yet: the UAV reports no "
                           "position (no GPS) and the ground frame is not yet anchored on the "
                           "UGV's start -- wait until the UGV has been seen")
        if gf is not None and gf.last is not None:
            # In the visual ground frame: the registered pose of that frame, or the one
            # predicted for it (a frame not registered yet, at the end of its tick).
            gp = gf.pose_at(t)
            if gp is None or abs(gp.t - t) > 1e-6:
                gp = gf.predicted(t, self._report(att, pos))
            if gp is not None:
                return FramePose(gp.x, gp.y, z, att.roll, att.pitch, gp.yaw)
        if pos is not None:
            return FramePose(pos.x, pos.y, z, att.roll, att.pitch, att.yaw)
        anchor = self._anchored_nadir(att, self.last_pose)
        if anchor is None:
            raise AgcError("cannot place a point of this frame yet: the UAV reports no "
                           "position (no GPS) and the ground frame is not set up -- wait until "
                           "the telemetry shows the ground frame registered")
        return FramePose(anchor[0], anchor[1], z, att.roll, att.pitch, att.yaw)

    def _new_current(self, reason: str, source: dict[str, Any] | None = None) -> None:
        self._wp_serial += 1
        self._reach_since = None
        self.des_wp.reset()
        self._waypoint_event("current", reason, source=source)

    def _apply_commands(self) -> None:
        while self._inbox:
            cmd = self._inbox.popleft()
            try:
                result = self._apply(cmd)
            except OperatorError as exc:
                result = f"refused: {exc}"
                self._log(f"operator {cmd.op}: {result}", "warning")
            if self.rec is not None:
                self.rec.write("/session/operator", self.t, {
                    "t": self.t, "op": cmd.op, "x": cmd.x, "y": cmd.y, "index": cmd.index,
                    "source": dict(cmd.source), "result": result})

    def _apply(self, cmd: OperatorCommand) -> str:
        op, n = cmd.op, len(self.route)
        if op == "estop":
            # Sent at once (before anything else this tick); repeated while latched.
            self._held_mode = -1
            self._hold_ugv(self.t, pm.STOP_ESTOP)
            if self.hold != HELD_ESTOP:
                self._log("operator: EMERGENCY STOP (UGV latched, UAV holding)", "warning")
            self.hold = HELD_ESTOP
            return "ok"
        if op == "release":
            if self.hold != HELD_ESTOP:
                raise OperatorError("no emergency stop to release")
            self.ugv.send_stop(pm.STOP_RELEASE)
            self.hold = HELD_PAUSED
            self._log("operator: emergency stop released; paused (resume to drive)")
            return "ok"
        if op == "stop":
            self._operator_stop = True
            return "ok"
        if op in ("land", "rtl"):
            if self.uav_task == LAND and op == "rtl":
                raise OperatorError("the UAV is already landing")
            self.uav_task = LAND if op == "land" else RTL
            self._log(f"operator: {'landing' if op == 'land' else 'returning to launch'}")
            return "ok"
        if op in ("start", "resume", "pause"):
            if self.hold == HELD_ESTOP:
                raise OperatorError("the emergency stop is latched: release it first")
            if op == "pause":
                self.hold = HELD_PAUSED
            elif op == "start" and self.hold != HELD_READY:
                raise OperatorError("already started (use resume after a pause)")
            else:
                self.hold = None
            self._log(f"operator: {op}")
            return "ok"
        if op == "add":
            was_waiting = self.wp_index >= n
            self.route.append((float(cmd.x), float(cmd.y)))
            self._waypoint_event("added", "operator", index=n, source=cmd.source)
            if was_waiting and self.phase == TRACK:
                self.wp_index = n
                self._new_current("added by the operator", cmd.source)
            return "ok"
        i = cmd.index
        if i >= n:
            raise OperatorError(f"there is no waypoint {i + 1} (the route has {n})")
        if op == "move":
            self.route[i] = (float(cmd.x), float(cmd.y))
            self._waypoint_event("moved", "operator", index=i, source=cmd.source)
            if i == self.wp_index:
                self._new_current("moved by the operator", cmd.source)
            return "ok"
        # delete
        self._waypoint_event("deleted", "operator", index=i)
        del self.route[i]
        if i < self.wp_index:
            self.wp_index -= 1
        elif i == self.wp_index:
            if self.wp_index < len(self.route):
                self._new_current("previous one deleted by the operator")
            else:
                self._wp_serial += 1
                self.des_wp.reset()
                self._log("route empty: waiting for waypoints")
        return "ok"

    # -- start -----------------------------------------------------------------------------
    def start(self) -> None:
        """Bring the links up: UAV state, HELLO handshake and CONFIG with the UGV."""
        c = self.cfg
        self.t = self.t_start = self.clock.now()
        if self.rec is not None:
            self.rec.write("/session/meta", self.t, {"meta": self.meta_record()})
        self.uav.poll(self.t)
        t_wait = self.t
        while self.uav.latest_attitude is None:
            t_wait = self.clock.pump()
            self.uav.poll(t_wait)
            if t_wait - self.t > 5.0:
                raise LinkError("the UAV has sent no attitude for 5 s: check the UAV link")
        if self._yaw is None:
            self._yaw = self.uav.latest_attitude.yaw
        peer = self.ugv.handshake(timeout=2.0, pump=self.clock.pump)
        self._log(f"UGV board: {peer.role_name}, protocol {peer.major}.{peer.minor}, "
                  f"software {'.'.join(map(str, peer.software))}")
        if c.configure_ugv:
            applied = self.ugv.configure(c.K, c.L, c.vmax, c.accel, c.link_timeout,
                                         c.telem_hz, pump=self.clock.pump)
            self._log(f"UGV configured: {applied}")
        self.uav.start_flight(self.clock.now(), c.hover_altitude, pump=self.clock.pump)
        self._log(f"UAV ready: {self.uav.health(self.clock.now()).mode}")
        if c.start_at is not None and self.clock.now() < c.start_at:
            self.clock.wait_until(c.start_at)
        self.t = self._last_rx = self.clock.now()
        if self.uav.flies:
            self._set_phase(TAKEOFF, f"climbing to {c.hover_altitude:g} m")
        else:
            self._set_phase(ACQUIRE, "fixed camera: no take-off")

    def meta_record(self) -> dict[str, Any]:
        c = self.cfg
        m = {"waypoints": [list(w) for w in c.waypoints], "waypoints_total": len(c.waypoints),
             "L": c.L, "K": c.K, "K1": c.gains.k1, "K2": c.gains.k2,
             "max_tilt": c.gains.max_tilt, "vmax": c.vmax, "hover_altitude": c.hover_altitude,
             "reach_distance": c.reach_distance, "reach_hold_s": c.reach_hold_s,
             "reach_alpha": c.reach_alpha,
             "control_hz": c.control_hz, "compensate": c.compensate, "settle_s": c.settle_s,
             "camera": {"fx": c.camera.fx, "fy": c.camera.fy, "cx": c.camera.cx,
                        "cy": c.camera.cy, "width": c.camera.width, "height": c.camera.height},
             "marker_spacing": c.marker_spacing}
        m.update(self.meta)
        return m

    # -- one tick ---------------------------------------------------------------------
    def tick(self, t: float) -> bool:
        """One control tick at session time ``t``; False once the session is over."""
        self.t = t
        self.ticks += 1
        c = self.cfg
        self._apply_commands()
        if self._operator_stop:
            self._finish("stopped by the operator")
            return False
        self.uav.poll(t)
        for msg in self.ugv.poll():
            self._last_rx = t
            if self.rec is not None:
                self.rec.write("/ugv/telemetry", t, {"t": t, "name": msg.name, "seq": msg.seq,
                                                     "fields": msg.fields})
            if msg.name == "TELEMETRY":
                state, flags = msg.values[0], msg.values[1]
                if flags & pm.TF_REFUSING:
                    raise ProtocolMismatch(
                        "the UGV board refuses to drive (it received frames of another protocol "
                        "version): reflash it with `agc flash` so both sides run the same protocol")
                if state == pm.ST_ERROR:
                    self._log("the UGV board reports an error state", "warning")
        if c.telem_hz > 0 and t - self._last_rx > c.link_silence_s:
            raise LinkError(f"the UGV board has sent nothing for {c.link_silence_s:g} s: check the "
                            "radio link and the board's power")
        pos = self._reported_at(t, latest=True)
        att = self.uav.latest_attitude
        # (Not while climbing: the tilt-acceleration balance assumes altitude held.)
        if self._bias_est is not None and att is not None and self.phase != TAKEOFF:
            self._feed_tilt_bias(pos, att)
        if self.rec is not None and att is not None and self.ticks % 2 == 0:
            if pos is not None:
                self.rec.pose("/uav/pose", t, pos.x, pos.y, pos.z, att.roll, att.pitch,
                              att.yaw)
            elif self._anchored or self.cfg.ugv_start is None:
                # (from the video; not before G is moved onto the route's frame)
                m = self._uav_motion(t)
                if m is not None:
                    self.rec.pose("/uav/pose", t, m[2], m[3], self._height(t), att.roll,
                                  att.pitch, att.yaw)

        frame = self.video.read(t)
        self._fresh = False
        if frame is not None:
            self._process_frame(frame)
            if self.on_frame is not None:
                self.on_frame(self, frame)
        elif getattr(self.video, "ended", False):
            # A file played to its end, or a stream that closed: nothing more to see.
            self._finish("the video ended", "warning")
            return False

        if t - self.t_start > c.duration_s:
            self._finish("duration limit reached", "warning")
            return False
        if not self._uav_failsafes(t):
            return False
        if self.phase == PAUSED:
            self._hold_ugv(t, pm.STOP_ESTOP if self.hold == HELD_ESTOP else pm.STOP_NOW)
            self._hover(t, "paused")
        elif self.uav_task is not None and self.phase in (ACQUIRE, TRACK):
            if not self._uav_task(t):
                return False
        elif self.phase == TAKEOFF:
            self._hold(t, "takeoff")
            h = self.uav.latest_height
            if h is not None and h.z >= c.takeoff_fraction * c.hover_altitude:
                self._set_phase(ACQUIRE, f"at {h.z:.2f} m")
            elif t - self.t_phase > c.takeoff_timeout_s:
                raise AgcError(f"the UAV did not reach {c.hover_altitude:g} m within "
                               f"{c.takeoff_timeout_s:g} s: check the UAV")
        elif self.phase == ACQUIRE:
            if self._pause_reason:
                self._brake(t)  # back from a pause: stop where it is, do not coast on
            else:
                self._hold(t, "acquire")
            if not self.des_servo.is_lost(t) and (self.waypoint is None
                                                  or not self.des_wp.is_lost(t)):
                self._set_phase(TRACK, "UGV in view")
                if self.waypoint is None:
                    self._log("no waypoint yet: the UGV waits for the operator's")
                else:
                    self._waypoint_event("current", "first waypoint")
            elif t - self.t_phase > c.acquire_timeout_s:
                raise AgcError(f"the UGV was not seen within {c.acquire_timeout_s:g} s after "
                               "take-off: check the marker colours and that the UGV is "
                               "below the UAV")
        elif self.phase == TRACK:
            if not self._track(t):
                return False
        self._ground_register()
        self._record_image()
        if self.on_tick is not None:
            self.on_tick(self, t)
        return True

    def _record_image(self) -> None:
        frame, self._pending_image = self._pending_image, None
        if frame is None or self.rec is None:
            return
        import cv2

        ok, jpg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 80])
        if ok:
            self.rec.image("/uav/camera", frame.t, jpg.tobytes())

    def _record_links(self, t: float, h: Any) -> None:
        """Once a second: the links' health as the operator's telemetry shows it -- the
        UGV link's cumulative counters (frames sent and received by kind, decoder
        rejects) and the UAV's mode, armed state, battery and heartbeat age -- so a
        replay (``agc replay --hmi``) and a post-flight reader see them too."""
        if self.rec is None or t < self._next_links:
            return
        self._next_links = t + LINKS_RECORD_S
        self.rec.write("/session/links", t, {
            "t": t, "ugv_counters": {k: int(v) for k, v in self.ugv.counters.items()},
            "uav": {"mode": str(h.mode), "armed": bool(h.armed),
                    "battery_pct": None if h.battery_pct is None else float(h.battery_pct),
                    "heartbeat_age_s": float(h.heartbeat_age_s),
                    "in_commanded_mode": bool(h.in_commanded_mode)}})

    def _uav_failsafes(self, t: float) -> bool:
        """The UAV-side failsafes of the module docstring; False ends the session."""
        c = self.cfg
        h = self.uav.health(t)
        self._record_links(t, h)
        if h.heartbeat_age_s > c.heartbeat_silence_s:
            if self.phase != PAUSED:
                self._pause_reason = self.phase
                self.ugv.send_stop(pm.STOP_NOW)
                self._log(f"the UAV's heartbeat has been silent for {h.heartbeat_age_s:.1f} s: "
                          "UGV stopped, session paused until the UAV is heard again", "warning")
                self._set_phase(PAUSED, "UAV heartbeat lost")
            return True
        if self.phase == PAUSED:
            self._log("the UAV's heartbeat is back: resuming", "warning")
            self._set_phase(ACQUIRE if self._pause_reason in (ACQUIRE, TRACK) else TAKEOFF,
                            "UAV heartbeat back")
            self.des_wp.reset()
        if not h.in_commanded_mode:
            self.uav.release()
            self._uav_released = True
            self.ugv.send_stop(pm.STOP_NOW)
            self._finish(f"the UAV left the commanded mode (it is in {h.mode} now"
                         + (f"; it said: {h.text}" if h.text else "")
                         + "): a pilot or the autopilot took over, agc stopped commanding it "
                         "and stopped the UGV", "error")
            return False
        if h.battery_pct is not None:
            if h.battery_pct <= c.battery_action_pct:
                self.ugv.send_stop(pm.STOP_NOW)
                self._uav_action(c.battery_action)
                self._finish(f"UAV battery at {h.battery_pct:.0f} % (<= "
                             f"{c.battery_action_pct:g} %): UGV stopped, UAV told to "
                             f"{c.battery_action}", "error")
                return False
            if h.battery_pct <= c.battery_warn_pct and not self._battery_warned:
                self._battery_warned = True
                self._log(f"UAV battery low: {h.battery_pct:.0f} % (it will "
                          f"{c.battery_action} at {c.battery_action_pct:g} %)", "warning")
        return True

    def _uav_action(self, name: str) -> None:
        """Hand the UAV to the autopilot's hold / land / RTL; no more targets after."""
        if not self.uav.flies:
            return  # a fixed camera: nothing to hand over
        self.uav.action(name, self.t, pump=self.clock.pump)
        self._uav_released = True
        self._log(f"UAV handed to the autopilot: {name}")

    def _hover(self, t: float, mode: str) -> None:
        if self.cfg.uav_output == "velocity":
            self._command_velocity(t, 0.0, 0.0, None, mode)
            return
        self._command(t, 0.0, 0.0, None, mode)

    def _hold(self, t: float, mode: str) -> None:
        """Before the UGV is tracked: hold the position of the take-off (the servo law on
        the offset of that point and the UAV's velocity, reported or without GPS the
        video's: ``_uav_motion``; a level hover while neither is known).  A
        level attitude is not a hover for a real autopilot: it levels its own estimate,
        and a tilt bias of half a degree drifts the UAV off by a metre in 5 s."""
        m = self._uav_motion(t)
        att = self.uav.latest_attitude
        if m is None or att is None or self.cfg.uav_output == "velocity":
            self._hover(t, mode)  # (a zero velocity target: the autopilot holds)
            return
        src, t_m, x, y, vx, vy = m
        if self._hold_at is None or self._hold_src != src:
            # (a hold point of one source is meaningless in the other's frame)
            self._hold_at, self._hold_src = (x, y), src
        ex, ey = world_to_level_xy(self._hold_at[0] - x, self._hold_at[1] - y, att.yaw)
        self._command(t, *self._hold_law((ex, ey), (vx, vy), att.yaw), None, mode)

    def _brake(self, t: float, mode: str = "lost") -> None:
        """UGV out of sight (or an E-STOP, ``mode="hold"``): stop the UAV where it is
        (the servo law on zero offset and the UAV's velocity, ``_uav_motion``) -- a
        level attitude would coast on."""
        m = self._uav_motion(t)
        att = self.uav.latest_attitude
        if m is None or att is None or self.cfg.uav_output == "velocity":
            self._hover(t, mode)
            return
        src, t_m, _x, _y, vx, vy = m
        self._command(t, *self._hold_law((0.0, 0.0), (vx, vy), att.yaw), None, mode)

    def _hold_law(self, e: tuple[float, float], v: tuple[float, float],
                  yaw: float) -> tuple[float, float]:
        """The servo law holding a ground point at level-frame offset ``e`` (m) of a UAV
        moving at ``v`` (m/s, ENU or G; ``_uav_motion``)."""
        vx, vy = world_to_level_xy(v[0], v[1], yaw)
        return servo_law(e, (-vx, -vy), self.cfg.gains)

    # -- where the UAV is -----------------------------------------------------------------
    def uav_where(self, t: float) -> tuple[float | None, float | None, float | None]:
        """(x, y, z) of the UAV at ``t`` as the session knows it (m, the session's
        frame): its reported position, or without GPS the video's once the ground
        frame is anchored; each None when unknown (what the HMI shows)."""
        h = self.uav.latest_height
        z = h.z if h is not None else None
        m = self._uav_motion(t)
        if m is None or (m[0] == VISION and self._awaiting_anchor(None)):
            return None, None, z
        return m[2], m[3], z

    def _reported_at(self, t: float, latest: bool = False) -> PositionSample | None:
        """The UAV's reported position at ``t`` (``latest``: its newest report), None
        when the link reports none now (no GPS, or the fix lost: ``position_fresh``)."""
        if not self.uav.position_fresh(self.t):
            return None
        return self.uav.latest_position if latest else self.uav.position_at(t)

    def _height(self, t: float) -> float:
        """The UAV's height (m) at ``t`` as the link reports it (its position's z, or
        without GPS its barometer / rangefinder); 0 when it reports none (the markers'
        spacing then gives it: ``ground.core.pose``)."""
        try:
            return self.uav.height_at(t)
        except LinkError:
            return 0.0

    def _uav_motion(self, t: float) -> tuple[str, float, float, float, float, float] | None:
        """(source, t_m, x, y, vx, vy): where the UAV is and how fast it moves (m, m/s)
        at ``t_m`` (s) -- its latest reported position and velocity when it reports them,
        else the video's at ``t``: the line through the ground frame's registered poses
        (``ground.core.groundframe.visual_velocity``) carried from its instant to ``t``
        by the attitude (``_carry``), while registration is recent
        (``_visual_fresh``).  None when neither is known (no GPS, no registration)."""
        pos = self._reported_at(t, latest=True)
        if pos is not None:
            return ("reported", pos.t, pos.x, pos.y, pos.vx, pos.vy)
        gf = self.ground
        att = self.uav.latest_attitude
        if not self._visual_fresh(t) or att is None:
            return None
        v = gf.velocity(VISUAL_VELOCITY_WINDOW_S)
        if v is None:
            return None
        t_mid, x, y, vx, vy = v
        # Carried from the line's instant to t by the attitude: the lag of the window
        # and of the video, and a registration lost for a moment, dead-reckoned.
        dx, dy, dvx, dvy = self._carry(t_mid, t)
        c, s = math.cos(att.yaw), math.sin(att.yaw)
        return (VISION, t, x + c * (vx * (t - t_mid) + dx) - s * (vy * (t - t_mid) + dy),
                y + s * (vx * (t - t_mid) + dx) + c * (vy * (t - t_mid) + dy),
                vx + c * dvx - s * dvy, vy + s * dvx + c * dvy)

    def _visual_fresh(self, t: float) -> bool:
        """Without GPS: whether the ground frame registered a frame well in the last
        ``VISUAL_DEAD_RECKONING_S`` before ``t`` -- past that, its pose is a guess that
        must not place a waypoint (the UGV would chase a point that moves with the UAV)."""
        gf = self.ground
        return gf is not None and gf.t_good is not None and t - gf.t_good <= \
            VISUAL_DEAD_RECKONING_S

    def _feed_tilt_bias(self, pos: PositionSample | None, att: Any) -> None:
        """The tilt-bias estimator's sample: the latest attitude and reported velocity,
        or without GPS the visual velocity with the attitude of its own instant (each
        visual instant once)."""
        if pos is not None:
            sample = (att.t, att.roll, att.pitch, pos.vx, pos.vy, att.yaw)
        else:
            v = self.ground.velocity(VISUAL_VELOCITY_WINDOW_S) if self.ground else None
            if v is None or v[0] <= self._bias_t:
                return
            self._bias_t = v[0]
            a = self.uav.attitude_at(v[0])
            sample = (v[0], a.roll, a.pitch, v[3], v[4], a.yaw)
        t_s, roll, pitch, vx, vy, yaw = sample
        lvx, lvy = world_to_level_xy(vx, vy, yaw)
        self._bias_est.add(t_s, roll, pitch, lvx, lvy)
        if self._bias_est.bias is not None:
            self.tilt_bias = self._bias_est.bias

    def _anchored_nadir(self, att: Any, pose: Any) -> tuple[float, float] | None:
        """Without GPS, before the ground frame is anchored: the UAV's nadir (m, the
        session's frame) from the UGV's markers in the frame (``pose``, level frame)
        and the UGV's known start (``ugv_start``) -- valid only while the UGV has not
        been sent a SETPOINT, i.e. still stands there.  None otherwise."""
        start = self.cfg.ugv_start
        if start is None or pose is None or att is None or \
                self.ugv.tx_counts.get("SETPOINT", 0) > 0:
            return None
        ex, ey = level_to_world_xy(pose.rc[0], pose.rc[1], att.yaw)
        return (start[0] - ex, start[1] - ey)

    def _report(self, att: Any, pos: PositionSample | None) -> Report:
        """What the ground frame is told of a frame captured at ``att.t``: the reported
        position, velocity and yaw; without GPS the yaw and the video's own velocity
        carried to that instant (``_uav_motion``), which keeps the prediction -- and
        the registration's search around it -- on the UAV between frames."""
        if pos is not None:
            return Report(pos.x, pos.y, pos.vx, pos.vy, att.yaw)
        m = self._uav_motion(att.t)
        if m is not None and m[0] == VISION:
            return Report(vx=m[4], vy=m[5], yaw=att.yaw)
        return Report(yaw=att.yaw)

    def _awaiting_anchor(self, pos: PositionSample | None) -> bool:
        """No GPS, a known UGV start, and G not moved onto it yet (``_anchor_ground``)."""
        return pos is None and self.cfg.ugv_start is not None and not self._anchored

    def _anchor_ground(self, att: Any, pose: Any, gpose: Any) -> Any:
        """Without GPS: move the ground frame (set up at the first nadir after the
        take-off) so that the UGV's markers in this frame sit on its known start, the
        point the route was placed from -- once, the first time the UGV is seen before
        it was sent a SETPOINT, and no registration is in flight.  Returns the frame's
        ground pose, moved with G."""
        gf = self.ground
        a = self._anchored_nadir(att, pose)
        if a is None or gpose is None or gf is None or not gf.initialised or gf.open_job:
            return gpose
        dx, dy = a[0] - gpose.x, a[1] - gpose.y
        gf.translate(dx, dy)
        if self._hold_at is not None and self._hold_src == VISION:
            self._hold_at = (self._hold_at[0] + dx, self._hold_at[1] + dy)  # (a G point)
        self._anchored = True
        self._log(f"ground frame anchored on the UGV's start ({self.cfg.ugv_start[0]:.2f}, "
                  f"{self.cfg.ugv_start[1]:.2f}) m: moved by ({dx:+.2f}, {dy:+.2f}) m (no GPS: "
                  "the UAV's drift since the take-off)")
        return replace(gpose, x=a[0], y=a[1])

    def _command_velocity(self, t: float, vx: float, vy: float,
                          e: tuple[float, float] | None, mode: str) -> None:
        """Send a level-frame velocity (m/s), rotated into ENU by the UAV's yaw."""
        c = self.cfg
        if self._uav_released or not self.uav.flies:
            return
        yaw = self._yaw if self._yaw is not None else 0.0
        att = self.uav.latest_attitude
        wx, wy = level_to_world_xy(vx, vy, att.yaw if att is not None else yaw)
        self.uav.send_velocity_target(t, wx, wy, yaw, c.hover_altitude)
        if self.rec is not None:
            self.rec.write("/uav/command", t, {
                "t": t, "vx": wx, "vy": wy, "yaw": yaw, "z": c.hover_altitude,
                "e_x": e[0] if e else None, "e_y": e[1] if e else None, "mode": mode})

    def _command(self, t: float, roll: float, pitch: float, e: tuple[float, float] | None,
                 mode: str, z: float | None = None) -> None:
        self.last_mode = mode
        if not self.uav.flies:
            return  # a fixed camera: no vehicle to command
        c = self.cfg
        if self._uav_released:
            return
        yaw = self._yaw if self._yaw is not None else 0.0
        z = c.hover_altitude if z is None else z
        # The autopilot levels its own estimate: to get this tilt, ask for it plus the
        # estimate's bias (zero unless estimate_tilt_bias).
        roll, pitch = roll + self.tilt_bias[0], pitch + self.tilt_bias[1]
        self.uav.send_attitude_target(t, roll, pitch, yaw, z)
        if self.rec is not None:
            self.rec.write("/uav/command", t, {
                "t": t, "roll": roll, "pitch": pitch, "yaw": yaw, "z": z,
                "e_x": e[0] if e else None, "e_y": e[1] if e else None, "mode": mode})

    def _hold_ugv(self, t: float, mode: int) -> None:
        """Keep the UGV stopped while it waits (operator hold, no waypoint, E-STOP,
        land/RTL, the UGV out of sight, a stale UAV attitude, a pause): STOP at once when the reason starts, then repeated at 0.8 x the
        board's link timeout -- often enough that the board never times out, not at
        50 Hz (the board ACKs every STOP, and its ACKs would fill the 9600-baud uplink)."""
        every = 0.8 * self.cfg.link_timeout if self.cfg.link_timeout > 0 else 0.08
        if mode != self._held_mode or t - self._held_at >= every - 1e-9 \
                or self.ugv.tx_counts.get("SETPOINT", 0) != self._held_sp:
            self.ugv.send_stop(mode)
            self._held_mode, self._held_at = mode, t
            self._held_sp = self.ugv.tx_counts.get("SETPOINT", 0)
            self._setpoint_record(t, math.nan, math.nan, stop=True)

    def _uav_task(self, t: float) -> bool:
        """Land or return to launch (operator commands): the UGV is held (latched if
        the emergency stop is) and the UAV handed to the autopilot's own LAND or RTL
        (``UavLink.action``; the MAVLink adapter cites the modes it switches to); the
        session ends once the UAV reports it is down (at once without a UAV)."""
        self._hold_ugv(t, pm.STOP_ESTOP if self.hold == HELD_ESTOP else pm.STOP_NOW)
        if not self._uav_released:
            self._uav_action(self.uav_task)
        h = self.uav.latest_height
        if not self.uav.flies or (h is not None and h.z < 0.1):
            self._finish(f"{'landed' if self.uav_task == LAND else 'returned and landed'} "
                         "(operator)")
            return False
        return True

    def _process_frame(self, frame: Frame) -> None:
        c = self.cfg
        self.frames += 1
        det = frame.detection if frame.detection is not None else self.tracker.update(frame.image)
        if self.rec is not None:
            self.rec.write("/vision/detection", self.t, {
                "t": self.t, "t_capture": frame.t, "found": bool(det.found),
                "rc": list(det.rc) if det.rc is not None else None,
                "rh": list(det.rh) if det.rh is not None else None,
                "quality": float(det.quality), "reason": det.reason})
            if frame.image is not None and c.image_hz > 0 and \
                    frame.t - self._last_image_t >= 1.0 / c.image_hz - 1e-9:
                self._last_image_t = frame.t
                # Encoded at the end of the tick (_record_image): a JPEG of a 1280x720
                # frame takes milliseconds, which must not delay this tick's SETPOINT.
                self._pending_image = frame
        self.last_detection = det
        if not det.found and (self.ground is None or frame.image is None):
            return
        # The attitude and position of the instant the picture was taken (False: the
        # latest report, which is what a loop without timestamps would use).
        t_cap = frame.t - self.video_delay
        t_att = t_cap if c.attitude_at_capture else self.t
        att = self.uav.attitude_at(t_att, c.attitude_smooth_s)
        pos = self._reported_at(t_att)
        z = self._height(t_att)
        if c.gimbal:
            tilt = self.uav.gimbal_attitude_at(t_att, c.attitude_smooth_s)
            roll, pitch = tilt.roll, tilt.pitch
        else:
            roll, pitch = att.roll - self.tilt_bias[0], att.pitch - self.tilt_bias[1]
        if not c.compensate:
            roll = pitch = 0.0
        pose = self.estimator.estimate(det, roll, pitch, z if z > 0.05 else None) \
            if det.found else None
        # This frame's waypoint is placed with the ground pose predicted for it; the frame
        # itself is registered at the end of the tick (_ground_register), after the
        # SETPOINT has gone out.
        gpose = self._ground_predict(frame, z, roll, pitch, det, self._report(att, pos))
        if not det.found:
            return
        self.frames_detected += 1
        if self.latency is not None:
            self._estimate_latency(frame, det, z)
        if pose is None:
            return
        self.last_pose = pose
        self.des_servo.update(t_cap, 0.0, 0.0, pose.rc[0], pose.rc[1])
        if self._awaiting_anchor(pos):
            gpose = self._anchor_ground(att, pose, gpose)
        wp = self.waypoint
        if wp is None:
            # No waypoint (an open route waiting for the operator): only the servo.
            self._fresh = True
            return
        wx, wy = wp
        nadir = (pos.x, pos.y) if pos is not None else self._anchored_nadir(att, pose)
        if self._awaiting_anchor(pos):
            gpose = None       # (a G not on the route's frame yet places nothing)
        if pos is None and gpose is not None and not self._visual_fresh(t_cap):
            gpose = None       # (lost for too long without GPS: a guess places nothing)
        if gpose is not None:
            wp_level = gpose.to_level((wx, wy))
        elif nadir is not None:
            wp_level = world_to_level_xy(wx - nadir[0], wy - nadir[1], att.yaw)
        else:
            # No GPS and no ground frame (featureless ground, or not set up yet): there
            # is nothing to place the waypoint with, so the UGV is held (no new d, alpha).
            if not self._unplaced_warned:
                self._unplaced_warned = True
                self._log("cannot place the waypoint: the UAV reports no position (no GPS) "
                          "and the ground frame is not registered; the UGV waits", "warning")
            self.des_wp.reset()
            return
        if self._unplaced_warned:
            self._unplaced_warned = False
            self._log("waypoint placed again")
        alpha, d = alpha_d(pose.rc, pose.rh, wp_level)
        self.des_wp.update(t_cap, d, alpha, 0.0, 0.0)
        self._fresh = True
        if self.rec is not None:
            self.rec.write("/session/estimate", self.t, {
                "t": self.t, "t_capture": t_cap, "rc": list(pose.rc), "rh": list(pose.rh),
                "beta": pose.beta, "z": pose.z, "roll": roll, "pitch": pitch,
                "wp_level": list(wp_level), "d": d, "alpha": alpha,
                "compensated": c.compensate})
            if nadir is not None:
                ex, ey = level_to_world_xy(pose.rc[0], pose.rc[1], att.yaw)
                ux, uy, uyaw = nadir[0] + ex, nadir[1] + ey, pose.beta + att.yaw
            else:
                ux, uy = gpose.to_ground(pose.rc)
                uyaw = pose.beta + gpose.yaw
            self.rec.pose("/ugv/pose_estimate", t_cap, ux, uy, 0.0, 0.0, 0.0, uyaw)

    def _motion_since_frame(self, t: float, ex: float, ey: float, e_dot: tuple[float, float]
                            ) -> tuple[float, float, tuple[float, float]]:
        """The servo error carried from the last frame's capture to ``t`` with the UAV's
        own acceleration in between (``_carry``).

        The DES extrapolates the UGV's offset with its trend, as if the relative
        velocity had stayed that of the frame; but the UAV has been accelerating since
        (it is the thing being servoed), and with video 100-200 ms late that missed
        change of velocity is a phase lag the paper's PD cannot take (at 190 ms the
        simulated UAV swings by decimetres).  The attitude reports are timely (tens of
        ms) and, at constant altitude, say the acceleration in the level frame:
        ``ground.core.tiltbias.tilt_acceleration``.  So, with dv(s) the velocity change since the
        capture t_c:  e(t) = e_DES(t) - integral dv,  e'(t) = e'_DES - dv(t).
        (The GPS velocity would do too, but its noise would go straight into the D term.)
        """
        dx, dy, dvx, dvy = self._carry(self.des_servo.t_meas, t)
        return ex - dx, ey - dy, (e_dot[0] - dvx, e_dot[1] - dvy)

    def _carry(self, t_c: float, t: float) -> tuple[float, float, float, float]:
        """(dx, dy, dvx, dvy): how far (m) the UAV moved and how much its velocity
        changed (m/s) from ``t_c`` to ``t``, in the level frame, by its own acceleration
        -- its reported attitude less the tilt bias (``tilt_acceleration``), piecewise
        constant per attitude sample (``_motion_since_frame``)."""
        times, rolls, pitches = self.uav.attitude_history()
        i = max(1, bisect.bisect_right(times, t_c))
        if i >= len(times) or not t > t_c:
            return 0.0, 0.0, 0.0, 0.0
        dvx = dvy = dx = dy = 0.0
        t_prev = t_c
        for k in range(i, len(times) + 1):
            # Piecewise-constant acceleration of the sample starting each interval.
            t_next = times[k] if k < len(times) else t
            if t_next > t:
                t_next = t
            a_roll, a_pitch = rolls[k - 1] - self.tilt_bias[0], pitches[k - 1] - self.tilt_bias[1]
            ax, ay = tilt_acceleration(a_roll, a_pitch)
            h = t_next - t_prev
            dx += dvx * h + 0.5 * ax * h * h
            dy += dvy * h + 0.5 * ay * h * h
            dvx += ax * h
            dvy += ay * h
            t_prev = t_next
            if t_prev >= t:
                break
        return dx, dy, dvx, dvy

    def _estimate_latency(self, frame: Frame, det: Any, z: float) -> None:
        """Feed the video latency estimator; adopt its estimate once it is trusted."""
        est = self.latency
        est.add_frame(frame.t, (det.rc, det.rh), z)
        if self.frames_detected % 15:
            return  # twice a second is plenty, and each update scores ~500 delays
        e = est.update(*self.uav.attitude_history(gimbal=self.cfg.gimbal))
        if e is None:
            return
        if e.trusted:
            self.video_delay = e.delay_s
        if self.rec is not None:
            self.rec.write("/session/latency", self.t, {
                "t": self.t, "estimate_s": e.delay_s,
                "std_s": e.std_s if math.isfinite(e.std_s) else None, "trusted": e.trusted,
                "frames": e.frames, "used_s": self.video_delay})

    def _ground_predict(self, frame: Frame, z: float, roll: float, pitch: float, det: Any,
                        report: Report) -> Any:
        """The ground pose predicted for this frame (None: no ground frame, no pixels,
        still taking off, or nothing registered yet), and the frame queued for
        registration (or propagation) at the end of the tick.  A registration still
        running on the worker is applied first, to its own frame."""
        gf = self.ground
        if gf is None or frame.image is None or z <= 0.05:
            return None
        if self.phase == TAKEOFF and (report.has_position or z < GROUND_FRAME_MIN_CLIMB_M):
            # With a reported position G waits for the hover; without one (no GPS) it
            # starts once the camera is high enough to see ground texture, so the climb
            # itself is held on the video (a level climb drifts off by the tilt bias).
            return None
        self._ground_collect(self._ground_wait)
        self._pending_ground = (frame, det, z, roll, pitch, report)
        return gf.predicted(frame.t, report)

    def _ground_register(self) -> None:
        """The frame queued by ``_ground_predict``: registered if ``GroundFrame.due``
        says so (on the worker, or here), else carried by the reported motion."""
        pending, self._pending_ground = self._pending_ground, None
        if pending is None:
            return
        self._ground_collect(self._ground_wait)
        if self._ground_job is not None:
            # Still registering an earlier frame (the wall clock does not wait): this
            # one was placed with the prediction, and that is all it gets.
            self.ground_skipped += 1
            return
        gf = self.ground
        frame, det, z, roll, pitch, report = pending
        if report.has_position and not gf.due(frame.t, report):
            # (Without GPS every frame is registered: the registered poses are all
            # there is of the UAV's position and velocity.)
            self._ground_done(gf.propagate(frame.t, z, report), frame.t)
            return
        ugv_px = (det.rc, det.rh) if det.found and det.rc is not None and det.rh is not None \
            else None
        job = gf.begin(frame.t, report)
        if self.cfg.ground_frame_worker:
            if self._ground_pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._ground_pool = ThreadPoolExecutor(1, thread_name_prefix="agc-ground")
            self._ground_job = (job, self._ground_pool.submit(
                gf.measure, job, frame.image, z, roll, pitch, ugv_px))
            return
        self._ground_done(gf.finish(job, *gf.measure(job, frame.image, z, roll, pitch, ugv_px)),
                          frame.t)

    def _ground_collect(self, wait: bool = True) -> None:
        """Apply the registration running on the worker to its frame, once it is done
        (``wait``: waiting for it)."""
        if self._ground_job is None:
            return
        job, future = self._ground_job
        if not wait and not future.done():
            return
        self._ground_job = None
        self._ground_done(self.ground.finish(job, *future.result()), job.t)

    def _ground_done(self, gp: Any, t_capture: float) -> None:
        """A frame's ground pose: its events logged, the pose kept and recorded."""
        gf = self.ground
        for _, level, msg in gf.events:
            self._log(msg, level)
        gf.events.clear()
        self.ground_pose = gp
        if self.rec is not None:
            reg = gp.registration
            self.rec.write("/ground/pose", self.t, {
                "t": self.t, "t_capture": t_capture, "x": gp.x, "y": gp.y, "yaw": gp.yaw,
                "z": gp.z, "source": gp.source, "reason": gp.reason, "sigma_m": gp.sigma_m,
                "registered": reg is not None,
                "inliers": reg.inliers if reg else None,
                "rms_px": reg.rms_px if reg and math.isfinite(reg.rms_px) else None,
                "keyframes": len(gf.keyframes)})

    def _track(self, t: float) -> bool:
        c = self.cfg
        if self.hold == HELD_ESTOP:
            # Latched on the board already; repeated so a lost frame cannot undo it.
            self._hold_ugv(t, pm.STOP_ESTOP)
            self._brake(t, "hold")
            return True
        if self.waypoint is None and not c.open_route:
            self._finish("route complete")
            return False
        att = self.uav.latest_attitude
        if att is None or t - att.t > c.uav_stale_s:
            # No fresh attitude: the servo and the de-rotation would act on the past.
            # The UGV waits and the UAV is asked to hold level until the link recovers
            # (or the heartbeat failsafe pauses the session).
            self._hold_ugv(t, pm.STOP_NOW)
            self._hover(t, "stale")
            return True
        ps = self.des_servo.predict_to(t)
        pw = self.des_wp.predict_to(t)
        if ps is None:
            # The UGV is out of sight: it must not drive blind, and the UAV holds level.
            if self._lost_since is None:
                self._lost_since = t
                self._log("UGV lost: stopping it until it is seen again", "warning")
            self._hold_ugv(t, pm.STOP_NOW)
            self._brake(t)
            if t - self._lost_since > c.lost_abort_s:
                if c.lost_action == "abort":
                    raise AgcError(f"the UGV has been out of view for {c.lost_abort_s:g} s: "
                                   "session aborted")
                self._uav_action(c.lost_action)
                self._finish(f"the UGV has been out of view for {c.lost_abort_s:g} s: UGV "
                             f"stopped, UAV told to {c.lost_action}", "warning")
                return False
            return True
        if self._lost_since is not None:
            self._log(f"UGV seen again after {t - self._lost_since:.2f} s")
            self._lost_since = None
        _, _, ex, ey = ps
        e_dot = self.des_servo.e_dot
        if c.predict_uav_motion:
            ex, ey, e_dot = self._motion_since_frame(t, ex, ey, e_dot)
        if c.uav_output == "velocity":
            m, att = self._uav_motion(t), self.uav.latest_attitude
            v_uav = world_to_level_xy(m[4], m[5], att.yaw) if m and att else (0.0, 0.0)
            vx, vy = velocity_servo((ex, ey), e_dot, v_uav, c.velocity_gain,
                                    c.velocity_max)
            self._command_velocity(t, vx, vy, (ex, ey), "servo")
        else:
            roll, pitch = servo_law((ex, ey), e_dot, c.gains)
            roll, pitch = self._keep_in_view(roll, pitch, ex, ey)
            self._command(t, roll, pitch, (ex, ey), "servo")
        if self.hold is not None or self.waypoint is None:
            # Held by the operator, or no waypoint yet: the UGV waits, the UAV follows.
            self._hold_ugv(t, pm.STOP_NOW)
            return True
        if pw is None:
            # A new waypoint and no frame since: hold the UGV, keep following it.
            self._hold_ugv(t, pm.STOP_NOW)
            return True
        d, alpha = pw[0], pw[1]
        if d < 0.0:
            d = 0.0
        flags = (0 if self._fresh else pm.SP_PREDICTED) | \
            (pm.SP_LAST_WP if self.wp_index == len(self.route) - 1 and not c.open_route else 0)
        self.ugv.send_setpoint(d, alpha, self.wp_id, flags)
        self.last_setpoint = (d, alpha)
        self._setpoint_record(t, d, alpha, predicted=not self._fresh)
        if d <= c.reach_distance and abs(alpha) <= c.reach_alpha:
            if self._reach_since is None:
                self._reach_since = t
            elif t - self._reach_since >= c.reach_hold_s:
                self.reached += 1
                self._waypoint_event("reached", f"d = {d:.3f} m for {c.reach_hold_s:g} s")
                self._reach_since = None
                if self.wp_index + 1 >= len(self.route) and not c.open_route:
                    self._finish("route complete")
                    self.ugv.send_stop(pm.STOP_NOW)
                    if c.end_action is not None:
                        # Over the stopped UGV: the autopilot holds it there for the operator.
                        try:
                            self._uav_action(c.end_action)
                        except AgcError as exc:
                            self._log(f"could not hand the UAV to its {c.end_action}: {exc}",
                                      "error")
                    return False
                self.wp_index += 1
                if self.wp_index < len(self.route):
                    self._new_current("previous waypoint reached")
                else:
                    self._wp_serial += 1
                    self.des_wp.reset()
                    self._log("route complete: the UGV waits for the operator's next waypoint")
        else:
            self._reach_since = None
        return True

    def _keep_in_view(self, roll: float, pitch: float, ex: float, ey: float) -> tuple[float, float]:
        """Scale the commanded tilt down so that both markers stay inside the image.

        The camera tilts with the UAV: accelerating towards a UGV near the edge of the
        image points the camera away from it (the paper's take-off, UGV 2.2 m behind,
        needs 18 deg of pitch at the gains K1, K2).  The servo's direction is kept and
        its magnitude reduced (bisection on the factor) until the UGV, seen at the
        commanded attitude, is ``view_margin_px`` inside the image (while the UAV
        accelerates towards it, down to ``VIEW_EDGE_PX`` of the border) -- or, when even a
        level UAV would not see it that far inside, no further out than level would.
        """
        c = self.cfg
        h = self.uav.latest_height
        pose = self.last_pose
        if pose is None or c.view_margin_px < 0 or c.gimbal:
            return roll, pitch  # (a gimbal keeps the camera level whatever the tilt)
        cam = c.camera
        z = h.z if h is not None and h.z > 0.05 else pose.z
        hx, hy = pose.rh[0] - pose.rc[0], pose.rh[1] - pose.rc[1]
        pts = ((ex, ey), (ex + hx, ey + hy))
        m = c.view_margin_px
        u_hi, v_hi = cam.width - 1 - m, cam.height - 1 - m

        def outside(k: float) -> float:
            # How far (px) the worse marker is beyond the margin box at k * the command.
            worst = 0.0
            for x, y in pts:
                try:
                    u, v = cam.level_to_pixel(x, y, z, k * roll, k * pitch)
                except ValueError:
                    return math.inf
                worst = max(worst, m - u, u - u_hi, m - v, v - v_hi)
            return worst

        full = outside(1.0)
        if full <= 0.0:
            return roll, pitch
        # Into the margin, never closer than VIEW_EDGE_PX to the border: a UGV near
        # the edge is approached by tilting towards it, which moves it outwards at
        # first; kept out of the margin altogether, the UAV could never start towards
        # it and would sit level while it drifts away.
        allowed = max(0.0, outside(0.0), m - VIEW_EDGE_PX)
        if full <= allowed:
            return roll, pitch
        lo, hi = 0.0, 1.0
        for _ in range(7):
            mid = 0.5 * (lo + hi)
            if outside(mid) <= allowed:
                lo = mid
            else:
                hi = mid
        self.view_limited += 1
        return lo * roll, lo * pitch

    def _setpoint_record(self, t: float, d: float, alpha: float, predicted: bool = False,
                         stop: bool = False) -> None:
        if self.rec is None:
            return
        L = self.cfg.L
        ok = math.isfinite(d)
        self.rec.write("/ugv/setpoint", t, {
            "t": t, "d": d if ok else None, "alpha": alpha if ok else None,
            "e_x": d * math.cos(alpha) - L if ok else None,
            "e_y": d * math.sin(alpha) if ok else None,
            "wp_id": self.wp_id, "predicted": predicted, "stop": stop})

    # -- stop ------------------------------------------------------------------------------
    def _finish(self, reason: str, level: str = "info") -> None:
        self.stop_reason = reason
        self._log(f"stopping: {reason}", level)

    def stop(self, reason: str) -> None:
        """The orderly stop: STOP to the UGV, level hover to the UAV (errors ignored,
        each step tried); the phase is recorded."""
        if self.phase == STOPPED:
            return
        self.stop_reason = self.stop_reason or reason
        t = self.t
        try:
            self.ugv.send_stop(pm.STOP_NOW)
        except Exception as exc:  # noqa: BLE001 - keep stopping the other robot
            self._log(f"could not send STOP to the UGV: {exc}", "error")
        try:
            if self._yaw is None:
                att = self.uav.latest_attitude
                self._yaw = att.yaw if att is not None else 0.0
            self._hover(t, "stop")
        except Exception as exc:  # noqa: BLE001
            self._log(f"could not level the UAV: {exc}", "error")
        try:
            self._record_image()  # one a tick that ended the session left pending
        except Exception:  # noqa: BLE001 - the record may be the thing that failed
            pass
        try:
            self._ground_collect()  # a registration still on the worker
        except Exception:  # noqa: BLE001 - it failed: nothing of it to keep
            pass
        if self._ground_pool is not None:
            self._ground_pool.shutdown(wait=True, cancel_futures=True)
            self._ground_pool = None
        try:
            self._set_phase(STOPPED, self.stop_reason)
        except Exception:  # noqa: BLE001 - the record may be the thing that failed
            self.phase = STOPPED

    def run(self) -> SessionResult:
        """Start, tick at ``control_hz`` until the end, stop in order; close the record."""
        dt = 1.0 / self.cfg.control_hz
        reason = "error"
        try:
            self.start()
            t0 = self.clock.now()
            k = 0
            while self.tick(t0 + k * dt):
                k += 1
                self.clock.wait_until(t0 + k * dt)
            reason = self.stop_reason or "done"
        except KeyboardInterrupt:
            reason = "interrupted (Ctrl-C)"
            self.stop_reason = reason
            raise
        except BaseException as exc:
            reason = f"error: {exc}"
            self.stop_reason = reason
            raise
        finally:
            self.stop(reason)
            self.result = self._result(reason)
            if self.rec is not None:
                self.rec.close(self.result.summary)
        return self.result

    def _result(self, reason: str) -> SessionResult:
        summary = {"reason": reason, "waypoints_reached": self.reached,
                   "waypoints_total": len(self.route),
                   "duration_s": self.t - self.t_start, "frames": self.frames,
                   "frames_detected": self.frames_detected, "ticks": self.ticks,
                   "view_limited_ticks": self.view_limited,
                   "ground_frame": dict(self.ground.counts) if self.ground is not None else None,
                   "ground_frames_registered": self.ground.registered
                   if self.ground is not None else None,
                   "ground_frames_skipped": self.ground_skipped,
                   "ugv_link": self.ugv.counters, "uav_link": dict(self.uav.counters)}
        return SessionResult(reason, self.reached, len(self.route),
                             self.t - self.t_start, self.frames, self.frames_detected, summary)
