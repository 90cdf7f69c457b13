"""A real session's settings file (``agc run --config session.toml``).

The keys are a scenario's session part (``ground.sim.scenario``), read by the same
parser (``load_tables``: types, ranges and unknown keys are errors naming the file,
the key and its line), so a scenario's tables can be copied into a session file::

    [gains]             # L (m), K (1/s), K1 (1/s^2), K2 (1/s), max_tilt_deg, [gains.des.*]
    L = 0.15
    K = 0.1
    [route]             # the reach rule: reach_distance (m, > L), reach_alpha (rad), reach_hold_s
    reach_distance = 0.25
    [uav]               # hover_altitude (m), output ("attitude" | "velocity"), gps_denied
    hover_altitude = 3.0
    [ugv]               # marker_spacing (m, R_c to R_h), max_wheel_speed (m/s), baud
    marker_spacing = 0.2
    [video]             # latency_s: camera-to-ground-station delay; fixed_height: see below
    latency_s = 0.1
    [firmware]          # what CONFIG carries besides K, L, vmax: accel_mm_s2, timeout_ms, telem_hz
    timeout_ms = 100
    [limits]            # duration_s, settle_s, takeoff_s, acquire_s, lost_abort_s, link_silence_s
    [failsafe]          # lost_action, heartbeat_silence_s, uav_stale_s, battery_warn_pct,
    end_action = "hold" # battery_action_pct, battery_action, end_action (SessionFailsafe)
    [ground_frame]      # enabled, register_hz (0: every frame), register_travel_m,
    register_hz = 3.0   # register_turn_deg, worker (SessionGroundFrame)

``video.fixed_height`` (m) is for a run without a UAV (``--uav none``: a hand-held or
mast-mounted camera looking down): the camera's height above the markers' plane;
0 (the default) takes it from the markers' known spacing in every frame
(``ground.core.pose``).  Every other firmware setting (geometry, pins, PWM) lives on
the board: set it with ``agc flash --config``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground.core.camera import CameraModel
from ground.core.des import DESParams
from ground.core.groundframe import GroundFrameParams
from ground.core.servo import ServoGains
from ground.sim.scenario import DesConfig, GainsConfig, _f, load_tables

# The firmware settings a session sends in CONFIG (besides K, L and vmax, set under
# [gains] and [ugv]); the board keeps the rest.
CONFIG_KEYS = ("accel_mm_s2", "timeout_ms", "telem_hz")
_SET_ELSEWHERE = {"k_e4": "gains.K", "l_mm": "gains.L", "vmax_mm_s": "ugv.max_wheel_speed"}


@dataclass
class SessionRoute:
    """When a waypoint counts as reached (``ground.mission.session``): d at most
    ``reach_distance`` (m, > L) with |alpha| at most ``reach_alpha`` (rad) for
    ``reach_hold_s`` (s).  The waypoints themselves come from ``--waypoints FILE``."""

    reach_distance: float = _f(0.25, lo=0.0, lo_open=True)
    reach_alpha: float = _f(0.25, lo=0.0, lo_open=True, hi=math.pi)
    reach_hold_s: float = _f(0.5, lo=0.0)


@dataclass
class SessionUav:
    """The UAV: ``hover_altitude`` (m above the ground) held during the session;
    ``output``: what the MAVLink link sends, "attitude" (SET_ATTITUDE_TARGET, the
    paper's roll/pitch servo) or "velocity" (SET_POSITION_TARGET_LOCAL_NED);
    ``gps_denied``: ArduCopter flies GUIDED_NOGPS, servoed by the video alone (the
    paper), instead of GUIDED with a position (``ground.links.mavlink``)."""

    hover_altitude: float = _f(3.0, lo=0.1)
    output: str = "attitude"
    gps_denied: bool = True


@dataclass
class SessionUgv:
    """The UGV: ``marker_spacing`` (m, R_c to R_h), ``max_wheel_speed`` (m/s, the
    firmware's vmax) and the radio's ``baud`` rate (the paper's ZigBee modules: 9600)."""

    marker_spacing: float = _f(0.2, lo=0.0, lo_open=True)
    max_wheel_speed: float = _f(0.5, lo=0.0, lo_open=True)
    baud: int = _f(9600, lo=50)


@dataclass
class SessionVideo:
    """The video: ``latency_s`` (s) from the camera's shutter to the ground station
    (each frame's capture time is its arrival minus this); ``fixed_height`` (m) of a
    camera without a UAV above the markers (0 = from the marker spacing);
    ``check_s``: how long the pre-flight check watches the video (s)."""

    latency_s: float = _f(0.0, lo=0.0, hi=5.0)
    fixed_height: float = _f(0.0, lo=0.0)
    check_s: float = _f(1.0, lo=0.1, hi=30.0)


@dataclass
class SessionLimits:
    """Time limits (s): ``duration_s`` ends the run; ``settle_s`` after each new
    waypoint is left out of "after settling" figures; ``takeoff_s`` allowed for the
    climb; ``acquire_s`` to see the UGV after it; ``lost_abort_s`` out of view before
    the run is aborted; ``link_silence_s`` without a frame from the UGV board."""

    duration_s: float = _f(600.0, lo=0.0, lo_open=True)
    settle_s: float = _f(3.0, lo=0.0)
    takeoff_s: float = _f(20.0, lo=0.0, lo_open=True)
    acquire_s: float = _f(10.0, lo=0.0, lo_open=True)
    lost_abort_s: float = _f(10.0, lo=0.0, lo_open=True)
    link_silence_s: float = _f(2.0, lo=0.0, lo_open=True)


@dataclass
class SessionFailsafe:
    """What the session does when something goes wrong (``ground.mission.session``):
    ``lost_action`` after the UGV has been out of view for ``limits.lost_abort_s``
    ("abort" the session, or the autopilot's "hold", "land" or "rtl");
    ``heartbeat_silence_s`` (s) of no HEARTBEAT pauses the session; ``uav_stale_s`` (s)
    without a fresh attitude stops the UGV; at ``battery_warn_pct`` (%) a warning, at
    ``battery_action_pct`` (%) the ``battery_action`` ("hold", "land", "rtl") ends it;
    ``end_action`` at the route's end: "hold", "land", "rtl" or "none"."""

    lost_action: str = "abort"
    heartbeat_silence_s: float = _f(2.0, lo=0.0, lo_open=True)
    uav_stale_s: float = _f(0.5, lo=0.0, lo_open=True)
    battery_warn_pct: float = _f(30.0, lo=0.0, hi=100.0)
    battery_action_pct: float = _f(20.0, lo=0.0, hi=100.0)
    battery_action: str = "land"
    end_action: str = "hold"


@dataclass
class SessionGroundFrame:
    """The visual ground frame that keeps waypoints on the ground
    (``ground.core.groundframe``): ``enabled`` (false: waypoints placed from the UAV's
    reported position only); ``register_hz``: frames registered per second (0: every
    frame), the frames between carried by the UAV's reported velocity and yaw;
    ``register_travel_m`` (m) / ``register_turn_deg`` (deg): register sooner once the
    reported motion since the last registration is this large; ``worker``: register
    on a worker thread, off the control loop (false: at the end of the frame's tick).
    Lower rates cost less CPU; between registrations the pose is only as good as the
    reported velocity (a metre-level GPS error does not matter, a velocity bias
    does, over 1 / register_hz seconds)."""

    enabled: bool = True
    register_hz: float = _f(GroundFrameParams.register_hz, lo=0.0, hi=1000.0)
    register_travel_m: float = _f(GroundFrameParams.register_travel_m, lo=0.0, lo_open=True)
    register_turn_deg: float = _f(GroundFrameParams.register_turn_deg, lo=0.0, lo_open=True, hi=180.0)
    worker: bool = True


_ACTION_CHOICES = {"lost_action": ("abort", "hold", "land", "rtl"),
                   "battery_action": ("hold", "land", "rtl"),
                   "end_action": ("hold", "land", "rtl", "none")}


@dataclass
class SessionSettings:
    """Everything ``agc run --config`` can set; the defaults are the paper's."""

    gains: GainsConfig = field(default_factory=GainsConfig)
    route: SessionRoute = field(default_factory=SessionRoute)
    uav: SessionUav = field(default_factory=SessionUav)
    ugv: SessionUgv = field(default_factory=SessionUgv)
    video: SessionVideo = field(default_factory=SessionVideo)
    firmware: dict[str, Any] = field(default_factory=dict)
    limits: SessionLimits = field(default_factory=SessionLimits)
    failsafe: SessionFailsafe = field(default_factory=SessionFailsafe)
    ground_frame: SessionGroundFrame = field(default_factory=SessionGroundFrame)
    source: str = ""


def load_session_settings(path: str | Path | None) -> SessionSettings:
    """The settings of ``path`` (None: the defaults); ``ConfigError`` naming key and line."""
    if path is None:
        return SessionSettings()
    st, error = load_tables(path, SessionSettings, "session settings",
                            "give an existing .toml file (see ground/mission/settings.py "
                            "for its keys)")
    st.source = str(path)
    from ground.infra.firmware_files import load_firmware_module

    cfg = load_firmware_module("config")
    for key, value in st.firmware.items():
        if key in _SET_ELSEWHERE:
            raise error(("firmware", key), f"is set by {_SET_ELSEWHERE[key]} in this file")
        if key not in CONFIG_KEYS:
            why = cfg.check_value(key, value)
            raise error(("firmware", key), why if why and "unknown key" in why else
                        "is kept by the board, not sent by a session: set it with "
                        f"`agc flash --config` (a session sets {', '.join(CONFIG_KEYS)})")
        why = cfg.check_value(key, value)
        if why:
            raise error(("firmware", key), f"is not a valid firmware setting: {why}")
    if st.uav.output not in ("attitude", "velocity"):
        raise error(("uav", "output"), f"must be \"attitude\" or \"velocity\", got {st.uav.output!r}")
    for key, choices in _ACTION_CHOICES.items():
        value = getattr(st.failsafe, key)
        if value not in choices:
            raise error(("failsafe", key), f"must be one of {', '.join(choices)}, got {value!r}")
    if st.failsafe.battery_action_pct > st.failsafe.battery_warn_pct:
        raise error(("failsafe", "battery_action_pct"),
                    f"must not exceed failsafe.battery_warn_pct = {st.failsafe.battery_warn_pct}")
    if st.route.reach_distance <= st.gains.L:
        raise error(("route", "reach_distance"),
                    f"must exceed gains.L = {st.gains.L} m (the law drives d to L, never below)")
    return st


def servo_gains(g: GainsConfig) -> ServoGains:
    """The UAV servo's gains of a ``[gains]`` table (max_tilt_deg in degrees)."""
    return ServoGains(k1=g.K1, k2=g.K2, max_tilt=math.radians(g.max_tilt_deg))


def des_params(d: DesConfig) -> DESParams:
    """The DES parameters of a ``[gains.des]`` table."""
    return DESParams(d=(d.d.gamma, d.d.lam), alpha=(d.alpha.gamma, d.alpha.lam),
                     x_rc=(d.x_rc.gamma, d.x_rc.lam), y_rc=(d.y_rc.gamma, d.y_rc.lam),
                     lost_after=d.lost_after_s)


def session_config(st: SessionSettings, camera: CameraModel,
                   waypoints: list[tuple[float, float]], **over: Any):
    """The ``ground.mission.session.SessionConfig`` of these settings for a real run."""
    from ground.infra.firmware_files import load_firmware_module
    from ground.mission.session import SessionConfig

    fw = dict(load_firmware_module("config").DEFAULTS)
    fw.update(st.firmware)
    g, lim, fs, gfs = st.gains, st.limits, st.failsafe, st.ground_frame
    kw: dict[str, Any] = dict(
        waypoints=[tuple(w) for w in waypoints], camera=camera,
        marker_spacing=st.ugv.marker_spacing, L=g.L, K=g.K, vmax=st.ugv.max_wheel_speed,
        accel=fw["accel_mm_s2"] * 1e-3, link_timeout=fw["timeout_ms"] * 1e-3,
        telem_hz=fw["telem_hz"], gains=servo_gains(g), des=des_params(g.des),
        hover_altitude=st.uav.hover_altitude, reach_distance=st.route.reach_distance,
        reach_alpha=st.route.reach_alpha, reach_hold_s=st.route.reach_hold_s,
        takeoff_timeout_s=lim.takeoff_s, acquire_timeout_s=lim.acquire_s,
        lost_abort_s=lim.lost_abort_s, link_silence_s=lim.link_silence_s,
        duration_s=lim.duration_s, settle_s=lim.settle_s, uav_output=st.uav.output,
        lost_action=fs.lost_action, heartbeat_silence_s=fs.heartbeat_silence_s,
        uav_stale_s=fs.uav_stale_s, battery_warn_pct=fs.battery_warn_pct,
        battery_action_pct=fs.battery_action_pct, battery_action=fs.battery_action,
        end_action=None if fs.end_action == "none" else fs.end_action,
        ground_frame=gfs.enabled, ground_frame_worker=gfs.worker,
        ground_frame_params=GroundFrameParams(register_hz=gfs.register_hz,
                                              register_travel_m=gfs.register_travel_m,
                                              register_turn_deg=gfs.register_turn_deg))
    kw.update(over)
    return SessionConfig(**kw)
