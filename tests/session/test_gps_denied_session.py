"""A session without GPS (the paper's setting), end to end in the simulator: the UAV
reports attitude and height only, and the session places it -- and the route -- by
its own video (ground.mission.session, "Without GPS").  Judged from the simulator's
truth: where the UGV's axle really was when each waypoint was declared reached, and
whether the wheels ever turned when nothing could place the waypoint."""

from __future__ import annotations

import bisect
import math

from ground.infra.record import read_record
from ground.sim.rig import run_simulation
from ground.sim.scenario import load_scenario


def _logs(rec, level=None):
    return [m["message"] for _, m in rec.messages("/log") if level is None or m["level"] == level]


def test_without_gps_a_simulated_arducopter_flies_the_route_on_the_video_alone(tmp_path):
    """GUIDED_NOGPS over MAVLink (the simulated ArduCopter without GPS: no
    LOCAL_POSITION_NED, the barometer's height), with the sensing errors and a video
    latency the session is not told: both waypoints are reached, where the truth says
    the UGV really stands, and the session's own idea of the UAV's position (the
    recorded /uav/pose, from the ground frame) follows the truth."""
    seen = {}

    def attach(rig, session):
        seen["rig"], seen["session"] = rig, session

    run = run_simulation("short", tmp_path, seed=0, mode="sil",
                         rig_options=dict(uav_link="mavlink", gps=False), attach=attach)
    link = seen["rig"].uav_link
    # What the operator's telemetry shows of the UAV at the end (Session.uav_where),
    # against where the simulated airframe really is.
    x, y, z = seen["session"].uav_where(seen["session"].t)
    tx, ty, tz = (float(v) for v in seen["rig"].world.uav.position)
    assert math.hypot(x - tx, y - ty) < 0.3 and abs(z - tz) < 0.3
    assert link.latest_position is None             # no position ever came over the link
    assert link.altitude_source == "SCALED_PRESSURE" or link.latest_height.source in (
        "SCALED_PRESSURE", "DISTANCE_SENSOR")
    m = run.metrics
    assert run.result.reason == "route complete", run.result.reason
    assert m["waypoints_reached"] == m["waypoints_total"] == 2
    # the reach tolerance (0.25 m) plus the anchoring on the UGV's markers (a frame's
    # attitude and latency errors) and the ground frame's drift
    assert m["waypoint_error_m"] < 0.5, m["waypoint_errors_m"]
    assert m["in_view_fraction"] > 0.98
    rec = read_record(tmp_path / "record.mcap")
    assert any("ground frame anchored on the UGV's start" in s for s in _logs(rec))
    # The UAV where the session believed it was, against where it was (after the
    # anchoring, once tracking).
    truth = rec.messages("/truth/uav/pose")
    tt = [t for t, _ in truth]
    errs = []
    for t, p in rec.messages("/uav/pose"):
        if t < 8.0:
            continue
        i = bisect.bisect_left(tt, t)
        q = truth[min(i, len(truth) - 1)][1]["pose"]["position"]
        pp = p["pose"]["position"]
        errs.append(math.hypot(pp["x"] - q["x"], pp["y"] - q["y"]))
    assert len(errs) > 100
    assert sorted(errs)[int(0.95 * len(errs))] < 0.3, max(errs)


def test_without_gps_on_a_featureless_field_the_ugv_is_never_driven(tmp_path):
    """Nothing to register and no GPS: no waypoint can be placed, so the UGV must not
    move -- checked at its wheels (the simulator's truth), not by the session's word
    -- and the record says why, once."""
    sc = load_scenario("featureless")
    run = run_simulation(sc, tmp_path, seed=1, mode="sil", duration_s=12.0,
                         rig_options=dict(gps=False))
    assert run.metrics["waypoints_reached"] == 0
    rec = read_record(tmp_path / "record.mcap")
    ugv = [m["pose"]["position"] for _, m in rec.messages("/truth/ugv/pose")]
    x0, y0 = sc.ugv.start
    assert max(math.hypot(p["x"] - x0, p["y"] - y0) for p in ugv) < 0.01
    warnings = [s for s in _logs(rec, 3) if s.startswith("cannot place the waypoint")]
    assert len(warnings) == 1 and "no GPS" in warnings[0]
    # and it did see the UGV (it was tracked, only not driven)
    assert any(m["found"] for _, m in rec.messages("/vision/detection"))
