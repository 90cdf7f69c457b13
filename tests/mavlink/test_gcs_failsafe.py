"""The simulated vehicle's own ground-station failsafe (what ``agc run --check`` warns
about when it is off), over loopback: the link's HEARTBEATs stop (its thread paused by
a long period) while it keeps streaming targets; the vehicle acts FS_GCS_TIMEOUT /
COM_DL_LOSS_T after the last HEARTBEAT it received -- measured from the wire."""

from __future__ import annotations

import pytest

from ground.links.mavlink import mavlink


def fly_without_heartbeats(pair_factory, autopilot: str, seconds: float, **vehicle_options):
    # heartbeat_period_s 3600: only the HEARTBEAT sent when the link opens.
    p = pair_factory(autopilot, "udp", heartbeat_period_s=3600.0,
                     vehicle_options=vehicle_options)
    p.link.start_flight(p.clock.t, 3.0)
    p.run(seconds, lambda t: p.link.send_attitude_target(t, 0.0, 0.0, 0.0, 3.0))
    last_hb = max(t for t, m in p.received("HEARTBEAT"))
    return p, last_hb


@pytest.mark.parametrize("params,mode", [({"FS_GCS_ENABLE": 5}, "LAND"),
                                         ({"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 3}, "LAND")])
def test_arducopter_gcs_failsafe_lands_after_fs_gcs_timeout(pair_factory, params, mode):
    """Without a position, RTL (1) is refused and ArduCopter lands, as SITL did."""
    p, last_hb = fly_without_heartbeats(pair_factory, "ardupilot", 8.0, gps=False,
                                        params=params)
    v = p.vehicle
    assert v.gcs_failsafe and v.mode == mode
    assert not p.link.health(p.clock.t).in_commanded_mode      # the session would stop
    texts = [x for _, _, x in p.link.statustexts]
    assert "GCS Failsafe" in texts
    if params["FS_GCS_ENABLE"] == 1:
        assert "Mode change to RTL failed: requires position" in texts
    # When: FS_GCS_TIMEOUT after the last HEARTBEAT the vehicle received.
    timeout = params.get("FS_GCS_TIMEOUT", 5.0)
    t_text = min(t for t, _, x in p.link.statustexts if x == "GCS Failsafe")
    assert t_text - last_hb == pytest.approx(timeout, abs=0.1)


def test_arducopter_gcs_failsafe_off_or_watching_another_gcs_does_nothing(pair_factory):
    for params in ({}, {"FS_GCS_ENABLE": 5, "MAV_GCS_SYSID": 200}):
        p, _ = fly_without_heartbeats(pair_factory, "ardupilot", 8.0, gps=False, params=params)
        assert not p.vehicle.gcs_failsafe and p.vehicle.mode == "GUIDED_NOGPS", params
        assert p.link.health(p.clock.t).in_commanded_mode


def test_px4_datalink_loss_lands_unless_offboard_is_excepted(pair_factory):
    p, last_hb = fly_without_heartbeats(pair_factory, "px4", 12.0,
                                        params={"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5})
    assert p.vehicle.gcs_failsafe and p.vehicle.mode == "AUTO.LAND"
    t_text = min(t for t, _, x in p.link.statustexts if x.startswith("Failsafe: no connection"))
    assert t_text - last_hb == pytest.approx(5.0, abs=0.1)
    q, _ = fly_without_heartbeats(pair_factory, "px4", 12.0,
                                  params={"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5,
                                          "COM_DLL_EXCEPT": 4})
    assert not q.vehicle.gcs_failsafe and q.vehicle.mode == "OFFBOARD"
    assert mavlink.MAV_MODE_FLAG_SAFETY_ARMED & q.link.base_mode
