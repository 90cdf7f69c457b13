"""`agc replay` and the states generator behind it, on a record of a real simulated run
(the firmware in MicroPython, rendered video: the record holds JPEG camera frames)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.infra.record import read_record
from ground.mission.replay import paced, states
from ground.sim.rig import run_simulation


@pytest.fixture(scope="module")
def sil_record(simulated_record):
    return simulated_record("short", "sil", 12.0)


def test_states_follow_the_session_and_pair_each_frame_with_its_detection(sil_record):
    data = read_record(sil_record)
    seq = list(states(data, step_s=0.1))
    span = data.time_span()
    assert seq[0].t == span[0] and seq[-1].t >= span[1] - 1e-9
    assert all(b.t - a.t == pytest.approx(0.1) for a, b in zip(seq, seq[1:]))
    assert sum(s.messages for s in seq[-1:]) == sum(
        len(data.messages(t)) for t in data.topics if t != "/ugv/wire")
    views = [s.view for s in seq if s.view is not None]
    assert len(views) == len(data.messages("/uav/camera"))
    assert all(v.jpeg[:2] == b"\xff\xd8" for v in views)
    # What the session found in that very frame (same capture time), not a later one.
    found = [v for v in views if v.detection is not None]
    assert len(found) >= 0.9 * len(views)
    assert all(v.detection["t_capture"] == pytest.approx(v.t_capture) for v in found)
    last = seq[-1]
    assert last.phase == "stop" and last.uav_pose is not None and last.ugv_estimate is not None
    # Estimate and truth both there, and apart: within a few cm of each other.
    assert math.hypot(last.ugv_estimate["x"] - last.truth_ugv["x"],
                      last.ugv_estimate["y"] - last.truth_ugv["y"]) < 0.1


def test_paced_spaces_states_by_session_time_over_speed():
    class S:
        def __init__(self, t):
            self.t = t

    now = [100.0]
    slept = []

    def sleep(dt):
        slept.append(dt)
        now[0] += dt

    out = list(paced([S(0.5 * k) for k in range(11)], 10.0, clock=lambda: now[0], sleep=sleep))
    assert len(out) == 11 and sum(slept) == pytest.approx(0.5)  # 5 s of session at 10x
    slept.clear()
    assert len(list(paced([S(0.5 * k) for k in range(11)], None, sleep=sleep))) == 11 and not slept
    with pytest.raises(ValueError):
        list(paced([S(0.0)], 0.0))


def test_replay_prints_progress_and_the_end_of_the_run(sil_record):
    res = CliRunner().invoke(cli, ["replay", str(sil_record), "--fast", "--every", "2"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith(f"replaying {sil_record}: scenario short")
    ts = [float(l.split()[1].split("/")[0]) for l in lines if l.startswith("t ")]
    assert len(ts) >= 6 and ts == sorted(ts)
    assert "end of the run: duration limit reached" in res.output
    assert "TRUNCATED" not in res.output


def test_replay_at_a_speed_takes_the_session_time_over_that_speed(sil_record):
    span = read_record(sil_record).time_span()
    t0 = time.monotonic()
    res = CliRunner().invoke(cli, ["replay", str(sil_record), "--speed", "40"])
    wall = time.monotonic() - t0
    assert res.exit_code == 0, res.output
    assert wall >= 0.95 * (span[1] - span[0]) / 40  # paced, never ahead of the record


def test_replay_video_has_every_frame_with_its_overlays(sil_record, tmp_path):
    import base64

    import cv2

    data = read_record(sil_record)
    out = tmp_path / "report.mp4"
    res = CliRunner().invoke(cli, ["replay", str(sil_record), "--video", str(out)])
    assert res.exit_code == 0, res.output
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    imgs = data.messages("/uav/camera")
    assert len(frames) == len(imgs)
    raw = cv2.imdecode(np.frombuffer(base64.b64decode(imgs[-1][1]["data"]), np.uint8), 1)
    assert frames[-1].shape == raw.shape
    dets = {round(m["t_capture"], 6): m for _, m in data.messages("/vision/detection")}
    det = dets[round(imgs[-1][0], 6)]
    # The R_c ring (yellow, 12 px radius) drawn where the session found R_c in that frame.
    u, v = det["rc"]
    ring = frames[-1][int(round(v)), int(round(u)) + 12].astype(int)
    assert ring[1] > 180 and ring[2] > 180 and ring[0] < 120, ring  # BGR yellow
    before = raw[int(round(v)), int(round(u)) + 12].astype(int)
    assert not (before[1] > 180 and before[2] > 180 and before[0] < 120)
    # The text panel (t, phase, waypoint, d, alpha): white text on a black box, top left.
    panel = frames[-1][8:80, 8:200]
    assert (panel.max(axis=2) < 40).mean() > 0.5 and (panel.min(axis=2) > 200).any()


def test_replay_of_a_truncated_record_says_so_and_how_much(sil_record, tmp_path):
    cut = tmp_path / "cut.mcap"
    raw = sil_record.read_bytes()
    cut.write_bytes(raw[: len(raw) * 2 // 3])
    from ground.mission.replay import REPLAY_TOPICS

    data = read_record(cut, topics=REPLAY_TOPICS)  # what replay reads (no wire dump)
    res = CliRunner().invoke(cli, ["replay", str(cut), "--fast"])
    assert res.exit_code == 0, res.output
    assert "TRUNCATED record (the run did not close it): recovered" in res.output
    assert f"TRUNCATED: the record ends at t = {data.time_span()[1]:.2f} s" in res.output
    assert "end of the run" not in res.output


def test_replay_video_of_a_record_without_frames_is_one_clear_error(tmp_path, capsys):
    from ground.cli import main

    run_simulation("short", tmp_path, mode="dynamics", duration_s=3.0)
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(tmp_path), "--video", str(tmp_path / "x.mp4")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no camera frames" in err
