"""``agc run --uav CONN`` with the simulated MAVLink vehicle (``ground.sim.mavlink_vehicle``,
a simulated ArduCopter serving a loopback UDP socket in real time) and the real firmware
on the unix board: the checklist reads the vehicle's heartbeat, mode, GPS/EKF and battery;
a run arms and climbs it, and the end of the session leaves it holding."""

from __future__ import annotations

import shutil
import threading

import pytest
from click.testing import CliRunner

from ground.cli import cli
from protocol import messages as pm

from .test_run_cli import scene  # noqa: F401  (the rendered video, camera and files)

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None,
                                reason="the micropython command is not installed")


@pytest.fixture
def vehicle():
    from ground.sim.mavlink_vehicle import MavlinkVehicle
    from ground.sim.quad import Quadcopter
    from ground.sim.scenario import load_scenario

    veh = MavlinkVehicle(Quadcopter.from_scenario(load_scenario("short")), "udpin:127.0.0.1:0",
                         "ardupilot")
    stop = threading.Event()
    th = threading.Thread(target=veh.run_realtime, kwargs={"stop": stop}, daemon=True)
    th.start()
    yield veh
    stop.set()
    th.join(timeout=5.0)
    veh.close()


def _args(scene, fw, veh, *extra):
    return ["run", "--video", str(scene / "uav.mp4"), "--ugv", fw.port, "--uav", veh.gcs_address,
            "--camera", str(scene / "camera.toml"), "--config", str(scene / "session.toml"),
            *extra]


def test_check_reads_the_vehicles_heartbeat_mode_gps_ekf_and_battery(scene, vehicle):
    from ground.infra.sil import FirmwareProcess

    with FirmwareProcess(lockstep=False) as fw:
        res = CliRunner().invoke(cli, _args(scene, fw, vehicle, "--check"), catch_exceptions=False)
    assert res.exit_code == 0, res.output
    lines = {line.split()[1] + (" " + line.split()[2] if line.split()[2] in ("mode", "GPS/EKF",
                                "battery", "altitude", "failsafe") else ""): line
             for line in res.output.splitlines() if line.strip().startswith("[")}
    assert "ardupilot" in lines["UAV"] and "heartbeat" in lines["UAV"]
    assert "STABILIZE, disarmed" in lines["UAV mode"] and "ATTITUDE" in lines["UAV mode"]
    assert "GPS_FIX_TYPE_3D_FIX" in lines["UAV GPS/EKF"] or "3D" in lines["UAV GPS/EKF"]
    assert "[ok]" in lines["UAV battery"] and "%" in lines["UAV battery"]
    assert "[ok]" in lines["UAV altitude"] and "from LOCAL_POSITION_NED" in lines["UAV altitude"]
    assert vehicle.mode == "STABILIZE" and not vehicle.fc.armed  # the check moved nothing


def test_a_run_flies_the_vehicle_and_leaves_it_holding(scene, vehicle, tmp_path):
    from ground.infra.record import read_record
    from ground.infra.sil import FirmwareProcess

    with FirmwareProcess(lockstep=False) as fw:
        res = CliRunner().invoke(cli, _args(scene, fw, vehicle, "--waypoints",
                                            str(scene / "route.csv"), "--out", str(tmp_path / "o")))
        last = fw.output
    # The video (4 s) ends during the climb: the session stops in order.
    assert res.exit_code == 0 and "stopped: the video ended" in res.output, res.output
    assert "UAV: holding (ALT_HOLD)" in res.output
    assert vehicle.fc.armed and vehicle.quad.position[2] > 0.3  # armed and climbing
    assert vehicle.mode in ("ALT_HOLD", "LOITER")  # the hold the session left it in
    assert last.state == pm.ST_IDLE
    data = read_record(tmp_path / "o" / "record.mcap")
    assert data.summary["reason"] == "the video ended"
    assert [m["phase"] for _, m in data.messages("/session/phase")][:1] == ["takeoff"]
    # The checklist's warning is recorded with it (FS_GCS_ENABLE 0, the default).
    fs = [c for c in data.meta["checklist"] if c["name"] == "UAV failsafe"]
    assert fs and fs[0]["ok"] and fs[0]["warn"] and "FS_GCS_ENABLE 0" in fs[0]["detail"]


def test_without_gps_the_route_starts_east_north_of_the_take_off_point(scene, tmp_path):
    """A vehicle without GPS reports no position: the pre-flight check measures the
    UGV's start from the camera alone, east/north of the take-off point (the origin),
    where the same vehicle with GPS puts it at its reported position plus that offset."""
    import re

    from ground.infra.sil import FirmwareProcess
    from ground.sim.mavlink_vehicle import MavlinkVehicle
    from ground.sim.quad import Quadcopter
    from ground.sim.scenario import load_scenario

    starts = {}
    for gps in (True, False):
        veh = MavlinkVehicle(Quadcopter.from_scenario(load_scenario("short")),
                             "udpin:127.0.0.1:0", "ardupilot", gps=gps)
        stop = threading.Event()
        th = threading.Thread(target=veh.run_realtime, kwargs={"stop": stop}, daemon=True)
        th.start()
        try:
            with FirmwareProcess(lockstep=False) as fw:
                res = CliRunner().invoke(cli, _args(scene, fw, veh, "--check", "--waypoints",
                                                    str(scene / "route.csv")),
                                         catch_exceptions=False)
        finally:
            stop.set()
            th.join(timeout=5.0)
            veh.close()
        assert res.exit_code == 0, res.output
        m = re.search(r"from the UGV's start at \((-?[\d.]+), (-?[\d.]+)\) m", res.output)
        assert m, res.output
        starts[gps] = (float(m.group(1)), float(m.group(2)))
        heading = [line for line in res.output.splitlines() if "] UAV heading" in line]
        if gps:
            assert not heading          # (COMPASS_AUTODEC has the GPS's position)
        else:
            # Without GPS ArduCopter's yaw is magnetic unless COMPASS_DEC is set.
            assert len(heading) == 1 and "[WARN]" in heading[0] and "COMPASS_DEC 0" in heading[0]
        if gps:
            x0, y0 = veh.quad.position[0], veh.quad.position[1]
    assert starts[False] == pytest.approx((starts[True][0] - x0, starts[True][1] - y0),
                                          abs=0.05)


def test_a_declination_set_by_hand_is_reported_not_warned():
    from ground.mission.preflight import heading_item

    assert heading_item({"COMPASS_DEC": 0.2234}) == (False, "COMPASS_DEC 12.8 deg (no GPS: set "
                                                            "by hand, kept)")
    assert heading_item({"COMPASS_DEC": None})[0] and heading_item({"COMPASS_DEC": 0.0})[0]
