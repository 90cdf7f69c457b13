"""The live video adapter for real runs: newest frame only, times on the session clock."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from ground.errors import SourceError
from ground.mission.session import CaptureVideo, WallClock


def test_capture_video_hands_the_newest_frame_once(tmp_path):
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (64, 48))
    for k in range(25):
        w.write(np.full((48, 64, 3), k * 10, np.uint8))
    w.release()
    clock = WallClock()
    video = CaptureVideo(str(path), clock, latency_s=0.1)
    seen = []
    deadline = time.monotonic() + 5.0
    while not video.ended and time.monotonic() < deadline:
        f = video.read(clock.now())
        if f is not None:
            seen.append(f)
        time.sleep(0.005)
    f = video.read(clock.now())
    if f is not None:
        seen.append(f)
    video.close()
    idx = [f.index for f in seen]
    assert idx == sorted(set(idx)) and idx[-1] == 24  # each frame at most once, in order
    assert all(b.t > a.t for a, b in zip(seen, seen[1:]))
    assert seen[-1].t < clock.now() - 0.1 + 1e-3  # capture time = grab time - latency
    assert seen[-1].image.shape == (48, 64, 3)


def test_capture_video_of_a_missing_file_is_a_source_error(tmp_path):
    with pytest.raises(SourceError):
        CaptureVideo(str(tmp_path / "nope.mp4"), WallClock())
