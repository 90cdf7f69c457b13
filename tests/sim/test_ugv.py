"""The differential-drive UGV: kinematics, yaw sign, wheel lag, speed limit, slip."""

import math

import pytest

from ground.sim.scenario import load_scenario
from ground.sim.ugv import DiffDrive


def run(ugv: DiffDrive, vl: float, vr: float, seconds: float, dt: float = 0.01) -> None:
    ugv.command(vl, vr)
    for _ in range(int(round(seconds / dt))):
        ugv.step(dt)


def test_straight_line_along_heading():
    for yaw in (0.0, math.pi / 2, -2.5):
        ugv = DiffDrive(1.0, 2.0, yaw, tau=0.0)
        run(ugv, 0.3, 0.3, 2.0)
        assert ugv.x == pytest.approx(1.0 + 0.6 * math.cos(yaw), abs=1e-9)
        assert ugv.y == pytest.approx(2.0 + 0.6 * math.sin(yaw), abs=1e-9)
        assert ugv.yaw == pytest.approx(yaw, abs=1e-12)


def test_turn_in_place_is_ccw_when_right_wheel_forward():
    ugv = DiffDrive(0.0, 0.0, 0.0, track_width=0.2, tau=0.0)
    run(ugv, -0.1, 0.1, 1.0)          # r = (vR - vL) / W = 1 rad/s
    assert ugv.yaw == pytest.approx(1.0, abs=1e-9)
    assert math.hypot(ugv.x, ugv.y) < 1e-12
    assert ugv.yaw_rate == pytest.approx(1.0)
    run(ugv, 0.1, -0.1, 2.0)
    assert ugv.yaw == pytest.approx(-1.0, abs=1e-9)


def test_faster_right_wheel_turns_left_on_an_exact_arc():
    # heading east, right wheel faster: the robot curves north (left, CCW)
    ugv = DiffDrive(0.0, 0.0, 0.0, track_width=0.2, tau=0.0)
    vl, vr = 0.2, 0.3
    run(ugv, vl, vr, 3.0, dt=0.05)
    u, r = (vl + vr) / 2, (vr - vl) / 0.2
    rad = u / r
    th = r * 3.0
    assert ugv.y > 0.0
    assert ugv.x == pytest.approx(rad * math.sin(th), abs=1e-9)
    assert ugv.y == pytest.approx(rad * (1 - math.cos(th)), abs=1e-9)
    assert ugv.yaw == pytest.approx(th, abs=1e-9)


def test_yaw_wraps_to_minus_pi_pi():
    ugv = DiffDrive(0.0, 0.0, 3.0, tau=0.0)
    run(ugv, -0.1, 0.1, 1.0)
    assert -math.pi < ugv.yaw <= math.pi
    assert ugv.yaw == pytest.approx(4.0 - 2 * math.pi, abs=1e-9)


def test_first_order_lag_time_constant():
    ugv = DiffDrive(tau=0.05)
    ugv.command(0.4, 0.4)
    for _ in range(50):               # one time constant in 1 ms steps
        ugv.step(0.001)
    assert ugv.v_left == pytest.approx(0.4 * (1 - math.exp(-1)), rel=1e-9)
    for _ in range(450):
        ugv.step(0.001)
    assert ugv.speed == pytest.approx(0.4, rel=1e-3)
    # the lag is exact: step size does not change the response
    coarse = DiffDrive(tau=0.05)
    coarse.command(0.4, 0.4)
    for _ in range(5):
        coarse.step(0.01)
    fine = DiffDrive(tau=0.05)
    fine.command(0.4, 0.4)
    for _ in range(50):
        fine.step(0.001)
    assert coarse.v_left == pytest.approx(fine.v_left, rel=1e-12)
    assert coarse.x == pytest.approx(fine.x, rel=2e-2)


def test_wheel_speed_limit_clamps_commands():
    ugv = DiffDrive(vmax=0.5, tau=0.0)
    ugv.command(2.0, -3.0)
    assert (ugv.cmd_left, ugv.cmd_right) == (0.5, -0.5)
    ugv.step(0.01)
    assert (ugv.v_left, ugv.v_right) == (0.5, -0.5)


def test_slip_is_seeded_noise():
    def drive(seed):
        u = DiffDrive(tau=0.05, slip=0.1, seed=seed)
        run(u, 0.3, 0.3, 3.0)
        return u.state()[:3]
    a, b, c = drive(1), drive(1), drive(2)
    assert a == b
    assert a != c
    clean = DiffDrive(tau=0.05)
    run(clean, 0.3, 0.3, 3.0)
    assert abs(a[2]) > 1e-4 and clean.yaw == 0.0    # slip makes it veer
    assert a[0] == pytest.approx(clean.x, rel=0.1)  # but on average drives the same


def test_from_scenario_and_markers():
    sc = load_scenario("paper")
    ugv = DiffDrive.from_scenario(sc)
    assert ugv.pose == (-8.0, -8.0, 0.0)
    assert ugv.track_width == sc.ugv.track_width and ugv.vmax == sc.ugv.max_wheel_speed
    assert ugv.tau == sc.ugv.wheel_lag_s
    ugv.yaw = math.pi / 2
    rc, rh = ugv.markers()
    assert rc == (-8.0, -8.0)
    assert rh == pytest.approx((-8.0, -8.0 + sc.ugv.marker_spacing))


def test_rejects_nonsense_geometry():
    with pytest.raises(ValueError):
        DiffDrive(track_width=0.0)
