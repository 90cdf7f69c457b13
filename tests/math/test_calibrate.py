"""Camera TOML files and ``agc calibrate`` on synthetic chessboard views.

The views are rendered here: a board texture warped (``warpPerspective``) into a known
pinhole camera at several poses, rendered at twice the size and area-downscaled so
edges are anti-aliased like a real photograph."""

import math
import warnings

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ground.core.camera import (CameraModel, UncalibratedCameraWarning, camera_or_default,
                           default_camera, load_camera, save_camera)
from ground.cli import cli
from ground.commands.calibrate import calibrate_views, iter_source
from ground.errors import AgcError, ConfigError

BOARD = (9, 6)
SQUARE = 0.025
TRUE = dict(fx=820.0, fy=815.0, cx=331.0, cy=236.5, w=640, h=480)
POSES = [((0.0, 0.0, 0.0), (0.0, 0.0, 0.55)), ((0.35, 0.0, 0.0), (0.02, -0.01, 0.6)),
         ((0.0, -0.4, 0.1), (-0.03, 0.02, 0.6)), ((-0.3, 0.3, -0.2), (0.0, 0.03, 0.65)),
         ((0.25, 0.35, 0.3), (0.05, -0.02, 0.7)), ((-0.2, -0.3, 1.6), (0.01, 0.0, 0.6)),
         ((0.45, -0.15, -0.1), (-0.04, -0.03, 0.62)), ((0.1, 0.5, 0.05), (0.03, 0.04, 0.68))]


def board_texture(s=60, margin=60):
    cols, rows = BOARD[0] + 1, BOARD[1] + 1
    tex = np.full((rows * s + 2 * margin, cols * s + 2 * margin), 255, np.uint8)
    for j in range(rows):
        for i in range(cols):
            if (i + j) % 2 == 0:
                tex[margin + j * s: margin + (j + 1) * s, margin + i * s: margin + (i + 1) * s] = 0
    return tex, s, margin


def render_views(seed=0):
    rng = np.random.default_rng(seed)
    tex, s, m = board_texture()
    th, tw = tex.shape
    # Render at 2x then area-downscale: pixel u of the output is 2u + 0.5 at 2x.
    K2 = np.array([[2 * TRUE["fx"], 0, 2 * TRUE["cx"] + 0.5], [0, 2 * TRUE["fy"], 2 * TRUE["cy"] + 0.5],
                   [0, 0, 1]])
    # Texture pixel -> board plane (m): inner corner (0, 0) at texture (m + s, m + s).
    corners_tex = np.float32([[0, 0], [tw, 0], [tw, th], [0, th]])
    corners_obj = np.float32([[(x - m - s) / s * SQUARE, (y - m - s) / s * SQUARE, 0.0]
                              for x, y in corners_tex])
    views = []
    for k, (rvec, tvec) in enumerate(POSES):
        # Centre the board on the optical axis before the pose's own offset.
        centre = np.array([BOARD[0] - 1, BOARD[1] - 1, 0.0]) * SQUARE / 2
        r = np.array(rvec)
        R, _ = cv2.Rodrigues(r)
        t = np.array(tvec) - R @ centre
        img_pts, _ = cv2.projectPoints(corners_obj, r, t, K2, None)
        H = cv2.getPerspectiveTransform(corners_tex, img_pts.reshape(4, 2).astype(np.float32))
        big = cv2.warpPerspective(tex, H, (2 * TRUE["w"], 2 * TRUE["h"]), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=150)
        img = cv2.resize(big, (TRUE["w"], TRUE["h"]), interpolation=cv2.INTER_AREA).astype(np.float32)
        img = np.clip(img * 0.8 + 25 + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        views.append((f"view{k}.png", cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)))
    return views


@pytest.fixture(scope="module")
def views():
    return render_views()


def test_calibration_recovers_the_intrinsics(views):
    cal = calibrate_views(views, BOARD, SQUARE)
    assert len(cal.used) == len(views) and not cal.skipped
    cam = cal.camera
    assert cam.fx == pytest.approx(TRUE["fx"], rel=0.02)
    assert cam.fy == pytest.approx(TRUE["fy"], rel=0.02)
    assert cam.cx == pytest.approx(TRUE["cx"], abs=6.0)
    assert cam.cy == pytest.approx(TRUE["cy"], abs=6.0)
    assert (cam.width, cam.height) == (TRUE["w"], TRUE["h"])
    assert cal.rms_px < 0.5


def test_per_view_errors_agree_with_the_rms(views):
    """Every view has the same number of corners, so OpenCV's overall RMS is the root
    of the mean of the squared per-view figures; each view's must be of its size."""
    cal = calibrate_views(views, BOARD, SQUARE)
    pv = np.array(cal.per_view_px)
    assert len(pv) == len(views)
    assert math.sqrt(float(np.mean(pv ** 2))) == pytest.approx(cal.rms_px, rel=1e-3)
    assert pv.max() < 3 * cal.rms_px and pv.max() < 0.5


def test_agc_calibrate_writes_the_camera_file(views, tmp_path):
    folder = tmp_path / "shots"
    folder.mkdir()
    for name, img in views:
        cv2.imwrite(str(folder / name), img)
    # One view without a board is skipped, not fatal.
    cv2.imwrite(str(folder / "zz_blank.png"), np.full((480, 640, 3), 128, np.uint8))
    out = tmp_path / "camera.toml"
    res = CliRunner().invoke(cli, ["calibrate", str(folder), "--board", "9x6", "--square", "0.025",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "RMS reprojection error" in res.output and "board found in 8 of 9 views" in res.output
    cam = load_camera(out)
    assert cam.calibrated and cam.fx == pytest.approx(TRUE["fx"], rel=0.02)
    rms = float(res.output.split("RMS reprojection error:")[1].split()[0])
    assert 0.0 < rms < 0.5
    # A glob selects the same images.
    res = CliRunner().invoke(cli, ["calibrate", str(folder / "view*.png"), "--out", str(out)])
    assert res.exit_code == 0 and "board found in 8 of 8 views" in res.output


def test_agc_calibrate_from_a_video(views, tmp_path):
    path = tmp_path / "board.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    assert vw.isOpened()
    for _, img in views:
        for _ in range(3):
            vw.write(img)
    vw.release()
    frames = list(iter_source(str(path), max_frames=8))
    assert len(frames) == 8
    cal = calibrate_views(frames, BOARD, SQUARE)
    assert cal.camera.fx == pytest.approx(TRUE["fx"], rel=0.03)


def test_calibrate_errors_are_one_clear_line(tmp_path):
    r = CliRunner()
    res = r.invoke(cli, ["calibrate", str(tmp_path / "nothing"), "--out", str(tmp_path / "c.toml")])
    assert res.exit_code != 0 and isinstance(res.exception, AgcError)
    assert "no such file or folder" in str(res.exception)
    res = r.invoke(cli, ["calibrate", str(tmp_path), "--board", "nine"])
    assert res.exit_code == 2 and "not a board size" in res.output
    res = r.invoke(cli, ["calibrate", str(tmp_path), "--board", "6x6"])
    assert res.exit_code == 2 and "ambiguous" in res.output
    (tmp_path / "blank.png").write_bytes(cv2.imencode(".png", np.zeros((48, 64), np.uint8))[1].tobytes())
    res = r.invoke(cli, ["calibrate", str(tmp_path), "--out", str(tmp_path / "c.toml")])
    assert isinstance(res.exception, AgcError) and "only 0 of 1 views" in str(res.exception)
    res = r.invoke(cli, ["calibrate", str(tmp_path), "--square", "-1"])
    assert res.exit_code == 2 and "--square" in res.output


def test_camera_toml_round_trip(tmp_path):
    cam = CameraModel(901.5, 899.0, 641.2, 359.9, 1280, 720, (-0.1, 0.02, 0.001, -0.002, 0.0005), True)
    p = tmp_path / "cam.toml"
    save_camera(cam, p, rms_px=0.21)
    back = load_camera(p)
    assert back == cam


@pytest.mark.parametrize("body,needle", [
    ("[camera]\nwidth = 1280\nheight = 720\nfy = 1.0\ncx = 1.0\ncy = 1.0\n", "missing key 'fx'"),
    ("[camera]\nwidth = 1280\nheight = 720\nfx = 'big'\nfy = 1.0\ncx = 1.0\ncy = 1.0\n", "key 'fx'"),
    ("[camera]\nwidth = 1280\nheight = 720\nfx = -5.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\n", "key 'fx' must be > 0"),
    ("[camera]\nwidth = 1280\nheight = 720\nfx = 5.0\nfy = 1.0\ncx = 1300.0\ncy = 1.0\n", "key 'cx'"),
    ("[camera]\nwidth = 1280\nheight = 720\nfx = 5.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\ndistortion = [1, 2]\n",
     "key 'distortion'"),
    ("[camera]\nwidth = 1280\nheight = 720\nfx = 5.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\nfocal = 3\n",
     "unknown key 'focal'"),
    ("[camera]\nwidth = 12.5\nheight = 720\nfx = 5.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\n", "whole pixels"),
    ("fx = 1000\n", "no [camera] table"),
    ("[camera\nfx = 1\n", "not valid TOML"),
])
def test_malformed_camera_files_name_the_problem(tmp_path, body, needle):
    p = tmp_path / "bad.toml"
    p.write_text(body)
    with pytest.raises(ConfigError) as e:
        load_camera(p)
    assert needle in str(e.value) and "bad.toml" in str(e.value)


def test_missing_camera_file():
    with pytest.raises(ConfigError, match="not found"):
        load_camera("/nonexistent/camera.toml")


def test_default_camera_warns_and_fits_the_frame(tmp_path):
    with pytest.warns(UncalibratedCameraWarning, match="no camera calibration"):
        cam = camera_or_default(None)
    assert (cam.fx, cam.fy, cam.width, cam.height) == (1000.0, 1000.0, 1280, 720) and not cam.calibrated
    with pytest.warns(UncalibratedCameraWarning):
        small = camera_or_default(None, 640, 480)
    assert small.fx == small.fy == 500.0 and (small.cx, small.cy) == (320.0, 240.0)
    p = tmp_path / "c.toml"
    save_camera(CameraModel(1000, 1000, 640, 360, 1280, 720, calibrated=True), p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        half = camera_or_default(p, 640, 360)
    assert half.fx == 500.0 and half.cx == 320.0 and half.calibrated
    with pytest.raises(ConfigError, match="aspect ratio"):
        camera_or_default(p, 640, 480)
    assert default_camera() == CameraModel()
