"""The session against a UAV that reports like a real autopilot (ground.sim.sensing):
it measures the video latency it is not told, keeps the UGV in view, and de-rotates
with the gimbal's attitude when the camera is on one.  Fast (dynamics) mode."""

from __future__ import annotations

import math

import pytest

from ground.infra.record import read_record, record_metrics
from ground.links.uav import SimUavLink
from ground.sim.rig import SimRig, run_simulation
from ground.sim.scenario import SensingConfig
from ground.sim.sensing import UavSensing
from ground.sim.world import World

from .conftest import make_scenario


def test_in_process_runs_are_truth_fed_by_default():
    sc = make_scenario("short")
    with SimRig(sc, mode="dynamics") as rig:
        assert rig.sensing is None
        for _ in range(20):
            rig.advance()
        att = rig.uav_link.latest_attitude
        assert (att.roll, att.pitch, att.yaw) == tuple(float(a) for a in rig.world.uav.attitude)


def test_readings_arrive_late_stamped_with_the_instant_they_describe():
    world = World(make_scenario("short"))
    sn = UavSensing(SensingConfig(attitude_latency_s=0.04, attitude_hz=50.0), seed=1)
    link = SimUavLink(world, sensing=sn)
    seen = []
    for k in range(1, 101):
        world.step(0.01)
        link.sample(round(k * 0.01, 9))
        if link.latest_attitude is not None:
            seen.append((k * 0.01, link.latest_attitude.t))
    assert seen and seen[0][0] == pytest.approx(0.05)  # first reading, 40 ms late
    for now, stamp in seen:
        assert now - stamp >= 0.04 - 1e-9  # never fresher than the latency
    assert 47 <= link.counters["attitude"] <= 49  # 50 Hz, the last ones still in flight
    assert link.latest_attitude.roll != 0.0  # the bias and the noise, on a level UAV


@pytest.fixture(scope="module")
def unknown_latency_run(tmp_path_factory):
    sc = make_scenario("short")
    sc.sensing.model = "errors"
    sc.sensing.video_latency_s = (0.18, 0.18)
    out = tmp_path_factory.mktemp("sensing")
    run = run_simulation(sc, out, seed=3, mode="dynamics")
    return run, read_record(out / "record.mcap")


def test_the_session_measures_the_video_latency_it_is_not_told(unknown_latency_run):
    run, data = unknown_latency_run
    lat = data.messages("/session/latency")
    assert lat, "no latency estimate recorded"
    last = lat[-1][1]
    assert last["trusted"] and last["used_s"] == last["estimate_s"]
    assert abs(last["estimate_s"] - 0.18) <= 0.010
    # The session started from its nominal guess, not from the truth.
    assert lat[0][1]["used_s"] == pytest.approx(0.15)


def test_with_the_errors_the_ugv_stays_in_view(unknown_latency_run):
    run, data = unknown_latency_run
    m = record_metrics(data)
    # A few frames may miss it right after take-off: the autopilot holds its
    # barometric altitude, so the true one (and the footprint) can be a little lower.
    assert m["in_view_fraction"] >= 0.99
    assert not any("UGV lost" in m.get("message", "") for _, m in data.messages("/log"))
    assert m["detected_fraction"] >= 0.99


def test_on_a_gimbal_the_camera_is_level_and_detections_use_its_attitude(tmp_path):
    sc = make_scenario("short")
    sc.camera.gimbal = True
    run = run_simulation(sc, tmp_path, seed=0, mode="dynamics")
    data = read_record(tmp_path / "record.mcap")
    assert run.result.reason == "route complete"
    assert record_metrics(data)["in_view_fraction"] == 1.0
    assert run.result.summary["uav_link"]["gimbal"] > 0
    truth = [m for _, m in data.messages("/sim/truth")]
    est = [m for _, m in data.messages("/session/estimate")]
    # The airframe tilts by degrees to follow the UGV; what the session de-rotated by
    # (the gimbal's report) stays within a fraction of that.
    uav_tilt = max(max(abs(m["uav_att"][0]), abs(m["uav_att"][1])) for m in truth)
    used = max(max(abs(m["roll"]), abs(m["pitch"])) for m in est)
    assert uav_tilt > math.radians(1.0)
    assert used < 0.25 * uav_tilt


def test_through_mavlink_the_errors_are_on_and_the_latency_is_found_on_the_links_clock(tmp_path):
    sc = make_scenario("short")
    sc.sensing.video_latency_s = (0.16, 0.16)
    run_simulation(sc, tmp_path, seed=2, mode="dynamics", duration_s=30.0,
                   rig_options={"uav_link": "mavlink"})
    data = read_record(tmp_path / "record.mcap")
    m = record_metrics(data)
    assert data.meta["sensing"] and data.meta["uav_link"] == "mavlink"  # "auto": on
    # The vehicle sends each reading attitude_latency_s after its instant: TIMESYNC
    # maps its clock all the same (an arrival-time fit would place attitude that late),
    # so the latency is found against the true timeline.
    assert abs(m["attitude_clock_error_ms"]) < 2.0
    assert m["latency_trusted"]
    assert m["latency_estimate_error_ms"] <= 10.0
    assert m["in_view_fraction"] >= 0.99
