"""``agc run --check`` reads the vehicle's own ground-link failsafe (ArduCopter's
FS_GCS_ENABLE, PX4's NAV_DLL_ACT) from the simulated vehicle over loopback UDP and,
when it is off or cannot arm, passes with a clearly worded warning item -- printed
``[WARN]``, named in the last line, recorded with the checklist -- never a failure."""

from __future__ import annotations

import shutil
import threading

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.mission.preflight import gcs_failsafe_item

from .test_run_cli import scene  # noqa: F401  (the rendered video, camera and files)

needs_mpy = pytest.mark.skipif(shutil.which("micropython") is None,
                               reason="the micropython command is not installed")


def check_with(scene, autopilot: str, params: dict) -> tuple[int, str]:  # noqa: F811
    """``agc run --check`` against a simulated vehicle with ``params``: (exit code, output)."""
    from ground.infra.sil import FirmwareProcess
    from ground.sim.mavlink_vehicle import MavlinkVehicle
    from ground.sim.quad import Quadcopter
    from ground.sim.scenario import load_scenario

    veh = MavlinkVehicle(Quadcopter.from_scenario(load_scenario("short")), "udpin:127.0.0.1:0",
                         autopilot, params=params)
    stop = threading.Event()
    th = threading.Thread(target=veh.run_realtime, kwargs={"stop": stop}, daemon=True)
    th.start()
    try:
        with FirmwareProcess(lockstep=False) as fw:
            res = CliRunner().invoke(cli, [
                "run", "--check", "--video", str(scene / "uav.mp4"), "--ugv", fw.port,
                "--uav", veh.gcs_address, "--camera", str(scene / "camera.toml"),
                "--config", str(scene / "session.toml")], catch_exceptions=False)
    finally:
        stop.set()
        th.join(timeout=5.0)
        veh.close()
    return res.exit_code, res.output


def item(output: str, name: str = "UAV failsafe") -> str:
    return next(ln.strip() for ln in output.splitlines() if name in ln and ln.strip()[:1] == "[")


@needs_mpy
def test_a_disabled_gcs_failsafe_is_a_warning_not_a_failure(scene):  # noqa: F811
    code, out = check_with(scene, "ardupilot", {})             # FS_GCS_ENABLE 0, the default
    assert code == 0, out
    line = item(out)
    assert line.startswith("[WARN] UAV failsafe FS_GCS_ENABLE 0")
    assert "set FS_GCS_ENABLE 5 (Land)" in line and "only the autopilot's own failsafe" in line
    assert out.strip().splitlines()[-1] == "pre-flight check passed with 1 warning(s): UAV failsafe"


@needs_mpy
def test_an_enabled_gcs_failsafe_passes_and_a_wrong_gcs_sysid_warns(scene):  # noqa: F811
    code, out = check_with(scene, "ardupilot", {"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 7})
    assert code == 0, out
    assert item(out).startswith("[ok]   UAV failsafe FS_GCS_ENABLE 5 (Land) after "
                                "FS_GCS_TIMEOUT 7 s")
    assert out.strip().splitlines()[-1] == "pre-flight check passed"
    code, out = check_with(scene, "ardupilot", {"FS_GCS_ENABLE": 5, "MAV_GCS_SYSID": 200})
    assert code == 0 and item(out).startswith("[WARN]")
    assert "watches GCS system 200" in item(out) and "set MAV_GCS_SYSID 255" in item(out)


@needs_mpy
def test_px4s_disabled_datalink_loss_failsafe_warns(scene):  # noqa: F811
    code, out = check_with(scene, "px4", {})                  # NAV_DLL_ACT 0, the default
    assert code == 0, out
    assert item(out).startswith("[WARN] UAV failsafe NAV_DLL_ACT 0") and \
        "set NAV_DLL_ACT 3 (Land)" in item(out)
    code, out = check_with(scene, "px4", {"NAV_DLL_ACT": 3})
    assert item(out).startswith("[ok]   UAV failsafe NAV_DLL_ACT 3 (Land) after "
                                "COM_DL_LOSS_T 10 s")


def test_gcs_failsafe_item_wording():
    # ArduCopter flown without a position: Land, since RTL would need one.
    warn, text = gcs_failsafe_item("ardupilot", {"FS_GCS_ENABLE": 0}, 255, has_position=False)
    assert warn and "not 1 (RTL), which needs a position" in text
    warn, text = gcs_failsafe_item("ardupilot", {"FS_GCS_ENABLE": 0}, 255, has_position=True)
    assert warn and "5 (Land) or 1 (RTL)" in text
    warn, text = gcs_failsafe_item("ardupilot", {"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 5},
                                   255, has_position=False)
    assert not warn and "without one ArduCopter lands" in text
    warn, text = gcs_failsafe_item("ardupilot", {"FS_GCS_ENABLE": None}, 255, True)
    assert warn and "unread" in text
    # ArduPilot before 4.7 names the watched GCS SYSID_MYGCS.
    warn, text = gcs_failsafe_item("ardupilot", {"FS_GCS_ENABLE": 5, "SYSID_MYGCS": 254}, 255,
                                   True)
    assert warn and "never arms" in text
    # PX4: a datalink-loss exception for Offboard (bit 2) disables it where agc flies.
    warn, text = gcs_failsafe_item("px4", {"NAV_DLL_ACT": 3, "COM_DLL_EXCEPT": 4}, 255, True)
    assert warn and "Offboard" in text
    warn, _ = gcs_failsafe_item("px4", {"NAV_DLL_ACT": 3, "COM_DLL_EXCEPT": 3}, 255, True)
    assert not warn
