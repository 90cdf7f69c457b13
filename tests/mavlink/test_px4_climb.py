"""PX4's own vertical limits in the link's climb law, against the simulated PX4 over
real loopback sockets: MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX (the accelerations the climb
is planned to brake with), MPC_Z_VEL_MAX_UP / _DN (the climb-rate caps) and
MPC_THR_HOVER, read off the wire with PARAM_REQUEST_READ.  Measured from the
setpoints the vehicle received and the simulated airframe's true height."""

from __future__ import annotations

import math

import pytest

from ground.links.mavlink import PX4_VERTICAL_DEFAULTS, MavlinkUavLink, climb_rate_for

FACTOR = MavlinkUavLink.CLIMB_ACCEL_FACTOR


def test_climb_law_brakes_a_descent_with_its_own_acceleration():
    # Up: 0.5 m/s^2 (linear within 0.5 m); down: 1.0 m/s^2 (linear within 1 m).
    assert climb_rate_for(2.0, 1.0, 0.5, 3.0, 3.0, 1.0) == pytest.approx(math.sqrt(1.75))
    assert climb_rate_for(-2.0, 1.0, 0.5, 3.0, 3.0, 1.0) == pytest.approx(-math.sqrt(3.0))
    assert climb_rate_for(-0.8, 1.0, 0.5, 3.0, 3.0, 1.0) == pytest.approx(-0.8)
    # Without accel_down it is ArduCopter's one WPNAV_ACCEL_Z both ways.
    assert climb_rate_for(-2.0, 1.0, 0.5, 3.0, 3.0) == -climb_rate_for(2.0, 1.0, 0.5, 3.0, 3.0)


def fly_velocity(pair_factory, params: dict, legs=((5.0, 8.0), (1.0, 7.0))):
    """Velocity output on the simulated PX4: climb to / descend to each (z, seconds);
    (error to the target in m, commanded climb in m/s) of every setpoint received."""
    p = pair_factory("px4", "udp", output="velocity", vehicle_options={"params": params})
    asked = {m.param_id for _, m in p.received("PARAM_REQUEST_READ")}
    p.link.start_flight(p.clock.t, legs[0][0])
    asked |= {m.param_id for _, m in p.received("PARAM_REQUEST_READ")}
    assert set(PX4_VERTICAL_DEFAULTS) <= asked          # read off the wire
    height: dict[float, tuple[float, float]] = {}
    out = []
    for z, seconds in legs:
        t0 = p.clock.t

        def command(t, z=z):
            height[round(t, 6)] = (z, p.quad.z)
            p.link.send_velocity_target(t, 0.0, 0.0, 0.0, z)

        p.run(seconds, command)
        for t, m in p.received("SET_POSITION_TARGET_LOCAL_NED"):
            if t >= t0 - 1e-9 and round(t, 6) in height:
                z_d, z_true = height[round(t, 6)]
                out.append((z_d - z_true, -m.vz))       # NED down -> climb up
        height.clear()
    return out


def braking_bound(error: float, accel: float, margin: float = 0.1) -> float:
    """The climb rate from which ``accel`` stops within ``error`` (+ the altitude the
    link's 25 Hz LOCAL_POSITION_NED can lag behind the truth)."""
    return math.sqrt(2.0 * accel * (abs(error) + margin)) + 0.02


def test_px4_climb_uses_the_vehicles_vertical_limits(pair_factory):
    d = PX4_VERTICAL_DEFAULTS
    # Each parameter set so that the law with it ignored (PX4's default in its place,
    # or the climb's acceleration used for the descent) breaks a bound below.
    runs = {"defaults": {},
            "slow climb": {"MPC_ACC_UP_MAX": 2.0, "MPC_Z_VEL_MAX_UP": 2.5},
            "slow descent": {"MPC_ACC_UP_MAX": 6.0, "MPC_ACC_DOWN_MAX": 2.0,
                             "MPC_Z_VEL_MAX_DN": 3.0}}
    flown = {name: fly_velocity(pair_factory, prm) for name, prm in runs.items()}
    for name, run in flown.items():
        prm = {**d, **runs[name]}
        climbs = [v for e, v in run if e > 0.0]
        descents = [-v for e, v in run if e < 0.0]
        assert climbs and descents
        # Never faster than the vehicle's MPC_Z_VEL_MAX_UP / _DN...
        assert max(climbs) <= prm["MPC_Z_VEL_MAX_UP"] + 1e-3, name
        assert max(descents) <= prm["MPC_Z_VEL_MAX_DN"] + 1e-3, name
        # ...and never faster than the speed from which CLIMB_ACCEL_FACTOR of its
        # MPC_ACC_UP_MAX (climbing) or MPC_ACC_DOWN_MAX (descending) stops at the target.
        for e, v in run:
            acc = FACTOR * (prm["MPC_ACC_UP_MAX"] if e > 0 else prm["MPC_ACC_DOWN_MAX"])
            assert abs(v) <= braking_bound(e, acc), (name, e, v, acc)
    # The caps are reached: 3 m/s up and 1.5 m/s down by default, 2.5 m/s up when set;
    # with MPC_Z_VEL_MAX_DN 3 the descent goes beyond PX4's default 1.5 m/s.
    up = {name: max(v for e, v in run if e > 0) for name, run in flown.items()}
    down = {name: max(-v for e, v in run if e < 0) for name, run in flown.items()}
    assert up["defaults"] == pytest.approx(d["MPC_Z_VEL_MAX_UP"], abs=1e-3)
    assert down["defaults"] == pytest.approx(d["MPC_Z_VEL_MAX_DN"], abs=1e-3)
    assert up["slow climb"] == pytest.approx(2.5, abs=1e-3)
    assert down["slow descent"] > d["MPC_Z_VEL_MAX_DN"] + 0.5
    # A lower MPC_ACC_UP_MAX changes the commands measurably: the default vehicle's
    # climb breaks the slow-climb vehicle's braking bound.
    assert any(e > 0 and v > braking_bound(e, FACTOR * 2.0) + 0.1 for e, v in flown["defaults"])


def test_px4_thrust_climb_is_capped_settles_and_centres_on_hover_thrust(pair_factory):
    """Attitude output (real thrust): the ground-side loop climbs no faster than the
    vehicle's MPC_Z_VEL_MAX_UP, settles on the target without overshoot, and its
    thrust at rest is the MPC_THR_HOVER the vehicle answered."""
    p = pair_factory("px4", "udp", vehicle_options={"params": {"MPC_Z_VEL_MAX_UP": 1.5}})
    hover = p.vehicle.params["MPC_THR_HOVER"]
    assert abs(hover - PX4_VERTICAL_DEFAULTS["MPC_THR_HOVER"]) > 0.05   # not the default
    p.link.start_flight(p.clock.t, 5.0)
    first = [m.thrust for _, m in p.received("SET_ATTITUDE_TARGET")]
    assert first and first[0] == pytest.approx(hover, abs=0.01)       # on the ground, at rest
    vz, z = [], []

    def command(t):
        p.link.send_attitude_target(t, 0.0, 0.0, 0.0, 5.0)
        vz.append(p.quad.vz)
        z.append(p.quad.z)

    p.run(10.0, command)
    assert 1.35 < max(vz) < 1.5 * 1.1          # the cap, not PX4's default 3 m/s
    assert max(z) < 5.1                        # no overshoot
    assert z[-1] == pytest.approx(5.0, abs=0.05)
