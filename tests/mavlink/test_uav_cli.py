"""``agc uav status|monitor``, ``agc fake-vehicle`` and ``agc bench mavlink`` through
click's CliRunner, against the simulated vehicle serving in real time on loopback."""

from __future__ import annotations

import json
import threading

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.sim.mavlink_vehicle import MavlinkVehicle
from ground.sim.quad import Quadcopter


@pytest.fixture
def live_vehicle():
    veh = MavlinkVehicle(Quadcopter(x=1.0, y=2.0), "udpin:127.0.0.1:0", "px4",
                         battery_pct=77.0)
    stop = threading.Event()
    th = threading.Thread(target=veh.run_realtime, kwargs={"stop": stop}, daemon=True)
    th.start()
    yield veh
    stop.set()
    th.join(2.0)
    veh.close()


def test_uav_status_reports_the_vehicle(live_vehicle):
    r = CliRunner().invoke(cli, ["uav", "status", live_vehicle.gcs_address, "--listen", "1",
                                 "--json"])
    assert r.exit_code == 0, r.output
    st = json.loads(r.output.strip().splitlines()[-1])
    assert st["autopilot"] == "px4" and st["mode"] == "POSCTL" and st["armed"] is False
    assert st["version"] == "1.14.0" and st["gps_fix"] == "GPS_FIX_TYPE_3D_FIX"
    assert st["battery_pct"] == 77.0 and st["ekf_position_ok"] is True
    assert st["position_m"][:2] == pytest.approx([1.0, 2.0], abs=1e-3)   # ENU
    # The rates themselves are measured on a loaded machine: only that they are reported.
    assert st["stream_hz"]["ATTITUDE"] > 5.0 and "LOCAL_POSITION_NED" in st["stream_hz"]
    assert "mode          POSCTL, disarmed" in r.output


def test_uav_monitor_prints_live_lines(live_vehicle):
    r = CliRunner().invoke(cli, ["uav", "monitor", live_vehicle.gcs_address, "--duration", "0.8",
                                 "--hz", "4"])
    assert r.exit_code == 0, r.output
    lines = [x for x in r.output.splitlines() if "POSCTL" in x]
    assert len(lines) >= 2 and "x    1.00 y    2.00 z   0.00" in lines[-1]


def test_bad_connection_strings_are_one_clear_error():
    r = CliRunner().invoke(cli, ["uav", "status", "udpout:nowhere"])
    assert r.exit_code == 2 and "is not a pymavlink connection string" in r.output
    r = CliRunner().invoke(cli, ["fake-vehicle", "--listen", "udpout:127.0.0.1:14560"])
    assert r.exit_code == 2 and "is not a listening endpoint" in r.output
    r = CliRunner().invoke(cli, ["fake-vehicle", "--rangefinder", "0.1"])
    assert r.exit_code == 2 and "--rangefinder" in r.output and "0.2" in r.output


def test_bench_mavlink_rtt_json():
    r = CliRunner().invoke(cli, ["bench", "mavlink", "--only", "rtt", "--commands", "5", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["link_rtt_ms_p50"] > 0 and out["udp_rtt_ms_p50"] > 0
