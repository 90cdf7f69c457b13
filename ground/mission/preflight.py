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
in one go; ``Checklist.ok`` is False when any failed.  An item can also pass with a
warning (``Check.warn``, printed ``[WARN]`` and recorded with the checklist): the
session may start, but the operator should act on its detail -- e.g. the vehicle's
own ground-link failsafe being off (``check_gcs_failsafe``).  Nothing here commands a robot:
HELLO only asks the board who it is.
"""

from __future__ import annotations

import math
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
    warn: bool = False    # passed, but the operator should act on ``detail``

    @property
    def tag(self) -> str:
        return "FAIL" if not self.ok else ("WARN" if self.warn else "ok")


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

    def add(self, name: str, ok: bool, detail: str, warn: bool = False) -> Check:
        c = Check(name, ok, detail, warn)
        self.items.append(c)
        return c

    def lines(self) -> list[str]:
        return [f"  [{c.tag}]{' ' * (5 - len(c.tag))}{c.name:<12} {c.detail}"
                for c in self.items]

    def failures(self) -> list[Check]:
        return [c for c in self.items if not c.ok]

    def warnings(self) -> list[Check]:
        return [c for c in self.items if c.ok and c.warn]

    def as_dict(self) -> list[dict[str, Any]]:
        return [{"name": c.name, "ok": c.ok, "warn": c.warn, "detail": c.detail}
                for c in self.items]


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
    position and yaw (``ground.core.frames``).  A UAV that reports no horizontal
    position (no GPS; the check runs on the ground, before take-off) is taken to be
    at the origin: the frame is then east/north of the take-off point, by the compass.
    None when no pose could be made."""
    from statistics import median

    from ground.core.frames import level_to_world_xy
    from ground.core.pose import PoseEstimator

    est = PoseEstimator(camera, spacing_m)
    xs, ys = [], []
    for frame, det in seen:
        att = uav.attitude_at(frame.t)
        if uav.latest_position is not None:
            pos = uav.position_at(frame.t)
            x0, y0, z = pos.x, pos.y, pos.z
        else:
            x0 = y0 = 0.0
            z = uav.height_at(frame.t) if uav.latest_height is not None else 0.0
        pose = est.estimate(det, att.roll, att.pitch, z if z > 0.05 else None)
        if pose is None:
            continue
        ex, ey = level_to_world_xy(pose.rc[0], pose.rc[1], att.yaw)
        xs.append(x0 + ex)
        ys.append(y0 + ey)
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
    check_gcs_failsafe(cl, uav)
    check_heading(cl, uav)


# The vehicle's own failsafe for a lost ground station, the parameters read per autopilot:
# ArduCopter (ArduCopter/Parameters.cpp, the source of ardupilot.org's Copter parameter
# list): FS_GCS_ENABLE "Ground Station Failsafe Enable", 0 Disabled/NoAction (the
# default), 1 RTL, 2 RTL or continue the mission (removed in 4.0), 3 SmartRTL or RTL,
# 4 SmartRTL or Land, 5 Land, 6 Auto DO_LAND_START / DO_RETURN_PATH_START or RTL, 7 Brake
# or Land; FS_GCS_TIMEOUT (s, default 5); it watches only the HEARTBEATs of system
# MAV_GCS_SYSID (SYSID_MYGCS before 4.7; default 255) and stays inert until it has seen
# one (Copter::failsafe_gcs_check, ArduCopter/events.cpp).  PX4
# (src/modules/commander/commander_params.c): NAV_DLL_ACT "Set GCS connection loss
# failsafe mode", 0 Disabled (the default), 1 Hold, 2 Return, 3 Land, 5 Terminate,
# 6 Disarm; COM_DL_LOSS_T (s, default 10); COM_DLL_EXCEPT, bit 2: "ignored" in Offboard.
FS_GCS_ENABLE_VALUES = {0: "disabled", 1: "RTL", 2: "RTL or continue the mission",
                        3: "SmartRTL or RTL", 4: "SmartRTL or Land", 5: "Land",
                        6: "DO_LAND_START or RTL", 7: "Brake or Land"}
NAV_DLL_ACT_VALUES = {0: "disabled", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate",
                      6: "Disarm"}
PX4_DLL_EXCEPT_OFFBOARD = 4


def gcs_failsafe_item(autopilot: str, params: dict[str, float | None], gcs_sysid: int,
                      has_position: bool) -> tuple[bool, str]:
    """(warn, detail) of the "UAV failsafe" item from the vehicle's parameters (None:
    unanswered).  A warning, never a failure: the session has its own heartbeat
    failsafe (the UGV stops when the vehicle goes silent) -- but when the ground
    station itself dies (a crash, its power, its radio) nothing of the session is left
    to act, and only the autopilot's own failsafe can bring the UAV down: ArduCopter in
    GUIDED_NOGPS then levels out after GUID_TIMEOUT and hovers (drifting, without a
    position) until its battery failsafe; PX4 leaves OFFBOARD after COM_OF_LOSS_T, but
    once the session has left it holding (AUTO.LOITER) it loiters on."""
    why = ("if this ground station dies, only the autopilot's own failsafe can act on "
           "the UAV (the session's failsafe dies with it)")
    if autopilot == "px4":
        act, t = params.get("NAV_DLL_ACT"), params.get("COM_DL_LOSS_T")
        fix = "set NAV_DLL_ACT 3 (Land)" + (" or 2 (Return)" if has_position else "")
        if act is None:
            return True, (f"NAV_DLL_ACT unread: check PX4's GCS-loss failsafe by hand "
                          f"({fix}); " + why)
        if int(act) == 0:
            return True, (f"NAV_DLL_ACT 0: PX4's GCS connection loss failsafe is disabled; "
                          f"{fix}: " + why)
        exc = params.get("COM_DLL_EXCEPT")
        if exc is not None and int(exc) & PX4_DLL_EXCEPT_OFFBOARD:
            return True, (f"COM_DLL_EXCEPT {int(exc)} ignores the GCS loss in Offboard, the "
                          "mode agc flies: clear its bit 2: " + why)
        after = f" after COM_DL_LOSS_T {t:g} s" if t is not None else ""
        return False, (f"NAV_DLL_ACT {int(act)} "
                       f"({NAV_DLL_ACT_VALUES.get(int(act), 'unknown')}){after} without us")
    en, t = params.get("FS_GCS_ENABLE"), params.get("FS_GCS_TIMEOUT")
    fix = "set FS_GCS_ENABLE 5 (Land)" + (" or 1 (RTL)" if has_position else
                                          ", not 1 (RTL), which needs a position this "
                                          "flight lacks")
    if en is None:
        return True, (f"FS_GCS_ENABLE unread: check ArduCopter's GCS failsafe by hand "
                      f"({fix}); " + why)
    if int(en) == 0:
        return True, f"FS_GCS_ENABLE 0: ArduCopter's GCS failsafe is disabled; {fix}: " + why
    sysid = params.get("MAV_GCS_SYSID")
    if sysid is None:
        sysid = params.get("SYSID_MYGCS")
    if sysid is not None and int(sysid) != int(gcs_sysid):
        return True, (f"FS_GCS_ENABLE {int(en)}, but it watches GCS system {int(sysid)} "
                      f"(MAV_GCS_SYSID) and this link is system {gcs_sysid}: it never arms; "
                      f"set MAV_GCS_SYSID {gcs_sysid}: " + why)
    after = f" after FS_GCS_TIMEOUT {t:g} s" if t is not None else ""
    rtl = "" if has_position or int(en) not in (1, 3, 6) else \
        " (RTL needs a position: without one ArduCopter lands, as measured on SITL)"
    return False, (f"FS_GCS_ENABLE {int(en)} ({FS_GCS_ENABLE_VALUES.get(int(en), 'unknown')})"
                   f"{after} without our HEARTBEAT{rtl}")


def heading_item(params: dict[str, float | None]) -> tuple[bool, str]:
    """(warn, detail) of the "UAV heading" item of an ArduCopter flown without GPS.

    ArduCopter's yaw is the compass's heading corrected by COMPASS_DEC (rad), which
    COMPASS_AUTODEC fills from the world magnetic model once the GPS gives a position
    (AP_Compass ``try_set_initial_location``); without GPS it stays as set by hand, 0
    unless someone set it.  The session takes its ground frame's axes -- the route's
    east and north -- from that yaw, so an uncorrected declination turns the whole route
    about the UGV's start.  Measured on ArduCopter SITL without GPS (CMAC, where
    AUTODEC with GPS sets 0.2234 rad = 12.8 deg): the yaw was 12.0 deg off the truth
    and the paper's waypoints were reached 0.87-1.33 m from where they were planned."""
    dec = params.get("COMPASS_DEC")
    if dec is None:
        return True, ("COMPASS_DEC unread: without GPS the vehicle's yaw is magnetic unless "
                      "COMPASS_DEC is set to the local declination; check it by hand")
    if dec == 0.0:
        return True, ("COMPASS_DEC 0 and no GPS: ArduCopter cannot look the magnetic "
                      "declination up, so its yaw -- and the route's east/north -- is magnetic: "
                      "set COMPASS_DEC to the local declination (rad, east positive) or the "
                      "route turns by it about the UGV's start")
    return False, f"COMPASS_DEC {math.degrees(dec):.1f} deg (no GPS: set by hand, kept)"


def check_heading(cl: Checklist, uav: Any) -> None:
    """The "UAV heading" item: an ArduCopter flown without a position, whose yaw then
    carries no declination unless COMPASS_DEC was set (``heading_item``)."""
    from ground.links.mavlink import mavlink

    if uav.autopilot != "ardupilot" or not hasattr(uav, "read_param") or \
            not (uav.output == "attitude" and uav.gps_denied) or \
            (uav.gps_fix is not None and uav.gps_fix >= mavlink.GPS_FIX_TYPE_3D_FIX):
        return   # (with a GPS fix COMPASS_AUTODEC has set it)
    warn, detail = heading_item({"COMPASS_DEC": uav.read_param("COMPASS_DEC", retries=2)})
    cl.add("UAV heading", True, detail, warn=warn)


GCS_FAILSAFE_PARAMS = {"ardupilot": ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "MAV_GCS_SYSID"),
                       "px4": ("NAV_DLL_ACT", "COM_DL_LOSS_T", "COM_DLL_EXCEPT")}


def check_gcs_failsafe(cl: Checklist, uav: Any) -> None:
    """The "UAV failsafe" item: the vehicle's ground-link failsafe read with
    PARAM_REQUEST_READ (``gcs_failsafe_item``); passes, with a warning when it is off
    or cannot arm."""
    names = GCS_FAILSAFE_PARAMS.get(uav.autopilot or "")
    if names is None or not hasattr(uav, "read_param"):
        return
    params = {n: uav.read_param(n, retries=2) for n in names}
    if uav.autopilot == "ardupilot" and params["MAV_GCS_SYSID"] is None:
        params["SYSID_MYGCS"] = uav.read_param("SYSID_MYGCS", retries=1)   # before 4.7
    warn, detail = gcs_failsafe_item(uav.autopilot, params, uav.system_id,
                                     has_position=not (uav.output == "attitude" and uav.gps_denied))
    cl.add("UAV failsafe", True, detail, warn=warn)
