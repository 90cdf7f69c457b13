"""Waypoint files as the planners save them, broken ones, the tangent plane, round trips
and ``agc waypoints``.

The files in ``files/`` are written by hand in each tool's own conventions: Mission
Planner's (CRLF, 8-decimal degrees, home row in frame 0, take-off and RTL rows with
zero positions), QGroundControl's text export (LF, full-precision doubles, ``nan``
yaw), one whose tabs an editor turned into spaces, Mission Planner's "no home set"
(a home row of zeros), QGroundControl .plan files (SimpleItems with null yaw, a survey
ComplexItem), and CSV routes with and without headers.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.errors import AgcError, WaypointFileError
from ground.mission.waypoints import (Geodetic, load_route, route_to_text, to_geodetic,
                                      to_local)

FILES = Path(__file__).resolve().parent / "files"

# WGS-84
A = 6378137.0
F = 1 / 298.257223563
E2 = F * (2 - F)


def radii(lat_deg: float) -> tuple[float, float]:
    """Meridian (M) and prime-vertical (N) radii of curvature of WGS-84 at a latitude:
    north = M dphi, east = N cos(phi) dlambda for small offsets (an independent check
    of how pymap3d is called: argument order, degrees, the home's height)."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - E2 * s * s)
    return A * (1 - E2) / w ** 3, A / w


def expected_en(lat, lon, home: Geodetic) -> tuple[float, float]:
    m, n = radii(home.lat)
    return (n + home.alt) * math.cos(math.radians(home.lat)) * math.radians(lon - home.lon), \
        (m + home.alt) * math.radians(lat - home.lat)


# ----------------------------------------------------------------------------- good files

def test_mission_planner_file_crlf_takeoff_speed_rtl():
    r = load_route(FILES / "mission_planner_square.waypoints")
    assert r.fmt == "wpl" and r.home == Geodetic(-35.363261, 149.165230, 584.09)
    # The three NAV_WAYPOINT rows: 10 m north, then 10 m east, then back south: a 10 m
    # square corner (the degrees were chosen for 0.0000899 deg = 10.0 m north at -35.36).
    (e1, n1), (e2, n2), (e3, n3) = r.points
    for (e, n), (lat, lon) in zip(r.points, [(-35.36317110, 149.16523000), (-35.36317110, 149.16534000),
                                             (-35.36326100, 149.16534000)]):
        ee, en = expected_en(lat, lon, r.home)
        assert e == pytest.approx(ee, abs=0.01) and n == pytest.approx(en, abs=0.01)
    assert n1 == pytest.approx(10.0, abs=0.05) and abs(e1) < 1e-6
    assert e2 == pytest.approx(10.0, abs=0.05) and n3 == pytest.approx(0.0, abs=0.01)
    assert r.legs()[0] == pytest.approx(math.hypot(e1, n1))
    # Take-off, speed change and RTL are skipped, one warning each, by name and line.
    assert [(s.where.rsplit(":", 1)[1], s.name) for s in r.skipped] == [
        ("3", "MAV_CMD_NAV_TAKEOFF"), ("5", "MAV_CMD_DO_CHANGE_SPEED"), ("8", "MAV_CMD_NAV_RETURN_TO_LAUNCH")]
    assert all("mission_planner_square.waypoints:" in w for w in r.warnings) and len(r.warnings) == 3


def test_qgc_text_export_frames_loiter_jump_land_trailing_blank():
    r = load_route(FILES / "qgc_export.waypoints")
    # Frames 3 (relative), 10 (terrain) and 0 (AMSL) all give points on the plane; the
    # altitude does not move them.
    assert [w.frame for w in r.waypoints] == [3, 10, 0]
    assert [w.where.rsplit(":", 1)[1] for w in r.waypoints] == ["3", "5", "7"]
    for w in r.waypoints:
        ee, en = expected_en(w.geo.lat, w.geo.lon, r.home)
        assert (w.east, w.north) == (pytest.approx(ee, abs=0.01), pytest.approx(en, abs=0.01))
    assert r.points[0][1] == pytest.approx(10.0, abs=0.05)
    assert [s.name for s in r.skipped] == ["MAV_CMD_NAV_LOITER_TIME", "MAV_CMD_DO_JUMP", "MAV_CMD_NAV_LAND"]
    assert "jumps are not repeated" in str(r.skipped[1])


def test_spaces_instead_of_tabs_and_trailing_empty_lines():
    r = load_route(FILES / "edited_spaces.waypoints")
    assert len(r.points) == 2 and r.points[0][1] == pytest.approx(10.0, abs=0.05)
    assert r.points[1][0] == pytest.approx(10.0, abs=0.05) and not r.warnings


def test_home_of_zeros_uses_first_waypoint_or_the_given_home():
    r = load_route(FILES / "no_home.waypoints")
    assert r.points[0] == (pytest.approx(0.0, abs=1e-9), pytest.approx(0.0, abs=1e-9))
    assert r.points[1][1] == pytest.approx(10.0, abs=0.05)
    assert len(r.notes) == 1 and "no_home.waypoints:2: home is latitude 0, longitude 0" in r.notes[0]
    home = Geodetic(48.85828, 2.29448, 35.0)
    r = load_route(FILES / "no_home.waypoints", home=home)
    assert r.home == home and not r.notes and r.points[0][1] == pytest.approx(10.0, abs=0.05)


def test_qgc_plan_simple_items_null_yaw():
    r = load_route(FILES / "qgc_route.plan")
    assert r.fmt == "plan" and r.home == Geodetic(47.3977419, 8.5455938, 488.2)
    assert len(r.points) == 2
    for w in r.waypoints:
        ee, en = expected_en(w.geo.lat, w.geo.lon, r.home)
        assert (w.east, w.north) == (pytest.approx(ee, abs=0.01), pytest.approx(en, abs=0.01))
    assert r.points[0] == (pytest.approx(0.0, abs=1e-6), pytest.approx(20.0, abs=0.1))
    assert r.points[1][0] == pytest.approx(20.0, abs=0.1)
    text = (FILES / "qgc_route.plan").read_text().splitlines()
    for w in r.waypoints:  # "file:LINE: item K" where LINE holds the item's "{"
        line = int(w.where.split(":")[1])
        assert text[line - 1].strip() == "{" and w.where.endswith(("item 2", "item 4"))
    assert [s.name for s in r.skipped] == ["MAV_CMD_NAV_TAKEOFF", "MAV_CMD_DO_CHANGE_SPEED",
                                           "MAV_CMD_NAV_LOITER_UNLIM", "MAV_CMD_NAV_RETURN_TO_LAUNCH"]


@pytest.mark.parametrize("name,points", [
    ("route_xy.csv", [(2.0, 0.0), (2.0, 1.5), (0.5, 1.5)]),
    ("route_no_header.csv", [(1.25, -0.5), (3.0, -0.5), (3.0, 2.0)]),
    ("route_east_north.csv", [(-1.0, 0.0), (-1.0, -2.5)]),
])
def test_csv_routes(name, points):
    r = load_route(FILES / name)
    assert r.fmt == "csv" and r.home is None and r.points == points and not r.warnings
    assert r.waypoints[0].where.startswith(f"{FILES / name}:")


def test_tangent_plane_round_trip_and_scale():
    home = Geodetic(60.0, -150.0, 1000.0)
    for e, n in [(0.0, 0.0), (100.0, -40.0), (-350.0, 250.0)]:
        g = to_geodetic(e, n, home, alt=7.0)
        assert g.alt == 7.0
        back = to_local(g, home)
        assert back == (pytest.approx(e, abs=1e-6), pytest.approx(n, abs=1e-6))
        if math.hypot(e, n) <= 150:  # the first-order check is good to ~1 mm there
            ee, en = expected_en(g.lat, g.lon, home)
            assert (ee, en) == (pytest.approx(e, abs=0.01), pytest.approx(n, abs=0.01))


# ----------------------------------------------------------------------------- broken files

def _write(tmp_path, name, data) -> Path:
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


def _mp_lines() -> list[str]:
    return (FILES / "mission_planner_square.waypoints").read_text().splitlines()


def _err(path: Path, **kw) -> str:
    with pytest.raises(WaypointFileError) as exc:
        load_route(path, **kw)
    assert isinstance(exc.value, AgcError)
    msg = str(exc.value)
    assert "\n" not in msg and "; " in msg  # one line: what is wrong; what to do
    return msg


@pytest.mark.parametrize("edit,line,match", [
    (lambda ls: ls[:3] + ["%%garbled ### line"] + ls[4:], 4, "3 columns, a QGC WPL 110 line has 12"),
    (lambda ls: ls[:4] + ["\t".join(ls[4].split("\t")[:11])] + ls[5:], 5, "11 columns"),
    (lambda ls: ls[:5] + [ls[5].replace("-35.36317110", "-35,36317110")] + ls[6:], 6,
     "column latitude = '-35,36317110' is not a number"),
    (lambda ls: ls[:2] + [ls[2].replace("\t22\t", "\t2x\t")] + ls[3:], 3, "column command = '2x' is not an integer"),
    (lambda ls: [ls[0]] + ls[2:], 2, "the home row is missing"),
    (lambda ls: ["QGC WPL 120"] + ls[1:], 1, "version 120 is not supported"),
    (lambda ls: ["QGC WPL 110"], 1, "no mission items after the header"),
    (lambda ls: ls[:2] + [ls[2].replace("\t3\t22\t", "\t1\t16\t").replace("\t10.000000", "\t10.0")] + ls[3:], 3,
     "MAV_FRAME_LOCAL_NED (1) has no latitude/longitude"),
    (lambda ls: ls[:3] + [ls[3].replace("-35.36317110", "-135.36317110")] + ls[4:], 4, "out of range"),
])
def test_broken_wpl_names_file_and_line(tmp_path, edit, line, match):
    p = _write(tmp_path, "m.waypoints", "\r\n".join(edit(_mp_lines())) + "\r\n")
    msg = _err(p)
    assert msg.startswith(f"{p}:{line}: ") and match in msg, msg


def test_non_utf8_empty_missing_and_all_skipped(tmp_path):
    lines = _mp_lines()
    data = ("\n".join(lines[:4]) + "\n").encode() + b"# r\xe9glage\n"
    msg = _err(_write(tmp_path, "latin1.waypoints", data))
    assert msg.startswith(f"{tmp_path / 'latin1.waypoints'}:5: not UTF-8 text (byte 0xe9)")
    for name, text in (("empty.csv", ""), ("blank.waypoints", "\n  \r\n")):
        assert _err(_write(tmp_path, name, text)).startswith(f"{tmp_path / name}:1: the file is empty")
    assert "no such waypoint file" in _err(tmp_path / "nope.plan")
    only = _write(tmp_path, "only.waypoints", "\n".join([lines[0], lines[1], lines[2], lines[7]]) + "\n")
    msg = _err(only)
    assert "no waypoints" in msg and "MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_RETURN_TO_LAUNCH" in msg


@pytest.mark.parametrize("text,line,match", [
    ("x,y\n1,2\n3,abc\n", 3, "y (north) 'abc' is not a number"),
    ("1,2\n3,4,5\n", 2, "3 columns"),
    ("1;2\n", 1, "columns separated by ';'"),
    ("lat,lon\n47.39,8.54\n", 1, "names latitude/longitude"),
    ("a,b\n1,2\n", 1, "header 'a,b' is not understood"),
    ("1,2\nnan,4\n", 2, "x (east) 'nan' is not a number"),
    ("# only a comment\n", 1, "no waypoints"),
])
def test_broken_csv(tmp_path, text, line, match):
    p = _write(tmp_path, "r.csv", text)
    msg = _err(p)
    assert msg.startswith(f"{p}:{line}: ") and match in msg, msg


def _plan() -> dict:
    return json.loads((FILES / "qgc_route.plan").read_text())


@pytest.mark.parametrize("change,match", [
    (lambda d: d["mission"].pop("plannedHomePosition"), "mission.plannedHomePosition is missing"),
    (lambda d: d["mission"].__setitem__("plannedHomePosition", [47.0, None, 3]), "is not [latitude, longitude"),
    (lambda d: d["mission"]["items"][1].__setitem__("params", [0, 0, 0, None, 47.0, 8.5]), "not 7 numbers"),
    (lambda d: d["mission"]["items"][1].__setitem__("command", "16"), "'command' is '16', not an integer"),
    (lambda d: d.__setitem__("fileType", "GeoFence"), "fileType is 'GeoFence', not \"Plan\""),
    (lambda d: d["mission"].__setitem__("version", 1), "mission version 1 is not supported"),
    (lambda d: d["mission"]["items"][3].__setitem__("type", "Waypoint"), "neither SimpleItem nor ComplexItem"),
])
def test_broken_plan(tmp_path, change, match):
    d = _plan()
    change(d)
    p = _write(tmp_path, "bad.plan", json.dumps(d, indent=4))
    msg = _err(p)
    assert msg.startswith(f"{p}:") and match in msg, msg
    int(msg.split(":")[1])  # a line number


def test_plan_syntax_error_and_survey_refused(tmp_path):
    text = (FILES / "qgc_route.plan").read_text().splitlines()
    text[40] = text[40].rstrip(",")  # drop a comma inside item 2
    p = _write(tmp_path, "syntax.plan", "\n".join(text))
    msg = _err(p)
    assert msg.startswith(f"{p}:42: not valid JSON (Expecting ',' delimiter"), msg
    msg = _err(FILES / "qgc_survey.plan")
    lines = (FILES / "qgc_survey.plan").read_text().splitlines()
    line = int(msg.split(":")[1])
    assert "item 3 is a survey (ComplexItem), which agc does not support" in msg
    assert lines[line - 1].strip() == "{" and '"TransectStyleComplexItem"' in lines[line]


def test_radius_refused_with_the_waypoint_line(tmp_path):
    msg = _err(FILES / "mission_planner_square.waypoints", max_radius_m=12.0)
    assert msg.startswith(f"{FILES / 'mission_planner_square.waypoints'}:6: waypoint 2 is 14.1 m from home, beyond the 12 m limit")
    p = _write(tmp_path, "mm.csv", "x,y\n1500,0\n")  # millimetres by mistake
    assert _err(p).startswith(f"{p}:2: waypoint 1 is 1500.0 m from the UGV's start")
    # A planner's home set far from the field.
    r = load_route(FILES / "qgc_route.plan")
    far = Geodetic(r.home.lat + 0.01, r.home.lon, r.home.alt)
    assert "from home, beyond the 500 m limit" in _err(FILES / "qgc_route.plan", home=far)


# ----------------------------------------------------------------------------- round trips

def _reload(tmp_path, text: str, name: str):
    return load_route(_write(tmp_path, name, text))


@pytest.mark.parametrize("src", ["mission_planner_square.waypoints", "qgc_export.waypoints", "qgc_route.plan"])
def test_mission_round_trips_keep_positions(tmp_path, src):
    r = load_route(FILES / src)
    wpl = _reload(tmp_path, route_to_text(r, "wpl"), "a.waypoints")
    plan = _reload(tmp_path, route_to_text(wpl, "plan"), "b.plan")
    back = _reload(tmp_path, route_to_text(plan, "wpl"), "c.waypoints")
    for x in (wpl, plan, back):
        assert x.home == Geodetic(pytest.approx(r.home.lat, abs=1e-8), pytest.approx(r.home.lon, abs=1e-8),
                                  pytest.approx(r.home.alt, abs=1e-6))
        assert [w.frame for w in x.waypoints] == [w.frame for w in r.waypoints]
        for a, b in zip(x.waypoints, r.waypoints):
            assert (a.geo.lat, a.geo.lon, a.geo.alt) == (pytest.approx(b.geo.lat, abs=1e-8),
                                                         pytest.approx(b.geo.lon, abs=1e-8),
                                                         pytest.approx(b.geo.alt, abs=1e-6))
            assert math.hypot(a.east - b.east, a.north - b.north) < 2e-3
        assert not x.warnings  # only waypoints are written
    csv = _reload(tmp_path, route_to_text(r, "csv"), "d.csv")
    assert all(math.hypot(a[0] - b[0], a[1] - b[1]) <= 1e-3 for a, b in zip(csv.points, r.points))


def test_csv_to_mission_needs_home_and_round_trips(tmp_path):
    r = load_route(FILES / "route_no_header.csv")
    with pytest.raises(WaypointFileError, match="give --home LAT,LON,ALT"):
        route_to_text(r, "wpl")
    home = Geodetic(-33.8688, 151.2093, 40.0)
    for fmt, name in (("wpl", "x.waypoints"), ("plan", "x.plan")):
        m = _reload(tmp_path, route_to_text(r, fmt, home), name)
        assert m.home == Geodetic(pytest.approx(home.lat, abs=1e-8), pytest.approx(home.lon, abs=1e-8), 40.0)
        assert all(math.hypot(a[0] - b[0], a[1] - b[1]) < 2e-3 for a, b in zip(m.points, r.points))
        assert all(w.frame == 3 and w.geo.alt == 0.0 for w in m.waypoints)
    doc = json.loads(route_to_text(r, "plan", home))
    # The keys QGroundControl's loader requires (MissionController::_loadJsonMissionFileV2).
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["mission"]["version"] == 2
    assert {"plannedHomePosition", "items", "firmwareType"} <= set(doc["mission"])
    assert all(len(i["params"]) == 7 and i["type"] == "SimpleItem" for i in doc["mission"]["items"])


# ----------------------------------------------------------------------------- agc waypoints

def test_cli_prints_route_distances_and_skipped():
    r = CliRunner().invoke(cli, ["waypoints", str(FILES / "mission_planner_square.waypoints")])
    assert r.exit_code == 0, r.output
    out = r.stdout
    assert "QGC WPL 110, 3 waypoints, home 35.3632610 S, 149.1652300 E, 584.1 m" in out
    rows = [ln.split() for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    assert [row[0] for row in rows] == ["1", "2", "3"] and "-0.00" not in out
    legs = [float(row[3]) for row in rows]
    totals = [float(row[4]) for row in rows]
    assert legs == pytest.approx([10.0, 10.0, 10.0], abs=0.05)
    assert totals == pytest.approx([10.0, 20.0, 30.0], abs=0.1)
    assert [row[-1] for row in rows] == ["4", "6", "7"]  # "line N"
    assert f"route length {totals[-1]:.2f} m" in out
    assert "skipped MAV_CMD_DO_CHANGE_SPEED (178)" in r.stderr and r.stderr.count("warning:") == 3


def test_cli_converts_and_refuses_to_overwrite(tmp_path):
    runner = CliRunner()
    out = tmp_path / "route.plan"
    args = ["waypoints", str(FILES / "route_xy.csv"), "--to", "plan", "--out", str(out),
            "--home", "47.3977419,8.5455938,488.2"]
    r = runner.invoke(cli, args)
    assert r.exit_code == 0 and "wrote 3 waypoints" in r.output, r.output
    again = load_route(out)
    assert [(round(e, 3), round(n, 3)) for e, n in again.points] == [(2.0, 0.0), (2.0, 1.5), (0.5, 1.5)]
    r = runner.invoke(cli, args)
    assert isinstance(r.exception, WaypointFileError) and "add --force" in str(r.exception)
    assert runner.invoke(cli, args + ["--force"]).exit_code == 0
    r = runner.invoke(cli, ["waypoints", str(out), "--to", "csv"])
    assert r.exit_code == 0 and r.stdout.splitlines() == ["east,north", "2.000,0.000", "2.000,1.500", "0.500,1.500"]
    r = runner.invoke(cli, ["waypoints", str(FILES / "route_xy.csv"), "--to", "wpl"])
    assert isinstance(r.exception, WaypointFileError) and "--home" in str(r.exception)
    r = runner.invoke(cli, ["waypoints", str(FILES / "route_xy.csv"), "--home", "47.3,abc"])
    assert r.exit_code == 2 and "is not LAT,LON[,ALT]" in r.output


def test_main_one_line_error_exit_2(tmp_path, capsys):
    from ground.cli import main
    bad = tmp_path / "bad.waypoints"
    shutil.copy(FILES / "mission_planner_square.waypoints", bad)
    bad.write_bytes(bad.read_bytes().replace(b"149.16534000", b"149.16x34000", 1))
    with pytest.raises(SystemExit) as exc:
        main(["waypoints", str(bad)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"agc: error: {bad}:6: column longitude = '149.16x34000' is not a number; fix the line "
                   "(12 columns: index, current, frame, command, param1-4, latitude, longitude, altitude, "
                   "autocontinue)"]
