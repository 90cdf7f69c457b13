"""The quadcopter: Bouabdallah model signs (ground.core.frames), hover, take-off and
altitude step, attitude and yaw tracking, the mixer and rotor saturation."""

import math

import pytest

from ground.sim.quad import G, Quadcopter
from ground.sim.scenario import load_scenario


def hovering(**kw) -> Quadcopter:
    q = Quadcopter(0.0, 0.0, 3.0, **kw)
    q.set_hover()
    q.command(0.0, 0.0, 0.0, 3.0)
    return q


def fly(q: Quadcopter, seconds: float, dt: float = 0.01) -> None:
    for _ in range(int(round(seconds / dt))):
        q.step(dt)


def test_hover_holds_position():
    q = hovering()
    fly(q, 5.0)
    assert q.position == pytest.approx((0.0, 0.0, 3.0), abs=1e-9)
    assert q.rotor_speeds == pytest.approx((q.hover_omega,) * 4, rel=1e-9)
    # 4 b Omega^2 = m g at the paper's parameters: Omega ~ 514 rad/s
    assert 4 * 1.3e-5 * q.hover_omega ** 2 == pytest.approx(1.4 * G)


def test_positive_pitch_accelerates_forward_positive_roll_right():
    q = hovering()
    q.command(0.0, math.radians(5), 0.0, 3.0)
    fly(q, 1.0)
    vx, vy, _ = q.velocity
    assert vx > 0.3 and abs(vy) < 1e-6
    q = hovering()
    q.command(math.radians(5), 0.0, 0.0, 3.0)
    fly(q, 1.0)
    vx, vy, _ = q.velocity
    assert vy < -0.3 and abs(vx) < 1e-6


def test_pitch_moves_along_the_nose_when_yawed():
    q = Quadcopter(0.0, 0.0, 3.0, yaw=math.pi / 2)   # nose north
    q.set_hover()
    q.command(0.0, math.radians(5), math.pi / 2, 3.0)
    fly(q, 1.0)
    vx, vy, _ = q.velocity
    assert vy > 0.3 and abs(vx) < 1e-3
    q = Quadcopter(0.0, 0.0, 3.0, yaw=math.pi / 2)
    q.set_hover()
    q.command(math.radians(5), 0.0, math.pi / 2, 3.0)   # roll right = east
    fly(q, 1.0)
    vx, vy, _ = q.velocity
    assert vx > 0.3 and abs(vy) < 1e-3


def test_horizontal_acceleration_matches_the_papers_equation():
    # a_x = (U1/m) cos(phi) sin(theta) at psi = 0, with U1 ~ m g / (cos phi cos theta)
    q = hovering()
    phi, th = math.radians(4), math.radians(6)
    q.phi, q.theta = phi, th
    q.command(phi, th, 0.0, 3.0)
    q.step(0.01)
    fly(q, 0.5)
    v0 = q.velocity
    fly(q, 0.5)
    v1 = q.velocity
    ax, ay = (v1[0] - v0[0]) / 0.5, (v1[1] - v0[1]) / 0.5
    u1m = G / (math.cos(phi) * math.cos(th))
    assert ax == pytest.approx(u1m * math.cos(phi) * math.sin(th), rel=2e-3)
    assert ay == pytest.approx(-u1m * math.sin(phi), rel=2e-3)


def test_mixer_signs_positive_roll_lifts_the_left_rotor_positive_pitch_the_rear():
    q = hovering()
    q.command(math.radians(10), 0.0, 0.0, 3.0)
    q.step(0.005)
    front, right, rear, left = q.rotor_speeds
    assert left > right and front == pytest.approx(rear)
    assert q.p > 0.0
    q = hovering()
    q.command(0.0, math.radians(10), 0.0, 3.0)
    q.step(0.005)
    front, right, rear, left = q.rotor_speeds
    assert rear > front and left == pytest.approx(right)
    assert q.q > 0.0


def test_takeoff_and_altitude_step():
    sc = load_scenario("paper")
    q = Quadcopter.from_scenario(sc)
    assert q.position == (-6.0, -9.0, 0.0)
    fly(q, 2.0)                      # z_d still 0: it rests on the ground
    assert q.z == 0.0 and q.on_ground
    q.command(0.0, 0.0, 0.0, sc.uav.hover_altitude)
    zs = []
    for _ in range(800):
        q.step(0.01)
        zs.append(q.z)
    assert max(zs) < 3.0 * 1.02                       # no real overshoot
    t90 = next(i for i, z in enumerate(zs) if z > 2.7) * 0.01
    assert 1.0 < t90 < sc.limits.takeoff_s             # climbs in the take-off window
    assert q.z == pytest.approx(3.0, abs=0.01)
    assert (q.x, q.y) == pytest.approx((-6.0, -9.0), abs=1e-6)
    q.command(0.0, 0.0, 0.0, 4.0)                       # altitude step up
    fly(q, 6.0)
    assert q.z == pytest.approx(4.0, abs=0.01)


def test_attitude_tracking_and_return_to_level():
    q = hovering()
    q.command(math.radians(10), math.radians(-8), 0.0, 3.0)
    hist = []
    for _ in range(100):
        q.step(0.01)
        hist.append(q.attitude)
    roll, pitch, _ = q.attitude
    assert roll == pytest.approx(math.radians(10), abs=math.radians(0.2))
    assert pitch == pytest.approx(math.radians(-8), abs=math.radians(0.2))
    assert max(h[0] for h in hist) < math.radians(10) * 1.05    # well damped
    t_rise = next(i for i, h in enumerate(hist) if h[0] > math.radians(9)) * 0.01
    assert t_rise < 0.4                                          # much faster than the servo
    q.command(0.0, 0.0, 0.0, 3.0)
    fly(q, 1.0)
    assert max(abs(a) for a in q.attitude[:2]) < math.radians(0.1)


def test_tilt_command_is_clamped_and_rotors_saturate():
    q = hovering(max_tilt=math.radians(30))
    q.command(math.radians(80), 0.0, 0.0, 3.0)
    fly(q, 1.0)
    assert q.phi == pytest.approx(math.radians(30), abs=math.radians(1))
    q = hovering(omega_max=600.0)
    q.command(0.0, 0.0, 0.0, 10.0)
    q.step(0.005)
    assert max(q.rotor_speeds) <= 600.0 + 1e-9


def test_yaw_tracking_within_its_small_authority():
    q = hovering()
    q.command(0.0, 0.0, math.radians(20), 3.0)
    fly(q, 8.0)
    assert q.psi == pytest.approx(math.radians(20), abs=math.radians(2))
    assert q.z == pytest.approx(3.0, abs=0.01)


def test_substeps_converge():
    def run(sub):
        q = hovering(substep=sub)
        q.command(math.radians(5), math.radians(3), 0.0, 3.0)
        fly(q, 2.0)
        return q.position
    a, b = run(0.005), run(0.0005)
    assert a == pytest.approx(b, abs=0.02)


def test_gyroscopic_term_couples_roll_rate_into_pitch():
    # A yaw demand unbalances the rotor spins (Omega_r = O2 + O4 - O1 - O3 > 0); with a
    # roll rate p the rotors' momentum then gives the pitch acceleration -Jr Omega_r p / Iy.
    def one_step(jr):
        q = hovering(jr=jr)
        q.p = 1.0
        q.kp_att = q.kd_att = 0.0     # no roll/pitch torque from the controller
        q.command(0.0, 0.0, 1.0, 3.0)
        q.step(0.001)
        return q
    a, b = one_step(0.0), one_step(6e-7)
    o1, o2, o3, o4 = b.rotor_speeds
    om_r = o2 + o4 - o1 - o3
    assert om_r > 100.0
    assert a.q == pytest.approx(0.0, abs=1e-12)
    assert b.q == pytest.approx(-6e-7 * om_r * 1.0 / 0.02616 * 0.001, rel=1e-6)


def test_attitude_response_does_not_depend_on_the_arm_length():
    # The table's 1 m arm vs a plausible 0.25 m: the inner loop commands angular
    # accelerations, so without rotor saturation the response is the same (up to the
    # tiny gyroscopic term and the yaw headroom, which depend on the rotor speeds).
    def response(arm):
        q = hovering(arm=arm)
        q.command(math.radians(12), math.radians(-6), 0.0, 3.0)
        out, spread = [], 0.0
        for _ in range(60):
            q.step(0.01)
            out.extend(q.attitude + q.position)
            o1, o2, o3, o4 = q.rotor_speeds
            spread = max(spread, abs(o4 * o4 - o2 * o2))     # the roll torque / (l b)
        return out, spread
    (a, spread_a), (b, spread_b) = response(1.0), response(0.25)
    assert a == pytest.approx(b, abs=1e-3)    # rad and m
    assert a[-6] == pytest.approx(math.radians(12), abs=math.radians(0.5))
    # the short arm needs 4x the rotor imbalance for the same torque
    assert spread_b == pytest.approx(4.0 * spread_a, rel=0.01)
