"""Waypoint files: a UGV route from the files teams already make, and back.

One entry point, ``load_route(path, *, max_radius_m, home=None) -> Route``, reads three
formats (told apart by their content, not their name), one reader each:

``csv``  -- metres, two columns ``x,y`` (or ``east,north``), a header line optional,
    ``#`` comments and blank lines ignored.  The points are metres east (x) and north
    (y) of the UGV's start position, where the UGV stands when the session starts:
    ``agc run`` measures it in the pre-flight check from the video, through the UAV's
    reported position and yaw (ENU); ``agc sim`` takes the scenario's ``ugv.start``.
    The session then holds each waypoint in its visual ground frame
    (``ground.core.groundframe``), which is aligned with the UAV's reported ENU
    position and yaw when it is set up (the first good frame): from then on a waypoint
    stays on its ground point while the reported position wanders.
``wpl``  -- the ``QGC WPL 110`` text file that QGroundControl and Mission Planner save
    (``.waypoints`` / ``.txt``): the line ``QGC WPL 110``, then one mission item a line,
    12 tab-separated columns: index, current, frame, command, param1..param4, latitude,
    longitude, altitude, autocontinue (https://mavlink.io/en/file_formats/).  Row 0 is
    the home position.  What real files contain is accepted: CRLF line ends (Mission
    Planner on Windows), spaces instead of tabs (files touched by an editor), blank
    lines, a UTF-8 byte-order mark, ``nan`` parameters, frames 0 / 3 / 10 (global,
    relative and terrain altitude; 5 / 6 / 11, their ``_INT`` twins, too).
``plan`` -- QGroundControl's JSON ``.plan`` (``fileType`` "Plan", ``version`` 1,
    ``mission.version`` 2; layout in QGC's ``MissionController::_loadJsonMissionFileV2``
    and ``MissionItem::load``): ``mission.plannedHomePosition`` = [lat, lon, alt AMSL],
    ``mission.items`` a list of ``SimpleItem`` (``command``, ``frame``, ``params``: 7
    numbers or null for NaN, param5..7 = lat, lon, alt) and ``ComplexItem``.

Mission items: ``MAV_CMD_NAV_WAYPOINT`` (16) becomes a waypoint; every other command
(take-off, land, loiters, RTL, speed changes, jumps, camera commands...) is skipped
with one warning naming its line or item and the command by name (pymavlink's
``MAV_CMD`` enum).  The UGV drives the waypoints in order, once: a DO_JUMP is not
repeated.  A NAV_WAYPOINT at latitude 0, longitude 0 is skipped too (ArduPilot flies
those at the vehicle's current position: there is no point to drive to).  Complex
items (surveys, corridor and structure scans, landing patterns) are refused: a ground
route needs plain waypoints.

Geodesy: latitude/longitude (WGS-84) become metres east/north on the local tangent
plane (ENU) whose origin is the home position, with pymap3d's ``geodetic2enu`` (a
well-kept implementation; no hand-rolled flat-earth formula).  Every point is taken at
home's height, so its altitude (which means different things in frames 0, 3 and 10)
does not move it on the plane; for a route of a few hundred metres the tangent plane
departs from the ground by millimetres.  Home is where the UGV starts: the session's
origin.  A home row of zeros (Mission Planner's "no home set") is not a place: then
``home=`` (``--home``) is used if given, else the first waypoint, with a warning.

A route with a waypoint farther than ``max_radius_m`` from its origin is refused
(typically a wrong home, or a CSV written in millimetres).

Every defect is one ``WaypointFileError`` "FILE:LINE: what is wrong; what to do".

Writers (``route_to_text``): ``csv`` (metres, mm resolution), ``wpl`` and ``plan``.
Mission points keep the file's own latitude/longitude/altitude and frame; metres from
a CSV need a home (``home=``) and are written at relative altitude 0 (frame 3).
"""

from __future__ import annotations

import bisect
import json
import json.decoder
import json.scanner
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground.errors import WaypointFileError

FORMATS = ("csv", "wpl", "plan")

# A UGV route that a drone's camera follows stays within radio and sight range; past
# this the file almost certainly has a wrong home or wrong units.
DEFAULT_MAX_RADIUS_M = 500.0

NAV_WAYPOINT = 16
# MAV_FRAME values whose x/y are latitude/longitude in degrees (in these files the
# _INT variants are written in degrees as well).
GLOBAL_FRAMES = {0: "MAV_FRAME_GLOBAL", 3: "MAV_FRAME_GLOBAL_RELATIVE_ALT",
                 10: "MAV_FRAME_GLOBAL_TERRAIN_ALT", 5: "MAV_FRAME_GLOBAL_INT",
                 6: "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT", 11: "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT"}
FRAME_RELATIVE_ALT = 3
# QGroundControl's AltMode for each frame (QGroundControlQmlGlobal::AltMode):
# 1 relative, 2 absolute (AMSL), 4 terrain frame.
_QGC_ALT_MODE = {0: 2, 5: 2, 3: 1, 6: 1, 10: 4, 11: 4}
MAV_TYPE_GROUND_ROVER = 10
MAV_AUTOPILOT_GENERIC = 0


@dataclass(frozen=True)
class Geodetic:
    """A WGS-84 position: ``lat``, ``lon`` in degrees, ``alt`` in metres (its meaning
    set by the MAVLink frame it came with; for a home, metres above mean sea level)."""

    lat: float
    lon: float
    alt: float = 0.0

    def __str__(self) -> str:
        return (f"{abs(self.lat):.7f} {'N' if self.lat >= 0 else 'S'}, "
                f"{abs(self.lon):.7f} {'E' if self.lon >= 0 else 'W'}, {self.alt:.1f} m")


@dataclass(frozen=True)
class Waypoint:
    """One point of the route: ``east``, ``north`` in metres from the origin (the
    UGV's start / the home position); ``where`` = "file:line" it came from; ``geo`` and
    ``frame`` (MAV_FRAME) when it came from a mission file."""

    east: float
    north: float
    where: str
    geo: Geodetic | None = None
    frame: int | None = None


@dataclass(frozen=True)
class Skipped:
    """A mission item that is not a waypoint of the ground route, and why."""

    where: str
    command: int
    name: str
    reason: str

    def __str__(self) -> str:
        return f"{self.where}: skipped {self.name} ({self.command}): {self.reason}"


@dataclass
class Route:
    """A route read from ``path`` (format ``fmt``: csv, wpl or plan).

    ``points``: (east, north) in metres, origin at the UGV's start (= ``home`` for the
    mission formats).  ``skipped``: the items left out (print them: each says what and
    where); ``warnings``: every warning, those included.  ``home``: the geodetic origin
    (None for a CSV)."""

    path: Path
    fmt: str
    waypoints: list[Waypoint]
    home: Geodetic | None = None
    skipped: list[Skipped] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def points(self) -> list[tuple[float, float]]:
        return [(w.east, w.north) for w in self.waypoints]

    @property
    def warnings(self) -> list[str]:
        return list(self.notes) + [str(s) for s in self.skipped]

    def legs(self) -> list[float]:
        """Length (m) of each leg: origin -> waypoint 1, then waypoint to waypoint."""
        out, prev = [], (0.0, 0.0)
        for p in self.points:
            out.append(math.hypot(p[0] - prev[0], p[1] - prev[1]))
            prev = p
        return out


# ----------------------------------------------------------------------------- helpers

def _err(where: str, what: str, todo: str) -> WaypointFileError:
    return WaypointFileError(f"{where}: {what}; {todo}")


def command_name(command: int) -> str:
    """The MAV_CMD name of ``command`` (pymavlink's ArduPilot dialect, a superset of
    common), or "command N" when MAVLink does not know it."""
    from pymavlink.dialects.v20 import ardupilotmega as mav
    entry = mav.enums["MAV_CMD"].get(command)
    if entry is None or not entry.name or entry.name.endswith("_ENUM_END"):
        return f"command {command}"
    return entry.name


def _frame_name(frame: int) -> str:
    from pymavlink.dialects.v20 import ardupilotmega as mav
    entry = mav.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None and entry.name else f"frame {frame}"


def to_local(geo: Geodetic, home: Geodetic) -> tuple[float, float]:
    """(east, north) in metres of ``geo`` on the tangent plane at ``home`` (WGS-84 ENU,
    pymap3d.geodetic2enu); the point is taken at home's height."""
    import pymap3d
    e, n, _u = pymap3d.geodetic2enu(geo.lat, geo.lon, home.alt, home.lat, home.lon, home.alt)
    return float(e), float(n)


def to_geodetic(east: float, north: float, home: Geodetic, alt: float = 0.0) -> Geodetic:
    """The inverse of ``to_local``: latitude/longitude of a point ``east``, ``north``
    metres from ``home`` on its tangent plane (pymap3d.enu2geodetic), with ``alt``."""
    import pymap3d
    lat, lon, _h = pymap3d.enu2geodetic(east, north, 0.0, home.lat, home.lon, home.alt)
    return Geodetic(float(lat), float(lon), alt)


def parse_home(text: str) -> Geodetic:
    """``LAT,LON,ALT`` (degrees, degrees, metres AMSL; ALT optional) as a Geodetic."""
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3) or not all(math.isfinite(v) for v in vals):
        raise WaypointFileError(f"home {text!r} is not LAT,LON[,ALT]; give degrees and metres, "
                                "e.g. 47.397742,8.545594,488")
    if not (-90 <= vals[0] <= 90 and -180 <= vals[1] <= 180):
        raise WaypointFileError(f"home {text!r}: latitude must be in [-90, 90] and longitude "
                                "in [-180, 180] degrees")
    return Geodetic(vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0)


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise WaypointFileError(f"{path}: no such waypoint file; give a .csv (metres), a QGC WPL "
                                ".waypoints or a QGroundControl .plan file") from None
    except IsADirectoryError:
        raise WaypointFileError(f"{path}: is a folder; give a waypoint file") from None
    except OSError as exc:
        raise WaypointFileError(f"{path}: cannot be read ({exc.strerror}); check the path and "
                                "its permissions") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise _err(f"{path}:{line}", f"not UTF-8 text (byte 0x{raw[exc.start]:02x})",
                   "save the file as UTF-8 (waypoint files are plain text)") from None


def sniff_format(text: str) -> str:
    """'wpl', 'plan' or 'csv', from the content (first non-blank character/line)."""
    stripped = text.lstrip()
    if stripped.startswith("QGC WPL") or stripped.upper().startswith("QGC WPL"):
        return "wpl"
    if stripped.startswith("{"):
        return "plan"
    return "csv"


# ----------------------------------------------------------------------------- CSV

_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
_HEADERS = {("x", "y"), ("east", "north"), ("x_m", "y_m"), ("east_m", "north_m")}


def _read_csv(text: str, path: Path) -> list[Waypoint]:
    out: list[Waypoint] = []
    first = True
    for no, line in enumerate(text.splitlines(), 1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        cols = [c.strip().strip('"').strip("'").strip() for c in body.split(",")]
        where = f"{path}:{no}"
        if len(cols) == 1 and ";" in body:
            raise _err(where, "columns separated by ';', a CSV route uses commas",
                       "write one waypoint a line as x,y in metres (east, north of the UGV's start)")
        if first and not all(_NUM.match(c) for c in cols):
            first = False
            names = tuple(c.lower() for c in cols)
            if names in _HEADERS:
                continue
            if names[:2] in {("lat", "lon"), ("latitude", "longitude"), ("lat", "lng")}:
                raise _err(where, f"header {body!r} names latitude/longitude, but a CSV route is "
                           "in metres", "convert the points to metres east,north of the UGV's "
                           "start, or save the route from the planner as a QGC WPL or .plan file")
            raise _err(where, f"header {body!r} is not understood",
                       "a CSV route has two columns x,y (or east,north) in metres; the header "
                       "line is optional")
        first = False
        if len(cols) != 2:
            raise _err(where, f"{len(cols)} columns, a CSV route has 2",
                       "write one waypoint a line as x,y in metres (east, north of the UGV's start)")
        vals = []
        for name, c in zip(("x (east)", "y (north)"), cols):
            v = float(c) if _NUM.match(c) else math.nan
            if not math.isfinite(v):
                raise _err(where, f"{name} {c!r} is not a number",
                           "write metres as plain decimal numbers, e.g. 2.5")
            vals.append(v)
        out.append(Waypoint(vals[0], vals[1], where))
    return out


# ----------------------------------------------------------------------------- mission items

@dataclass
class _Item:
    where: str
    frame: int
    command: int
    params: list[float]          # param1..param7 (NaN for null/nan)


def _mission_waypoints(items: list[_Item], home: Geodetic | None, home_where: str,
                       home_override: Geodetic | None) -> tuple[list[Waypoint], Geodetic, list[Skipped], list[str]]:
    """Waypoints (in metres from the origin) of the NAV_WAYPOINT items; skipped items."""
    notes: list[str] = []
    skipped: list[Skipped] = []
    geo_points: list[tuple[_Item, Geodetic]] = []
    for it in items:
        name = command_name(it.command)
        if it.command != NAV_WAYPOINT:
            skipped.append(Skipped(it.where, it.command, name, _skip_reason(it.command)))
            continue
        lat, lon, alt = it.params[4], it.params[5], it.params[6]
        if it.frame not in GLOBAL_FRAMES:
            raise _err(it.where, f"{name} in {_frame_name(it.frame)} ({it.frame}) has no latitude/"
                       "longitude", "use a global frame (0, 3 or 10: absolute, relative or "
                       "terrain altitude), as the planners save by default")
        if not (math.isfinite(lat) and math.isfinite(lon)):
            raise _err(it.where, f"{name} has no position (latitude {lat}, longitude {lon})",
                       "give the waypoint a position in the planner")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise _err(it.where, f"latitude {lat} / longitude {lon} out of range",
                       "latitude is in [-90, 90], longitude in [-180, 180] degrees")
        if lat == 0.0 and lon == 0.0:
            skipped.append(Skipped(it.where, it.command, name,
                                   "at latitude 0, longitude 0 (ArduPilot flies it where the "
                                   "vehicle is): no point to drive to"))
            continue
        geo_points.append((it, Geodetic(lat, lon, alt if math.isfinite(alt) else 0.0)))

    if home_override is not None:
        origin = home_override
    elif home is not None and not (home.lat == 0.0 and home.lon == 0.0):
        origin = home
    elif geo_points:
        origin = Geodetic(geo_points[0][1].lat, geo_points[0][1].lon, home.alt if home else 0.0)
        notes.append(f"{home_where}: home is latitude 0, longitude 0 (no home set in the planner): "
                     "the first waypoint is the origin, so place the UGV there (or give --home)")
    else:
        origin = home or Geodetic(0.0, 0.0)
    wps = [Waypoint(*to_local(g, origin), it.where, g, it.frame) for it, g in geo_points]
    return wps, origin, skipped, notes


def _skip_reason(command: int) -> str:
    if command == 177:
        return "the ground route is driven once, jumps are not repeated"
    if command in (17, 18, 19, 31):
        return "a loiter is not a point of the ground route"
    if command in (20, 21, 22, 84, 85):
        return "a take-off/landing/return is the UAV's, not the ground route's"
    if command == 178:
        return "the UGV's speed comes from its law (K, vmax), not from the mission"
    return "not a waypoint (only MAV_CMD_NAV_WAYPOINT items become ground waypoints)"


# ----------------------------------------------------------------------------- QGC WPL 110

_WPL_COLUMNS = ("index", "current", "frame", "command", "param1", "param2", "param3",
                "param4", "latitude", "longitude", "altitude", "autocontinue")


def _wpl_number(tok: str, col: str, where: str, integer: bool) -> float:
    try:
        v = float(tok)
    except ValueError:
        v = None
    if v is None or (integer and not (math.isfinite(v) and v == int(v))):
        kind = "an integer" if integer else "a number"
        raise _err(where, f"column {col} = {tok!r} is not {kind}",
                   "fix the line (12 columns: index, current, frame, command, param1-4, "
                   "latitude, longitude, altitude, autocontinue)")
    return v


def _read_wpl(text: str, path: Path) -> tuple[list[_Item], Geodetic | None, str]:
    lines = text.splitlines()
    head_no = next(i for i, ln in enumerate(lines) if ln.strip())
    header = lines[head_no].strip()
    m = re.fullmatch(r"QGC WPL (\d+)", header)
    if not m:
        raise _err(f"{path}:{head_no + 1}", f"header {header!r} is not 'QGC WPL 110'",
                   "save the mission as a QGC WPL 110 file (QGroundControl / Mission Planner)")
    if m.group(1) != "110":
        raise _err(f"{path}:{head_no + 1}", f"QGC WPL version {m.group(1)} is not supported",
                   "save the mission again as QGC WPL 110")
    items: list[_Item] = []
    home: Geodetic | None = None
    home_where = f"{path}:{head_no + 2}"
    first = True
    for no in range(head_no + 1, len(lines)):
        line = lines[no].strip()
        if not line:
            continue
        where = f"{path}:{no + 1}"
        toks = line.split()  # tabs as written; runs of spaces from editors too
        if len(toks) != 12:
            raise _err(where, f"{len(toks)} columns, a QGC WPL 110 line has 12",
                       "restore the line (index, current, frame, command, param1-4, latitude, "
                       "longitude, altitude, autocontinue, tab-separated) or delete it")
        vals = [_wpl_number(t, c, where, integer=i in (0, 1, 2, 3, 11))
                for i, (t, c) in enumerate(zip(toks, _WPL_COLUMNS))]
        if first:
            first = False
            if vals[0] != 0:
                raise _err(where, f"the first item has index {int(vals[0])}, not 0: the home "
                           "row is missing", "add the home row '0 1 0 16 0 0 0 0 LAT LON ALT 1' "
                           "(save from the planner with a home position), or give --home")
            home = Geodetic(vals[8], vals[9], vals[10] if math.isfinite(vals[10]) else 0.0)
            home_where = where
            if not (math.isfinite(home.lat) and math.isfinite(home.lon)):
                raise _err(where, "home has no latitude/longitude", "set a home position in the planner")
            continue
        items.append(_Item(where, int(vals[2]), int(vals[3]), vals[4:11]))
    if home is None:
        raise _err(f"{path}:{head_no + 1}", "no mission items after the header",
                   "save a mission with a home row and at least one waypoint")
    return items, home, home_where


# ----------------------------------------------------------------------------- QGC .plan

class _Obj(dict):
    """A JSON object that remembers the line its '{' is on."""

    line = 0


def _json_with_lines(text: str) -> Any:
    starts = [0] + [m.end() for m in re.finditer("\n", text)]
    orig = json.decoder.JSONObject

    def parse_object(s_and_end, *args, **kwargs):
        obj, end = orig(s_and_end, *args, **kwargs)
        out = _Obj(obj)
        out.line = bisect.bisect_right(starts, s_and_end[1] - 1)
        return out, end

    dec = json.JSONDecoder()
    dec.parse_object = parse_object  # type: ignore[attr-defined]
    dec.scan_once = json.scanner.py_make_scanner(dec)  # the pure-Python scanner calls it
    return dec.decode(text)


_COMPLEX_NAMES = {"survey": "survey", "CorridorScan": "corridor scan",
                  "StructureScan": "structure scan", "fwLandingPattern": "fixed-wing landing pattern",
                  "vtolLandingPattern": "VTOL landing pattern"}


def _num_or_nan(v: Any) -> float | None:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def _read_plan(text: str, path: Path) -> tuple[list[_Item], Geodetic | None, str]:
    try:
        doc = _json_with_lines(text)
    except json.JSONDecodeError as exc:
        raise _err(f"{path}:{exc.lineno}", f"not valid JSON ({exc.msg}, column {exc.colno})",
                   "fix the syntax there or save the plan again from QGroundControl") from None
    top = f"{path}:1"
    if not isinstance(doc, dict):
        raise _err(top, "a .plan file is one JSON object", "save the plan from QGroundControl")
    ft = doc.get("fileType")
    if ft != "Plan":
        raise _err(f"{path}:{getattr(doc, 'line', 1)}", f"fileType is {ft!r}, not \"Plan\"",
                   "give a QGroundControl .plan file (File > Save in the Plan view)")
    if doc.get("version") != 1:
        raise _err(top, f"plan version {doc.get('version')!r} is not supported (agc reads version 1)",
                   "save the plan again with QGroundControl")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise _err(top, "no 'mission' object", "save a plan that has a mission")
    mwhere = f"{path}:{mission.line}"
    if mission.get("version") != 2:
        raise _err(mwhere, f"mission version {mission.get('version')!r} is not supported "
                   "(agc reads version 2)", "open and save the plan again with a current QGroundControl")
    hp = mission.get("plannedHomePosition")
    if hp is None:
        raise _err(mwhere, "mission.plannedHomePosition is missing",
                   "set the planned home position in QGroundControl (Mission Start) and save again")
    hvals = [_num_or_nan(v) for v in hp] if isinstance(hp, list) else []
    if len(hvals) != 3 or any(v is None or not math.isfinite(v) for v in hvals[:2]):
        raise _err(mwhere, f"mission.plannedHomePosition {hp!r} is not [latitude, longitude, altitude]",
                   "set the planned home position in QGroundControl and save again")
    home = Geodetic(hvals[0], hvals[1], hvals[2] if math.isfinite(hvals[2]) else 0.0)
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise _err(mwhere, "mission.items is missing or not a list", "save a plan with mission items")
    items: list[_Item] = []
    for k, it in enumerate(raw_items, 1):
        line = getattr(it, "line", mission.line)
        at, where = f"{path}:{line}", f"{path}:{line}: item {k}"
        if not isinstance(it, dict):
            raise _err(f"{path}:{mission.line}", f"item {k} is not a JSON object", "save the plan again from QGroundControl")
        kind = it.get("type")
        if kind == "ComplexItem":
            ctype = it.get("complexItemType")
            what = _COMPLEX_NAMES.get(ctype, f"complex item {ctype!r}")
            raise _err(at, f"item {k} is a {what} (ComplexItem), which agc does not support",
                       "a ground route needs plain waypoints: replace it with waypoints in "
                       "QGroundControl's Plan view")
        if kind != "SimpleItem":
            raise _err(at, f"item {k} has type {kind!r}, neither SimpleItem nor ComplexItem",
                       "save the plan again from QGroundControl")
        cmd, frame = it.get("command"), it.get("frame")
        for key, v in (("command", cmd), ("frame", frame)):
            if isinstance(v, bool) or not isinstance(v, int):
                raise _err(at, f"item {k}: '{key}' is {v!r}, not an integer",
                           "save the plan again from QGroundControl")
        params = it.get("params")
        vals = [_num_or_nan(v) for v in params] if isinstance(params, list) else []
        if len(vals) != 7 or any(v is None for v in vals):
            raise _err(at, f"item {k}: 'params' is {params!r}, not 7 numbers (or null)",
                       "save the plan again from QGroundControl")
        items.append(_Item(where, frame, cmd, vals))  # type: ignore[arg-type]
    return items, home, mwhere


# ----------------------------------------------------------------------------- entry point

def load_route(path: str | Path, *, max_radius_m: float = DEFAULT_MAX_RADIUS_M,
               home: Geodetic | None = None) -> Route:
    """Read the route in ``path`` (CSV in metres, QGC WPL 110 or QGroundControl .plan).

    ``max_radius_m``: refuse a waypoint farther than this from the origin.  ``home``:
    the geodetic origin to use for a mission file instead of its own home (e.g. where
    the UGV really starts); ignored for a CSV, whose points are already metres.
    Raises ``WaypointFileError`` ("file:line: what; what to do") for every defect.
    """
    p = Path(path)
    text = _read_text(p)
    if not text.strip():
        raise _err(f"{p}:1", "the file is empty",
                   "give a route: x,y lines in metres, or a mission saved by the planner")
    fmt = sniff_format(text)
    skipped: list[Skipped] = []
    notes: list[str] = []
    origin: Geodetic | None = None
    if fmt == "csv":
        wps = _read_csv(text, p)
    else:
        items, fhome, home_where = (_read_wpl if fmt == "wpl" else _read_plan)(text, p)
        wps, origin, skipped, notes = _mission_waypoints(items, fhome, home_where, home)
    if not wps:
        what = "no waypoints" + (f" (the {len(skipped)} mission items are all skipped: "
                                 f"{', '.join(s.name for s in skipped)})" if skipped else "")
        raise _err(f"{p}:1", what, "add at least one waypoint (MAV_CMD_NAV_WAYPOINT for a mission)")
    if not (max_radius_m > 0):
        raise WaypointFileError(f"max radius {max_radius_m} m must be > 0")
    for i, w in enumerate(wps, 1):
        r = math.hypot(w.east, w.north)
        if r > max_radius_m:
            frm = "home" if origin is not None else "the UGV's start (0, 0)"
            raise _err(w.where, f"waypoint {i} is {r:.1f} m from {frm}, beyond the {max_radius_m:g} m "
                       "limit", "check the file's home position and units, or raise --max-radius")
    return Route(p, fmt, wps, origin, skipped, notes)


# ----------------------------------------------------------------------------- writers

def _geo_points(route: Route, home: Geodetic | None) -> tuple[Geodetic, list[tuple[Geodetic, int]]]:
    if route.fmt != "csv":
        origin = home if home is not None else route.home
        assert origin is not None
        return origin, [(w.geo, w.frame if w.frame is not None else FRAME_RELATIVE_ALT)  # type: ignore[misc]
                        for w in route.waypoints]
    if home is None:
        raise WaypointFileError(f"{route.path}: a CSV route is in metres; to write it as a mission "
                                "give --home LAT,LON,ALT, the position of the UGV's start")
    return home, [(to_geodetic(w.east, w.north, home), FRAME_RELATIVE_ALT) for w in route.waypoints]


def to_csv(route: Route) -> str:
    """The route as CSV: header ``east,north``, metres with mm resolution."""
    rows = ["east,north"] + [f"{e:.3f},{n:.3f}" for e, n in route.points]
    return "\n".join(rows) + "\n"


def to_wpl(route: Route, home: Geodetic | None = None) -> str:
    """The route as QGC WPL 110 (row 0 home in frame 0, then NAV_WAYPOINT rows), with
    the column formats Mission Planner writes (8 decimals for degrees)."""
    origin, pts = _geo_points(route, home)
    rows = ["QGC WPL 110",
            f"0\t1\t0\t16\t0\t0\t0\t0\t{origin.lat:.8f}\t{origin.lon:.8f}\t{origin.alt:.6f}\t1"]
    for i, (g, frame) in enumerate(pts, 1):
        rows.append(f"{i}\t0\t{frame}\t{NAV_WAYPOINT}\t0\t0\t0\t0\t{g.lat:.8f}\t{g.lon:.8f}\t{g.alt:.6f}\t1")
    return "\n".join(rows) + "\n"


def to_plan(route: Route, home: Geodetic | None = None) -> str:
    """The route as a QGroundControl .plan (version 1, mission version 2, the keys
    QGroundControl requires: plannedHomePosition, items, firmwareType)."""
    origin, pts = _geo_points(route, home)
    items = []
    for i, (g, frame) in enumerate(pts, 1):
        items.append({"AMSLAltAboveTerrain": None, "Altitude": g.alt,
                      "AltitudeMode": _QGC_ALT_MODE.get(frame, 1), "autoContinue": True,
                      "command": NAV_WAYPOINT, "doJumpId": i, "frame": frame,
                      "params": [0, 0, 0, None, g.lat, g.lon, g.alt], "type": "SimpleItem"})
    doc = {"fileType": "Plan",
           "geoFence": {"circles": [], "polygons": [], "version": 2},
           "groundStation": "agc",
           "mission": {"cruiseSpeed": 1, "firmwareType": MAV_AUTOPILOT_GENERIC,
                       "globalPlanAltitudeMode": 1, "hoverSpeed": 1, "items": items,
                       "plannedHomePosition": [origin.lat, origin.lon, origin.alt],
                       "vehicleType": MAV_TYPE_GROUND_ROVER, "version": 2},
           "rallyPoints": {"points": [], "version": 2},
           "version": 1}
    return json.dumps(doc, indent=4) + "\n"


def route_to_text(route: Route, fmt: str, home: Geodetic | None = None) -> str:
    """The route in ``fmt`` ('csv', 'wpl' or 'plan'); ``home`` is needed to write a CSV
    route as a mission (and replaces a mission's origin otherwise)."""
    if fmt == "csv":
        return to_csv(route)
    if fmt == "wpl":
        return to_wpl(route, home)
    if fmt == "plan":
        return to_plan(route, home)
    raise WaypointFileError(f"unknown waypoint format {fmt!r}: use one of {', '.join(FORMATS)}")
