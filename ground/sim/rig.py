"""The simulated world behind the session's edges, and the clock that drives it.

``SimRig(scenario, seed, mode)`` builds, for one run of ``ground.mission.session.Session``:

* the world (``ground.sim.world.World``: the UGV and the quadcopter);
* the UGV link: in ``mode="sil"`` the real firmware in the real ``micropython``
  interpreter (``ground.infra.sil.FirmwareProcess``, lockstep) behind
  ``SerialUgvLink(fw.port)`` -- its wheel outputs drive the simulated UGV; in
  ``mode="dynamics"`` the in-process ``InProcessBoard`` (the firmware's own main loop on
  CPython) behind ``InProcessUgvLink`` -- for tests and sweeps where the firmware
  is not the subject;
* the UAV link: ``SimUavLink`` on the world's quadcopter, sampled every step
  (``uav_link="sim"``), or (``uav_link="mavlink"``) the real ``MavlinkUavLink`` talking
  real MAVLink bytes over a loopback socket (UDP or TCP, ``transport``) to
  ``ground.sim.mavlink_vehicle.MavlinkVehicle`` -- the same quadcopter behind a
  simulated ArduCopter or PX4.  Lockstep: at each step the vehicle first takes in
  every packet the link has sent (it waits, in wall time, until the kernel has
  delivered them all), the world steps, the vehicle sends the streams due and the
  link takes in every packet the vehicle sent, stamped with the step's time.  The
  vehicle's ``time_boot_ms`` is the simulated time plus its boot time on a slightly
  fast clock, so the link's clock mapping is exercised, and the run stays
  deterministic for a seed (the GCS heartbeat thread's packets change nothing);
  or, with ``uav_connection`` (real time only), ``MavlinkUavLink`` on that connection
  string to a vehicle simulated elsewhere -- ArduPilot's SITL -- and ``uav_pose``
  (``ground.sim.sitl_uav.SitlUav``, SITL's own airframe pose) in place of the world's
  quadcopter: the rig renders the camera and records the truth from it
  (``tools/sitl_paper.py`` flies the paper scenario that way);
* sensing: the link reports the exact state, or with ``sensing`` (scenario
  ``[sensing]``) what a real autopilot reports (``ground.sim.sensing``), and then
  the frames are stamped with their arrival time: the session is not told the video
  latency and estimates it;
* on a gimbal (scenario ``camera.gimbal``) the camera stays level but for the
  gimbal's lag, and the link reports the gimbal's attitude;
* ``gps=False``: the UAV has no GPS (the paper's setting) -- the in-process link
  reports only attitude and height, the simulated MAVLink vehicle flies as
  ArduCopter without a GPS (``ground.sim.mavlink_vehicle``, ``gps``), and the
  session places the UAV by its video;
* with ``gps_sigma_m`` > 0 (the in-process link only) its horizontal position carries
  a seeded GPS-like error (a first-order Gauss-Markov process per axis, 1 sigma
  ``gps_sigma_m``, correlation time ``gps_tau_s``: the slowly wandering metre-level
  error of an uncorrected receiver) -- a minimal stand-in until a full sensor model
  is wired in;
* the video: ``SimVideo``, the renderer's frames at the camera's rate (``sil``), or
  in ``dynamics`` mode the true markers projected through the same camera model
  with the true attitude (``level_to_pixel``) plus pixel noise, as a ready
  ``Detection`` (no image drawn, no tracker run); frames arrive ``latency_s`` after
  their capture, which is why the session looks the attitude up at capture time;
* ``SimClock``: the session's clock.  ``wait_until(t)`` advances the world in steps
  of ``limits.step_s`` (dynamics, UAV sample, frame capture), stepping the board
  (``board.step(t)``: every firmware tick due runs, in lockstep) right after each
  session tick and then every ``board_period_s`` (20 ms, the SETPOINT period: the
  firmware's outputs only change on a frame, a timeout or its slew limit, and each
  step is a round trip to the MicroPython process), so the run is deterministic for
  a seed and as fast as the host allows; ``realtime=True`` paces it to the wall
  clock.

At every captured frame the rig records the simulator's truth (``/truth/uav/pose``,
``/truth/ugv/pose`` and ``/sim/truth``): both poses, whether both markers are inside
the image, and the UGV's offset on the ground from the point the image centre sees
(and from the UAV's nadir).

``run_simulation(...)`` puts it all together for ``agc sim`` and the benchmark.
"""

from __future__ import annotations

import math
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ground.errors import AgcError
from ground.core.frames import world_to_level_xy
from ground.links.board import InProcessBoard, InProcessUgvLink
from ground.links.uav import SimUavLink
from ground.links.ugv import SerialUgvLink, UgvLink
from ground.mission.session import Frame, Session, SessionConfig, SessionResult

MODES = ("sil", "dynamics")
UAV_LINKS = ("sim", "mavlink")


class _GeometricDetection:
    """A ``Detection``-shaped result computed from the true marker positions."""

    __slots__ = ("found", "rc", "rh", "area_rc", "area_rh", "quality", "reason", "acquired")

    def __init__(self, rc, rh, reason=None):
        self.found = rc is not None and rh is not None
        self.rc, self.rh = rc, rh
        self.area_rc = self.area_rh = 0.0
        self.quality = 1.0 if self.found else 0.0
        self.reason = reason
        self.acquired = False


class SimVideo:
    """Frames of the rig's camera, delivered ``latency_s`` after capture."""

    def __init__(self) -> None:
        self.queue: deque[tuple[float, Frame]] = deque()
        self.dropped = 0

    def push(self, available_at: float, frame: Frame) -> None:
        self.queue.append((available_at, frame))

    def read(self, now: float) -> Frame | None:
        out = None
        while self.queue and self.queue[0][0] <= now + 1e-9:
            if out is not None:
                self.dropped += 1
            out = self.queue.popleft()[1]
        if out is not None and isinstance(out.image, Future):
            out.image = out.image.result()
        return out


class _SilUgvLink(SerialUgvLink):
    """``SerialUgvLink`` on the firmware process's pty, made deterministic.

    A pty hands written bytes to the other side asynchronously (a kernel worker moves
    them), so a firmware tick run right after a write may not see them yet and the run
    would depend on the machine's load.  Before each lockstep step the rig waits until
    everything written since the last step is readable on the firmware's side
    (FIONREAD on the pty master, which the firmware drains at every tick).
    """

    def __init__(self, fw: Any, baud: int):
        super().__init__(fw.port, baud)
        self._fw = fw
        self._pending = 0

    def _write(self, data: bytes) -> None:
        super()._write(data)
        self._pending += len(data)

    def wait_readable(self, timeout_s: float) -> bool:
        """Wait (wall time) until bytes from the firmware are readable; True if any."""
        import select

        try:
            return bool(select.select([self._ser.fileno()], [], [], timeout_s)[0])
        except (OSError, ValueError):
            return False

    def wait_delivered(self, timeout_s: float = 1.0) -> None:
        if self._pending:
            deadline = time.monotonic() + timeout_s
            spins = 0
            while self._fw.input_waiting() < self._pending and time.monotonic() < deadline:
                # The kernel moves pty bytes on a worker thread of the ordinary scheduler:
                # yield a few times (it usually runs on the other core), then really sleep
                # -- a SCHED_FIFO loop's sched_yield gives its core to no ordinary thread,
                # so spinning would keep the worker off it, and with the other core busy
                # (a browser) the loop would spin until the worker got a turn there.
                spins += 1
                time.sleep(0.0 if spins < 8 else 50e-6)
        self._pending = 0


class GpsError:
    """A GPS-like horizontal position error, seeded: per axis
    x(t + dt) = a x(t) + sigma sqrt(1 - a^2) w, a = exp(-dt / tau), w ~ N(0, 1)
    (stationary, 1 sigma ``sigma_m`` whatever the sampling).  ``__call__(t)`` -> (ex, ey)
    m, for ``SimUavLink(position_error=...)``; times must not decrease."""

    def __init__(self, sigma_m: float, tau_s: float, seed: int):
        self.sigma, self.tau = float(sigma_m), float(tau_s)
        self._rng = np.random.default_rng(seed + 0x6A5)
        self.error = self._rng.normal(0.0, self.sigma, 2)
        self._t: float | None = None

    def __call__(self, t: float) -> tuple[float, float]:
        if self._t is not None and t > self._t:
            a = math.exp(-(t - self._t) / self.tau)
            self.error = a * self.error + self.sigma * math.sqrt(1.0 - a * a) * \
                self._rng.standard_normal(2)
        self._t = t
        return float(self.error[0]), float(self.error[1])


class SimRig:
    """World, board, links, video and clock for one simulated session."""

    def __init__(self, scenario: Any, seed: int = 0, mode: str = "sil",
                 latency_s: float = 0.05, pixel_noise_px: float = 0.3,
                 record: Any = None, render_noise: bool = True,
                 board_period_s: float = 0.02, render_thread: bool = True,
                 uav_link: str = "sim", autopilot: str = "ardupilot", transport: str = "udp",
                 uav_output: str = "attitude", vehicle_options: dict[str, Any] | None = None,
                 link_options: dict[str, Any] | None = None, realtime: bool = False,
                 fault: Any = None, sensing: bool | None = None,
                 key: bytes | None = None, gps_sigma_m: float = 0.0,
                 gps_tau_s: float = 30.0, uav_pose: Any = None,
                 uav_connection: str | None = None, gps: bool = True):
        from ground.sim.sensing import Gimbal, UavSensing, sensing_enabled
        from ground.sim.world import World

        if mode not in MODES:
            raise AgcError(f"unknown simulation mode {mode!r}: use one of {', '.join(MODES)}")
        if uav_link not in UAV_LINKS:
            raise AgcError(f"unknown UAV link {uav_link!r}: use one of {', '.join(UAV_LINKS)}")
        if transport not in ("udp", "tcp"):
            raise AgcError(f"unknown MAVLink transport {transport!r}: use udp or tcp")
        if uav_connection is not None and (uav_link != "mavlink" or not realtime):
            raise AgcError("a MAVLink vehicle flown elsewhere (uav_connection, e.g. ArduPilot "
                           "SITL) flies on the wall clock: use uav_link='mavlink' and realtime")
        self.sc = scenario
        self.mode = mode
        self.world = World(scenario, seed)
        self.uav_connection = uav_connection
        if uav_pose is not None:
            # An airframe simulated elsewhere (ground.sim.sitl_uav: ArduPilot SITL's own)
            # replaces the quadcopter model: the rig renders and records its pose.
            self.world.uav = uav_pose
        self.camera = self.world.camera
        self.dt = float(scenario.limits.step_s)
        self.fps = float(scenario.camera.fps)
        self.latency = float(latency_s)
        self.pixel_noise = float(pixel_noise_px)
        self.render_noise = render_noise
        self.rng = np.random.default_rng(seed + 1000)
        self.rec = record
        self.video = SimVideo()
        self.uav_output = uav_output
        self.uav_link_kind = uav_link
        self.gps = bool(gps)
        self.autopilot = autopilot if uav_link == "mavlink" else None
        self.vehicle = None
        self.uav_link: Any = None
        # Sensing errors (scenario [sensing]; "auto" is truth in process): then the
        # video latency is the model's, and the session is not told it -- frames are
        # stamped with their arrival time, as a live capture without a latency setting.
        path = "mavlink" if uav_link == "mavlink" else "inprocess"
        self.sensing = UavSensing(scenario.sensing, seed) \
            if (sensing if sensing is not None else sensing_enabled(scenario, path)) else None
        if self.sensing is not None:
            self.latency = self.sensing.video_latency_s
        cam_cfg = scenario.camera
        self.gimbal = Gimbal(cam_cfg.gimbal_lag_s,
                             cam_cfg.gimbal_noise_deg if self.sensing is not None else 0.0,
                             seed) if cam_cfg.gimbal else None
        self.gps_error = GpsError(gps_sigma_m, gps_tau_s, seed) if gps_sigma_m > 0 else None
        if uav_link == "sim":
            self.uav_link = SimUavLink(self.world.uav, sensing=self.sensing, gimbal=self.gimbal,
                                       position_error=self.gps_error, gps=gps)
            self.uav_link.sample(0.0)
        self.frame_index = 0
        # (capture time, UAV position, attitude) of the recent frames: the truth a
        # test or benchmark needs to click on a known ground point of a given frame.
        self.frame_truth: deque[tuple[float, tuple, tuple]] = deque(maxlen=64)
        self._next_frame_t = 0.0
        self.render_s = 0.0
        self.firmware_s = 0.0
        self.board_period = float(board_period_s)
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="agc-render") \
            if mode == "sil" and render_thread else None
        self._board_t = -math.inf
        self.fw = None
        # The firmware's settings implied by the scenario (gains, geometry, [firmware]).
        self.firmware_config = dict(scenario.firmware_config())
        if mode == "sil":
            try:
                from ground.infra.sil import FirmwareProcess
            except ImportError as exc:
                raise AgcError(f"the firmware-in-the-loop runner is not available ({exc}); "
                               "run with the dynamics-only mode") from exc
            self.fw = FirmwareProcess(config=self.firmware_config, lockstep=True, key=key)
            self.board = self.fw
            try:
                # a signed link runs at 19200 Bd: signed SETPOINTs overfill 9600 at 50 Hz
                self.ugv_link: UgvLink = _SilUgvLink(self.fw, 19200 if key is not None else 9600)
            except BaseException:
                self.fw.close()  # no rig to close yet: do not leave the interpreter running
                raise
        else:
            self.board = InProcessBoard(self.firmware_config, key=key)
            self.ugv_link = InProcessUgvLink(self.board)
        if key is not None:
            self.ugv_link.use_key(key)
        self.clock = SimClock(self, realtime=realtime)
        if hasattr(uav_pose, "bind_clock"):
            uav_pose.bind_clock(self.clock)
        # A fault campaign's run (ground.sim.faults): the radio between the link and the
        # board, the judge of the board's wheel outputs, the video faults at capture.
        self.fault = fault
        self.judge = self.radio = None
        if fault is not None:
            from ground.sim.faults import Judge, RadioFaults

            self.judge = Judge(self.firmware_config)
            self.radio = RadioFaults(fault, seed, lambda: self.world.t, self.judge)
            self.radio.wrap(self.ugv_link)
        if uav_link == "mavlink":
            try:
                self._open_mavlink(autopilot, transport, uav_output, vehicle_options or {},
                                   link_options or {})
            except BaseException:
                self.close()
                raise

    def _open_mavlink(self, autopilot: str, transport: str, output: str,
                      vehicle_options: dict[str, Any], link_options: dict[str, Any]) -> None:
        from ground.links.mavlink import MavlinkUavLink
        from ground.sim.mavlink_vehicle import MavlinkVehicle

        opts = dict(gps_denied=output == "attitude")
        opts.update(link_options)
        if self.uav_connection is not None:
            # A vehicle flown elsewhere (SITL): the link only, on its connection string.
            self.uav_link = MavlinkUavLink(self.uav_connection, clock=self.clock,
                                           output=output, **opts)
            return
        listen = "udpin:127.0.0.1:0" if transport == "udp" else "tcpin:127.0.0.1:0"
        vehicle_options = dict(vehicle_options)
        vehicle_options.setdefault("sensing", self.sensing)
        vehicle_options.setdefault("gimbal", self.gimbal)
        vehicle_options.setdefault("gps", self.gps)
        self.vehicle = MavlinkVehicle(self.world.uav, listen, autopilot, **vehicle_options)
        self.uav_link = MavlinkUavLink(self.vehicle.gcs_address, clock=self.clock,
                                       output=output, **opts)

    @property
    def t(self) -> float:
        return self.world.t

    def advance(self, step_board: bool = True) -> None:
        """One dynamics step: firmware (when asked), wheels, robots, UAV report, camera."""
        w = self.world
        veh, link = self.vehicle, self.uav_link
        if veh is not None:
            if self.fault is not None and self.fault.uav:
                self.fault.apply_to_vehicle(veh, w.t)
            veh.before_step(link, w.t, self.dt)
        if step_board or w.t - self._board_t >= self.board_period - 1e-9:
            t0 = time.perf_counter()
            if self.radio is not None:
                self.radio.release(w.t)
            if isinstance(self.ugv_link, _SilUgvLink):
                self.ugv_link.wait_delivered()
            out = self.board.step(w.t)
            self.firmware_s += time.perf_counter() - t0
            self._board_t = w.t
            if self.judge is not None:
                self.judge.output(w.t, out.left_mm_s, out.right_mm_s, out.state)
            w.ugv.command(out.left_mm_s * 1e-3, out.right_mm_s * 1e-3)
        w.step(self.dt)
        # Rounding keeps the step grid exact over long runs (10 ms steps, 30 fps frames).
        w.t = round(w.t, 9)
        if self.gimbal is not None:
            roll, pitch, _ = w.uav.attitude
            self.gimbal.step(self.dt, roll, pitch)
        if veh is not None:
            veh.after_step(link, w.t)
        elif self.uav_connection is None:
            self.uav_link.sample(w.t)
        if w.t >= self._next_frame_t - 1e-9:
            self._capture()
            self.frame_index += 1
            self._next_frame_t = self.frame_index / self.fps

    def _capture(self) -> None:
        w = self.world
        t = w.t
        pos = w.uav.position
        att = self.camera_attitude()
        cam = self.camera
        (rcx, rcy), (rhx, rhy) = w.ugv.markers()
        yaw = att[2]
        rc_l = world_to_level_xy(rcx - pos[0], rcy - pos[1], yaw)
        rh_l = world_to_level_xy(rhx - pos[0], rhy - pos[1], yaw)
        z = pos[2]
        in_view = False
        px = []
        if z > 0.05:
            for p in (rc_l, rh_l):
                try:
                    u, v = cam.level_to_pixel(p[0], p[1], z, att[0], att[1])
                except ValueError:
                    px.append(None)
                    continue
                px.append((u, v) if (0.0 <= u <= cam.width - 1 and 0.0 <= v <= cam.height - 1)
                          else None)
            in_view = px[0] is not None and px[1] is not None
        hidden = self.fault is not None and self.fault.kind == "occlusion" and self.fault.active(t)
        if hidden:
            in_view = False
        if self.fault is not None and self.fault.kind == "freeze" and self.fault.active(t):
            frame = None  # the video link delivers nothing
        elif self.mode == "sil":
            if self._pool is None:
                img: Any = self._render(pos, att, w.ugv.pose, hide=px if hidden else None)
            else:
                # Rendered on the worker thread (OpenCV releases the GIL) while the
                # world, the firmware and the session go on; one worker, in order, so
                # the noise draws and the frames are the same as rendering inline.
                img = self._pool.submit(self._render, pos, att, w.ugv.pose,
                                        px if hidden else None)
            frame = Frame(t, image=img, index=self.frame_index)
        else:
            if hidden:
                det = _GeometricDetection(None, None, "occluded")
            elif in_view:
                n = self.rng.normal(0.0, self.pixel_noise, 4) if self.pixel_noise > 0 else (0,) * 4
                det = _GeometricDetection((px[0][0] + n[0], px[0][1] + n[1]),
                                          (px[1][0] + n[2], px[1][1] + n[3]))
            else:
                det = _GeometricDetection(None, None, "out of view")
            frame = Frame(t, detection=det, index=self.frame_index)
        if frame is not None:
            if self.sensing is not None:
                frame.t = t + self.latency  # stamped on arrival: the latency is not known
            self.video.push(t + self.latency, frame)
        self.frame_truth.append((t, tuple(pos), tuple(att)))
        if self.rec is not None:
            offset = None
            if z > 0.05:
                try:
                    cx, cy = cam.pixel_to_level(cam.cx, cam.cy, z, att[0], att[1])
                    offset = math.hypot(rc_l[0] - cx, rc_l[1] - cy)
                except ValueError:
                    offset = None
            # Truth under Foxglove's pose schema, apart from what the links reported
            # (/uav/pose) and what the video estimated (/ugv/pose_estimate).
            self.rec.pose("/truth/uav/pose", t, pos[0], pos[1], pos[2], att[0], att[1], att[2])
            ux, uy, uyaw = w.ugv.pose
            self.rec.pose("/truth/ugv/pose", t, ux, uy, 0.0, 0.0, 0.0, uyaw)
            self.rec.write("/sim/truth", t, {
                "t": t, "uav": list(pos), "uav_att": list(w.uav.attitude), "ugv": list(w.ugv.pose),
                "in_view": in_view, "offset_m": offset,
                "offset_nadir_m": math.hypot(rc_l[0], rc_l[1]),
                "clock_error_s": self._attitude_clock_error(t)})

    def _attitude_clock_error(self, t: float) -> float | None:
        """How much later than the true instant the UAV link places an attitude reading
        of instant ``t`` (s): zero in process (stamped exactly); through MAVLink the link
        maps time_boot_ms by TIMESYNC (near zero), or, when the vehicle does not answer
        it, by the lower envelope of arrival times, to which a constant delay of the
        readings (``attitude_latency_s``) is invisible: it shifts the whole attitude
        timeline, and the video delay the session must find is then the video latency
        less this."""
        link, veh = self.uav_link, self.vehicle
        if self.uav_connection is not None:
            return None   # a vehicle flown elsewhere: its boot clock is not known here
        if veh is None:
            return 0.0
        cm = getattr(link, "clockmap", None)
        if cm is None or not cm.ready:
            return None
        return cm.to_session(veh.boot_ms(t) / 1000.0) - t

    def camera_attitude(self) -> tuple[float, float, float]:
        """The camera's true (roll, pitch, yaw): the airframe's, or on a gimbal the
        camera's own (level but for what the gimbal missed) with the airframe's yaw."""
        att = self.world.uav.attitude
        if self.gimbal is None:
            return att
        return (*self.gimbal.camera_tilt, att[2])

    def _render(self, pos, att, ugv_pose, hide=None):
        t0 = time.perf_counter()
        w = self.world
        img = w.renderer.render(pos, att, ugv_pose, rng=w.rng, noise=self.render_noise)
        if hide:
            # An occlusion: something between the camera and the UGV covers both markers
            # (a grey disc of three marker radii over each, wherever it is in the image).
            import cv2

            z = max(pos[2], 0.1)
            r = int(math.ceil(1.5 * self.camera.fx * self.sc.ugv.marker_diameter / z)) + 2
            for p in hide:
                if p is not None:
                    cv2.circle(img, (int(round(p[0])), int(round(p[1]))), r, (128, 128, 128), -1)
        self.render_s += time.perf_counter() - t0
        return img

    def session_config(self, compensate: bool = True, **over: Any) -> SessionConfig:
        """The session configuration of the scenario (gains, route, camera, limits)."""
        from ground.infra.firmware_files import load_firmware_module
        from ground.mission.settings import des_params, servo_gains

        sc = self.sc
        g = sc.gains
        fw = dict(load_firmware_module("config").DEFAULTS)
        fw.update(self.firmware_config)
        des = des_params(g.des)
        kw: dict[str, Any] = dict(
            waypoints=[tuple(w) for w in sc.route.waypoints], camera=self.camera,
            ugv_start=tuple(sc.ugv.start),
            marker_spacing=sc.ugv.marker_spacing, L=g.L, K=g.K, vmax=fw["vmax_mm_s"] * 1e-3,
            accel=fw["accel_mm_s2"] * 1e-3, link_timeout=fw["timeout_ms"] * 1e-3,
            telem_hz=fw["telem_hz"],
            gains=servo_gains(g),
            des=des, hover_altitude=sc.uav.hover_altitude, yaw=sc.uav.yaw,
            reach_distance=sc.route.reach_distance, compensate=compensate,
            takeoff_timeout_s=max(sc.limits.takeoff_s * 3.0, 10.0),
            duration_s=sc.limits.duration_s, settle_s=sc.limits.settle_s,
            image_hz=2.0 if self.mode == "sil" else 0.0, start_at=0.5,
            uav_output=self.uav_output,
            gimbal=self.gimbal is not None,
            # On the lockstep clock the session waits for the ground frame's worker at
            # the next frame anyway, and on two cores the renderer's thread already
            # takes the spare one: measured, the worker was waited for nearly all its
            # time and ran slower beside the renderer, so the simulator registers inline
            # (after the tick's SETPOINT).  Real runs keep the worker, and so does a
            # real-time run (SITL, the HMI), whose clock does not wait for it (SimClock).
            ground_frame_worker=self.clock.realtime,
            # Not told the video latency, the session estimates it (ground.core.latency);
            # against a real autopilot's reports it also takes out the tilt bias and
            # averages the attitude noise around each frame (ground.mission.session).
            # It starts from a nominal 150 ms (the middle of what digital video links
            # show), the same whatever the drawn latency, and corrects it once measured.
            **(dict(estimate_latency=True, video_delay_s=0.15, estimate_tilt_bias=True,
                    attitude_smooth_s=0.02) if self.sensing is not None else {}))
        kw.update(over)
        return SessionConfig(**kw)

    def render_ugv_view(self) -> Any:
        """The UGV's own camera frame now: a Future on the render worker (so it never
        runs beside a UAV frame on the renderer) or, without the worker, the image.
        Call from the session's thread (the pose is read here)."""
        pose = tuple(self.world.ugv.pose)
        if self._pool is not None:
            return self._pool.submit(self.world.renderer.render_ugv_view, pose)
        return self.world.renderer.render_ugv_view(pose)

    def meta(self) -> dict[str, Any]:
        """What the figures need from the scenario: obstacles, world size, mode."""
        from ground.sim.scenario import scenario_to_dict

        sc = self.sc
        obstacles = []
        for ob in sc.world.obstacles:
            if ob.kind == "cylinder":
                obstacles.append({"x": ob.center[0], "y": ob.center[1], "r": ob.radius})
            else:
                c, s = math.cos(ob.yaw), math.sin(ob.yaw)
                hx, hy = ob.size[0] / 2, ob.size[1] / 2
                corners = [[ob.center[0] + c * a - s * b, ob.center[1] + s * a + c * b]
                           for a, b in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]
                obstacles.append({"x": ob.center[0], "y": ob.center[1], "corners": corners})
        x0, y0, x1, y1 = sc.world.extent
        return {"scenario": sc.name, "mode": self.mode, "seed": self.world.seed,
                "obstacles": obstacles, "extent": [x0, y0, x1, y1],
                "latency_s": self.latency, "step_s": self.dt, "fps": self.fps,
                "uav_link": self.uav_link_kind, "autopilot": self.autopilot,
                "uav_connection": self.uav_connection,
                "uav_output": self.uav_output,
                "sensing": self.sensing is not None, "gimbal": self.gimbal is not None,
                "attitude_bias": list(self.sensing.bias) if self.sensing is not None else None,
                # the link key is never recorded, only its id
                "ugv_link_key_id": self.ugv_link.key_id,
                "scenario_data": scenario_to_dict(sc)}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        try:
            self.ugv_link.close()
        finally:
            if self.fw is not None:
                self.fw.close()
                self.fw = None
            if self.vehicle is not None or self.uav_connection is not None:
                if self.uav_link is not None:
                    self.uav_link.close()
            if self.vehicle is not None:
                self.vehicle.close()
                self.vehicle = None

    def __enter__(self) -> "SimRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimClock:
    """The session clock of a ``SimRig``: simulated seconds, advanced by the session.
    ``lockstep``: the session waits for its background work (the ground frame's
    registration) at fixed points, so a run is the same whatever the machine's load --
    except in real time, where the loop must keep its 50 Hz as ``agc run``'s does, and a
    registration still running when the next frame comes is skipped instead."""

    lockstep = True

    def __init__(self, rig: SimRig, realtime: bool = False):
        self.rig = rig
        self.realtime = realtime
        if realtime:
            self.lockstep = False
        self._wall0: float | None = None

    def now(self) -> float:
        return self.rig.world.t

    def wall_time(self, t: float) -> float | None:
        """The wall-clock instant (``time.monotonic``) world time ``t`` stands for in
        real time; None before pacing has started or when not real time."""
        return self._wall0 + t if self.realtime and self._wall0 is not None else None

    def wait_until(self, t: float) -> None:
        rig = self.rig
        half = 0.5 * rig.dt
        first = True
        while rig.world.t + half <= t:
            # The board runs right after the session wrote (the tick just before), then
            # every board_period: the firmware's own ticks all run, its outputs are
            # sampled at the SETPOINT rate (they change only on a frame, a timeout or
            # the slew limit).
            rig.advance(step_board=first)
            first = False
        self._pace()

    def _pace(self) -> None:
        """In real time: sleep until the wall clock has caught up with the world."""
        if self.realtime:
            if self._wall0 is None:
                self._wall0 = time.monotonic() - self.rig.world.t
            lag = self._wall0 + self.rig.world.t - time.monotonic()
            if lag > 0:
                time.sleep(lag)

    def pump(self) -> float:
        """One step while the session waits for an answer (handshake, CONFIG)."""
        self.rig.advance()
        self._pace()
        link = self.rig.ugv_link
        if isinstance(link, _SilUgvLink):
            # The firmware answered within this step, but the pty hands its bytes over
            # asynchronously: give them a moment of wall time, so that how many steps
            # the handshake takes does not depend on the machine's load.
            link.wait_readable(0.05)
        return self.rig.world.t


@dataclass
class SimRun:
    """The outcome of ``run_simulation``."""

    result: SessionResult
    record_path: Path | None
    metrics: dict[str, Any]
    wall_s: float
    sim_s: float
    render_s: float
    firmware_s: float

    @property
    def realtime_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf


def run_simulation(scenario: Any = "paper", out_dir: str | Path | None = None, *, seed: int = 0,
                   mode: str = "sil", realtime: bool = False, compensate: bool = True,
                   record: bool = True, on_tick: Callable[[Session, float], None] | None = None,
                   duration_s: float | None = None, latency_s: float = 0.05,
                   rig_options: dict[str, Any] | None = None, sensing: bool | None = None,
                   attach: Callable[["SimRig", Session], None] | None = None,
                   overwrite: bool = True, **session_over: Any) -> SimRun:
    """Run one scenario end to end; write ``record.mcap`` into ``out_dir`` when given
    (``overwrite=False``: an AgcError, before anything runs, if one is already there).

    ``attach(rig, session)``, when given, is called once both exist and before the
    session starts (the HMI hooks itself in there)."""
    from ground.infra.record import Recorder, read_record, record_metrics
    from ground.sim.scenario import Scenario, load_scenario
    from ground.vision import make_tracker

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    rec = None
    rec_path = None
    if record and out_dir is not None:
        rec_path = Path(out_dir) / "record.mcap"
        rec = Recorder(rec_path, overwrite=overwrite)
    wall0 = time.perf_counter()
    try:
        rig = SimRig(sc, seed=seed, mode=mode, record=rec, latency_s=latency_s,
                     sensing=sensing, **(rig_options or {}))
    except BaseException:
        if rec is not None:
            rec.close({"reason": "could not start the simulation"})
        raise
    with rig:
        try:
            rig.clock.realtime = realtime
            if duration_s is not None:
                session_over["duration_s"] = duration_s
            cfg = rig.session_config(compensate=compensate, **session_over)
            tracker = make_tracker("color") if mode == "sil" else None
            session = Session(cfg, rig.video, tracker, rig.ugv_link, rig.uav_link, rig.clock,
                              record=rec, on_tick=on_tick, meta=rig.meta())
            if attach is not None:
                attach(rig, session)
        except BaseException:
            if rec is not None:
                rec.close({"reason": "could not start the session"})
            raise
        result = session.run()  # closes the record, whatever happens
        wall = time.perf_counter() - wall0
        sim_s = rig.world.t
        render_s, fw_s = rig.render_s, rig.firmware_s
    metrics: dict[str, Any] = {}
    if rec_path is not None:
        metrics = record_metrics(read_record(rec_path))
    return SimRun(result, rec_path, metrics, wall, sim_s, render_s, fw_s)
