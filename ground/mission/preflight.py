"""The pre-flight check of a real session: a checklist run before anything moves.

Each item is a ``Check`` (name, ok, detail).  ``run_checklist(...)`` goes through

* **video**: the source opens and gives frames (resolution, measured frame rate over
  ``check_s`` seconds);
* **calibration**: a camera file is given and matches the video's resolution (the
  same aspect ratio is accepted, scaled: ``CameraModel.for_frame``);
* **colours**: the marker colours are loaded (a file, or the built-in ranges) and
  both markers are found in the first frames;
* **UGV**: the board answers HELLO (protocol version, board, firmware version);
* **UAV**: the link's own check (heartbeat, mode, GPS/EKF, battery) when the link
  has one (``preflight()`` returning ``(ok, detail)`` items), or the fixed camera.

Every item is tried even after one failed, so the operator sees everything to fix
in one go; ``Checklist.ok`` is False when any failed.  Nothing here commands a robot:
HELLO only asks the board who it is.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ground.errors import AgcError


@dataclass
class Check:
    """One checklist item: ``name``, ``ok`` and a one-line ``detail`` (why, when not ok)."""

    name: str
    ok: bool
    detail: str


@dataclass
class Checklist:
    """The items in order, and what the session needs from them (``frame_size``)."""

    items: list[Check] = field(default_factory=list)
    frame_size: tuple[int, int] | None = None
    camera: Any = None
    fps: float | None = None

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.items)

    def add(self, name: str, ok: bool, detail: str) -> Check:
        c = Check(name, ok, detail)
        self.items.append(c)
        return c

    def lines(self) -> list[str]:
        return [f"  [{'ok' if c.ok else 'FAIL'}]{' ' * (5 - len('ok' if c.ok else 'FAIL'))}"
                f"{c.name:<12} {c.detail}" for c in self.items]

    def failures(self) -> list[Check]:
        return [c for c in self.items if not c.ok]

    def as_dict(self) -> list[dict[str, Any]]:
        return [{"name": c.name, "ok": c.ok, "detail": c.detail} for c in self.items]


class PreflightFailed(AgcError):
    """The pre-flight check found something wrong; nothing was moved."""


def watch_video(video: Any, clock: Any, seconds: float, max_frames: int = 90,
                poll: Callable[[float], Any] | None = None) -> list[Any]:
    """The distinct frames ``video`` (a ``CaptureVideo``) hands over in ``seconds``
    (wall time on ``clock``), at most ``max_frames`` of them kept; ``poll(now)`` is
    called meanwhile (the UAV link, so its attitude at those frames is known)."""
    frames: list[Any] = []
    t_end = clock.now() + seconds
    while clock.now() < t_end:
        if poll is not None:
            poll(clock.now())
        f = video.read(clock.now())
        if f is not None:
            frames.append(f)
            if len(frames) > max_frames:
                frames.pop(0)
        elif getattr(video, "ended", False):
            break
        time.sleep(0.002)
    return frames


def check_video(cl: Checklist, source: str, frames: list[Any]) -> None:
    if not frames:
        cl.add("video", False, f"{source}: opened but gave no frame in the check's time: "
               "is the stream up, the camera free, the file not empty?")
        return
    h, w = frames[0].image.shape[:2]
    cl.frame_size = (w, h)
    span = frames[-1].t - frames[0].t
    fps = (len(frames) - 1) / span if len(frames) > 1 and span > 0 else None
    cl.fps = fps
    rate = f"{fps:.1f} fps measured over {len(frames)} frames" if fps else \
        f"{len(frames)} frame(s), too few for a rate"
    if fps is not None and fps < 5.0:
        cl.add("video", False, f"{source}: {w}x{h} but only {rate}: the loop needs >= 5 fps")
        return
    cl.add("video", True, f"{source}: {w}x{h}, {rate}")


def check_calibration(cl: Checklist, camera_path: str | None) -> None:
    from ground.core.camera import load_camera

    if camera_path is None:
        cl.add("calibration", False, "no camera calibration: give --camera camera.toml "
               "(make one with `agc calibrate`); distances from a guessed lens are wrong")
        return
    try:
        cam = load_camera(camera_path)
    except AgcError as exc:
        cl.add("calibration", False, str(exc))
        return
    if cl.frame_size is None:
        cl.add("calibration", False, f"{camera_path}: loaded, but no video frame to compare "
               "its resolution with")
        return
    w, h = cl.frame_size
    if (cam.width, cam.height) == (w, h):
        cl.camera = cam
        cl.add("calibration", True, f"{camera_path}: {cam.width}x{cam.height}, fx {cam.fx:.1f} px")
        return
    if abs(cam.width / cam.height - w / h) > 0.01 * w / h:
        cl.add("calibration", False, f"{camera_path} is for {cam.width}x{cam.height} frames, the "
               f"video is {w}x{h} (another aspect ratio): calibrate at the video's resolution")
        return
    cl.camera = cam.for_frame(w, h)
    cl.add("calibration", True, f"{camera_path}: {cam.width}x{cam.height}, scaled to the "
           f"video's {w}x{h}")


def check_colors(cl: Checklist, colors_path: str | None, tracker_factory: Callable[[Any], Any],
                 frames: list[Any]) -> tuple[Any, list[tuple[Any, Any]]]:
    """Load the colours, build the tracker, look for both markers; returns the colours
    and the (frame, detection) pairs that found both."""
    from ground.vision import load_colors

    try:
        colors = load_colors(colors_path) if colors_path else None
    except AgcError as exc:
        cl.add("colours", False, str(exc))
        return None, []
    what = colors_path or "built-in ranges"
    if not frames:
        cl.add("colours", False, f"{what}: loaded, but no video frame to look for the markers in")
        return colors, []
    tracker = tracker_factory(colors)
    seen = [(f, det) for f in frames for det in (tracker.update(f.image),) if det.found]
    found = len(seen)
    if found == 0:
        cl.add("colours", False, f"{what}: no frame of {len(frames)} shows both markers: put "
               "the UGV in view, or fit the colours with `agc colors`")
    else:
        cl.add("colours", True, f"{what}: both markers found in {found}/{len(frames)} frames")
    return colors, seen


def ugv_start(seen: list[tuple[Any, Any]], camera: Any, spacing_m: float,
              uav: Any) -> tuple[float, float] | None:
    """Where the UGV stands (m, the session's world frame: ENU, or a fixed camera's
    level frame), the median over the check's detections: each marker pose de-rotated
    by the UAV's attitude at the frame's capture time and placed through its
    position and yaw (``ground.core.frames``).  None when no pose could be made."""
    from statistics import median

    from ground.core.frames import level_to_world_xy
    from ground.core.pose import PoseEstimator

    est = PoseEstimator(camera, spacing_m)
    xs, ys = [], []
    for frame, det in seen:
        att, pos = uav.attitude_at(frame.t), uav.position_at(frame.t)
        pose = est.estimate(det, att.roll, att.pitch, pos.z if pos.z > 0.05 else None)
        if pose is None:
            continue
        ex, ey = level_to_world_xy(pose.rc[0], pose.rc[1], att.yaw)
        xs.append(pos.x + ex)
        ys.append(pos.y + ey)
    return (median(xs), median(ys)) if xs else None


def check_route(cl: Checklist, route: Any, start: tuple[float, float] | None) -> list | None:
    """The route (``ground.mission.waypoints.Route``: metres from the UGV's start) placed
    at the UGV's start; returns the waypoints in the session's frame, or None."""
    if route is None:
        cl.add("route", False, "no route: give --waypoints FILE (CSV in metres, QGC WPL 110 "
               "or a QGroundControl .plan)")
        return None
    if start is None:
        cl.add("route", False, f"{route.path}: {len(route.points)} waypoints, but the UGV's start "
               "is unknown (no pose from the check's frames): put the UGV in view")
        return None
    pts = [(start[0] + e, start[1] + n) for e, n in route.points]
    skipped = f", {len(route.skipped)} mission items skipped" if route.skipped else ""
    cl.add("route", True, f"{route.path} ({route.fmt}): {len(pts)} waypoints, "
           f"{sum(route.legs()):.1f} m, from the UGV's start at ({start[0]:.2f}, {start[1]:.2f}) m"
           + skipped)
    return pts


def check_ugv(cl: Checklist, ugv: Any) -> None:
    try:
        peer = ugv.handshake(timeout=2.0)
    except AgcError as exc:
        cl.add("UGV", False, str(exc))
        return
    cl.add("UGV", True, f"{ugv.describe()}: board {peer.role_name}, protocol "
           f"{peer.major}.{peer.minor}, firmware {'.'.join(map(str, peer.software))}")


def check_uav(cl: Checklist, uav: Any) -> None:
    if not uav.flies:
        h = getattr(uav, "height", 0.0)
        cl.add("UAV", True, "none: a fixed camera, the session drives the UGV only (camera "
               + (f"{h:g} m above the markers)" if h > 0 else "height from the marker spacing)"))
        return
    if not hasattr(uav, "ekf_flags"):
        cl.add("UAV", False, f"{type(uav).__name__} has no pre-flight state (heartbeat, mode, "
               "GPS/EKF, battery)")
        return
    check_mavlink(cl, uav, uav.clock.now())


MIN_BATTERY_PCT = 30.0


def check_mavlink(cl: Checklist, uav: Any, now: float) -> None:
    """The UAV items of a ``MavlinkUavLink`` from what it has heard (HEARTBEAT, SYS_STATUS,
    GPS_RAW_INT, EKF_STATUS_REPORT, the altitude source; ``agc uav status`` shows the
    same state).

    GPS/EKF: in the paper's setting (attitude output, ``gps_denied``: ArduCopter's
    GUIDED_NOGPS) the vehicle flies without a position, so neither is required; otherwise
    the EKF must report an absolute horizontal position (EKF_POS_HORIZ_ABS), which
    ArduCopter needs for GUIDED (``ground.links.mavlink``)."""
    from ground.links.mavlink import mav_name, mavlink

    age = uav.health(now).heartbeat_age_s
    who = f"{uav.connection}: {uav.autopilot or 'unknown autopilot'}, system {uav.target_system}"
    cl.add("UAV", age <= 3.0, f"{who}, heartbeat {age:.1f} s ago" if age <= 3.0 else
           f"{who}: no HEARTBEAT for {age:.1f} s: check the telemetry radio")
    streams = [k for k in ("ATTITUDE", "LOCAL_POSITION_NED")
               if k in uav.rates and uav.rates[k].count >= 3]
    cl.add("UAV mode", True, f"{uav.mode}, {'ARMED' if uav.armed else 'disarmed'}; streams "
           + (", ".join(f"{k} {uav.rates[k].hz:.0f} Hz" for k in streams) or "none yet"))
    fix = mav_name("GPS_FIX_TYPE", uav.gps_fix) if uav.gps_fix is not None else "no GPS report"
    ekf = uav.ekf_flags
    pos_ok = ekf is not None and bool(ekf & mavlink.EKF_POS_HORIZ_ABS)
    nogps = uav.output == "attitude" and uav.gps_denied
    ekf_txt = "EKF position ok" if pos_ok else ("EKF: no position" if ekf is not None
                                                 else "no EKF report")
    if nogps:
        cl.add("UAV GPS/EKF", True, f"{fix}, {ekf_txt} (not needed: flown without a position)")
    else:
        cl.add("UAV GPS/EKF", pos_ok, f"{fix}, {ekf_txt}" + ("" if pos_ok else
               ": wait for the EKF's position, or set [uav] gps_denied = true"))
    # The altitude the link would climb to and hold on (ground.links.mavlink, "Altitude").
    alt = next((r for r in map(uav.altitude_reading, uav.altitude_sources) if r), None)
    if alt is None:
        cl.add("UAV altitude", False, "none: no LOCAL_POSITION_NED (no EKF origin), no "
               "downward DISTANCE_SENSOR in range, no SCALED_PRESSURE -- the UAV could not "
               "take off; agc uav status shows what the vehicle sends")
    else:
        cl.add("UAV altitude", True, f"{alt.z:.2f} m from {alt.source}" + (
            f" (barometer above {uav.ground_pressure_hpa:.2f} hPa, read before arming)"
            if alt.source == "SCALED_PRESSURE" else ""))
    bat = uav.battery_pct
    if bat is None:
        cl.add("UAV battery", False, "the vehicle reports no battery level (SYS_STATUS)")
    else:
        volts = f" ({uav.battery_v:.2f} V)" if uav.battery_v is not None else ""
        cl.add("UAV battery", bat >= MIN_BATTERY_PCT, f"{bat:.0f} %{volts}" + (
            "" if bat >= MIN_BATTERY_PCT else f": below {MIN_BATTERY_PCT:.0f} %, charge it"))
