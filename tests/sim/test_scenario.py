"""Scenario files: the built-in paper scenario's values, inheritance, and one clear
ConfigError naming the key and its line for every kind of defect."""

import math
from pathlib import Path

import pytest

from ground.errors import ConfigError
from ground.sim.scenario import builtin_scenarios, load_scenario, scenario_to_dict


def test_paper_scenario_is_the_papers_setup():
    sc = load_scenario("paper")
    assert sc.name == "paper"
    assert sc.uav.start == (-6.0, -9.0) and sc.uav.start_z == 0.0
    assert sc.uav.hover_altitude == 3.0
    assert sc.ugv.start == (-8.0, -8.0)
    g = sc.gains
    assert (g.L, g.K, g.K1, g.K2) == (0.15, 0.1, 1.5, 3.0)
    u = sc.uav
    assert (u.mass, u.thrust_coeff, u.drag_coeff, u.rotor_inertia) == (1.4, 1.3e-5, 1e-9, 6e-7)
    assert (u.ix, u.iy, u.iz) == (0.02582, 0.02616, 0.04543)
    # a closed rectangle: four legs, axis-aligned, back to the start
    wps = sc.route.waypoints
    assert len(wps) == 4 and wps[-1] == sc.ugv.start
    pts = [sc.ugv.start] + wps
    for a, b in zip(pts, pts[1:]):
        assert (a[0] == b[0]) != (a[1] == b[1])
    assert sc.world.obstacles, "obstacles beside the path"
    cam = sc.camera_model()
    assert (cam.width, cam.height) == (640, 480) and sc.camera.fps == 30.0
    assert sc.ugv.marker_spacing == 0.2 and sc.ugv.marker_spacing != sc.gains.L


@pytest.mark.parametrize("name", builtin_scenarios())
def test_builtin_routes_keep_clear_of_obstacles(name):
    # every leg (straight, start to waypoint to waypoint) passes obstacles with room
    # for the UGV's half width (circumscribed circles, conservative)
    sc = load_scenario(name)
    pts = [sc.ugv.start] + list(sc.route.waypoints)
    for ob in sc.world.obstacles:
        r = ob.radius if ob.kind == "cylinder" else math.hypot(*ob.size) / 2
        for a, b in zip(pts, pts[1:]):
            ax, ay, bx, by = *a, *b
            t = max(0.0, min(1.0, ((ob.center[0] - ax) * (bx - ax) + (ob.center[1] - ay) * (by - ay))
                             / ((bx - ax) ** 2 + (by - ay) ** 2)))
            dist = math.hypot(ob.center[0] - (ax + t * (bx - ax)), ob.center[1] - (ay + t * (by - ay)))
            assert dist - r > 0.2, (name, ob.center, a, b)


def test_short_extends_paper_and_replaces_the_route():
    paper, short = load_scenario("paper"), load_scenario("short")
    assert {"paper", "short"} <= set(builtin_scenarios())
    assert short.name == "short"
    assert 1 <= len(short.route.waypoints) <= 2
    assert short.route.waypoints != paper.route.waypoints
    assert short.ugv == paper.ugv and short.uav == paper.uav and short.gains == paper.gains
    assert short.limits.duration_s < paper.limits.duration_s
    assert scenario_to_dict(short)["route"]["waypoints"] == [list(w) for w in short.route.waypoints]


def test_a_path_loads_and_defaults_fill_the_rest(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[ugv]\nstart = [1.0, 2.0]\n[route]\nwaypoints = [[3.0, 2.0]]\n')
    sc = load_scenario(p)
    assert sc.name == "mine" and sc.ugv.start == (1.0, 2.0) and sc.route.waypoints == [(3.0, 2.0)]
    assert sc.gains.K == 0.1


def _err(tmp_path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg
    return msg


@pytest.mark.parametrize("text, key, line", [
    ('extends = "paper"\n[ugv]\nstart = [-8.0, -8.0]\nwheel_lag_s = "fast"\n', "ugv.wheel_lag_s", 4),
    ('extends = "paper"\n\n[gains]\nK = -0.1\n', "gains.K", 4),
    ('[world]\n[[world.obstacles]]\nkind = "box"\n[[world.obstacles]]\nkind = "cylinder"\nradus = 0.3\n',
     "world.obstacles[1].radus", 6),
    ('[world]\n[[world.obstacles]]\nkind = "box"\n[[world.obstacles]]\nkind = "cone"\n',
     "world.obstacles[1].kind", 5),
    ('extends = "paper"\n[ugvv]\nx = 1\n', "ugvv", 2),
    ('extends = "paper"\n[route]\nwaypoints = [[1.0, 2.0], [3.0, "a"]]\n', "route.waypoints[1][1]", 3),
    ('extends = "paper"\n[route]\nwaypoints = [[-4.0, -8.0], [50.0, 0.0]]\n', "route.waypoints[1]", 3),
    ('extends = "paper"\n[camera]\nwidth = 640.5\n', "camera.width", 3),
    ('extends = "paper"\n[route]\nreach_distance = 0.1\n', "route.reach_distance", 3),
    ('[world]\n[[world.obstacles]]\ncolor = [30, 30, 230]\n', "world.obstacles[0].color", 3),
    ('extends = "paper"\n[gains.des.d]\ngamma = 1.5\n', "gains.des.d.gamma", 3),
    ('[uav]\nomega_max = 200.0\n', "uav.omega_max", 2),
    ('extends = "paper"\n[uav]\nomega_min = 900.0\n', "uav.omega_min", 3),
    ('extends = "paper"\n[camera]\nground_filter = "cubic"\n', "camera.ground_filter", 3),
    ('extends = "paper"\n[camera]\ncx = 100.0\ncy = 900.0\n', "camera.cy", 4),
    ('extends = "paper"\n[world]\nextent = [-600.0, -600.0, 600.0, 600.0]\n', "world.extent", 3),
    ('extends = "paper"\n[firmware]\ntimeout_ms = 5\n', "firmware.timeout_ms", 3),
    ('extends = "paper"\n[firmware]\ntelem_hz = 10\nfoo = 1\n', "firmware.foo", 4),
    ('extends = "paper"\n[firmware]\ntrack_mm = 250\n', "firmware.track_mm", 3),
    ('extends = "paper"\n[ugv]\nmax_wheel_speed = 9.0\n', "ugv.max_wheel_speed", 3),
    ('extends = "short"\n[route]\nwaypoints = []\n', "route.waypoints", 3),
])
def test_malformed_file_names_key_and_line(tmp_path, text, key, line):
    msg = _err(tmp_path, text)
    assert f"'{key}'" in msg
    assert f"line {line}:" in msg


def test_firmware_config_carries_gains_geometry_and_overrides(tmp_path):
    from ground.infra.firmware_files import load_firmware_module
    cfg = load_firmware_module("config")
    paper = load_scenario("paper")
    fw = paper.firmware_config()
    # the paper scenario's robot is the firmware's default robot
    for key in ("k_e4", "l_mm", "vmax_mm_s", "track_mm", "wheel_radius_mm"):
        assert fw[key] == cfg.DEFAULTS[key], key
    p = tmp_path / "fw.toml"
    p.write_text('extends = "paper"\n[gains]\nK = 0.2\n[firmware]\ntelem_hz = 20\n')
    fw = load_scenario(p).firmware_config()
    assert fw["k_e4"] == 2000 and fw["telem_hz"] == 20
    cfg.check(fw)


def test_toml_syntax_error_names_the_line(tmp_path):
    msg = _err(tmp_path, '[ugv]\nstart = [1.0 2.0]\n')
    assert "line 2" in msg and "TOML" in msg


def test_unknown_name_and_missing_file_and_bad_extends(tmp_path):
    with pytest.raises(ConfigError, match="built-in scenarios are"):
        load_scenario("no_such_scenario")
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "missing.toml")
    msg = _err(tmp_path, 'extends = "nope"\n')
    assert "unknown scenario 'nope'" in msg or "nope" in msg
    p = tmp_path / "loop.toml"
    p.write_text(f'extends = "{p}"\n')
    with pytest.raises(ConfigError, match="cycle"):
        load_scenario(p)


def test_agc_sim_refuses_an_empty_route_before_flying(tmp_path):
    """The refusal comes from loading the file: no simulation, no record, no folder."""
    from click.testing import CliRunner
    from ground.cli import cli
    p = tmp_path / "empty.toml"
    p.write_text('extends = "short"\n[route]\nwaypoints = []\n')
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", str(p), "--out", str(out), "--quiet", "--mode", "dynamics"])
    assert isinstance(r.exception, ConfigError) and "'route.waypoints' is empty" in str(r.exception)
    assert "line 3" in str(r.exception) and not out.exists()


def test_agc_sim_list_names_every_builtin_scenario_and_flies_nothing(tmp_path, monkeypatch):
    from click.testing import CliRunner
    from ground.cli import cli
    from ground.sim.scenario import builtin_scenarios
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["sim", "--list"])
    assert r.exit_code == 0, r.output
    names = [ln.split()[0] for ln in r.output.splitlines()]
    assert names == builtin_scenarios() and {"paper", "short"} <= set(names)
    paper = next(ln for ln in r.output.splitlines() if ln.startswith("paper "))
    assert load_scenario("paper").description in paper and "4 waypoints" in paper
    assert list(tmp_path.iterdir()) == []  # no agc-runs/ folder: nothing was flown
    assert "--list" in CliRunner().invoke(cli, ["sim", "--help"]).output


WAYPOINT_FILES = Path(__file__).resolve().parents[1] / "waypoints" / "files"


def test_route_from_a_waypoint_file(tmp_path):
    """route.waypoints_file: CSV metres and mission files, points relative to ugv.start."""
    import shutil
    import warnings
    from ground.sim.scenario import RouteFileWarning
    shutil.copy(WAYPOINT_FILES / "route_no_header.csv", tmp_path / "yard.csv")
    p = tmp_path / "csv.toml"
    p.write_text('extends = "paper"\n[route]\nwaypoints_file = "yard.csv"\n')
    sc = load_scenario(p)
    sx, sy = sc.ugv.start
    assert sc.route.waypoints == [(sx + 1.25, sy - 0.5), (sx + 3.0, sy - 0.5), (sx + 3.0, sy + 2.0)]
    # A mission file (home = the UGV's start); its skipped items become warnings.
    shutil.copy(WAYPOINT_FILES / "edited_spaces.waypoints", tmp_path / "m.waypoints")
    (tmp_path / "small.toml").write_text(
        '[world]\nextent = [-20.0, -20.0, 20.0, 20.0]\n[route]\nwaypoints_file = "m.waypoints"\n')
    sc = load_scenario(tmp_path / "small.toml")
    assert [(round(x), round(y)) for x, y in sc.route.waypoints] == [(0, 10), (10, 10)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        (tmp_path / "mp.toml").write_text(
            f'[world]\nextent = [-20.0, -20.0, 20.0, 20.0]\n[route]\n'
            f'waypoints_file = "{WAYPOINT_FILES / "mission_planner_square.waypoints"}"\n')
        sc = load_scenario(tmp_path / "mp.toml")
    assert len(sc.route.waypoints) == 3
    assert [str(w.message).split(": ", 1)[1].split(" (")[0] for w in caught
            if issubclass(w.category, RouteFileWarning)] == [
        "skipped MAV_CMD_NAV_TAKEOFF", "skipped MAV_CMD_DO_CHANGE_SPEED", "skipped MAV_CMD_NAV_RETURN_TO_LAUNCH"]
    # A child's inline route replaces the parent's file, and the other way round.
    (tmp_path / "child.toml").write_text('extends = "csv.toml"\n[route]\nwaypoints = [[-7.0, -8.0]]\n')
    assert load_scenario(tmp_path / "child.toml").route.waypoints == [(-7.0, -8.0)]


def test_route_file_errors(tmp_path):
    from ground.errors import WaypointFileError
    msg = _err(tmp_path, 'extends = "paper"\n[route]\nwaypoints = [[1.0, 1.0]]\nwaypoints_file = "a.csv"\n')
    assert "'route.waypoints_file' and route.waypoints are both given" in msg and "line 4" in msg
    (tmp_path / "bad.csv").write_text("x,y\n1,2\n1,zz\n")
    (tmp_path / "s.toml").write_text('extends = "paper"\n[route]\nwaypoints_file = "bad.csv"\n')
    with pytest.raises(WaypointFileError, match=r"bad\.csv:3: y \(north\) 'zz' is not a number"):
        load_scenario(tmp_path / "s.toml")
    (tmp_path / "far.csv").write_text("x,y\n1,0\n30,0\n")  # 30 m east of (-8, -8): outside
    (tmp_path / "s.toml").write_text('extends = "paper"\n[route]\nwaypoints_file = "far.csv"\n')
    with pytest.raises(WaypointFileError, match=r"far\.csv:3: waypoint 2 lands at \(22\.00, -8\.00\) m"):
        load_scenario(tmp_path / "s.toml")
    (tmp_path / "s.toml").write_text('extends = "paper"\n[route]\nwaypoints_file = "none.csv"\n')
    with pytest.raises(WaypointFileError, match="no such waypoint file"):
        load_scenario(tmp_path / "s.toml")
