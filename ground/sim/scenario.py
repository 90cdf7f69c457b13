"""Scenarios: TOML files describing a simulated run, loaded into a plain dataclass tree.

``load_scenario(name_or_path)`` accepts a built-in name (a file ``<name>.toml`` in
``ground/sim/scenarios/``, e.g. ``paper`` or ``short``) or a path to a TOML file.
A scenario file may start with ``extends = "paper"`` (a built-in name or a path
relative to the file) and then give only what differs; tables merge key by key,
arrays and scalars replace.

Units: metres, seconds, radians unless a key's name says otherwise (``*_deg`` in
degrees, ``*_px`` in pixels, ``*_mm_s`` in mm/s).  Positions are ENU world
coordinates (``ground.core.frames``); yaw is CCW from +x (east).

Every defect of a file (TOML syntax, unknown key, wrong type, value out of range) is
reported as one ``ConfigError`` naming the file, the key and its line.
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ground.core.camera import CameraModel
from ground.core.pose import MARKER_SPACING_M
from ground.errors import ConfigError
from ground.sim.quad import G
from ground.infra.tomlfile import read_toml

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

# Marker paint of the contract (BGR), used by the renderer.  Obstacle colours are
# checked against these hues so a scenario cannot paint a fake marker.
PAINT_RC_BGR = (40, 40, 220)
PAINT_RH_BGR = (220, 80, 30)

# The renderer builds the ground texture in memory at texture_px_per_m over the whole
# extent: 100 m x 100 m at 100 px/m takes ~20 s and a few GB; beyond that a typo in the
# extent would exhaust the memory instead of giving an error.
MAX_TEXTURE_PX = 100_000_000


def _f(default: float, *, lo: float | None = None, hi: float | None = None,
       lo_open: bool = False, doc: str = "") -> Any:
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "doc": doc})


@dataclass
class Obstacle:
    """An obstacle on the ground: ``kind`` "box" (``size`` = x, y extent before yaw)
    or "cylinder" (``radius``); ``height`` in m; ``color`` BGR 0..255."""

    kind: str = "box"
    center: tuple[float, float] = (0.0, 0.0)
    size: tuple[float, float] = (1.0, 1.0)
    radius: float = _f(0.5, lo=0.0, lo_open=True)
    yaw_deg: float = 0.0
    height: float = _f(0.5, lo=0.0)
    color: tuple[int, int, int] = (120, 120, 120)

    @property
    def yaw(self) -> float:
        return math.radians(self.yaw_deg)


@dataclass
class WorldConfig:
    """The ground: ``extent`` = (x_min, y_min, x_max, y_max) in m (ENU); the texture is
    procedural from ``texture_seed`` at ``texture_px_per_m``; ``texture`` "field"
    (grass, gravel, asphalt, dirt: image registration works) or "featureless" (a flat
    colour: registration fails and the ground frame falls back to the UAV's position)."""

    extent: tuple[float, float, float, float] = (-10.0, -10.0, 10.0, 10.0)
    texture: str = "field"
    texture_seed: int = 1
    texture_px_per_m: float = _f(100.0, lo=10.0, hi=400.0)
    obstacles: list[Obstacle] = field(default_factory=list)


@dataclass
class UgvConfig:
    """The wheeled robot: initial pose, geometry and drive.

    ``track_width`` (m) is the distance between the wheel contact points,
    ``wheel_radius`` (m); ``wheel_lag_s`` the first-order time constant of each
    wheel's speed response; ``max_wheel_speed`` (m/s) the drive's limit (the
    firmware's ``vmax``).  ``marker_spacing`` is the distance R_c (red, at the axle
    centre) to R_h (blue, ahead on the centre line); ``marker_height`` the height
    of the marker plane above the ground (0 = markers modelled in the ground plane).
    """

    start: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    track_width: float = _f(0.2, lo=0.0, lo_open=True)
    wheel_radius: float = _f(0.035, lo=0.0, lo_open=True)
    wheel_lag_s: float = _f(0.05, lo=0.0)
    max_wheel_speed: float = _f(0.5, lo=0.0, lo_open=True)
    body_length: float = _f(0.36, lo=0.0, lo_open=True)
    body_width: float = _f(0.16, lo=0.0, lo_open=True)
    body_rear: float = _f(0.1, lo=0.0)
    marker_spacing: float = _f(MARKER_SPACING_M, lo=0.0, lo_open=True)
    marker_diameter: float = _f(0.06, lo=0.0, lo_open=True)
    marker_height: float = _f(0.0, lo=0.0)
    camera_height: float = _f(0.15, lo=0.0, lo_open=True)

    @property
    def yaw(self) -> float:
        return math.radians(self.yaw_deg)


@dataclass
class UavConfig:
    """The quadcopter: start position (on the ground unless ``start_z`` > 0), hover
    altitude, yaw, the model parameters of the paper's table and the inner loop.

    ``arm_length``: the paper's table gives L = 1 m, which looks like a unit slip for
    a 1.4 kg airframe whose inertia (Ix = 0.026 kg m^2) implies arms of about
    0.2-0.25 m.  The inner loop below commands angular accelerations and the mixer
    divides by the arm length, so attitude tracking is the same for either value as
    long as no rotor saturates; the table value is kept as the default and a file may
    override it.
    """

    start: tuple[float, float] = (0.0, 0.0)
    start_z: float = _f(0.0, lo=0.0)
    hover_altitude: float = _f(3.0, lo=0.1)
    yaw_deg: float = 0.0
    mass: float = _f(1.4, lo=0.0, lo_open=True)
    thrust_coeff: float = _f(1.3e-5, lo=0.0, lo_open=True)
    drag_coeff: float = _f(1e-9, lo=0.0, lo_open=True)
    rotor_inertia: float = _f(6e-7, lo=0.0)
    arm_length: float = _f(1.0, lo=0.0, lo_open=True)
    ix: float = _f(0.02582, lo=0.0, lo_open=True)
    iy: float = _f(0.02616, lo=0.0, lo_open=True)
    iz: float = _f(0.04543, lo=0.0, lo_open=True)
    linear_drag: float = _f(0.0, lo=0.0)
    omega_max: float = _f(800.0, lo=0.0, lo_open=True)
    omega_min: float = _f(0.0, lo=0.0)
    # Inner loop (stands in for the autopilot): natural frequency (rad/s) and
    # damping ratio of the attitude, yaw and altitude loops.
    attitude_wn: float = _f(15.0, lo=0.0, lo_open=True)
    attitude_zeta: float = _f(0.9, lo=0.0, lo_open=True)
    yaw_wn: float = _f(3.0, lo=0.0, lo_open=True)
    yaw_zeta: float = _f(1.0, lo=0.0, lo_open=True)
    altitude_wn: float = _f(2.0, lo=0.0, lo_open=True)
    altitude_zeta: float = _f(1.0, lo=0.0, lo_open=True)
    max_vertical_accel: float = _f(4.0, lo=0.0, lo_open=True)
    max_tilt_deg: float = _f(35.0, lo=0.0, lo_open=True, hi=80.0)
    substep_s: float = _f(0.005, lo=0.0, lo_open=True, hi=0.01)

    @property
    def yaw(self) -> float:
        return math.radians(self.yaw_deg)


@dataclass
class CameraConfig:
    """The UAV camera: image size, frame rate, pinhole intrinsics (pixels; ``cx``/``cy``
    < 0 mean the image centre) and distortion (k1, k2, p1, p2, k3).

    ``ground_filter``: how the renderer samples the ground texture: "linear",
    "nearest", or "auto" (nearest while a texel covers at most 1.5 image pixels, where
    it looks the same and costs a third less; linear when magnified, e.g. during
    take-off).  Markers and obstacles are always drawn anti-aliased on top.
    ``ugv_*``: the UGV's forward camera (size in pixels, focal length in pixels).
    ``gimbal``: the camera hangs on a two-axis stabilising gimbal (the image stays
    level up to ``gimbal_lag_s`` times the body rates; the gimbal reports the camera's
    attitude with ``gimbal_noise_deg`` of noise, and the session de-rotates with that);
    false = fixed under the airframe, tilting with it (the paper's setting)."""

    width: int = _f(640, lo=16, hi=8192)
    height: int = _f(480, lo=16, hi=8192)
    fps: float = _f(30.0, lo=0.0, lo_open=True, hi=1000.0)
    fx: float = _f(320.0, lo=0.0, lo_open=True)
    fy: float = _f(320.0, lo=0.0, lo_open=True)
    cx: float = -1.0
    cy: float = -1.0
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    ground_filter: str = "auto"
    ugv_width: int = _f(320, lo=16, hi=4096)
    ugv_height: int = _f(240, lo=16, hi=4096)
    ugv_fx: float = _f(200.0, lo=0.0, lo_open=True)
    gimbal: bool = False
    gimbal_lag_s: float = _f(0.02, lo=0.0, hi=1.0)
    gimbal_noise_deg: float = _f(0.1, lo=0.0, hi=5.0)

    def model(self) -> CameraModel:
        """The ``ground.core.camera.CameraModel`` of this camera."""
        cx = (self.width - 1) / 2.0 if self.cx < 0 else self.cx
        cy = (self.height - 1) / 2.0 if self.cy < 0 else self.cy
        return CameraModel(self.fx, self.fy, cx, cy, self.width, self.height,
                           tuple(self.dist), calibrated=True)


@dataclass
class NoiseConfig:
    """Sensor imperfections: ``sensor_sigma`` (grey levels, Gaussian, per channel),
    ``blur_sigma_px`` (Gaussian blur, 0 = none), ``jpeg_quality`` (1..100, 0 = no JPEG
    round trip), ``wheel_slip`` (relative 1-sigma noise on each wheel's ground speed)."""

    sensor_sigma: float = _f(0.0, lo=0.0, hi=64.0)
    blur_sigma_px: float = _f(0.0, lo=0.0, hi=10.0)
    jpeg_quality: int = _f(0, lo=0, hi=100)
    wheel_slip: float = _f(0.0, lo=0.0, hi=0.5)


SENSING_MODELS = ("auto", "errors", "truth")


@dataclass
class SensingConfig:
    """What the UAV reports, ``ground.sim.sensing.UavSensing``.  ``model``: "truth"
    (the simulator's exact state, the reference), "errors" (the errors below), or
    "auto" (errors through the MAVLink path, truth in process).

    Attitude: white noise ``attitude_noise_deg`` (1 sigma) per reading, a constant
    tilt bias of ``attitude_bias_deg`` (direction drawn from the seed), a yaw bias of
    ``yaw_bias_deg``; readings at ``attitude_hz`` arrive ``attitude_latency_s`` late.
    Altitude: barometer noise ``baro_noise_m`` and a Gauss-Markov drift
    (``baro_drift_m``, ``baro_drift_tau_s``).  Horizontal position: a Gauss-Markov GPS
    error per axis (smooth, second order: ``gps_sigma_m``, ``gps_tau_s``) plus white
    ``gps_noise_m``;
    velocity noise ``velocity_noise_m_s``; readings at ``position_hz``.
    ``video_latency_s``: [min, max] of the frame delay the session is not told (one
    value drawn per seed; equal bounds fix it)."""

    model: str = "auto"
    attitude_noise_deg: float = _f(0.2, lo=0.0, hi=10.0)
    attitude_bias_deg: float = _f(0.5, lo=0.0, hi=10.0)
    yaw_bias_deg: float = _f(1.0, lo=0.0, hi=45.0)
    attitude_latency_s: float = _f(0.03, lo=0.0, hi=1.0)
    attitude_hz: float = _f(50.0, lo=1.0, hi=1000.0)
    baro_noise_m: float = _f(0.05, lo=0.0, hi=10.0)
    baro_drift_m: float = _f(0.2, lo=0.0, hi=10.0)
    baro_drift_tau_s: float = _f(120.0, lo=0.0, lo_open=True)
    gps_sigma_m: float = _f(1.0, lo=0.0, hi=50.0)
    gps_tau_s: float = _f(60.0, lo=0.0, lo_open=True)
    gps_noise_m: float = _f(0.02, lo=0.0, hi=10.0)
    velocity_noise_m_s: float = _f(0.05, lo=0.0, hi=5.0)
    position_hz: float = _f(10.0, lo=1.0, hi=1000.0)
    video_latency_s: tuple[float, float] = (0.1, 0.2)


@dataclass
class RouteConfig:
    """Waypoints (ENU, m) given to the UGV one by one; the next is sent when d drops
    below ``reach_distance`` (m; it must exceed the control offset L, since d -> L).

    ``waypoints_file``: a waypoint file in place of ``waypoints`` (CSV in metres, QGC WPL
    110 or a QGroundControl .plan; ``ground.mission.waypoints``), its path relative to
    the scenario file.  Its points are metres east/north of the UGV's start (a mission's
    home is taken as the UGV's start), so each becomes ``ugv.start + point``."""

    waypoints: list[tuple[float, float]] = field(default_factory=list)
    waypoints_file: str = ""
    reach_distance: float = _f(0.25, lo=0.0, lo_open=True)


@dataclass
class DesChannel:
    """Double exponential smoothing parameters of one channel (paper's gamma, lambda)."""

    gamma: float = _f(0.5, lo=0.0, lo_open=True, hi=1.0)
    lam: float = _f(0.3, lo=0.0, lo_open=True, hi=1.0)


@dataclass
class DesConfig:
    """DES channels for d, alpha and the red marker's position, and the time (s) after
    which a track with no detection is considered lost."""

    d: DesChannel = field(default_factory=DesChannel)
    alpha: DesChannel = field(default_factory=DesChannel)
    x_rc: DesChannel = field(default_factory=DesChannel)
    y_rc: DesChannel = field(default_factory=DesChannel)
    lost_after_s: float = _f(0.5, lo=0.0, lo_open=True)


@dataclass
class GainsConfig:
    """Control gains: UGV law ``L`` (m) and ``K`` (1/s); UAV servo ``K1`` (1/s^2),
    ``K2`` (1/s), ``max_tilt_deg``; DES parameters."""

    L: float = _f(0.15, lo=0.0, lo_open=True)
    K: float = _f(0.1, lo=0.0, lo_open=True)
    K1: float = _f(1.5, lo=0.0, lo_open=True)
    K2: float = _f(3.0, lo=0.0, lo_open=True)
    max_tilt_deg: float = _f(20.0, lo=0.0, lo_open=True, hi=60.0)
    des: DesConfig = field(default_factory=DesConfig)


@dataclass
class LimitsConfig:
    """Time limits: ``duration_s`` ends the run; ``takeoff_s`` is the time allowed for
    the climb to hover before the route starts; ``settle_s`` the time after each new
    waypoint ignored by "after settling" figures; ``step_s`` the dynamics step."""

    duration_s: float = _f(300.0, lo=0.0, lo_open=True)
    takeoff_s: float = _f(6.0, lo=0.0)
    settle_s: float = _f(3.0, lo=0.0)
    step_s: float = _f(0.01, lo=0.0, lo_open=True, hi=0.05)


@dataclass
class Scenario:
    """A whole simulated run.  ``firmware`` holds the ``[firmware]`` table: overrides of
    the firmware's config keys (``firmware/ugv/config.py``), checked with its ranges.
    Start the firmware with ``firmware_config()`` (those overrides plus K, L, vmax and
    the geometry of this scenario), so board and simulated robot always agree."""

    name: str = "unnamed"
    description: str = ""
    world: WorldConfig = field(default_factory=WorldConfig)
    ugv: UgvConfig = field(default_factory=UgvConfig)
    uav: UavConfig = field(default_factory=UavConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    route: RouteConfig = field(default_factory=RouteConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    firmware: dict[str, Any] = field(default_factory=dict)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    source: str = ""

    def camera_model(self) -> CameraModel:
        return self.camera.model()

    def derived_firmware_config(self) -> dict[str, int]:
        """Firmware settings implied by the scenario's gains and UGV geometry (wire units)."""
        return {"k_e4": int(round(self.gains.K * 1e4)),
                "l_mm": int(round(self.gains.L * 1000)),
                "vmax_mm_s": int(round(self.ugv.max_wheel_speed * 1000)),
                "track_mm": int(round(self.ugv.track_width * 1000)),
                "wheel_radius_mm": int(round(self.ugv.wheel_radius * 1000))}

    def firmware_config(self) -> dict[str, Any]:
        """The config overrides to start the firmware with (``FirmwareProcess(config=...)``):
        the scenario's K, L, wheel-speed limit and geometry in the firmware's keys, plus
        the ``[firmware]`` table (which cannot contradict them: checked at load)."""
        out: dict[str, Any] = self.derived_firmware_config()
        out.update(self.firmware)
        return out


# ----------------------------------------------------------------------------- loading

def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with agc."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _resolve(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    s = str(name_or_path)
    if s and not s.endswith(".toml") and "/" not in s and "\\" not in s:
        p = SCENARIO_DIR / f"{s}.toml"
        if p.is_file():
            return p
        raise ConfigError(f"unknown scenario {s!r}: built-in scenarios are "
                          f"{', '.join(builtin_scenarios())}, or give a path to a .toml file")
    p = Path(s).expanduser()
    if not p.is_absolute() and relative_to is not None and not p.exists():
        p = relative_to / p
    if not p.is_file():
        raise ConfigError(f"scenario file {s} not found: give a built-in name "
                          f"({', '.join(builtin_scenarios())}) or an existing .toml file")
    return p


class _Src:
    """One TOML file's text, to locate keys by line for error messages."""

    def __init__(self, path: Path, text: str, kind: str = "scenario"):
        self.path = path
        self.kind = kind
        self.lines = text.splitlines()

    def line_of(self, keypath: tuple) -> int | None:
        """1-based line where ``keypath`` (e.g. ('world', 'obstacles', 2, 'kind')) is set."""
        tables = [k for k in keypath[:-1] if isinstance(k, str)]
        key = keypath[-1]
        if isinstance(key, int):  # an array element: report the array's key
            return self.line_of(keypath[:-1])
        idx = [k for k in keypath if isinstance(k, int)]
        # Find the table header region [a.b] or [[a.b]] (nth occurrence for arrays),
        # then the key; fall back to dotted keys and inline tables anywhere.
        start, end = 0, len(self.lines)
        for depth in range(len(tables), 0, -1):
            name = ".".join(tables[:depth])
            hdr = re.compile(r"^\s*\[\[?\s*" + re.escape(name) + r"\s*\]\]?\s*(#.*)?$")
            hits = [i for i, ln in enumerate(self.lines) if hdr.match(ln)]
            if hits:
                n = idx[0] if (idx and depth == len(tables)) else 0
                n = min(n, len(hits) - 1)
                start = hits[n]
                end = next((i for i in range(start + 1, len(self.lines))
                            if re.match(r"^\s*\[", self.lines[i])), len(self.lines))
                rest = tables[depth:]
                break
        else:
            rest = tables
        pat = re.compile(r"(^|[\s{,.])" + re.escape(str(key)) + r"\s*=")
        for i in range(start, end):
            ln = self.lines[i].split("#", 1)[0]
            if pat.search(ln) and all(r in ln for r in rest):
                return i + 1
        for i in range(start, end):
            if pat.search(self.lines[i].split("#", 1)[0]):
                return i + 1
        # The key may itself be a table: [a.key] or [[a.key]] (or a dotted prefix of one).
        full = ".".join(tables + [str(key)])
        hdr = re.compile(r"^\s*\[\[?\s*" + re.escape(full) + r"\s*[\].]")
        for i, ln in enumerate(self.lines):
            if hdr.match(ln):
                return i + 1
        if start or end != len(self.lines):
            return start + 1
        return None

    def error(self, keypath: tuple, what: str) -> ConfigError:
        dotted = ".".join(f"[{k}]" if isinstance(k, int) else k for k in keypath).replace(".[", "[")
        line = self.line_of(keypath)
        where = f"{self.path}" + (f", line {line}" if line else "")
        return ConfigError(f"{self.kind} {where}: key '{dotted}' {what}")


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true or false"
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        return f"an array of {len(args)} {_type_name(args[0]).split(' ', 1)[1]}s"
    if origin is list:
        return "an array"
    return "a table"


def _convert(value: Any, tp: Any, keypath: tuple, src: _Src, meta: dict | None = None) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (tuples, dataclasses)."""
    bad = lambda: src.error(keypath, f"must be {_type_name(tp)}, got {value!r}")  # noqa: E731
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise bad()
        return _build(tp, value, keypath, src)
    origin = typing.get_origin(tp)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad()
        out: Any = float(value)
        if not math.isfinite(out):
            raise src.error(keypath, f"must be a finite number, got {value!r}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad()
        out = value
    elif tp is str:
        if not isinstance(value, str):
            raise bad()
        out = value
    elif tp is bool:
        if not isinstance(value, bool):
            raise bad()
        out = value
    elif origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list) or len(value) != len(args):
            raise bad()
        out = tuple(_convert(v, a, keypath + (i,), src) for i, (v, a) in enumerate(zip(value, args)))
    elif origin is list:
        (arg,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise bad()
        out = [_convert(v, arg, keypath + (i,), src) for i, v in enumerate(value)]
    elif origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise bad()
        out = dict(value)
    else:  # pragma: no cover - a schema annotation this loader does not know
        raise TypeError(f"unsupported scenario field type {tp!r}")
    if meta:
        lo, hi = meta.get("lo"), meta.get("hi")
        if lo is not None and (out < lo or (meta.get("lo_open") and out <= lo)):
            raise src.error(keypath, f"must be {'>' if meta.get('lo_open') else '>='} {lo}, got {value!r}")
        if hi is not None and out > hi:
            raise src.error(keypath, f"must be <= {hi}, got {value!r}")
    return out


def _build(cls: type, raw: dict, keypath: tuple, src: _Src) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "source"}
    for key in raw:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise src.error(keypath + (key,), f"is not a known setting (known here: {known})")
    kwargs = {}
    for name, f in fields.items():
        if name in raw:
            kwargs[name] = _convert(raw[name], hints[name], keypath + (name,), src, dict(f.metadata))
    return cls(**kwargs)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _read(path: Path, seen: tuple = ()) -> tuple[dict, _Src]:
    raw, text = read_toml(path, "scenario", "give a built-in name (" + ", ".join(builtin_scenarios()) + ") or an existing .toml file")
    src = _Src(path, text)
    _resolve_route_file(raw, path, src)
    parent = raw.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise src.error(("extends",), f"must be a string (a built-in scenario name or a path), got {parent!r}")
        try:
            ppath = _resolve(parent, path.parent)
        except ConfigError as exc:
            raise src.error(("extends",), f"= {parent!r}: {exc}") from None
        if ppath.resolve() in seen:
            raise src.error(("extends",), f"makes a cycle ({parent!r} extends this file again)")
        # Check this file's own keys first, so an error points into this file.
        _build(Scenario, raw, (), src)
        base, _ = _read(ppath, seen + (path.resolve(),))
        # A route given here, inline or as a file, replaces the inherited one of either kind.
        mine, theirs = raw.get("route"), base.get("route")
        if isinstance(mine, dict) and isinstance(theirs, dict):
            if "waypoints" in mine:
                theirs.pop("waypoints_file", None)
            if "waypoints_file" in mine:
                theirs.pop("waypoints", None)
        raw = _merge(base, raw)
    return raw, src


def _resolve_route_file(raw: dict, path: Path, src: _Src) -> None:
    """Make this file's ``route.waypoints_file`` absolute (relative to ``path``) and
    refuse it next to an inline ``route.waypoints``."""
    route = raw.get("route")
    if not isinstance(route, dict) or "waypoints_file" not in route:
        return
    if "waypoints" in route:
        raise src.error(("route", "waypoints_file"), "and route.waypoints are both given: keep one")
    f = route["waypoints_file"]
    if not isinstance(f, str) or not f:
        raise src.error(("route", "waypoints_file"), f"must be a path to a waypoint file, got {f!r}")
    p = Path(f).expanduser()
    route["waypoints_file"] = str(p if p.is_absolute() else path.parent / p)


def _load_route_file(sc: Scenario) -> None:
    """Fill ``sc.route.waypoints`` from ``sc.route.waypoints_file`` (world = ugv.start +
    file point); each skipped mission item becomes a ``RouteFileWarning``."""
    import warnings

    from ground.errors import WaypointFileError
    from ground.mission.waypoints import load_route
    route = load_route(sc.route.waypoints_file, max_radius_m=math.inf)
    x0, y0, x1, y1 = sc.world.extent
    sx, sy = sc.ugv.start
    pts = []
    for i, w in enumerate(route.waypoints, 1):
        p = (sx + w.east, sy + w.north)
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            raise WaypointFileError(
                f"{w.where}: waypoint {i} lands at ({p[0]:.2f}, {p[1]:.2f}) m in the world of scenario "
                f"{sc.name}, outside world.extent {list(sc.world.extent)}; its points are metres "
                f"from ugv.start {list(sc.ugv.start)}")
        pts.append(p)
    sc.route.waypoints = pts
    for text in route.warnings:
        warnings.warn(text, RouteFileWarning, stacklevel=3)


class RouteFileWarning(UserWarning):
    """A scenario's waypoint file had items that are not waypoints (they were skipped)."""


def _check(sc: Scenario, src: _Src) -> None:
    """Cross-field checks that a per-key type check cannot make."""
    x0, y0, x1, y1 = sc.world.extent
    if not (x1 > x0 and y1 > y0):
        raise src.error(("world", "extent"), "must be [x_min, y_min, x_max, y_max] with max > min")
    tex_w, tex_h = round((x1 - x0) * sc.world.texture_px_per_m), round((y1 - y0) * sc.world.texture_px_per_m)
    if tex_w * tex_h > MAX_TEXTURE_PX:
        raise src.error(("world", "extent"),
                        f"{list(sc.world.extent)} at world.texture_px_per_m = {sc.world.texture_px_per_m} "
                        f"needs a {tex_w} x {tex_h} px ground texture (at most {MAX_TEXTURE_PX // 10**6} "
                        "million px): shrink the extent or lower texture_px_per_m")

    def inside(p: tuple[float, float]) -> bool:
        return x0 <= p[0] <= x1 and y0 <= p[1] <= y1

    for i, ob in enumerate(sc.world.obstacles):
        if ob.kind not in ("box", "cylinder"):
            raise src.error(("world", "obstacles", i, "kind"), f"must be \"box\" or \"cylinder\", got {ob.kind!r}")
        if min(ob.size) <= 0.0:
            raise src.error(("world", "obstacles", i, "size"), "must be two positive lengths (m)")
        if any(not 0 <= c <= 255 for c in ob.color):
            raise src.error(("world", "obstacles", i, "color"), "must be three integers 0..255 (B, G, R)")
        if _looks_like_marker(ob.color):
            raise src.error(("world", "obstacles", i, "color"),
                            f"{list(ob.color)} is too close to the marker paint (saturated red or blue); "
                            "use a muted colour")
    if not inside(sc.ugv.start):
        raise src.error(("ugv", "start"), f"{list(sc.ugv.start)} is outside world.extent {list(sc.world.extent)}")
    if not inside(sc.uav.start):
        raise src.error(("uav", "start"), f"{list(sc.uav.start)} is outside world.extent {list(sc.world.extent)}")
    for i, wp in enumerate(sc.route.waypoints):
        if not inside(wp):
            raise src.error(("route", "waypoints", i), f"{list(wp)} is outside world.extent {list(sc.world.extent)}")
    if sc.route.reach_distance <= sc.gains.L:
        raise src.error(("route", "reach_distance"),
                        f"must exceed gains.L = {sc.gains.L} m (the law drives d to L, never below)")
    if sc.ugv.marker_spacing >= sc.ugv.body_length:
        raise src.error(("ugv", "marker_spacing"), "must be shorter than ugv.body_length")
    if sc.world.texture not in ("field", "featureless"):
        raise src.error(("world", "texture"),
                        f"must be \"field\" or \"featureless\", got {sc.world.texture!r}")
    if sc.camera.ground_filter not in ("auto", "linear", "nearest"):
        raise src.error(("camera", "ground_filter"),
                        f"must be \"auto\", \"linear\" or \"nearest\", got {sc.camera.ground_filter!r}")
    for key, size in (("cx", sc.camera.width), ("cy", sc.camera.height)):
        if getattr(sc.camera, key) >= size:
            raise src.error(("camera", key), "principal point must lie inside the image (or -1 for the centre)")
    _check_firmware(sc, src)
    if sc.sensing.model not in SENSING_MODELS:
        raise src.error(("sensing", "model"), f"must be one of {', '.join(map(repr, SENSING_MODELS))}, "
                        f"got {sc.sensing.model!r}")
    lo, hi = sc.sensing.video_latency_s
    if not 0.0 <= lo <= hi <= 2.0:
        raise src.error(("sensing", "video_latency_s"),
                        f"must be [min, max] seconds with 0 <= min <= max <= 2, got {[lo, hi]}")
    if sc.uav.omega_min >= sc.uav.omega_max:
        raise src.error(("uav", "omega_min"), f"must be below uav.omega_max = {sc.uav.omega_max} rad/s")
    if sc.uav.omega_max ** 2 * 4 * sc.uav.thrust_coeff <= sc.uav.mass * G:
        raise src.error(("uav", "omega_max"), "gives less total thrust than the weight: the UAV cannot hover")
    if not sc.route.waypoints:
        raise src.error(("route", "waypoints"), "is empty: give at least one waypoint [x, y] "
                        "(ENU, m), or route.waypoints_file")


_DERIVED_FROM = {"k_e4": "gains.K", "l_mm": "gains.L", "vmax_mm_s": "ugv.max_wheel_speed",
                 "track_mm": "ugv.track_width", "wheel_radius_mm": "ugv.wheel_radius"}


def _check_firmware(sc: Scenario, src: _Src) -> None:
    """``[firmware]`` keys must be the firmware's own (same ranges, ``config.py``) and
    must not contradict the gains and geometry the simulator uses for the UGV."""
    from ground.infra.firmware_files import load_firmware_module
    cfg = load_firmware_module("config")
    derived = sc.derived_firmware_config()
    for key, value in sc.firmware.items():
        why = cfg.check_value(key, value)
        if why:
            raise src.error(("firmware", key), f"is not a valid firmware setting: {why}")
        if key in derived and derived[key] != value:
            raise src.error(("firmware", key),
                            f"= {value} contradicts {_DERIVED_FROM[key]} (= {derived[key]} in "
                            f"firmware units); set it only there")
    for key, value in derived.items():
        why = cfg.check_value(key, value)
        if why:
            path = tuple(_DERIVED_FROM[key].split("."))
            raise src.error(path, f"is outside what the firmware accepts: {why}")


def _looks_like_marker(bgr: tuple[int, int, int]) -> bool:
    """True for colours a marker detector could take for paint: saturated red or blue."""
    import colorsys
    b, g, r = (c / 255.0 for c in bgr)
    h, s, v = colorsys.rgb_to_hsv(r, g, b)
    hue_deg = h * 360.0
    red = hue_deg < 25.0 or hue_deg > 320.0
    blue = 190.0 < hue_deg < 260.0
    return s > 0.45 and v > 0.25 and (red or blue)


def load_tables(path: str | Path, cls: type, kind: str,
                missing_hint: str) -> tuple[Any, Callable[[tuple, str], ConfigError]]:
    """A TOML file read into the dataclass ``cls`` with the scenario's checks (types,
    ranges, unknown keys), errors naming ``kind``, the file, the key and its line.
    Returns the object and ``error(keypath, what)``, which makes such an error for a
    cross-field check of the caller (``("route", "reach_distance")``, "must ...").

    Other files made of scenario tables use it (``ground.mission.settings``: a real
    session's settings are a scenario's session part), so there is one parser.
    """
    p = Path(path)
    raw, text = read_toml(p, kind, missing_hint)
    src = _Src(p, text, kind)
    return _build(cls, raw, (), src), src.error


def load_scenario(name_or_path: str | Path = "paper") -> Scenario:
    """Load a built-in scenario by name (``paper``, ``short``) or a TOML file by path.

    Raises ``ConfigError`` (naming file, key and line) for any defect.
    """
    path = _resolve(name_or_path)
    raw, src = _read(path)
    sc = _build(Scenario, raw, (), src)
    if not sc.name or sc.name == "unnamed":
        sc.name = path.stem
    sc.source = str(path)
    if sc.route.waypoints_file:
        _load_route_file(sc)
    _check(sc, src)
    return sc


def scenario_to_dict(sc: Scenario) -> dict:
    """The scenario as plain data (tuples as lists), e.g. to store in a session record."""
    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v
    return conv(sc)

