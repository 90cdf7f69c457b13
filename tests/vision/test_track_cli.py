"""``agc track`` on a small synthetic video file written here; ``agc bench vision`` runs."""

import csv
import json
import math

import cv2
import pytest
from click.testing import CliRunner

from ground.core.camera import default_camera
from ground.cli import cli
from ground.commands.track import HEADER
from ground.errors import AgcError
from ground.vision.synthetic import CONDITIONS, SyntheticCamera, trajectory

W, H = 640, 480


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """30 frames at 10 fps: the UGV drives a loop, leaves the frame for frames 20-24."""
    d = tmp_path_factory.mktemp("track")
    path = d / "ugv.avi"
    # MJPG in AVI at high quality: lossless enough that centroids stay sub-pixel.
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (W, H))
    assert writer.isOpened()
    cam = SyntheticCamera(W, H, CONDITIONS["clean"], seed=8, marker_radius_px=6, spacing_px=24.0)
    truths = []
    for i, (rc, rh) in enumerate(trajectory(30, W, H, 24.0, "loop", seed=8)):
        if 20 <= i < 25:
            rc, rh = (-100.0, -100.0), (-120.0, -100.0)
        frame, truth = cam.render(rc, rh)
        writer.write(frame)
        truths.append(truth)
    writer.release()
    return path, truths


def _rows(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_track_csv_header_and_contents(tmp_path, video):
    path, truths = video
    out = tmp_path / "poses.csv"
    vid = tmp_path / "annotated.mp4"
    r = CliRunner().invoke(cli, ["track", str(path), "--csv", str(out), "--video", str(vid),
                                 "--marker-spacing", "0.15"])
    assert r.exit_code == 0, r.output
    header, rows = _rows(out)
    assert ",".join(header) == "frame,t_s,found,x_rc,y_rc,x_rh,y_rh,beta_rad,z_m,quality"
    assert header == HEADER
    assert len(rows) == 30
    cam = default_camera(W, H)
    for i, (row, truth) in enumerate(zip(rows, truths)):
        rec = dict(zip(header, row))
        assert int(rec["frame"]) == i and float(rec["t_s"]) == pytest.approx(i / 10.0, abs=1e-3)
        if not truth.visible:
            assert rec["found"] == "0" and rec["x_rc"] == "" and rec["beta_rad"] == ""
            continue
        assert rec["found"] == "1"
        rc = (float(rec["x_rc"]), float(rec["y_rc"]))
        rh = (float(rec["x_rh"]), float(rec["y_rh"]))
        assert math.dist(rc, truth.rc) < 0.5 and math.dist(rh, truth.rh) < 0.5
        # beta: heading of R_c -> R_h in the level frame (x forward = image up, y left).
        du, dv = truth.rh[0] - truth.rc[0], truth.rh[1] - truth.rc[1]
        beta_true = math.atan2(-du / cam.fx, -dv / cam.fy)
        # Smoothed by DES: close to the truth but not equal on a curve.
        assert abs(math.remainder(float(rec["beta_rad"]) - beta_true, 2 * math.pi)) < 0.25
        # z from the spacing: 0.15 m seen as 24 px with the default camera.
        assert float(rec["z_m"]) > 0
        assert 0.0 <= float(rec["quality"]) <= 1.0
    assert vid.exists() and vid.stat().st_size > 1000
    cap = cv2.VideoCapture(str(vid))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 30
    cap.release()
    assert "no camera calibration" in r.output  # the warning without --camera


def test_track_with_colors_file_and_frame_limit(tmp_path, video):
    from ground.vision.colors import default_colors, save_colors
    path, _ = video
    colors = tmp_path / "colors.toml"
    save_colors(default_colors(), colors)
    out = tmp_path / "p.csv"
    r = CliRunner().invoke(cli, ["track", str(path), "--csv", str(out), "--colors", str(colors),
                                 "--frames", "5"])
    assert r.exit_code == 0, r.output
    _, rows = _rows(out)
    assert len(rows) == 5 and all(row[2] == "1" for row in rows)


def test_track_missing_file_is_one_clear_error(tmp_path):
    r = CliRunner().invoke(cli, ["track", str(tmp_path / "nope.mp4"), "--csv", str(tmp_path / "o.csv")])
    assert r.exit_code != 0
    from ground.errors import SourceError
    assert isinstance(r.exception, SourceError)
    assert "no such file" in str(r.exception) and "camera index" in str(r.exception)


def test_track_unreadable_file_and_bad_colors(tmp_path, video):
    from ground.errors import ConfigError, SourceError
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video")
    r = CliRunner().invoke(cli, ["track", str(junk), "--csv", str(tmp_path / "o.csv")])
    assert isinstance(r.exception, SourceError)
    bad = tmp_path / "bad.toml"
    bad.write_text("[rc]\nh = 3\n")
    r = CliRunner().invoke(cli, ["track", str(video[0]), "--csv", str(tmp_path / "o.csv"),
                                 "--colors", str(bad)])
    assert isinstance(r.exception, ConfigError)


def test_camera_file_and_bad_sources(tmp_path, video):
    from ground.core.camera import CameraModel, save_camera
    from ground.errors import ConfigError, SourceError
    cam_file = tmp_path / "camera.toml"
    save_camera(CameraModel(800.0, 800.0, 320.0, 240.0, W, H), cam_file)
    out = tmp_path / "p.csv"
    r = CliRunner().invoke(cli, ["track", str(video[0]), "--csv", str(out), "--camera", str(cam_file),
                                 "--frames", "3", "--marker-spacing", "0.2"])
    assert r.exit_code == 0, r.output
    assert "no camera calibration" not in r.output
    header, rows = _rows(out)
    # 0.2 m seen as 24 px with f = 800 px: z = 800 * 0.2 / 24 (DES-smoothed, starts exact).
    assert float(rows[0][header.index("z_m")]) == pytest.approx(800 * 0.2 / 24.0, rel=0.03)
    # A missing camera file fails before the CSV is touched.
    before = out.read_bytes()
    r = CliRunner().invoke(cli, ["track", str(video[0]), "--csv", str(out), "--camera", str(tmp_path / "no.toml")])
    assert isinstance(r.exception, ConfigError) and out.read_bytes() == before
    for src in ("99", "rtsp://127.0.0.1:1/none", str(tmp_path)):
        r = CliRunner().invoke(cli, ["track", src, "--csv", str(tmp_path / "o.csv")])
        assert isinstance(r.exception, SourceError), src


def test_main_prints_one_line_error(tmp_path, capsys):
    from ground.cli import main
    with pytest.raises(SystemExit) as exc:
        main(["track", str(tmp_path / "missing.mp4"), "--csv", str(tmp_path / "o.csv")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("agc: error: video source")


def test_bench_vision_runs_and_prints_keys():
    r = CliRunner().invoke(cli, ["bench", "vision", "--json", "--frames", "5", "--repeats", "1"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output.strip().splitlines()[-1])
    for key in ("track_fps_720p", "acquire_ms_720p", "naive_fps_720p", "mean_err_px", "miss_rate",
                "track_fps_480p", "naive_fps_480p"):
        assert key in res
    assert "clean_720p" in res["conditions"] and "naive_mean_err_px" in res["conditions"]["noise12_480p"]


def test_track_aruco_backend(tmp_path):
    """One tag: CSV rc = tag centre, beta = the tag's heading, z = from the tag's size."""
    from ground.vision.synthetic import render_aruco, textured_background
    bg = textured_background(W, H, seed=4)
    path = tmp_path / "tag.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (W, H))
    side = 0.10 * 500.0 / 2.0  # a 10 cm tag seen from 2 m by the default 640 px camera (f = 500)
    truth = []
    for i in range(8):
        c, hd = (300.0 + 4.0 * i, 240.0 - 2.0 * i), -1.2  # image heading: up and a bit right
        writer.write(render_aruco(bg, c, hd, side))
        truth.append(c)
    writer.release()
    out = tmp_path / "tag.csv"
    r = CliRunner().invoke(cli, ["track", str(path), "--csv", str(out), "--backend", "aruco",
                                 "--tag-size", "0.10", "--marker-spacing", "0.15"])
    assert r.exit_code == 0, r.output
    header, rows = _rows(out)
    assert len(rows) == 8
    for row, c in zip(rows, truth):
        rec = dict(zip(header, row))
        assert rec["found"] == "1"
        assert math.dist((float(rec["x_rc"]), float(rec["y_rc"])), c) < 0.5
        # image heading -1.2 rad (du = cos, dv = sin): forward = -dv, left = -du.
        beta_true = math.atan2(-math.cos(-1.2), -math.sin(-1.2))
        assert abs(math.remainder(float(rec["beta_rad"]) - beta_true, 2 * math.pi)) < 0.03
        assert float(rec["z_m"]) == pytest.approx(2.0, rel=0.03)


def _cut(src, dst, keep: int):
    dst.write_bytes(src.read_bytes()[:keep])
    return dst


def test_truncated_video_is_an_error_that_keeps_the_rows_it_could_read(tmp_path, video):
    path, _ = video
    cut = _cut(path, tmp_path / "cut.avi", len(path.read_bytes()) // 2)
    out = tmp_path / "cut.csv"
    r = CliRunner().invoke(cli, ["track", str(cut), "--csv", str(out)], standalone_mode=False)
    assert r.exit_code != 0
    _, rows = _rows(out)                       # what could be decoded is kept
    assert 0 < len(rows) < 30
    assert (f"{cut}: the file announces 30 frames but only {len(rows)} could be decoded"
            in str(r.exception)) and f"{out} has those {len(rows)} rows" in str(r.exception)
    assert f"{len(rows)} frames (of 30 announced: truncated)" in r.stdout
    # Through the real entry point: one error line, exit 2.
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "ground.cli", "track", str(cut), "--csv", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    [err] = [ln for ln in p.stderr.splitlines() if ln.startswith("agc: error:")]
    assert "announces 30 frames" in err
    # The whole file: no warning.
    r = CliRunner().invoke(cli, ["track", str(path), "--csv", str(out)])
    assert r.exit_code == 0 and "announces" not in r.stderr and "30 frames, markers" in r.stdout


def test_failed_track_leaves_no_csv_and_keeps_an_old_one(tmp_path, video):
    from ground.errors import SourceError
    path, _ = video
    data = path.read_bytes()
    # Cut inside the first frame: the file opens (its header is whole) but nothing decodes.
    cut = _cut(path, tmp_path / "head.avi", data.index(b"00dc", data.index(b"movi")) + 64)
    out = tmp_path / "poses.csv"
    r = CliRunner().invoke(cli, ["track", str(cut), "--csv", str(out)])
    assert isinstance(r.exception, SourceError) and "gave no frame" in str(r.exception)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["head.avi"]  # no CSV, no .part
    out.write_text("an earlier run\n")
    r = CliRunner().invoke(cli, ["track", str(path), "--csv", str(out), "--video",
                                 str(tmp_path / "no" / "such" / "dir.mp4")])
    assert isinstance(r.exception, AgcError) and "cannot write video" in str(r.exception)
    assert out.read_text() == "an earlier run\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["head.avi", "poses.csv"]


def test_marker_spacing_defaults_to_the_ugv_markers(tmp_path, video):
    """Without --marker-spacing the altitude comes from the agc UGV's 0.2 m spacing, the
    simulated UGV's too, so tracking a simulated run's video needs no option."""
    from ground.core.camera import save_camera, CameraModel
    from ground.sim.scenario import UgvConfig, load_scenario
    assert UgvConfig().marker_spacing == load_scenario("paper").ugv.marker_spacing == 0.2
    cam_file = tmp_path / "cam.toml"
    save_camera(CameraModel(800.0, 800.0, 320.0, 240.0, W, H), cam_file)
    out = tmp_path / "p.csv"
    r = CliRunner().invoke(cli, ["track", str(video[0]), "--csv", str(out), "--camera", str(cam_file),
                                 "--frames", "3"])
    assert r.exit_code == 0, r.output
    header, rows = _rows(out)
    assert float(rows[0][header.index("z_m")]) == pytest.approx(800 * 0.2 / 24.0, rel=0.03)
    assert "default: 0.2" in CliRunner().invoke(cli, ["track", "--help"]).output
