"""Clicks to ground points (ground.core.clicks): conventions, tilt, yaw, round trip."""

import math

import numpy as np
import pytest

from ground.core.camera import CameraModel
from ground.core.clicks import FramePose, ground_to_pixel, pixel_to_ground
from ground.core.frames import body_to_world

CAM = CameraModel(320.0, 320.0, 320.0, 240.0, 640, 480)


def test_centre_pixel_of_a_level_uav_is_its_nadir():
    pose = FramePose(2.0, -3.0, 3.0, 0.0, 0.0, 0.7)
    x, y = pixel_to_ground(CAM, pose, CAM.cx, CAM.cy)
    assert (x, y) == pytest.approx((2.0, -3.0), abs=1e-9)


def test_image_top_is_the_nose_and_yaw_turns_it():
    # 100 px above the centre at z = 3 m, f = 320 px: 0.9375 m ahead of the nadir.
    ahead = 3.0 * 100.0 / 320.0
    x, y = pixel_to_ground(CAM, FramePose(0.0, 0.0, 3.0, 0.0, 0.0, 0.0), CAM.cx, CAM.cy - 100)
    assert (x, y) == pytest.approx((ahead, 0.0), abs=1e-9)       # nose east: +x
    x, y = pixel_to_ground(CAM, FramePose(0.0, 0.0, 3.0, 0.0, 0.0, math.pi / 2), CAM.cx, CAM.cy - 100)
    assert (x, y) == pytest.approx((0.0, ahead), abs=1e-9)       # nose north: +y
    # Left of the centre is the UAV's left (+y at yaw 0): an unmirrored top view.
    x, y = pixel_to_ground(CAM, FramePose(0.0, 0.0, 3.0, 0.0, 0.0, 0.0), CAM.cx - 100, CAM.cy)
    assert (x, y) == pytest.approx((0.0, ahead), abs=1e-9)


@pytest.mark.parametrize("roll,pitch,yaw", [(0.2, 0.0, 0.0), (0.0, -0.25, 0.4), (0.15, 0.1, -2.0)])
def test_tilted_optical_axis_hits_where_the_body_axis_points(roll, pitch, yaw):
    # Independent of the camera code: the optical axis is the body's -z; intersect it
    # with the ground from the UAV's position.
    p = np.array([1.0, 2.0, 3.0])
    d = body_to_world(roll, pitch, yaw) @ np.array([0.0, 0.0, -1.0])
    expect = p[:2] + d[:2] * (p[2] / -d[2])
    got = pixel_to_ground(CAM, FramePose(1.0, 2.0, 3.0, roll, pitch, yaw), CAM.cx, CAM.cy)
    assert got == pytest.approx(tuple(expect), abs=1e-9)


def test_tilt_is_compensated_not_ignored():
    level = pixel_to_ground(CAM, FramePose(0, 0, 3.0, 0.0, 0.0, 0.0), 100.0, 50.0)
    tilted = pixel_to_ground(CAM, FramePose(0, 0, 3.0, 0.0, 0.2, 0.0), 100.0, 50.0)
    assert math.dist(level, tilted) > 0.5


@pytest.mark.parametrize("u,v", [(0.0, 0.0), (639.0, 479.0), (123.4, 400.2), (320.0, 10.0)])
def test_round_trip(u, v):
    pose = FramePose(-4.0, -7.5, 2.7, 0.12, -0.08, 1.1)
    x, y = pixel_to_ground(CAM, pose, u, v)
    assert ground_to_pixel(CAM, pose, x, y) == pytest.approx((u, v), abs=1e-6)


def test_bad_clicks_are_refused():
    pose = FramePose(0, 0, 3.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="outside"):
        pixel_to_ground(CAM, pose, 700.0, 10.0)
    with pytest.raises(ValueError, match="not a number"):
        pixel_to_ground(CAM, pose, math.nan, 10.0)
    with pytest.raises(ValueError, match="too low"):
        pixel_to_ground(CAM, FramePose(0, 0, 0.0, 0.0, 0.0, 0.0), 10.0, 10.0)
    with pytest.raises(ValueError, match="horizon"):
        # Rolled 80 degrees: the image's far edge looks above the horizon.
        pixel_to_ground(CAM, FramePose(0, 0, 3.0, 1.4, 0.0, 0.0), 0.0, 240.0)
