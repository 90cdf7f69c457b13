"""The UAV camera renderer agrees with ``CameraModel.pixel_to_level``: a rendered
marker's centroid maps back to its true ground position within a few mm at several
attitudes (with and without lens distortion); the ground never looks like marker
paint; the UGV's forward camera sees what is ahead."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from ground.core.frames import level_to_world_xy
from ground.sim.render import Renderer, ground_texture
from ground.sim.scenario import PAINT_RC_BGR, PAINT_RH_BGR, load_scenario

ATTITUDES = [(0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.0, -0.25, 0.5), (0.15, 0.2, -2.0),
             (-0.3, 0.1, 2.5), (0.05, 0.3, 1.2)]


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def renderer(paper):
    return Renderer(paper, seed=3)


def paint_centroid(img: np.ndarray, bgr) -> tuple[float, float]:
    """Centroid (OpenCV convention) of the pixels within reach of a paint colour,
    weighted by how close they are (anti-aliased edges count partially)."""
    dist = np.abs(img.astype(np.int32) - np.array(bgr)).sum(axis=2).astype(np.float64)
    w = np.clip(1.0 - dist / 300.0, 0.0, 1.0) ** 2
    w[dist > 150] = 0.0
    m = cv2.moments(w.astype(np.float32))
    assert m["m00"] > 5.0, "marker not visible"
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def back_to_world(cam, px, uav, att):
    xl, yl = cam.pixel_to_level(px[0], px[1], uav[2], att[0], att[1])
    wx, wy = level_to_world_xy(xl, yl, att[2])
    return uav[0] + wx, uav[1] + wy


@pytest.mark.parametrize("att", ATTITUDES)
def test_marker_centroids_map_back_to_ground_truth(renderer, paper, att):
    uav = (-7.6, -8.3, 3.0)
    ugv = (-8.0, -8.0, 0.7)
    img = renderer.render(uav, att, ugv, noise=False)
    s = paper.ugv.marker_spacing
    truth = {PAINT_RC_BGR: (ugv[0], ugv[1]),
             PAINT_RH_BGR: (ugv[0] + s * math.cos(ugv[2]), ugv[1] + s * math.sin(ugv[2]))}
    for paint, (tx, ty) in truth.items():
        wx, wy = back_to_world(renderer.cam, paint_centroid(img, paint), uav, att)
        assert math.hypot(wx - tx, wy - ty) < 0.004, (att, paint)


def test_marker_positions_agree_with_level_to_pixel_at_other_heights(paper):
    r = Renderer(paper, noise=False)
    for z in (1.5, 5.0):
        uav, att, ugv = (-8.3, -7.8, z), (0.1, -0.12, -0.4), (-8.0, -8.0, 2.0)
        img = r.render(uav, att, ugv, noise=False)
        from ground.core.frames import world_to_level_xy
        xl, yl = world_to_level_xy(ugv[0] - uav[0], ugv[1] - uav[1], att[2])
        u, v = r.cam.level_to_pixel(xl, yl, z, att[0], att[1])
        cu, cv = paint_centroid(img, PAINT_RC_BGR)
        assert math.hypot(cu - u, cv - v) < 0.15 * (3.0 / z) + 0.1


def test_distorted_lens_still_agrees(paper):
    cam = dataclasses.replace(paper.camera, dist=(-0.25, 0.08, 0.001, -0.001, 0.0))
    sc = dataclasses.replace(paper, camera=cam)
    r = Renderer(sc)
    assert r.cam.has_distortion()
    uav, ugv = (-7.0, -8.9, 3.0), (-8.0, -8.0, -0.5)    # UGV near the image corner
    for att in ATTITUDES[:3]:
        img = r.render(uav, att, ugv, noise=False)
        wx, wy = back_to_world(r.cam, paint_centroid(img, PAINT_RC_BGR), uav, att)
        assert math.hypot(wx - ugv[0], wy - ugv[1]) < 0.006


def test_image_top_is_the_nose_and_left_is_left(renderer):
    # UAV yawed to face north; UGV 1 m north (ahead) then 1 m west (left of the nose)
    uav, att = (-8.0, -8.0, 3.0), (0.0, 0.0, math.pi / 2)
    cx, cy = renderer.cam.cx, renderer.cam.cy
    u, v = paint_centroid(renderer.render(uav, att, (-8.0, -7.0, 0.0), noise=False), PAINT_RC_BGR)
    assert v < cy - 50 and abs(u - cx) < 1
    u, v = paint_centroid(renderer.render(uav, att, (-9.0, -8.0, 0.0), noise=False), PAINT_RC_BGR)
    assert u < cx - 50 and abs(v - cy) < 1


def test_the_vision_tracker_finds_the_rendered_ugv_under_noise(paper):
    from ground.vision import make_tracker
    sc = dataclasses.replace(paper, noise=dataclasses.replace(paper.noise, sensor_sigma=6.0,
                                                              blur_sigma_px=0.7, jpeg_quality=80))
    r = Renderer(sc, seed=5)
    tracker = make_tracker()
    rng = np.random.default_rng(1)
    for att in ATTITUDES:
        uav, ugv = (-7.6, -8.3, 3.0), (-8.0, -8.0, 0.7)
        tracker.reset()
        det = tracker.update(r.render(uav, att, ugv, rng=rng))
        assert det.found, det.reason
        wx, wy = back_to_world(r.cam, det.rc, uav, att)
        assert math.hypot(wx - ugv[0], wy - ugv[1]) < 0.02


def test_ground_and_obstacles_never_look_like_markers(paper):
    from ground.vision import make_tracker
    tracker = make_tracker()
    r = Renderer(paper, seed=2)
    x0, y0, x1, y1 = paper.world.extent
    rng = np.random.default_rng(0)
    # look at every obstacle and at random places, without the UGV
    spots = [ob.center for ob in paper.world.obstacles]
    spots += [(rng.uniform(x0 + 2, x1 - 2), rng.uniform(y0 + 2, y1 - 2)) for _ in range(6)]
    for (x, y) in spots:
        tracker.reset()
        det = tracker.update(r.render((x, y, 3.0), (0.1, -0.1, 0.3), None))
        assert not det.found
    tex = ground_texture(paper.world.texture_seed, tuple(paper.world.extent),
                         paper.world.texture_px_per_m)
    hsv = cv2.cvtColor(tex, cv2.COLOR_BGR2HSV)
    assert hsv[..., 1].max() <= 80                   # saturation <= 0.31
    assert tex.std() > 8.0                           # textured, not flat


def test_texture_is_seeded_and_frames_are_deterministic(paper):
    a = ground_texture(1, (-2.0, -2.0, 2.0, 2.0), 50.0)
    b = ground_texture(1, (-2.0, -2.0, 2.0, 2.0), 50.0)
    c = ground_texture(2, (-2.0, -2.0, 2.0, 2.0), 50.0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    args = ((-7.6, -8.3, 3.0), (0.1, 0.0, 0.0), (-8.0, -8.0, 0.0))
    f1 = Renderer(paper, seed=4).render(*args, rng=np.random.default_rng(9))
    f2 = Renderer(paper, seed=4).render(*args, rng=np.random.default_rng(9))
    clean = Renderer(paper, seed=4).render(*args, noise=False)
    assert np.array_equal(f1, f2)
    assert f1.shape == (480, 640, 3) and f1.dtype == np.uint8
    noise = f1.astype(float) - clean
    assert 1.5 < noise.std() < 4.5                    # paper: sensor_sigma = 3


def test_resolution_follows_the_camera(paper):
    cam = paper.camera_model().scaled(320, 240)
    img = Renderer(paper, cam).render((-7.6, -8.3, 3.0), (0.0, 0.0, 0.0), (-8.0, -8.0, 0.0))
    assert img.shape == (240, 320, 3)


def test_ugv_forward_camera_sees_an_obstacle_ahead(paper):
    r = Renderer(paper)
    ob = paper.world.obstacles[0]                    # box south of the first leg
    x, y = ob.center[0] - 3.0, ob.center[1]          # 3 m west of it
    east = r.render_ugv_view((x, y, 0.0))
    west = r.render_ugv_view((x, y, math.pi))
    h, w = paper.camera.ugv_height, paper.camera.ugv_width
    assert east.shape == (h, w, 3)
    # the obstacle's projected centre column, at the horizon row, has its colour
    p = r.ugv_projection((x, y, 0.0)) @ np.array([ob.center[0], ob.center[1], ob.height / 2, 1.0])
    u, v = p[0] / p[2], p[1] / p[2]
    assert abs(u - (w - 1) / 2) < 2 and v > (h - 1) / 2 - 30
    def near_obstacle(img):
        px = img[int(v), int(u)].astype(int)
        return np.abs(px - np.array(ob.color) * 0.85).max() < 25 or np.abs(px - np.array(ob.color)).max() < 25
    assert near_obstacle(east) and not near_obstacle(west)
    assert east[0].mean() > 150                       # sky at the top


def test_extreme_tilt_shows_sky_where_rays_miss_the_ground(renderer):
    from ground.sim.render import SKY_HORIZON_BGR
    cam = renderer.cam
    sky = SKY_HORIZON_BGR.astype(int)
    for pitch, sky_row in ((1.2, cam.height - 1), (-1.0, 0)):
        img = renderer.render((-7.0, -8.0, 3.0), (0.0, pitch, 0.0), None, noise=False)
        assert np.abs(img[sky_row].astype(int) - sky).max() <= 1
        # and every pixel that does see the ground is where pixel_to_level works
        with pytest.raises(ValueError):
            cam.pixel_to_level(cam.cx, sky_row, 3.0, 0.0, pitch)


def test_rendered_frames_through_tracker_and_pose_give_true_alpha_and_d(paper):
    """The whole perception chain on rendered frames: the UGV's heading, d and alpha
    towards a waypoint come out as the world's truth (tilted, yawed UAV, noisy frames)."""
    from ground.core.frames import world_to_level_xy, wrap_angle
    from ground.core.pose import PoseEstimator, alpha_d
    from ground.vision import make_tracker
    r = Renderer(paper, seed=11)
    est = PoseEstimator(r.cam, paper.ugv.marker_spacing)
    tracker = make_tracker()
    rng = np.random.default_rng(4)
    wp = (-5.0, -7.0)
    for i in range(8):
        uav = (-8.0 + rng.uniform(-0.8, 0.8), -8.0 + rng.uniform(-0.6, 0.6), 3.0 + rng.uniform(-0.3, 0.3))
        att = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi))
        ugv = (-8.0, -8.0, rng.uniform(-math.pi, math.pi))
        tracker.reset()
        pose = est.estimate(tracker.update(r.render(uav, att, ugv, rng=rng)), att[0], att[1], uav[2])
        assert pose is not None
        assert wrap_angle(pose.beta - (ugv[2] - att[2])) == pytest.approx(0.0, abs=0.04)
        wl = world_to_level_xy(wp[0] - uav[0], wp[1] - uav[1], att[2])
        a_est, d_est = pose.alpha_d(wl)
        s = paper.ugv.marker_spacing
        a_true, d_true = alpha_d(ugv[:2], (ugv[0] + s * math.cos(ugv[2]), ugv[1] + s * math.sin(ugv[2])), wp)
        assert d_est == pytest.approx(d_true, abs=0.01)
        assert wrap_angle(a_est - a_true) == pytest.approx(0.0, abs=0.04)


def test_ground_filter_changes_only_the_texture_sampling(paper):
    def frame(f, z=3.0):
        sc = dataclasses.replace(paper, camera=dataclasses.replace(paper.camera, ground_filter=f))
        return Renderer(sc).render((-7.6, -8.3, z), (0.1, -0.05, 0.3), (-8.0, -8.0, 0.5), noise=False)
    lin, nn, auto = frame("linear"), frame("nearest"), frame("auto")
    assert np.array_equal(auto, nn)                  # 3 m: a texel is ~1.07 px
    assert np.array_equal(frame("auto", 1.0), frame("linear", 1.0))   # magnified: linear
    diff = np.abs(lin.astype(int) - nn.astype(int))
    assert 0.0 < diff.mean() < 3.0                   # the same ground, sampled differently
    for paint in (PAINT_RC_BGR, PAINT_RH_BGR):
        a, b = paint_centroid(lin, paint), paint_centroid(nn, paint)
        assert math.hypot(a[0] - b[0], a[1] - b[1]) < 0.05
