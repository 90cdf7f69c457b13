"""The camera gimbal over MAVLink: GIMBAL_DEVICE_ATTITUDE_STATUS from the simulated
ArduCopter on a loopback socket, as ArduPilot's mount backend sends it, read back by the
link as the gimbal's earth-frame attitude; and the session de-rotating with it."""

from __future__ import annotations

import math

import pytest

from ground.infra.record import read_record, record_metrics
from ground.links.mavlink import mavlink, quaternion_to_euler
from ground.sim.rig import run_simulation

from ..session.conftest import make_scenario


class _Gimbal:
    """A gimbal whose report the test sets (rad, ENU/FLU: pitch > 0 is nose down)."""

    def __init__(self) -> None:
        self.tilt = (0.0, 0.0)

    def report(self):
        return self.tilt


def test_gimbal_attitude_on_the_wire_and_back(pair_factory):
    gim = _Gimbal()
    p = pair_factory("ardupilot", "udp", vehicle_options={"gimbal": gim})
    seen = []
    handle = p.link._handle

    def spy(msg, now):
        if msg.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            seen.append((now, msg))
        return handle(msg, now)

    p.link._handle = spy
    asked = [m for _, m in p.received("COMMAND_LONG")
             if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
             and int(m.param1) == mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS]
    assert asked and asked[0].param2 == pytest.approx(1e6 / 50.0)
    gim.tilt = (math.radians(2.0), math.radians(-3.0))
    p.run(1.0)
    assert len(seen) >= 45                      # 50 Hz over the second
    msg = seen[-1][1]
    assert (msg.target_system, msg.target_component) == (0, 0)
    assert msg.flags == (mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
                         | mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK)
    r, pi, y = quaternion_to_euler(msg.q)       # NED/FRD on the wire: pitch up positive
    assert (math.degrees(r), math.degrees(pi), y) == pytest.approx((2.0, 3.0, 0.0), abs=1e-4)
    got = p.link.gimbal_attitude_at(p.clock.t - 0.1)
    assert (got.roll, got.pitch) == pytest.approx(gim.tilt, abs=1e-6)
    # body-frame yaw 0: the camera looks where the airframe does
    assert got.yaw == pytest.approx(p.link.latest_attitude.yaw, abs=1e-3)
    # stamped with the vehicle's time_boot_ms of sending, mapped through TIMESYNC
    assert p.link.clock_source == "timesync"
    assert seen[-1][0] - got.t < 0.2


def test_without_a_gimbal_nothing_is_sent_and_the_link_opens(pair_factory):
    p = pair_factory("ardupilot", "udp")
    p.run(0.5)
    assert p.link.counters.get("gimbal", 0) == 0


def test_the_session_derotates_with_the_gimbal_over_mavlink(tmp_path):
    sc = make_scenario("short")
    sc.camera.gimbal = True
    run = run_simulation(sc, tmp_path, seed=0, mode="dynamics", duration_s=25.0,
                         rig_options={"uav_link": "mavlink"})
    data = read_record(tmp_path / "record.mcap")
    assert data.meta["uav_link"] == "mavlink" and data.meta["gimbal"]
    assert run.result.summary["uav_link"]["gimbal"] > 500
    assert record_metrics(data)["in_view_fraction"] >= 0.99
    truth = [m for _, m in data.messages("/sim/truth")]
    est = [m for _, m in data.messages("/session/estimate")]
    uav_tilt = max(max(abs(m["uav_att"][0]), abs(m["uav_att"][1])) for m in truth)
    used = max(max(abs(m["roll"]), abs(m["pitch"])) for m in est)
    assert uav_tilt > math.radians(1.0)
    assert used < 0.25 * uav_tilt
