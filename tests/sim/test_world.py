"""World: determinism with a seed, and dynamics-only closed loops with the firmware's
own fixed-point law on true d/alpha: waypoints in every quadrant (also behind the
UGV), the UAV converging from offsets in every direction, and the paper's claim
e_X = d cos(alpha) - L decaying with time constant 1/K."""

import dataclasses
import math

import numpy as np
import pytest

from ground.sim.bench import dynamics_realtime_factor, render_ms, run_dynamics, setpoint_wire
from ground.sim.scenario import load_scenario
from ground.sim.world import World


def test_world_bundles_time_and_both_robots():
    w = World("paper", seed=1)
    assert w.t == 0.0 and w.ugv.pose == (-8.0, -8.0, 0.0) and w.uav.position == (-6.0, -9.0, 0.0)
    w.uav.command(0.0, 0.0, 0.0, 3.0)
    w.ugv.command(0.2, 0.2)
    for _ in range(100):
        w.step()
    assert w.t == pytest.approx(1.0)
    assert w.ugv.x > -8.0 and w.uav.z > 0.3
    img = w.render()
    assert img.shape == (480, 640, 3)
    assert w.render_ugv_view().shape == (240, 320, 3)


def _noisy(sc):
    return dataclasses.replace(sc, noise=dataclasses.replace(sc.noise, wheel_slip=0.05))


def test_same_seed_same_run_other_seed_other_run():
    sc = _noisy(load_scenario("short"))
    def go(seed):
        w = World(sc, seed)
        w.uav.command(0.05, -0.05, 0.0, 3.0)
        frames = []
        for i in range(300):
            w.ugv.command(0.3, 0.25)
            w.step()
            if i % 100 == 0:
                frames.append(w.render())
        return w.state(), frames
    (s1, f1), (s2, f2), (s3, f3) = go(7), go(7), go(8)
    assert s1 == s2 and all(np.array_equal(a, b) for a, b in zip(f1, f2))
    assert s1 != s3 and not np.array_equal(f1[-1], f3[-1])


def test_paper_route_completes_in_dynamics_only_mode():
    sc = load_scenario("paper")
    run = run_dynamics(sc, trace_period=0.1)
    assert run.all_reached and run.waypoints_total == 4
    times = [t for _, t in run.reached]
    assert times == sorted(times) and times[-1] < sc.limits.duration_s
    tr = {k: np.array(v) for k, v in run.trace.items()}
    # the UAV keeps the UGV near its nadir once it has caught up
    after = tr["t"] > sc.limits.takeoff_s + 10
    off = np.hypot(tr["ugv_x"] - tr["uav_x"], tr["ugv_y"] - tr["uav_y"])[after]
    assert off.max() < 0.3
    assert np.abs(tr["uav_z"][after] - 3.0).max() < 0.05
    tilt = np.degrees(np.maximum(np.abs(tr["roll"]), np.abs(tr["pitch"])))
    assert tilt.max() <= sc.gains.max_tilt_deg + 0.5


@pytest.mark.parametrize("dx, dy", [(2.0, 1.5), (-2.0, 1.5), (-2.0, -1.5), (2.0, -1.5), (-2.5, 0.0)])
def test_ugv_reaches_a_waypoint_in_every_quadrant(dx, dy):
    sc = load_scenario("short")
    x0, y0 = sc.ugv.start
    run = run_dynamics(sc, waypoints=[(x0 + dx, y0 + dy)], seconds=80.0, uav_follows=False)
    assert run.all_reached, (dx, dy)
    ugv = run.world.ugv
    assert math.hypot(ugv.x - (x0 + dx), ugv.y - (y0 + dy)) < sc.route.reach_distance


@pytest.mark.parametrize("ang", range(0, 360, 45))
def test_uav_converges_from_every_direction(ang):
    sc = load_scenario("short")
    sc = dataclasses.replace(sc, uav=dataclasses.replace(
        sc.uav, start=(sc.ugv.start[0] + 1.5 * math.cos(math.radians(ang)),
                       sc.ugv.start[1] + 1.5 * math.sin(math.radians(ang))),
        start_z=3.0))
    sc = dataclasses.replace(sc, limits=dataclasses.replace(sc.limits, takeoff_s=0.0))
    run = run_dynamics(sc, waypoints=[], seconds=10.0, stop_when_done=False, trace_period=0.05)
    tr = {k: np.array(v) for k, v in run.trace.items()}
    off = np.hypot(tr["ugv_x"] - tr["uav_x"], tr["ugv_y"] - tr["uav_y"])
    assert off[0] == pytest.approx(1.5, abs=1e-6)
    assert off[-1] < 0.02
    assert np.all(np.diff(off[tr["t"] > 0.5]) < 1e-3)   # no overshoot or limit cycle


def test_error_decays_with_time_constant_one_over_k():
    sc = load_scenario("paper")
    run = run_dynamics(sc, trace_period=0.02)
    tr = {k: np.array(v) for k, v in run.trace.items()}
    e_x = tr["d"] * np.cos(tr["alpha"]) - sc.gains.L
    taus = []
    for i in range(len(sc.route.waypoints)):
        leg = (tr["wp"] == i) & (tr["t"] >= sc.limits.takeoff_s)
        t, e = tr["t"][leg], e_x[leg]
        # unsaturated, aligned part: |alpha| small, well below the start value
        use = (np.abs(tr["alpha"][leg]) < 0.05) & (e < 0.8 * sc.ugv.max_wheel_speed / sc.gains.K) & (e > 0.1)
        slope = np.polyfit(t[use], np.log(e[use]), 1)[0]
        taus.append(-1.0 / slope)
    for tau in taus:
        assert tau == pytest.approx(1.0 / sc.gains.K, rel=0.05)


def test_setpoint_wire_saturates():
    assert setpoint_wire(1.2345, -0.5) == (1234 + 1 if round(1234.5) == 1235 else 1234, -5000)
    assert setpoint_wire(100.0, 4.0) == (65535, 31416)
    assert setpoint_wire(-1.0, -4.0) == (0, -31416)


def test_bench_figures_run():
    from ground.sim.bench import figures
    f = figures(0.2, 2)
    assert set(f) == {"realtime_factor_dynamics", "render_ms_640x480"}
    assert all(v > 0 for v in f.values())
    rtf = dynamics_realtime_factor(0.5)
    ms = render_ms(64, 48, 2)
    assert rtf > 0.0 and math.isfinite(rtf)
    assert ms > 0.0 and math.isfinite(ms)
