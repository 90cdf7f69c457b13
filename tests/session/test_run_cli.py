"""``agc run`` end to end: the real firmware on the unix board (real time, over a pty), a
video file rendered by the simulator, ``--uav none`` (a fixed camera looking down).

What is asserted is what a user sees: the checklist, the wheel speeds the firmware put
out while the session ran (they must be the law's for the d and alpha of the rendered
scene), the STOP at the end (the board idles, it does not time out into FAILSAFE), the
bytes that went over the port, and a complete record.
"""

from __future__ import annotations

import math
import shutil

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.core.camera import save_camera
from ground.infra.record import read_record
from protocol import host
from protocol import messages as pm
from tests.sigint import sigint_default

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None,
                                reason="the micropython command is not installed")

import law  # noqa: E402  (firmware/ugv on the path, see tests/conftest.py)

CAM_AT = (-6.0, -7.0)            # ENU (m) of the fixed camera, 3 m up, yaw 0
UGV = (-6.3, -7.2, 0.4)          # ENU pose of the (still) UGV: x, y, yaw (rad)
SPACING = 0.2                     # the short scenario's marker spacing (m)
ROUTE = (0.7, 1.2)                # the waypoint file's point: metres from the UGV's start
WP_LEVEL = (UGV[0] - CAM_AT[0] + ROUTE[0], UGV[1] - CAM_AT[1] + ROUTE[1])  # camera's level frame
FPS = 30.0


def expected_d_alpha() -> tuple[float, float]:
    """d (m) and alpha (rad) from the scene's true geometry, in the camera's level frame."""
    rc = (UGV[0] - CAM_AT[0], UGV[1] - CAM_AT[1])
    dx, dy = WP_LEVEL[0] - rc[0], WP_LEVEL[1] - rc[1]
    alpha = math.atan2(dy, dx) - UGV[2]
    return math.hypot(dx, dy), math.atan2(math.sin(alpha), math.cos(alpha))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A 4 s mp4 of the still UGV seen from 3 m, its camera file, and the settings file."""
    from ground.sim.render import Renderer
    from ground.sim.scenario import load_scenario

    d = tmp_path_factory.mktemp("run")
    sc = load_scenario("short")
    cam = sc.camera_model()
    renderer = Renderer(sc, cam, seed=0)
    video = d / "uav.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), FPS, (cam.width, cam.height))
    rng = np.random.default_rng(0)
    for _ in range(int(4 * FPS)):
        w.write(renderer.render((CAM_AT[0], CAM_AT[1], 3.0), (0.0, 0.0, 0.0), UGV, rng=rng))
    w.release()
    save_camera(cam, d / "camera.toml")
    (d / "route.csv").write_text(f"x,y\n{ROUTE[0]},{ROUTE[1]}\n", encoding="utf-8")
    (d / "session.toml").write_text(
        "[ugv]\n"
        f"marker_spacing = {SPACING}\n"
        "[video]\n"
        "check_s = 0.5\n", encoding="utf-8")
    return d


def run_agc(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_agc_run_drives_the_real_firmware_towards_the_waypoint_then_stops(scene, tmp_path):
    from ground.infra.sil import FirmwareProcess

    with FirmwareProcess(lockstep=False) as fw:
        res = run_agc("run", "--video", str(scene / "uav.mp4"), "--ugv", fw.port, "--uav", "none",
                      "--camera", str(scene / "camera.toml"), "--config",
                      str(scene / "session.toml"), "--waypoints", str(scene / "route.csv"),
                      "--out", str(tmp_path / "out"))
        outputs = list(fw.history)
    assert res.exit_code == 0, res.output
    out = res.output
    for item in ("video", "calibration", "colours", "UGV", "UAV", "route"):
        assert any(line.strip().startswith("[ok]") and item in line for line in out.splitlines()), out
    assert "640x480" in out and "board unix" in out and "stopped: the video ended" in out
    status = [line for line in out.splitlines() if " track " in line and "waypoint 1/1" in line]
    assert status and " d 1." in status[-1]  # the status line shows the SETPOINT being sent

    # The wheels: while driving, the law's speeds for the scene's true d and alpha.
    d, alpha = expected_d_alpha()
    want = law.wheel_speeds(round(d * 1000), round(alpha * 1e4))
    driving = [o for o in outputs if o.state == pm.ST_DRIVING]
    assert len(driving) >= 1
    settled = driving[-1]
    assert abs(settled.left_mm_s - want[0]) <= 0.05 * abs(want[0]) + 3, (settled, want)
    assert abs(settled.right_mm_s - want[1]) <= 0.05 * abs(want[1]) + 3, (settled, want)
    # The end: STOP made the board idle with the wheels at rest (not the link timeout's FAILSAFE).
    assert outputs[-1].state == pm.ST_IDLE
    assert outputs[-1].left_mm_s == outputs[-1].right_mm_s == 0

    # The bytes written to the port, as recorded: SETPOINTs towards the pose, STOP last.
    data = read_record(tmp_path / "out" / "record.mcap")
    tx = b"".join(bytes.fromhex(m["hex"]) for _, m in data.messages("/ugv/wire") if m["dir"] == "tx")
    frames = [m for m in host.decode(tx) if hasattr(m, "name")]
    names = [m.name for m in frames]
    assert names[0] == "HELLO" and "CONFIG" in names and names[-1] == "STOP"
    sps = [m for m in frames if m.name == "SETPOINT"]
    assert len(sps) >= 50  # 50 Hz over more than a second of tracking
    last = sps[-1].fields
    assert abs(last["d"] - d) < 0.03 * d
    assert abs(last["alpha"] - alpha) < 0.03
    assert data.summary["reason"] == "the video ended"
    phases = [m["phase"] for _, m in data.messages("/session/phase")]
    assert phases == ["acquire", "track", "stop"]
    assert data.meta["mode"] == "real" and [c["ok"] for c in data.meta["checklist"]] == [True] * 6
    assert (tmp_path / "out" / "d_alpha.png").is_file() or any((tmp_path / "out").glob("*.png"))


def test_a_failed_pre_flight_item_refuses_to_start_and_moves_nothing(scene, tmp_path):
    # loop:// echoes our HELLO: no board there.  No camera file either.  Both are named.
    res = CliRunner().invoke(cli, ["run", "--video", str(scene / "uav.mp4"), "--ugv", "loop://",
                                   "--uav", "none", "--config", str(scene / "session.toml"),
                                   "--waypoints", str(scene / "route.csv"),
                                   "--out", str(tmp_path / "out")])
    assert res.exit_code != 0
    assert "[FAIL] calibration" in res.output and "[FAIL] UGV" in res.output
    assert "[ok]   colours" in res.output
    assert isinstance(res.exception, Exception) and "nothing was moved" in str(res.exception)
    assert not (tmp_path / "out" / "record.mcap").exists()
    # A port that does not open is a failed item too, with the rest still checked.
    res = CliRunner().invoke(cli, ["run", "--check", "--video", str(scene / "uav.mp4"),
                                   "--ugv", str(tmp_path / "ttyNOPE"), "--uav", "none",
                                   "--camera", str(scene / "camera.toml")])
    assert res.exit_code != 0 and "[FAIL] UGV" in res.output and "cannot open the UGV link" in res.output
    assert "[ok]   calibration" in res.output and "[ok]   UAV" in res.output


def test_session_settings_errors_name_the_key_and_line(scene, tmp_path):
    from ground.errors import ConfigError
    from ground.mission.settings import load_session_settings

    bad = tmp_path / "bad.toml"
    bad.write_text("[gains]\nL = 0.15\n\n[firmware]\ntrack_mm = 180\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"line 5: key 'firmware.track_mm' .*agc flash --config"):
        load_session_settings(bad)
    bad.write_text("[route]\nreach_distance = 0.1\n", encoding="utf-8")  # below L = 0.15
    with pytest.raises(ConfigError, match=r"line 2: key 'route.reach_distance' must exceed gains.L"):
        load_session_settings(bad)
    bad.write_text("[uav]\nmass = 1.4\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"line 2: key 'uav.mass' is not a known setting"):
        load_session_settings(bad)
    bad.write_text("[failsafe]\nlost_action = \"land\"\nend_action = \"loiter\"\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"line 3: key 'failsafe.end_action' must be one of hold, "
                                          r"land, rtl, none, got 'loiter'"):
        load_session_settings(bad)
    # What the file sets is what the session runs with.
    from ground.core.camera import default_camera
    from ground.mission.settings import session_config

    good = tmp_path / "good.toml"
    good.write_text("[gains]\nK = 0.2\n[failsafe]\nlost_action = \"land\"\nend_action = \"none\"\n"
                    "[firmware]\ntimeout_ms = 250\n"
                    "[ground_frame]\nregister_hz = 10\nworker = false\n", encoding="utf-8")
    cfg = session_config(load_session_settings(good), default_camera(), [(1.0, 0.0)])
    assert (cfg.K, cfg.lost_action, cfg.end_action, cfg.link_timeout) == (0.2, "land", None, 0.25)
    assert (cfg.ground_frame, cfg.ground_frame_params.register_hz, cfg.ground_frame_worker) == \
        (True, 10.0, False)
    bad.write_text("[ground_frame]\nregister_hz = -1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"line 2: key 'ground_frame.register_hz' must be >= 0"):
        load_session_settings(bad)
    # Through the command: one line, exit 2, before any port is opened.
    from ground.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["run", "--video", str(scene / "uav.mp4"), "--ugv", "loop://", "--uav", "none",
              "--config", str(bad), "--waypoints", str(scene / "route.csv")])
    assert exc.value.code == 2


def test_check_against_a_real_h264_stream_over_udp_loopback(scene, tmp_path):
    """``--check`` on what a drone's video link sends: ffmpeg's H.264 in MPEG-TS over UDP."""
    import socket

    from ground.infra.sil import FirmwareProcess
    from ground.vision.teststream import StampedUdpStream

    background = cv2.VideoCapture(str(scene / "uav.mp4")).read()[1]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with FirmwareProcess(lockstep=False) as fw, \
            StampedUdpStream(port, 640, 480, fps=FPS, background=background) as stream:
        res = run_agc("run", "--check", "--video", stream.url, "--ugv", fw.port, "--uav", "none",
                      "--camera", str(scene / "camera.toml"), "--config", str(scene / "session.toml"))
    assert res.exit_code == 0, res.output
    video = next(line for line in res.output.splitlines() if "[ok]   video" in line)
    assert f"udp://127.0.0.1:{port}: 640x480" in video
    fps = float(video.split(", ")[1].split(" fps")[0])
    assert 20.0 <= fps <= 40.0  # the sender's 30 fps, measured on arrival
    assert "both markers found" in res.output and "pre-flight check passed" in res.output


def _agc_run_process(scene, port, out):
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-c", "from ground.cli import main; main()", "run", "--video",
         str(scene / "uav.mp4"), "--ugv", port, "--uav", "none", "--camera",
         str(scene / "camera.toml"), "--config", str(scene / "session.toml"), "--waypoints",
         str(scene / "route.csv"), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, preexec_fn=sigint_default)


def _wait_driving(fw, proc, timeout_s=20.0):
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if any(o.state == pm.ST_DRIVING for o in list(fw.history)):
            return True
        time.sleep(0.02)
    return False


def test_ctrl_c_stops_the_ugv_in_order_and_keeps_the_record(scene, tmp_path):
    import signal

    from ground.infra.sil import FirmwareProcess

    with FirmwareProcess(lockstep=False) as fw:
        proc = _agc_run_process(scene, fw.port, tmp_path / "out")
        try:
            assert _wait_driving(fw, proc), proc.communicate(timeout=10)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        last = fw.output
    assert proc.returncode == 130, err.decode()
    assert "Traceback" not in err.decode()  # click reports the interrupt as "aborted"
    # STOP reached the board: it idles (a dead link would have left it in FAILSAFE).
    assert last.state == pm.ST_IDLE and last.left_mm_s == last.right_mm_s == 0
    data = read_record(tmp_path / "out" / "record.mcap")
    assert data.summary["reason"] == "interrupted (Ctrl-C)"
    assert [m["phase"] for _, m in data.messages("/session/phase")][-1] == "stop"
    assert "record" in out.decode()  # the summary was still printed


def test_a_board_that_goes_silent_ends_the_run_in_order_with_one_error(scene, tmp_path):
    from ground.infra.sil import FirmwareProcess

    fw = FirmwareProcess(lockstep=False)
    proc = _agc_run_process(scene, fw.port, tmp_path / "out")
    try:
        assert _wait_driving(fw, proc), proc.communicate(timeout=10)
        fw.close()  # the board is gone (power, cable): nothing comes back
        out, err = proc.communicate(timeout=30)
    finally:
        fw.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    msg = err.decode().strip().splitlines()
    assert proc.returncode == 2 and msg[-1].startswith("agc: error: "), err.decode()
    assert "UGV" in msg[-1] and "Traceback" not in err.decode(), msg[-1]
    data = read_record(tmp_path / "out" / "record.mcap")
    assert data.summary["reason"].startswith("error: ")
    assert [m["phase"] for _, m in data.messages("/session/phase")][-1] == "stop"


def test_agc_run_with_the_boards_key_drives_it_and_without_the_key_is_refused(scene, tmp_path):
    from ground.infra.sil import FirmwareProcess

    key = bytes(range(32))
    key_file = tmp_path / "link.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    with FirmwareProcess(lockstep=False, key=key) as fw:
        res = CliRunner().invoke(cli, ["run", "--check", "--video", str(scene / "uav.mp4"),
                                       "--ugv", fw.port, "--uav", "none", "--camera",
                                       str(scene / "camera.toml"), "--config",
                                       str(scene / "session.toml")])
        assert res.exit_code != 0 and "[FAIL] UGV" in res.output, res.output
        res = run_agc("run", "--video", str(scene / "uav.mp4"), "--ugv", fw.port, "--uav", "none",
                      "--camera", str(scene / "camera.toml"), "--config",
                      str(scene / "session.toml"), "--waypoints", str(scene / "route.csv"),
                      "--key", str(key_file), "--out", str(tmp_path / "out"))
        outputs = list(fw.history)
    assert res.exit_code == 0, res.output
    assert "signed link: the UGV radio at 19200 Bd" in res.output
    # The board obeys motion only from signed frames: it drove, then idled on the STOP.
    assert any(o.state == pm.ST_DRIVING for o in outputs)
    assert outputs[-1].state == pm.ST_IDLE
    raw = (tmp_path / "out" / "record.mcap").read_bytes()
    assert key not in raw and key.hex().encode() not in raw


def test_a_route_beyond_max_radius_is_refused_and_the_advice_can_be_followed(scene, tmp_path, capsys):
    """The refusal says "raise --max-radius": agc run has that option, and raising it lets the
    same file through to the pre-flight checklist (--check: nothing is driven)."""
    from ground.cli import main

    far = tmp_path / "far.csv"
    far.write_text("x,y\n0.5,0.5\n30.0,40.0\n", encoding="utf-8")   # 50 m from the start
    common = ["run", "--video", str(scene / "uav.mp4"), "--ugv", "loop://", "--uav", "none",
              "--waypoints", str(far), "--check"]
    with pytest.raises(SystemExit) as exc:
        main(common + ["--max-radius", "20"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "far.csv:3" in err and "50.0 m" in err and "--max-radius" in err
    with pytest.raises(SystemExit) as exc:
        main(common + ["--max-radius", "60"])
    assert "beyond the" not in capsys.readouterr().err
