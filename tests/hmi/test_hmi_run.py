"""`agc run --hmi` with no route: the operator clicks the waypoint on a real video (a
file rendered by the simulator, a fixed camera looking down, `--uav none`) and the real
firmware on the unix board is driven towards the clicked ground point."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import threading

import cv2
import numpy as np
import pytest

from ground.core.camera import save_camera
from ground.infra.record import read_record
from protocol import host

from .conftest import click_image, wait_for
from .test_hmi_browser import let_run, open_hmi, take_control

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None,
                                reason="the micropython command is not installed")

CAM_AT = (-6.0, -7.0)            # ENU (m) of the fixed camera, 3 m up, level, yaw 0
UGV = (-6.3, -7.2, 0.4)          # the (still) UGV: x, y, yaw (rad)
FPS = 30.0


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from ground.sim.render import Renderer
    from ground.sim.scenario import load_scenario

    d = tmp_path_factory.mktemp("hmirun")
    sc = load_scenario("short")
    cam = sc.camera_model()
    renderer = Renderer(sc, cam, seed=0)
    w = cv2.VideoWriter(str(d / "uav.mp4"), cv2.VideoWriter.fourcc(*"mp4v"), FPS,
                        (cam.width, cam.height))
    rng = np.random.default_rng(0)
    # 20 s (the run is stopped from the HMI long before); the scene is still, so a
    # rendered view (fresh sensor noise) every 10 frames is enough.
    for i in range(int(20 * FPS)):
        if i % 10 == 0:
            img = renderer.render((CAM_AT[0], CAM_AT[1], 3.0), (0.0, 0.0, 0.0), UGV, rng=rng)
        w.write(img)
    w.release()
    save_camera(cam, d / "camera.toml")
    (d / "session.toml").write_text("[ugv]\nmarker_spacing = 0.2\n[video]\ncheck_s = 0.5\n",
                                    encoding="utf-8")
    return d, cam


def test_agc_run_hmi_without_a_route_drives_to_the_clicked_point(browser, scene, tmp_path):
    from ground.infra.sil import FirmwareProcess

    d, cam = scene
    with FirmwareProcess(lockstep=False) as fw:
        proc = subprocess.Popen(
            [sys.executable, "-m", "ground.cli", "run", "--video", str(d / "uav.mp4"), "--ugv",
             fw.port, "--uav", "none", "--camera", str(d / "camera.toml"), "--config",
             str(d / "session.toml"), "--hmi", "127.0.0.1:0", "--out", str(tmp_path / "out")],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        got = threading.Event()

        def pump():
            for line in proc.stdout:
                lines.append(line.rstrip())
                if line.startswith("HMI: http"):
                    got.set()
            got.set()

        threading.Thread(target=pump, daemon=True).start()
        try:
            assert got.wait(30), "\n".join(lines)
            url = next(x for x in lines if x.startswith("HMI: http")).split()[1]
            page = open_hmi(browser, url)
            wait_for(page, "window.agcState && window.agcState.phase === 'track' && "
                           "agcStats.shown > 2", 20, "tracking")
            take_control(page)
            u, v = cam.cx + 150, cam.cy - 90
            click_image(page, u, v)
            page.click("#confirm-yes")
            wait_for(page, "window.agcState.route.length === 1 && window.agcState.d !== null",
                     5, "the waypoint and SETPOINTs to it")
            let_run(page, 1.0)
            page.click("#buttons button[data-op=stop]")
            assert proc.wait(30) == 0, "\n".join(lines)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert "stopped: stopped by the operator" in "\n".join(lines)
    rec = read_record(tmp_path / "out" / "record.mcap")
    added = [m for _, m in rec.messages("/session/waypoint") if m["event"] == "added"]
    assert len(added) == 1
    # The click's ground point from the camera's true pose: a run without a UAV lives
    # in the camera's level frame (origin below it, x to the image's top, y to its
    # left); 3 m up (measured here from the markers' spacing, no height was given).
    want = (3.0 * (cam.cy - added[0]["source"]["v"]) / cam.fy,
            3.0 * (cam.cx - added[0]["source"]["u"]) / cam.fx)
    assert math.dist(want, (added[0]["x"], added[0]["y"])) < 0.05
    # The SETPOINTs on the wire point the still UGV at that ground point.
    tx = b"".join(bytes.fromhex(m["hex"]) for _, m in rec.messages("/ugv/wire") if m["dir"] == "tx")
    sps = [m for m in host.decode(tx) if getattr(m, "name", "") == "SETPOINT"]
    assert len(sps) >= 10
    dx, dy = want[0] - (UGV[0] - CAM_AT[0]), want[1] - (UGV[1] - CAM_AT[1])
    alpha = math.atan2(dy, dx) - UGV[2]
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    assert abs(sps[-1].fields["d"] - math.hypot(dx, dy)) < 0.05
    assert abs(sps[-1].fields["alpha"] - alpha) < 0.05
