"""MavlinkUavLink against the simulated vehicle over real UDP and TCP loopback sockets:
what goes on the wire, what the vehicle does with it, and the clear errors."""

from __future__ import annotations

import math
import socket

import pytest

from ground.errors import LinkError
from ground.links.mavlink import (ATTITUDE_TYPE_MASK, VELOCITY_TYPE_MASK, CommandRefused,
                                  MavlinkUavLink, mavlink, ned_to_enu, ned_to_enu_euler,
                                  quaternion_to_euler)


def angle_close(a: float, b: float, tol: float) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) <= tol


@pytest.mark.parametrize("transport", ["udp", "tcp"])
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_open_heartbeats_and_streams_on_the_wire(pair_factory, autopilot, transport):
    p = pair_factory(autopilot, transport)
    link = p.link
    assert link.autopilot == autopilot and link.target_system == 1
    hb = p.received("HEARTBEAT")
    assert hb and all(m.type == mavlink.MAV_TYPE_GCS and m.get_srcSystem() == 255 for _, m in hb)
    intervals = {int(m.param1): m.param2 for _, m in p.received("COMMAND_LONG")
                 if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert intervals[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(20000.0)
    assert intervals[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(40000.0)
    est = (mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT if autopilot == "ardupilot"
           else mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS)
    assert est in intervals
    for _, m in p.received("COMMAND_LONG"):
        assert (m.target_system, m.target_component) == (1, 1)
    n0 = link.counters["attitude"]
    p.run(2.0)
    assert link.counters["attitude"] - n0 == pytest.approx(100, abs=1)   # 50 Hz, sim time


def test_attitude_target_bytes_and_flight_ardupilot(pair_factory):
    p = pair_factory("ardupilot", "udp")
    p.link.start_flight(p.clock.t, 3.0)
    assert p.vehicle.mode == "GUIDED_NOGPS" and p.vehicle.fc.armed
    p.run(8.0, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.3, 3.0))
    assert p.quad.z == pytest.approx(3.0, abs=0.1)         # climbed on climb-rate thrust
    p.run(0.6, lambda t: p.link.send_attitude_target(t, 0.1, 0.05, 0.3, 3.0))
    _, m = p.received("SET_ATTITUDE_TARGET")[-1]
    assert (m.target_system, m.target_component, m.type_mask) == (1, 1, 7) == \
        (1, 1, ATTITUDE_TYPE_MASK)                            # body rates ignored
    roll, pitch, yaw = quaternion_to_euler(m.q)               # NED/FRD on the wire
    assert roll == pytest.approx(0.1, abs=1e-6) and pitch == pytest.approx(-0.05, abs=1e-6)
    assert angle_close(yaw, math.pi / 2 - 0.3, 1e-6)
    assert 0.45 < m.thrust < 0.6                              # about 0.5: altitude held
    # The vehicle flew what was meant: positive ENU pitch accelerates east (+x, yaw ~0.3).
    r, pt, _ = p.quad.attitude
    assert r == pytest.approx(0.1, abs=0.01) and pt == pytest.approx(0.05, abs=0.01)
    assert p.quad.vx > 0.1


def test_velocity_target_bytes_and_flight_px4(pair_factory):
    p = pair_factory("px4", "tcp", output="velocity")
    p.link.start_flight(p.clock.t, 3.0)
    assert p.vehicle.mode == "OFFBOARD" and p.vehicle.fc.armed
    p.run(6.0, lambda t: p.link.send_velocity_target(t, 1.0, 0.0, 0.0, 3.0))
    _, m = p.received("SET_POSITION_TARGET_LOCAL_NED")[-1]
    assert m.type_mask == VELOCITY_TYPE_MASK == 0x9C7
    assert m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert (m.target_system, m.target_component) == (1, 1)
    assert ned_to_enu(m.vx, m.vy, 0.0)[:2] == pytest.approx((1.0, 0.0))
    assert angle_close(ned_to_enu_euler(0, 0, m.yaw)[2], 0.0, 1e-6)
    assert p.quad.vx == pytest.approx(1.0, abs=0.1) and abs(p.quad.vy) < 0.1
    assert p.quad.z == pytest.approx(3.0, abs=0.3)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_no_setpoint_gap_over_100ms_through_commands(pair_factory, autopilot):
    """Start-up (mode, arming, parameter reads) and commands while flying keep the stream up."""
    p = pair_factory(autopilot, "udp")
    p.link.send_attitude_target(p.clock.t, 0.0, 0.0, 0.0, 3.0)
    p.link.start_flight(p.clock.t, 3.0)
    p.run(1.0, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.0, 3.0))
    p.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1e6)
    p.link.read_param("NO_SUCH_PARAM", retries=1)            # a 0.5 s wait
    p.run(0.5, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.0, 3.0))
    times = [t for t, _ in p.received("SET_ATTITUDE_TARGET")]
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(times) > 100 and max(gaps) <= 0.1 + 1e-9


def test_attitude_at_is_the_instant_not_the_arrival(pair_factory):
    """time_boot_ms (boot offset, a fast crystal) mapped onto the session clock."""
    p = pair_factory("ardupilot", "udp", vehicle_options={"clock_drift": 200e-6})
    p.link.start_flight(p.clock.t, 3.0)
    p.run(8.0, lambda t: p.link.send_attitude_target(t, 0.15 * math.sin(2 * t), 0.0, 0.0, 3.0))
    truth = dict(p.truth)
    for t in (7.0, 7.5, 7.9):           # inside the link's 2 s history
        got = p.link.attitude_at(t)
        assert got.roll == pytest.approx(truth[t][0], abs=2e-3)
    assert p.link.clockmap.offset(45.0) == pytest.approx(-37.25 - 200e-6 * 45.0, abs=2e-3)


def test_refused_arm_is_one_clear_error(pair_factory):
    p = pair_factory("ardupilot", "udp",
                     vehicle_options={"prearm_failure": "Battery below minimum arming voltage"})
    with pytest.raises(CommandRefused) as err:
        p.link.start_flight(p.clock.t, 3.0)
    msg = str(err.value)
    assert "MAV_CMD_COMPONENT_ARM_DISARM" in msg and "MAV_RESULT_FAILED" in msg
    assert "Arm: Battery below minimum arming voltage" in msg
    assert not p.vehicle.fc.armed


def test_refused_mode_changes_are_clear_errors(pair_factory):
    p = pair_factory("ardupilot", "udp", vehicle_options={"gps": False})
    with pytest.raises(CommandRefused, match=r"refused the mode GUIDED: MAV_RESULT_FAILED "
                                             r"\(Mode change to GUIDED failed: requires position\)"):
        p.link.set_mode("GUIDED")
    q = pair_factory("px4", "udp")
    with pytest.raises(CommandRefused, match="OFFBOARD: MAV_RESULT_TEMPORARILY_REJECTED "
                                             r"\(Switching to Offboard rejected"):
        q.link.set_mode("OFFBOARD")                     # no setpoint stream yet
    assert q.vehicle.mode == "POSCTL"


def test_guided_timeout_levels_and_offboard_loss_leaves_offboard(pair_factory):
    p = pair_factory("ardupilot", "udp")
    p.link.start_flight(p.clock.t, 3.0)
    p.run(5.0, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.0, 3.0))
    p.run(0.5, lambda t: p.link.send_attitude_target(t, 0.2, 0.0, 0.0, 3.0))
    p.run(2.0)                                      # silent, under GUID_TIMEOUT (3 s)
    assert p.quad.phi == pytest.approx(0.2, abs=0.02)
    p.run(1.5)                                      # past it: the vehicle levels out
    assert abs(p.quad.phi) < 0.02 and p.vehicle.mode == "GUIDED_NOGPS"
    q = pair_factory("px4", "udp")
    q.link.start_flight(q.clock.t, 3.0)
    q.run(1.0, lambda t: q.link.send_attitude_target(t, 0.0, 0.0, 0.0, 3.0))
    assert q.link.health(q.clock.t).in_commanded_mode
    q.link.release()                                # the stream stops
    q.run(1.5)                                      # past COM_OF_LOSS_T (1 s)
    h = q.link.health(q.clock.t)
    assert q.vehicle.mode == "AUTO.LOITER" and not h.in_commanded_mode and h.mode == "AUTO.LOITER"
    assert "offboard lost" in h.text


def test_no_vehicle_and_bad_connection_are_clear_errors():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        conn = f"udpout:127.0.0.1:{port}"
        with pytest.raises(LinkError, match=f"no HEARTBEAT from a vehicle on {conn} within 0.3 s"):
            MavlinkUavLink(conn, heartbeat_timeout_s=0.3)
    with pytest.raises(LinkError, match="cannot open the MAVLink connection '/dev/agc-no-such-port,57600'"):
        MavlinkUavLink("/dev/agc-no-such-port,57600", heartbeat_timeout_s=0.3)


def test_vehicle_is_picked_by_system_id(pair_factory):
    p = pair_factory("ardupilot", "udp", link=False)
    with pytest.raises(LinkError, match="with system id 7"):
        p.open(target_system=7, heartbeat_timeout_s=0.5)
    link = p.open(target_system=1)
    assert link.target_system == 1 and link.autopilot == "ardupilot"
