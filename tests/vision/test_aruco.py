"""ArUco backend: tag centre and heading reported as the two marker points."""

import math

import numpy as np
import pytest

from ground.core.camera import default_camera
from ground.core.pose import PoseEstimator
from ground.vision import make_tracker
from ground.vision.synthetic import render_aruco, textured_background


@pytest.mark.parametrize("heading", [0.0, 0.7, 1.9, -2.6, math.pi - 0.05, -math.pi / 2])
def test_position_and_heading(heading):
    bg = textured_background(1280, 720, seed=2)
    tracker = make_tracker("aruco", tag_size_m=0.10, spacing_m=0.15)
    centre = (612.37, 341.81)
    det = tracker.update(render_aruco(bg, centre, heading, side_px=64.0))
    assert det.found
    assert math.dist(det.rc, centre) < 0.3
    got = math.atan2(det.rh[1] - det.rc[1], det.rh[0] - det.rc[0])
    assert abs(math.remainder(got - heading, 2 * math.pi)) < math.radians(0.3)
    # rh sits at the marker spacing: 0.15 m / 0.10 m tag sides ahead of the centre.
    assert math.dist(det.rc, det.rh) == pytest.approx(1.5 * 64.0, rel=0.003)


@pytest.mark.parametrize("side", [20.0, 26.0, 40.0])
def test_small_tags_under_noise_keep_heading_and_size(side):
    """Edge-fitted corners: OpenCV's own read small tags 2 deg and 2 % off; these do not."""
    import cv2
    bg = textured_background(640, 480, seed=4)
    rng = np.random.default_rng(int(side))
    for heading in (-1.2, 0.4, 2.9):
        img = render_aruco(bg, (300.3, 240.6), heading, side)
        img = cv2.add(img, rng.normal(0, 6, img.shape).astype(np.int16), dtype=cv2.CV_8U)
        det = make_tracker("aruco", tag_size_m=0.1, spacing_m=0.1).update(img)
        assert det.found
        got = math.atan2(det.rh[1] - det.rc[1], det.rh[0] - det.rc[0])
        assert abs(math.remainder(got - heading, 2 * math.pi)) < math.radians(0.5)
        assert math.dist(det.rc, det.rh) == pytest.approx(side, rel=0.006)
        assert math.dist(det.rc, (300.3, 240.6)) < 0.3


def test_tracks_a_moving_tag_and_feeds_pose():
    bg = textured_background(1280, 720, seed=3)
    tracker = make_tracker("aruco", tag_size_m=0.10, spacing_m=0.15)
    cam = default_camera()
    est = PoseEstimator(cam, 0.15)
    side = 0.10 * cam.fx / 3.0  # a 10 cm tag seen from 3 m
    acquired = 0
    for i in range(12):
        c = (500.0 + 7.3 * i, 300.0 + 3.1 * i)
        hd = 0.2 + 0.05 * i
        det = tracker.update(render_aruco(bg, c, hd, side))
        acquired += det.acquired
        assert det.found and math.dist(det.rc, c) < 0.3
        pose = est.estimate(det)
        assert pose.z == pytest.approx(3.0, rel=0.005)
    assert acquired == 1  # later frames found in the crop around the last tag


def test_lost_and_wrong_id():
    bg = textured_background(640, 480, seed=1)
    det = make_tracker("aruco").update(bg)
    assert not det.found and "ArUco" in det.reason
    frame = render_aruco(bg, (320.0, 240.0), 0.0, 60.0, tag_id=3)
    assert not make_tracker("aruco", tag_id=5).update(frame).found
    assert make_tracker("aruco", tag_id=3).update(frame).found


def test_bad_dictionary():
    from ground.errors import ConfigError
    with pytest.raises(ConfigError, match="dictionary"):
        make_tracker("aruco", dictionary="DICT_NOPE")
