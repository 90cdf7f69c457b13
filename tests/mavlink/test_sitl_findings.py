"""Behaviours of the real ArduCopter found with tools/sitl_check.py (ArduCopter SITL),
reproduced by the simulated vehicle and handled by the link -- over real sockets.

Each test names the ArduPilot source the behaviour comes from."""

from __future__ import annotations

import time

import pytest

from ground.errors import LinkError
from ground.links.mavlink import CommandRefused, mavlink
from ground.sim.mavlink_vehicle import MavlinkVehicle
from ground.sim.quad import Quadcopter

try:
    from pymavlink import mavutil
except ImportError:  # pragma: no cover
    mavutil = None


def _raw_gcs(vehicle: MavlinkVehicle):
    """A bare pymavlink GCS on the vehicle's UDP port (no link code in between)."""
    gcs = mavutil.mavlink_connection(vehicle.gcs_address, source_system=255, source_component=190,
                                     dialect="ardupilotmega")
    gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return gcs


def _step_and_read(vehicle, gcs, t, seconds, out):
    end = t + seconds
    while t < end:
        vehicle.service(t)
        vehicle.update(0.01)
        vehicle.quad.step(0.01)
        t = round(t + 0.01, 9)
        vehicle.emit(t)
        time.sleep(0.001)
        while (m := gcs.recv_msg()) is not None:
            if m.get_type() in ("COMMAND_ACK", "STATUSTEXT"):
                out.append(m)
    return t


def test_refusal_texts_follow_the_ack_on_the_wire():
    """GCS_Common.cpp: handle_command_long() sends the ACK at once, send_textv() only
    queues the "Arm: ..." text for the next update_send() -- the text comes after."""
    v = MavlinkVehicle(Quadcopter(), "udpin:127.0.0.1:0", "ardupilot",
                       prearm_failure="Accels inconsistent")
    gcs = _raw_gcs(v)
    try:
        out: list = []
        t = _step_and_read(v, gcs, 0.0, 0.1, out)
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        _step_and_read(v, gcs, t, 0.2, out)
        kinds = [m.get_type() for m in out]
        assert kinds == ["COMMAND_ACK", "STATUSTEXT"]
        assert out[0].result == mavlink.MAV_RESULT_FAILED
        assert out[1].text == "Arm: Accels inconsistent"
    finally:
        gcs.close()
        v.close()


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_refused_arm_names_the_text_that_came_after_the_ack(pair_factory, transport):
    p = pair_factory("ardupilot", transport,
                     vehicle_options={"prearm_failure": "Need Position Estimate"})
    t0 = p.clock.t
    with pytest.raises(CommandRefused) as err:
        p.link.arm()
    assert err.value.text == "Arm: Need Position Estimate"
    assert str(err.value) == ("the vehicle refused MAV_CMD_COMPONENT_ARM_DISARM: "
                              "MAV_RESULT_FAILED (Arm: Need Position Estimate)")
    assert p.clock.t - t0 < 0.5          # waited for the text, not for a timeout


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_ardupilot_without_an_origin_sends_no_local_position_and_the_link_still_opens(
        pair_factory, transport):
    """GCS_Common.cpp send_local_position(): no EKF origin (no GPS yet), no
    LOCAL_POSITION_NED -- the link opens on ATTITUDE and says why it cannot fly."""
    p = pair_factory("ardupilot", transport, vehicle_options={"gps": False})
    p.run(2.0)
    assert p.link.rates["ATTITUDE"].count > 50
    assert "LOCAL_POSITION_NED" not in p.link.rates and p.link.latest_position is None
    asked = {int(m.param1) for _, m in p.received("COMMAND_LONG")
             if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED in asked      # asked, not sent
    # A link told to fly on LOCAL_POSITION_NED alone says why it cannot.
    p.link.altitude_sources = ("LOCAL_POSITION_NED",)
    with pytest.raises(LinkError, match="no LOCAL_POSITION_NED.*EKF has an origin"):
        p.link.start_flight(p.clock.t, 3.0)
    assert not p.vehicle.fc.armed

