"""The visual ground frame (ground.core.groundframe) on synthetic image pairs with known
motion: frames of the simulator's textured field rendered from known UAV poses, so
every recovered motion is checked against the truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from ground.core.frames import world_to_level_xy
from ground.core.groundframe import (PREDICTED, REPORTED, VISION, FeatureExtractor,
                                     GroundFrame, GroundFrameParams, Report, make_keyframe,
                                     register)
from ground.sim.render import Renderer
from ground.sim.scenario import load_scenario

Z = 3.0
HOME = (-6.0, -7.0)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def renderer(paper):
    return Renderer(paper, seed=3)


def _pair(renderer, motion, att2=(0.0, 0.0), z2=Z, ugv=None):
    """Keyframe at HOME (level, yaw 0) and a second frame moved by ``motion`` =
    (dx, dy, dyaw) in the world; returns (keyframe, features of frame 2)."""
    ext = FeatureExtractor(renderer.cam)
    img1 = renderer.render((HOME[0], HOME[1], Z), (0.0, 0.0, 0.0), ugv)
    dx, dy, dyaw = motion
    img2 = renderer.render((HOME[0] + dx, HOME[1] + dy, z2), (att2[0], att2[1], dyaw), ugv)
    kf = make_keyframe(ext.extract(img1, Z), 0.0, 0.0, 0.0, renderer.cam)
    return kf, ext, img2


@pytest.mark.parametrize("motion", [(0.4, 0.0, 0.0), (-0.3, 0.5, 0.0), (0.0, 0.0, math.radians(20)),
                                    (0.6, -0.4, math.radians(-35))])
def test_translation_and_yaw_are_recovered(renderer, motion):
    kf, ext, img2 = _pair(renderer, motion)
    reg = register(ext.extract(img2, Z), kf, GroundFrameParams())
    assert reg.ok, reg.reason
    assert math.hypot(reg.x - motion[0], reg.y - motion[1]) < 0.01       # m
    assert abs(math.degrees(reg.yaw - motion[2])) < 0.3
    assert abs(reg.scale - 1.0) < 0.01
    assert reg.inliers >= 40 and reg.rms_px < 1.5


def test_tilt_is_taken_out_with_the_attitude_of_the_frame(renderer):
    # 8 deg of roll and -6 deg of pitch shift the image by ~0.4 m of ground at 3 m; with
    # the frame's attitude the registration still finds the nadir to the centimetre.
    att = (math.radians(8), math.radians(-6))
    kf, ext, img2 = _pair(renderer, (0.3, 0.2, 0.2), att2=att)
    good = register(ext.extract(img2, Z, *att), kf, GroundFrameParams())
    assert good.ok, good.reason
    assert math.hypot(good.x - 0.3, good.y - 0.2) < 0.01
    blind = register(ext.extract(img2, Z), kf, GroundFrameParams(max_rms_px=10, max_scale_error=1))
    assert math.hypot(blind.x - 0.3, blind.y - 0.2) > 0.2      # what de-rotation removes


def test_a_scale_change_gives_the_altitude_ratio(renderer):
    # The UAV climbs from 3.0 m to 3.3 m; frame 2 is given the old altitude, and the
    # similarity's scale is the true ratio (the level points are linear in z).
    kf, ext, img2 = _pair(renderer, (0.2, 0.1, 0.1), z2=3.3)
    reg = register(ext.extract(img2, Z), kf, GroundFrameParams(max_scale_error=0.2))
    assert reg.ok, reg.reason
    assert reg.scale == pytest.approx(1.1, abs=0.005)
    assert math.hypot(reg.x - 0.2, reg.y - 0.1) < 0.01
    # given the right altitude the scale is 1 again
    assert register(ext.extract(img2, 3.3), kf, GroundFrameParams()).scale == \
        pytest.approx(1.0, abs=0.005)


def test_the_ugv_is_masked_out(renderer, paper):
    ugv = (HOME[0] + 0.4, HOME[1] + 0.3, 0.5)
    img = renderer.render((HOME[0], HOME[1], Z), (0.0, 0.0, 0.0), ugv)
    cam = renderer.cam
    (rcx, rcy), (rhx, rhy) = [(ugv[0] + k * paper.ugv.marker_spacing * math.cos(ugv[2]),
                               ugv[1] + k * paper.ugv.marker_spacing * math.sin(ugv[2]))
                              for k in (0.0, 1.0)]
    px = [cam.level_to_pixel(*world_to_level_xy(x - HOME[0], y - HOME[1], 0.0), Z)
          for x, y in ((rcx, rcy), (rhx, rhy))]
    ext = FeatureExtractor(cam)
    mid = np.array(world_to_level_xy((rcx + rhx) / 2 - HOME[0], (rcy + rhy) / 2 - HOME[1], 0.0))

    def on_ugv(feat):
        return int(np.sum(np.hypot(*(feat.level - mid).T) < 0.3))   # the body is 0.36 m long

    assert on_ugv(ext.extract(img, Z)) >= 5                # the dark chassis has corners
    masked = ext.extract(img, Z, ugv_px=(px[0], px[1]))
    assert on_ugv(masked) == 0
    assert masked.count >= 300                              # the ground keeps its features


def test_featureless_ground_is_detected_and_falls_back_to_the_reported_position(paper):
    from dataclasses import replace
    flat = replace(paper, world=replace(paper.world, texture="featureless"))
    r = Renderer(flat, seed=1)
    gf = GroundFrame(r.cam)
    for i in range(3):
        pose = gf.update(i / 30, r.render((HOME[0] + 0.01 * i, HOME[1], Z), (0, 0, 0), None), Z,
                         report=Report(HOME[0] + 0.01 * i, HOME[1], 0.3, 0.0, 0.0))
        assert pose.source == REPORTED and pose.reason.startswith("featureless ground")
        assert (pose.x, pose.y) == pytest.approx((HOME[0] + 0.01 * i, HOME[1]))
    assert not gf.initialised
    # without any report the pose can only be predicted, and says so
    gf2 = GroundFrame(r.cam)
    assert gf2.update(0.0, r.render((HOME[0], HOME[1], Z), (0, 0, 0), None), Z).source == PREDICTED


def test_blur_and_lost_registration_are_reported_and_recovered(renderer):
    gf = GroundFrame(renderer.cam)
    pos = (HOME[0], HOME[1], Z)
    # G is set up on the second frame, which confirms the first one's features repeat
    first = gf.update(-1 / 30, renderer.render(pos, (0, 0, 0), None), Z,
                      report=Report(*HOME, 0.0, 0.0, 0.0))
    assert first.source == REPORTED and not gf.initialised
    assert gf.update(0.0, renderer.render(pos, (0, 0, 0), None), Z,
                     report=Report(*HOME, 0.0, 0.0, 0.0)).source == VISION
    blurred = cv2.GaussianBlur(renderer.render(pos, (0, 0, 0), None), (0, 0), 2.0)
    p = gf.update(1 / 30, blurred, Z, report=Report(HOME[0] + 0.02, HOME[1], 0.0, 0.0, 0.0))
    assert p.source == REPORTED and p.reason.startswith("blur")
    assert gf.events[-1][1] == "warning" and "registration lost (blur" in gf.events[-1][2]
    # a frame of somewhere else entirely (the UAV jumped 5 m between two frames)
    p = gf.update(2 / 30, renderer.render((HOME[0] - 5, HOME[1] - 4, Z), (0, 0, 0), None), Z,
                  report=Report(*HOME, 0.0, 0.0, 0.0))
    assert p.source == REPORTED
    p = gf.update(3 / 30, renderer.render((HOME[0] + 0.05, HOME[1], Z), (0, 0, 0), None), Z,
                  report=Report(*HOME, 0.0, 0.0, 0.0))
    assert p.source == VISION and "regained" in gf.events[-1][2]
    assert p.x - HOME[0] == pytest.approx(0.05, abs=0.01)


def test_repetitive_texture_is_not_registered(renderer):
    # A regular tile pattern (paving slabs): every corner looks like every other one.
    tile = np.full((40, 40), 90, np.uint8)
    tile[:2, :] = tile[:, :2] = 40
    cv2.circle(tile, (20, 20), 6, 160, -1)
    img = cv2.cvtColor(np.tile(tile, (12, 16)), cv2.COLOR_GRAY2BGR)
    ext = FeatureExtractor(renderer.cam)
    kf = make_keyframe(ext.extract(img, Z), 0.0, 0.0, 0.0, renderer.cam)
    shifted = np.roll(img, (0, 13), axis=(0, 1))
    reg = register(ext.extract(shifted, Z), kf, GroundFrameParams())
    assert not reg.ok
    assert reg.reason.startswith(("repetitive texture", "lost registration", "featureless"))


def test_a_clicked_point_stays_on_the_ground_while_the_uav_moves_and_turns(renderer):
    """Closed loop over 90 frames: the UAV travels 2 m, yaws 30 deg and sways, with no
    position report; the clicked ground point, carried in G and taken back to each
    frame's level frame, stays where the truth puts it."""
    cam = renderer.cam
    gf = GroundFrame(cam)
    click_px = (470.0, 150.0)
    start = (HOME[0], HOME[1], Z)
    gf.update(0.0, renderer.render(start, (0, 0, 0), None), Z, report=Report(yaw=0.0))
    g = gf.to_ground(cam.pixel_to_level(*click_px, Z), 0.0)
    truth = np.array(cam.pixel_to_level(*click_px, Z)) + np.array(HOME)   # world point
    worst = 0.0
    n = 90
    for i in range(1, n + 1):
        f = i / n
        pos = (HOME[0] + 2.0 * f * math.cos(0.6), HOME[1] + 2.0 * f * math.sin(0.6), Z)
        att = (0.06 * math.sin(0.3 * i), -0.05 * math.cos(0.2 * i), math.radians(30) * f)
        pose = gf.update(i / 30, renderer.render(pos, att, None), Z, att[0], att[1],
                         Report(yaw=att[2]))
        assert pose.source == VISION, pose.reason
        est = pose.to_level(g)
        true = world_to_level_xy(truth[0] - pos[0], truth[1] - pos[1], att[2])
        worst = max(worst, math.hypot(est[0] - true[0], est[1] - true[1]))
    assert worst < 0.03
    assert len(gf.keyframes) >= 2          # the reference followed the UAV


def test_the_prediction_for_the_next_frame_uses_the_reported_motion_and_changes_nothing(renderer):
    # The session places a frame's waypoint with this prediction and registers the
    # frame after the SETPOINT; over a frame period it must be good to millimetres.
    gf = GroundFrame(renderer.cam)
    v = (0.5, -0.3)                                        # m/s, reported (ENU)

    def at(i):
        t = i / 30
        return t, (HOME[0] + v[0] * t, HOME[1] + v[1] * t, Z), 0.01 * i

    for i in range(6):
        t, pos, yaw = at(i)
        gf.update(t, renderer.render(pos, (0, 0, yaw), None), Z,
                  report=Report(pos[0], pos[1], v[0], v[1], yaw))
    before = (gf.x.copy(), gf.P.copy(), gf.t)
    t, pos, yaw = at(6)
    pred = gf.predicted(t, Report(pos[0] + 1.0, pos[1], v[0], v[1], yaw))   # GPS 1 m off
    assert math.hypot(pred.x - pos[0], pred.y - pos[1]) < 0.005
    assert pred.yaw == pytest.approx(yaw, abs=1e-3)
    assert np.array_equal(before[0], gf.x) and np.array_equal(before[1], gf.P) and gf.t == before[2]


def _fly(renderer, gf, n, step, on_frame):
    """The UAV flies 2 m along a curve, yawing 30 deg and swaying, reporting its true
    velocity and yaw (with a GPS 1.5 m off); ``step(gf, t, image, att, report)`` gives
    each frame's pose, ``on_frame(i, pos, att, pose)`` checks it."""
    for i in range(n + 1):
        f = i / n
        t = i / 30
        pos = (HOME[0] + 2.0 * f * math.cos(0.6), HOME[1] + 2.0 * f * math.sin(0.6), Z)
        v = 2.0 / (n / 30)
        att = (0.06 * math.sin(0.3 * i), -0.05 * math.cos(0.2 * i), math.radians(30) * f)
        rep = Report(pos[0] + 1.5, pos[1], v * math.cos(0.6), v * math.sin(0.6), att[2])
        on_frame(i, pos, att, step(gf, t, renderer.render(pos, att, None), att, rep))


def test_frames_between_registrations_are_carried_by_the_reported_motion(renderer):
    """At register_hz = 6, one frame in five is registered and the others propagated by
    the reported velocity and yaw; a clicked ground point stays where the truth puts it
    on every frame, registered or not, as when every frame is registered."""
    cam = renderer.cam
    click_px = (470.0, 150.0)
    for hz in (0.0, 6.0):
        gf = GroundFrame(cam, GroundFrameParams(register_hz=hz, register_travel_m=1.0,
                                                register_turn_deg=90.0))
        worst = [0.0]
        clicked = {}

        def step(gf, t, img, att, rep):
            if gf.due(t, rep):
                return gf.update(t, img, Z, att[0], att[1], rep)
            return gf.propagate(t, Z, rep)

        def check(i, pos, att, pose):
            if i == 2:       # G is set up (frames 0 and 1): click
                p_l = cam.pixel_to_level(*click_px, Z, att[0], att[1])
                clicked["g"] = pose.to_ground(p_l)
                ex, ey = (np.array(p_l) @ np.array([[math.cos(att[2]), math.sin(att[2])],
                                                    [-math.sin(att[2]), math.cos(att[2])]]))
                clicked["world"] = (pos[0] + ex, pos[1] + ey)
            if i > 2:
                assert pose.source == VISION, pose.reason
                est = pose.to_level(clicked["g"])
                wx, wy = clicked["world"]
                true = world_to_level_xy(wx - pos[0], wy - pos[1], att[2])
                worst[0] = max(worst[0], math.hypot(est[0] - true[0], est[1] - true[1]))

        _fly(renderer, gf, 90, step, check)
        assert worst[0] < 0.03, (hz, worst[0])
        if hz:
            # 3 s at 6 Hz after the two set-up frames: 18-19 registrations, not 91
            assert 18 <= gf.registered <= 21
            # (the first frame had nothing to register to: it became the candidate reference)
            assert sum(p.registered for p in gf.history) == gf.registered - 1
        else:
            assert gf.registered == 91


def test_registration_is_due_at_the_rate_sooner_on_motion_and_always_without_velocity(renderer):
    img = renderer.render((HOME[0], HOME[1], Z), (0, 0, 0), None)
    gf = GroundFrame(renderer.cam, GroundFrameParams(register_hz=5.0, register_travel_m=0.1,
                                                     register_turn_deg=3.0))
    still = Report(HOME[0], HOME[1], 0.0, 0.0, 0.0)
    assert gf.due(0.0, still)                 # G not set up: every frame
    gf.update(0.0, img, Z, report=still)
    assert gf.due(1 / 30, still)
    gf.update(1 / 30, img, Z, report=still)
    assert gf.initialised and not gf.due(2 / 30, still)
    assert gf.due(2 / 30, Report(HOME[0], HOME[1], None, None, 0.0))   # nothing carries it
    t = 1 / 30
    for k in range(2, 7):                      # 5 frames = 0.167 s < 0.2 s
        t = k / 30
        assert not gf.due(t, still)
        gf.propagate(t, Z, still)
    assert gf.due(7 / 30, still)               # 0.2 s after the last registered frame
    # moving: due as soon as the reported motion took the pose 0.1 m from it
    fast = Report(HOME[0], HOME[1], 1.5, 0.0, 0.0)
    gf2 = GroundFrame(renderer.cam, GroundFrameParams(register_hz=1.0))
    gf2.update(0.0, img, Z, report=fast)
    gf2.update(1 / 30, img, Z, report=fast)   # (same image: registered, not moved)
    k = 2
    while not gf2.due(k / 30, fast):
        gf2.propagate(k / 30, Z, fast)
        k += 1
    assert 0.1 <= math.hypot(*(gf2.x[:2] - gf2._x_reg[:2])) < 0.1 + 1.5 / 30 + 1e-9
    # turning
    gf3 = GroundFrame(renderer.cam, GroundFrameParams(register_hz=1.0))
    gf3.update(0.0, img, Z, report=still)
    gf3.update(1 / 30, img, Z, report=still)
    gf3.propagate(2 / 30, Z, Report(HOME[0], HOME[1], 0.0, 0.0, math.radians(4)))
    assert gf3.due(3 / 30, Report(HOME[0], HOME[1], 0.0, 0.0, math.radians(4)))


def test_a_registration_measured_on_a_worker_thread_gives_the_same_poses(renderer):
    """begin / measure (on another thread) / finish is update, pose for pose; nothing may
    change the state while a registration is open."""
    from concurrent.futures import ThreadPoolExecutor

    frames = []
    _fly(renderer, None, 12, lambda gf, t, img, att, rep: (t, img, att, rep),
         lambda i, pos, att, item: frames.append(item))
    inline = GroundFrame(renderer.cam)
    threaded = GroundFrame(renderer.cam)
    with ThreadPoolExecutor(1) as pool:
        for t, img, att, rep in frames:
            a = inline.update(t, img, Z, att[0], att[1], rep)
            job = threaded.begin(t, rep)
            fut = pool.submit(threaded.measure, job, img, Z, att[0], att[1])
            with pytest.raises(RuntimeError, match="open"):
                threaded.propagate(t, Z, rep)
            with pytest.raises(RuntimeError, match="open"):
                threaded.begin(t, rep)
            b = threaded.finish(job, *fut.result())
            assert (a.x, a.y, a.yaw, a.source, a.sigma_m) == (b.x, b.y, b.yaw, b.source, b.sigma_m)
    assert inline.counts == threaded.counts and inline.registered == threaded.registered == 13


def test_a_featureless_frame_costs_no_feature_search(paper):
    from dataclasses import replace
    flat = replace(paper, world=replace(paper.world, texture="featureless"))
    r = Renderer(flat, seed=1)
    feat = FeatureExtractor(r.cam).extract(r.render((HOME[0], HOME[1], Z), (0, 0, 0), None), Z)
    assert feat.count == 0 and feat.texture < GroundFrameParams().min_texture


def test_visual_velocity_is_the_slope_of_the_registered_poses_only():
    """The line through the registered poses of the window: exact for a constant
    velocity, blind to poses that were only predicted or came from a report, and
    None when the window holds too few registered frames."""
    from ground.core.groundframe import GroundPose, Registration, visual_velocity

    ok = Registration(ok=True, x=0.0, y=0.0, yaw=0.0, scale=1.0, inliers=80)
    poses = [GroundPose(t=k / 30, x=1.0 + 0.6 * k / 30, y=-2.0 - 0.3 * k / 30, yaw=0.0,
                        z=3.0, source=VISION, registration=ok) for k in range(30)]
    t_mid, x, y, vx, vy = visual_velocity(poses, t_end=29 / 30, window_s=0.4)
    assert (vx, vy) == (pytest.approx(0.6), pytest.approx(-0.3))
    assert x == pytest.approx(1.0 + 0.6 * t_mid) and y == pytest.approx(-2.0 - 0.3 * t_mid)
    assert 29 / 30 - 0.4 < t_mid < 29 / 30
    # A wild pose that was not registered by vision changes nothing.
    wild = [GroundPose(t=0.95, x=50.0, y=50.0, yaw=0.0, z=3.0, source=src, registration=reg)
            for src, reg in ((PREDICTED, ok), (REPORTED, None), (VISION, None))]
    assert visual_velocity(poses + wild, 29 / 30, 0.4)[3:] == (pytest.approx(0.6),
                                                                 pytest.approx(-0.3))
    assert visual_velocity(poses[-3:], 29 / 30, 0.4) is None   # 3 frames: too few
    assert visual_velocity(poses, 29 / 30, 0.05) is None       # span under 0.1 s


def test_without_any_report_the_ground_frame_measures_the_velocity(renderer):
    """A UAV that reports nothing but its yaw (no GPS): every frame is registered, and
    the slope of the poses is the true velocity to a few cm/s."""
    gf = GroundFrame(renderer.cam)
    errs = []

    def step(gf, t, img, att, rep):
        assert gf.due(t, Report(yaw=att[2]))
        return gf.update(t, img, Z, att[0], att[1], Report(yaw=att[2]))

    def check(i, pos, att, pose):
        v = gf.velocity()
        if i > 20 and v is not None:
            # G's axes are the reported yaw's at set-up (yaw 0 there: ENU).
            errs.append(math.hypot(v[3] - 2.0 * math.cos(0.6), v[4] - 2.0 * math.sin(0.6)))

    _fly(renderer, gf, 30, step, check)
    assert len(errs) >= 8 and max(errs) < 0.1, errs


def test_translating_the_ground_frame_moves_every_pose_and_keyframe_with_it(renderer):
    """G moved by d (a UAV without GPS, anchored on the UGV's start after its
    take-off): the next frame registers to the moved keyframes at the moved pose,
    as if G had been set up there."""
    cam = renderer.cam
    moved = GroundFrame(cam)
    plain = GroundFrame(cam)
    d = (-5.5, 3.25)
    for i in range(6):
        pos = (HOME[0] + 0.05 * i, HOME[1], Z)
        img = renderer.render(pos, (0.0, 0.0, 0.0), None)
        a = moved.update(i / 30, img, Z, 0.0, 0.0, Report(yaw=0.0))
        b = plain.update(i / 30, img, Z, 0.0, 0.0, Report(yaw=0.0))
        if i == 3:
            moved.translate(*d)
            assert (moved.last.x, moved.last.y) == pytest.approx((b.x + d[0], b.y + d[1]))
            assert all(p.x == pytest.approx(q.x + d[0]) for p, q in
                       zip(moved.history, plain.history))
        if i > 3:
            assert a.source == b.source == VISION
            assert (a.x, a.y, a.yaw) == pytest.approx((b.x + d[0], b.y + d[1], b.yaw), abs=1e-6)
    job = moved.begin(1.0, Report(yaw=0.0))
    with pytest.raises(RuntimeError, match="finish"):
        moved.translate(1.0, 0.0)        # not while a registration is open
    moved.finish(job, *moved.measure(job, img, Z))
