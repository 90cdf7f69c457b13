"""Pose math: headings, alpha and d in all quadrants and across +-pi, altitude from the
marker spacing, and a round trip through the tilted camera (level_to_pixel at several
attitudes, recovered by the pose estimator)."""

import math
from collections import namedtuple

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground.core.camera import default_camera
from ground.core.frames import wrap_angle
from ground.core.pose import Pose, PoseEstimator, alpha_d, altitude_from_markers, heading

# The fields of ground.vision's Detection that the estimator reads.
Det = namedtuple("Det", "found rc rh")

PI = math.pi


@pytest.mark.parametrize("to,expected", [
    ((1.0, 1.0), PI / 4), ((-1.0, 1.0), 3 * PI / 4),
    ((-1.0, -1.0), -3 * PI / 4), ((1.0, -1.0), -PI / 4),
    ((1.0, 0.0), 0.0), ((0.0, 1.0), PI / 2), ((0.0, -1.0), -PI / 2),
    ((-1.0, 0.0), PI),        # (-pi, pi]: straight back is +pi, never -pi
])
def test_heading_quadrants(to, expected):
    p0 = (2.0, -3.0)
    assert heading(p0, (p0[0] + to[0], p0[1] + to[1])) == pytest.approx(expected, abs=1e-12)


def test_heading_just_below_minus_x_axis_is_near_minus_pi():
    assert heading((0.0, 0.0), (-1.0, -1e-9)) == pytest.approx(-PI, abs=1e-8)


def test_heading_of_coincident_points_raises():
    with pytest.raises(ValueError):
        heading((1.0, 1.0), (1.0, 1.0))


@pytest.mark.parametrize("wp,alpha", [
    ((1.0, 1.0), PI / 4),        # ahead-left: turn left, alpha > 0
    ((-1.0, 1.0), 3 * PI / 4),   # behind-left
    ((-1.0, -1.0), -3 * PI / 4), # behind-right
    ((1.0, -1.0), -PI / 4),      # ahead-right: turn right, alpha < 0
])
def test_alpha_in_four_quadrants_of_the_ugv_body(wp, alpha):
    # UGV at (0.5, 0.5) heading +x (R_h 0.2 m ahead of R_c).
    rc, rh = (0.5, 0.5), (0.7, 0.5)
    a, d = alpha_d(rc, rh, (rc[0] + wp[0], rc[1] + wp[1]))
    assert a == pytest.approx(alpha, abs=1e-12)
    assert d == pytest.approx(math.sqrt(2.0))


def test_alpha_across_plus_minus_pi_takes_the_short_way():
    # UGV heading 179 deg; waypoint bearing -179 deg: 2 deg to the left, not 358 right.
    b, th = math.radians(179.0), math.radians(-179.0)
    rc = (0.0, 0.0)
    rh = (math.cos(b), math.sin(b))
    wp = (3.0 * math.cos(th), 3.0 * math.sin(th))
    a, d = alpha_d(rc, rh, wp)
    assert a == pytest.approx(math.radians(2.0), abs=1e-12)
    assert d == pytest.approx(3.0)
    a2, _ = alpha_d(rc, wp, rh)   # and the mirror case: 2 deg to the right
    assert a2 == pytest.approx(math.radians(-2.0), abs=1e-12)


def test_alpha_when_on_the_waypoint_is_zero():
    assert alpha_d((1.0, 1.0), (1.2, 1.0), (1.0, 1.0)) == (0.0, 0.0)


coord = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.floats(-PI, PI), st.floats(0.05, 0.5), coord, coord, st.floats(-PI, PI))
def test_alpha_is_invariant_under_rotation_and_wrapped(x, y, beta, spacing, wx, wy, rot):
    rc = (x, y)
    rh = (x + spacing * math.cos(beta), y + spacing * math.sin(beta))
    wp = (wx, wy)
    if math.hypot(wx - x, wy - y) < 1e-6:
        return
    a, d = alpha_d(rc, rh, wp)
    assert -PI < a <= PI
    c, s = math.cos(rot), math.sin(rot)
    r = lambda p: (c * p[0] - s * p[1], s * p[0] + c * p[1])
    a2, d2 = alpha_d(r(rc), r(rh), r(wp))
    assert wrap_angle(a2 - a) == pytest.approx(0.0, abs=1e-6)
    assert d2 == pytest.approx(d, rel=1e-9, abs=1e-9)


def test_image_directions_map_to_ccw_level_headings():
    """A level camera: image top = UAV nose, so the UGV pointing to the image top has
    beta = 0 and pointing to the image's left has beta = +pi/2 (CCW seen from above),
    although image v points down."""
    cam = default_camera()
    est = PoseEstimator(cam, 0.2)
    c = (cam.cx, cam.cy)
    cases = {(0.0, -100.0): 0.0, (-100.0, 0.0): PI / 2, (0.0, 100.0): PI, (100.0, 0.0): -PI / 2,
             (-100.0, -100.0): PI / 4, (100.0, 100.0): -3 * PI / 4}
    for (du, dv), beta in cases.items():
        pose = est.estimate(Det(True, c, (c[0] + du, c[1] + dv)), z=3.0)
        assert pose.beta == pytest.approx(beta, abs=1e-12), (du, dv)
    # A marker above the image centre is ahead of the nadir (+x), left of it is +y.
    x, y = cam.pixel_to_level(cam.cx, cam.cy - 50.0, 3.0)
    assert x > 0 and abs(y) < 1e-12
    x, y = cam.pixel_to_level(cam.cx - 50.0, cam.cy, 3.0)
    assert y > 0 and abs(x) < 1e-12


ATTITUDES = [(0.0, 0.0), (0.2, 0.0), (0.0, -0.25), (-0.15, 0.1), (0.3, 0.3), (-0.05, -0.3)]


@pytest.mark.parametrize("roll,pitch", ATTITUDES)
@pytest.mark.parametrize("z", [1.5, 3.0, 8.0])
def test_round_trip_through_the_tilted_camera(roll, pitch, z):
    cam = default_camera()
    spacing = 0.2
    est = PoseEstimator(cam, spacing)
    for x, y, beta in [(0.3, -0.2, 2.5), (-0.4, 0.1, -3.1), (0.05, 0.35, 0.7), (-0.2, -0.3, -1.6)]:
        rc = (x * z / 3.0, y * z / 3.0)
        rh = (rc[0] + spacing * math.cos(beta), rc[1] + spacing * math.sin(beta))
        det = Det(True, cam.level_to_pixel(*rc, z, roll, pitch),
                  cam.level_to_pixel(*rh, z, roll, pitch))
        assert altitude_from_markers(det.rc, det.rh, cam, spacing, roll, pitch) == pytest.approx(z, rel=1e-9)
        pose = est.estimate(det, roll, pitch)
        assert isinstance(pose, Pose) and pose.z_source == "markers"
        assert pose.z == pytest.approx(z, rel=1e-9)
        assert pose.rc == pytest.approx(rc, abs=1e-9)
        assert pose.rh == pytest.approx(rh, abs=1e-9)
        assert wrap_angle(pose.beta - beta) == pytest.approx(0.0, abs=1e-9)
        assert pose.spacing == pytest.approx(spacing, rel=1e-9)
        # The reported altitude is preferred when the UAV gives one.
        pose_uav = est.estimate(det, roll, pitch, z=z)
        assert pose_uav.z_source == "uav" and pose_uav.rc == pytest.approx(rc, abs=1e-9)
        # alpha and d towards a waypoint straight from the pose.
        wp = (rc[0] + 1.0, rc[1])
        a, d = pose.alpha_d(wp)
        assert d == pytest.approx(1.0, rel=1e-9)
        assert wrap_angle(a + beta) == pytest.approx(0.0, abs=1e-9)


def test_attitude_matters_ignoring_it_misplaces_the_ugv():
    cam = default_camera()
    est = PoseEstimator(cam, 0.2)
    z, pitch = 5.0, math.radians(10.0)
    rc, rh = (0.0, 0.0), (0.2, 0.0)
    det = Det(True, cam.level_to_pixel(*rc, z, 0.0, pitch), cam.level_to_pixel(*rh, z, 0.0, pitch))
    naive = est.estimate(det, z=z)
    # Nose down by 10 deg, the belly camera looks back: the UGV seems z tan(10 deg) ahead.
    assert naive.rc[0] == pytest.approx(z * math.tan(pitch), rel=0.02)
    assert est.estimate(det, 0.0, pitch, z=z).rc == pytest.approx(rc, abs=1e-9)


def test_uses_the_camera_distortion_model():
    cam = default_camera()
    cam.dist = (-0.12, 0.03, 0.001, -0.0005, 0.0)
    est = PoseEstimator(cam, 0.25)
    rc, rh = (1.1, -0.6), (1.3, -0.45)
    det = Det(True, cam.level_to_pixel(*rc, 4.0, 0.1, -0.1), cam.level_to_pixel(*rh, 4.0, 0.1, -0.1))
    pose = est.estimate(det, 0.1, -0.1)
    assert pose.z == pytest.approx(4.0, rel=1e-6)
    assert pose.rc == pytest.approx(rc, abs=1e-6)


def test_no_pose_without_both_markers_or_with_degenerate_geometry():
    cam = default_camera()
    est = PoseEstimator(cam, 0.2)
    assert est.estimate(Det(False, None, None)) is None
    assert est.estimate(Det(True, (600.0, 300.0), None)) is None
    assert est.estimate(Det(True, (600.0, 300.0), (600.0, 300.0))) is None
    # Markers 2 px apart for a 0.2 m spacing would mean z = 100 m ... and 0.5 px, 400 m:
    # beyond max_z, so no pose rather than a wild one.
    assert est.estimate(Det(True, (600.0, 300.0), (600.5, 300.0))) is None
    # A camera tilted past the horizon (ray never meets the ground): no pose.
    assert est.estimate(Det(True, (640.0, 360.0), (660.0, 360.0)), roll=2.0, z=3.0) is None


def test_bad_spacing_is_refused():
    cam = default_camera()
    with pytest.raises(ValueError):
        PoseEstimator(cam, 0.0)
    with pytest.raises(ValueError):
        altitude_from_markers((1.0, 1.0), (5.0, 1.0), cam, -0.1)
