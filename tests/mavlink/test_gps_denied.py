"""GPS-denied flight (the paper's setting) through MAVLink: no EKF origin, so no
LOCAL_POSITION_NED; the link climbs to and holds the hover altitude on the barometer
(SCALED_PRESSURE) or a downward rangefinder (DISTANCE_SENSOR), in GUIDED_NOGPS, against
the simulated ArduCopter over real loopback sockets.  Measured from the wire and from
the simulated airframe's true height, not from the link's own numbers."""

from __future__ import annotations

import json
import statistics

import pytest

from ground.errors import LinkError
from ground.links.mavlink import (baro_height, climb_rate_for, mavlink, pressure_altitude,
                                  rangefinder_height)
from ground.sim.mavlink_vehicle import MavlinkVehicle, pressure_at_altitude
from ground.sim.quad import Quadcopter
from ground.sim.scenario import SensingConfig
from ground.sim.sensing import UavSensing

from .conftest import uav_status

SCALED_PRESSURE = mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE


def baro_sensing(seed: int = 3, **kw) -> UavSensing:
    """A barometer with noise and drift (the other errors as in the scenarios)."""
    cfg = dict(model="errors", baro_noise_m=0.05, baro_drift_m=0.2, baro_drift_tau_s=120.0)
    cfg.update(kw)
    return UavSensing(SensingConfig(**cfg), seed=seed)


def true_z(p, seconds: float, z: float, every: float = 0.1) -> list[float]:
    """Fly ``seconds`` holding ``z``; the airframe's true height every ``every`` s."""
    out = []
    for _ in range(int(round(seconds / every))):
        p.run(every, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.3, z))
        out.append(p.quad.z)
    return out


def test_pressure_height_matches_arducopter_sitl():
    # ArduCopter 4.7 SITL, GPS1_TYPE 0 (tools/sitl_check.py --gps-denied): 945.0283 hPa
    # on the ground, 944.5149 hPa in the hover, GLOBAL_POSITION_INT.relative_alt 4.523 m
    # (AP_Baro's own 1976-atmosphere height above its ground pressure).
    assert baro_height(944.514892578125, 945.0282592773438) == pytest.approx(4.523, abs=0.005)
    assert pressure_altitude(pressure_at_altitude(584.0)) == pytest.approx(584.0, abs=1e-6)
    assert pressure_altitude(1013.25) == 0.0
    assert rangefinder_height(5.0, 0.0, 0.0) == 5.0
    assert rangefinder_height(2.0, 0.3, -0.2) == pytest.approx(2.0 * 0.955336 * 0.980067, rel=1e-5)


def test_climb_law_is_arducopters_sqrt_controller():
    # gain 1/s, 0.5 m/s^2: linear within 0.5 m, then the speed that brakes at 0.5 m/s^2.
    assert climb_rate_for(0.3, 1.0, 0.5, 2.5, 1.5) == pytest.approx(0.3)
    assert climb_rate_for(2.0, 1.0, 0.5, 2.5, 1.5) == pytest.approx((2 * 0.5 * 1.75) ** 0.5)
    assert climb_rate_for(-2.0, 1.0, 0.5, 2.5, 1.5) == pytest.approx(-(2 * 0.5 * 1.75) ** 0.5)
    assert climb_rate_for(40.0, 1.0, 0.5, 2.5, 1.5) == 2.5          # WPNAV_SPEED_UP
    assert climb_rate_for(-40.0, 1.0, 0.5, 2.5, 1.5) == -1.5        # WPNAV_SPEED_DN
    # Continuous where the two branches meet.
    assert climb_rate_for(0.5 + 1e-9, 1.0, 0.5, 2.5, 1.5) == pytest.approx(0.5, abs=1e-6)


def test_baro_only_takeoff_and_hold_in_guided_nogps(pair_factory):
    p = pair_factory("ardupilot", "udp",
                     vehicle_options={"gps": False, "sensing": baro_sensing()})
    link = p.link
    asked = {int(m.param1): m.param2 for _, m in p.received("COMMAND_LONG")
             if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert asked[SCALED_PRESSURE] == pytest.approx(50000.0)     # 20 Hz
    p.run(1.5)
    assert link.latest_position is None and "LOCAL_POSITION_NED" not in link.rates
    assert link.altitude_source == "SCALED_PRESSURE"
    link.start_flight(p.clock.t, 3.0)
    assert p.vehicle.mode == "GUIDED_NOGPS" and p.vehicle.fc.armed
    climb = true_z(p, 8.0, 3.0)
    assert max(climb) < 3.6                                      # no runaway climb
    hold = true_z(p, 6.0, 3.0)
    # The true height holds 3 m within the baro's errors (0.05 m noise, a drift that
    # moves little in 15 s against its 120 s correlation time).
    assert statistics.mean(hold) == pytest.approx(3.0, abs=0.15)
    assert statistics.pstdev(hold) < 0.1
    _, m = p.received("SET_ATTITUDE_TARGET")[-1]
    assert 0.4 < m.thrust < 0.6                                  # about 0.5: holding
    # What ArduCopter would put in GLOBAL_POSITION_INT without an origin.
    g = link.global_pos
    assert (g.lat, g.lon, g.alt) == (0, 0, 0) and g.relative_alt == pytest.approx(3000, abs=250)


def test_stale_baro_never_drives_the_climb(pair_factory):
    p = pair_factory("ardupilot", "tcp",
                     vehicle_options={"gps": False, "sensing": baro_sensing(seed=5)})
    p.run(1.5)
    p.link.start_flight(p.clock.t, 2.0)
    true_z(p, 8.0, 2.0)
    z_before = p.quad.z
    # The barometer stops reporting (a failed sensor, a stream that dies): the link
    # must not keep climbing on the last value.  Then it asks for 4 m.
    p.vehicle.intervals.pop(SCALED_PRESSURE)
    p.run(0.6, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.3, 2.0))
    assert p.link.altitude_source == "none"
    n0 = len(p.received("SET_ATTITUDE_TARGET"))
    zs = true_z(p, 3.0, 4.0)
    thrusts = [m.thrust for _, m in p.received("SET_ATTITUDE_TARGET")[n0:]]
    assert len(thrusts) > 100 and all(th == 0.5 for th in thrusts)   # hold, no climb
    assert max(zs) - z_before < 0.15
    # The baro back: it climbs to the new altitude.
    p.vehicle.intervals[SCALED_PRESSURE] = 0.05
    assert max(true_z(p, 5.0, 4.0)) > 3.7


def test_rangefinder_is_preferred_to_the_barometer(pair_factory):
    # A baro that drifts by metres: holding on it would leave the true height off;
    # the rangefinder (in range once off the ground) holds the true 3 m.
    p = pair_factory("ardupilot", "udp", vehicle_options={
        "gps": False, "rangefinder_max_m": 20.0,
        "sensing": baro_sensing(seed=11, baro_drift_m=3.0, baro_drift_tau_s=5.0)})
    p.run(1.5)
    # On the ground the rangefinder reads below its 20 cm minimum: the baro it is.
    assert p.link.altitude_source == "SCALED_PRESSURE"
    p.link.start_flight(p.clock.t, 3.0)
    true_z(p, 8.0, 3.0)
    assert p.link.altitude_source == "DISTANCE_SENSOR"
    hold = true_z(p, 4.0, 3.0)
    assert statistics.mean(hold) == pytest.approx(3.0, abs=0.1)
    baro = p.link.altitude_reading("SCALED_PRESSURE")
    assert abs(baro.z - p.quad.z) > 0.3       # the baro alone would have been off


def test_no_altitude_at_all_is_one_clear_error(pair_factory):
    p = pair_factory("ardupilot", "udp", vehicle_options={"gps": False})
    p.vehicle.intervals.pop(SCALED_PRESSURE, None)
    p.link.POSITION_WAIT_S = 1.0
    p.run(1.0)
    with pytest.raises(LinkError) as err:
        p.link.start_flight(p.clock.t, 3.0)
    assert "reports no altitude" in str(err.value) and "no SCALED_PRESSURE" in str(err.value)
    assert not p.vehicle.fc.armed


def test_uav_status_on_a_vehicle_without_gps_says_which_altitude_source():
    """`agc uav status` against a live fake ArduCopter without GPS: exit 0, no position,
    no EKF position, ATTITUDE streaming, the barometer as the altitude."""
    r = uav_status(2.0, gps=False)
    assert r.exit_code == 0, r.output
    st = json.loads(r.output.strip().splitlines()[-1])
    assert st["position_m"] is None and st["ekf_position_ok"] is False
    assert st["stream_hz"]["ATTITUDE"] > 0   # measured under load: only that it streams
    assert st["altitude_source"] == "SCALED_PRESSURE"
    assert st["altitude_m"] == pytest.approx(0.0, abs=0.05)
    assert st["ground_pressure_hpa"] == pytest.approx(pressure_at_altitude(150.0), abs=0.01)
    row = [x for x in r.output.splitlines() if x.startswith("altitude")][0]
    assert "from SCALED_PRESSURE (barometer above" in row


def test_preflight_names_the_altitude_source_or_fails(pair_factory):
    from ground.mission.preflight import Checklist, check_mavlink

    p = pair_factory("ardupilot", "udp", vehicle_options={"gps": False})
    p.run(1.0)
    cl = Checklist()
    check_mavlink(cl, p.link, p.clock.t)
    item = [c for c in cl.items if c.name == "UAV altitude"][0]
    assert item.ok and "from SCALED_PRESSURE (barometer above" in item.detail
    p.link.altitude_sources = ("LOCAL_POSITION_NED",)    # as if it had no barometer
    cl = Checklist()
    check_mavlink(cl, p.link, p.clock.t)
    item = [c for c in cl.items if c.name == "UAV altitude"][0]
    assert not item.ok and "could not take off" in item.detail
