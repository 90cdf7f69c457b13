"""Closed-loop behaviour in the fast dynamics-only mode (the firmware's own code in process,
markers projected through the camera model): signs in every direction and the
paper's claims in numbers."""

from __future__ import annotations

import math

import pytest

from ground.errors import AgcError
from ground.sim.rig import run_simulation
from ground.infra.record import read_record, record_metrics

UGV0 = (-8.0, -8.0)


def _truth(path):
    return read_record(path, topics=["/sim/truth", "/session/waypoint", "/session/phase",
                                     "/ugv/setpoint", "/session/meta"])


@pytest.mark.parametrize("rel", [(1.5, 1.0), (-1.5, 1.0), (-1.5, -1.0), (1.5, -1.0),
                                 (-1.5, 0.0), (0.0, 1.5)],
                         ids=["ahead-left", "behind-left", "behind-right", "ahead-right",
                              "behind", "left"])
def test_ugv_reaches_a_waypoint_in_every_quadrant(tmp_path, scenario_factory, rel):
    wp = (UGV0[0] + rel[0], UGV0[1] + rel[1])
    sc = scenario_factory(ugv_start=UGV0, ugv_yaw_deg=0.0, uav_start=UGV0, airborne=True,
                          waypoints=[wp], duration=90.0)
    run = run_simulation(sc, tmp_path, mode="dynamics")
    assert run.result.reason == "route complete"
    data = _truth(run.record_path)
    last = data.messages("/sim/truth")[-1][1]
    x, y, yaw = last["ugv"]
    # d -> L: the axle centre ends L (+ the reach tolerance) from the waypoint, facing it.
    d = math.hypot(wp[0] - x, wp[1] - y)
    assert d <= sc.route.reach_distance + 0.02
    heading_error = math.atan2(wp[1] - y, wp[0] - x) - yaw
    # alpha -> 0: within the session's reach tolerance (0.25 rad) plus measurement noise.
    assert abs(math.atan2(math.sin(heading_error), math.cos(heading_error))) < 0.3


@pytest.mark.parametrize("uav_yaw_deg", [120.0, -60.0])
def test_waypoints_are_placed_right_when_the_uav_is_yawed(tmp_path, scenario_factory, uav_yaw_deg):
    # The ENU waypoint goes to the level frame through the UAV's yaw: a sign error there
    # would send the UGV elsewhere.
    wp = (UGV0[0] - 1.0, UGV0[1] + 1.5)
    sc = scenario_factory(ugv_start=UGV0, ugv_yaw_deg=30.0, uav_start=UGV0, airborne=True,
                          uav_yaw_deg=uav_yaw_deg, waypoints=[wp], duration=90.0)
    run = run_simulation(sc, tmp_path, mode="dynamics")
    assert run.result.reason == "route complete"
    x, y, _ = _truth(run.record_path).messages("/sim/truth")[-1][1]["ugv"]
    assert math.hypot(wp[0] - x, wp[1] - y) <= sc.route.reach_distance + 0.02


@pytest.mark.parametrize("angle_deg", range(0, 360, 45))
def test_uav_converges_over_the_ugv_from_every_direction(tmp_path, scenario_factory, angle_deg):
    a = math.radians(angle_deg)
    start = (UGV0[0] + 1.5 * math.cos(a), UGV0[1] + 1.5 * math.sin(a))
    sc = scenario_factory(ugv_start=UGV0, uav_start=start, airborne=True,
                          waypoints=[(UGV0[0] + 3.0, UGV0[1])], duration=14.0)
    run = run_simulation(sc, tmp_path, mode="dynamics")
    assert run.result.reason == "duration limit reached"
    truth = _truth(run.record_path).messages("/sim/truth")
    assert truth[0][1]["offset_nadir_m"] == pytest.approx(1.5, abs=0.05)
    late = [m["offset_nadir_m"] for t, m in truth if t > 10.0]
    assert max(late) < 0.1
    assert all(m["in_view"] for t, m in truth if t > 0.3)


def test_the_papers_claims_in_numbers(tmp_path):
    """The paper scenario: every waypoint reached; after each one d -> L and alpha -> 0
    with the time constant 1/K (fitted on e_X = d cos(alpha) - L, unsaturated part,
    within 15 %); the UGV never leaves the image after take-off; the image offset is
    small with tilt compensation and worse without."""
    run = run_simulation("paper", tmp_path / "comp", mode="dynamics")
    m = run.metrics
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    K = 0.1
    segs = m["tau_segments"]
    assert len(segs) == 4 and all(s["tau"] is not None for s in segs)
    for s in segs:
        assert abs(s["tau"] * K - 1.0) <= 0.15, s
        assert s["t1"] - s["t0"] > 15.0  # a real exponential stretch, not a few samples
    assert m["in_view_fraction"] == 1.0
    assert m["image_offset_rms_m"] <= 0.10
    data = read_record(run.record_path)
    L = data.meta["L"]
    sp = data.messages("/ugv/setpoint")
    for t_reach in [t for t, w in data.messages("/session/waypoint") if w["event"] == "reached"]:
        before = [s for t, s in sp if t_reach - 0.5 <= t <= t_reach and not s["stop"]]
        assert before and all(L < s["d"] <= 0.25 for s in before)  # d -> L from above
        assert all(abs(s["alpha"]) < 0.1 for s in before)  # alpha -> 0
    # alpha decays: after each new waypoint |alpha| 10 s later is a fraction of its start.
    for t_wp in [t for t, w in data.messages("/session/waypoint") if w["event"] == "current"]:
        a0 = max(abs(s["alpha"]) for t, s in sp if t_wp < t < t_wp + 1.0 and not s["stop"])
        a10 = [abs(s["alpha"]) for t, s in sp if t_wp + 10.0 < t < t_wp + 10.5]
        assert max(a10) < max(0.05, 0.2 * a0)

    with pytest.raises(AgcError, match="out of view"):
        run_simulation("paper", tmp_path / "nocomp", mode="dynamics", compensate=False)
    unc = record_metrics(read_record(tmp_path / "nocomp" / "record.mcap"))
    assert unc["image_offset_rms_m"] > m["image_offset_rms_m"]
    assert unc["in_view_fraction"] < 1.0


def test_same_seed_same_run_other_seed_other_noise(tmp_path, scenario_factory):
    def truth(seed, name):
        sc = scenario_factory(duration=8.0)
        run = run_simulation(sc, tmp_path / name, seed=seed, mode="dynamics")
        return [m for _, m in _truth(run.record_path).messages("/sim/truth")]

    a, b, c = truth(3, "a"), truth(3, "b"), truth(4, "c")
    assert a == b
    assert a != c


def _estimate_error_rms(path):
    """RMS (m) of the session's R_c estimate against the truth at the frame's capture."""
    from ground.core.frames import world_to_level_xy

    data = read_record(path, topics=["/sim/truth", "/session/estimate"])
    truth = {round(t, 6): m for t, m in data.messages("/sim/truth")}
    errs = []
    for _, e in data.messages("/session/estimate"):
        m = truth[round(e["t_capture"], 6)]
        (ux, uy, _), (gx, gy, _), yaw = m["uav"], m["ugv"], m["uav_att"][2]
        x, y = world_to_level_xy(gx - ux, gy - uy, yaw)
        errs.append((e["rc"][0] - x) ** 2 + (e["rc"][1] - y) ** 2)
    return math.sqrt(sum(errs) / len(errs))


def test_de_rotating_by_the_attitude_at_capture_time_beats_the_latest_attitude(tmp_path):
    # 50 ms of video latency (the rig's default): the attitude moves meanwhile, and
    # de-rotating by the newer attitude feeds an error back (it grows into a wobble).
    kw = dict(mode="dynamics", latency_s=0.05, duration_s=60.0)
    run_simulation("paper", tmp_path / "capture", **kw)
    run_simulation("paper", tmp_path / "latest", attitude_at_capture=False, **kw)
    at_capture = _estimate_error_rms(tmp_path / "capture" / "record.mcap")
    latest = _estimate_error_rms(tmp_path / "latest" / "record.mcap")
    assert at_capture < 0.01  # pixel noise only
    assert latest > 5.0 * at_capture
