"""The UGV's pose seen from the UAV: the paper's equations 1-3, written with atan2.

Every quantity here lives in the level frame of ``ground.core.frames`` (x forward, y left,
origin at the UAV's nadir, metres; angles CCW-positive in (-pi, pi]).  Pixels enter only
through ``CameraModel.pixel_to_level``, which de-rotates each pixel's ray by the UAV's
roll and pitch at the frame's time: image v points down, so an atan2 taken directly on
raw pixels would be clockwise; taking every angle in the level frame handles that once.

    beta  = heading of R_c -> R_h                         (UGV heading, eq. 1)
    theta = bearing of R_c -> waypoint                    (eq. 1)
    alpha = wrap(theta - beta)                            (steering angle)
    d     = |waypoint - R_c|                              (eq. 2, metres)

Altitude: ``pixel_to_level`` is linear in the camera height z for a flat ground (the
ray through a pixel is fixed once the attitude is fixed, and it is scaled to reach the
plane z below the camera), so the marker spacing seen at z = 1 m gives z in closed form:
z = spacing / |P_h(1) - P_c(1)|; no iteration is needed even with the UAV tilted.
z is the camera's height above the plane of the markers (the UGV's top).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ground.core.camera import CameraModel
from ground.core.frames import wrap_angle

Point = tuple[float, float]

# The agc UGV's marker spacing (m): R_c (red, over the axle centre) to R_h (blue, ahead
# on the centre line).  The simulated UGV (``ground.sim.scenario.UgvConfig``), the session
# and ``agc track`` all default to it, so a video of the robot needs no option.
MARKER_SPACING_M = 0.2

# Marker pairs closer than this (m at z = 1 m, i.e. a fraction of the focal length)
# cannot give an altitude: the two centroids are practically one pixel.
_MIN_SPACING_AT_1M = 1e-6


def heading(p_from: Point, p_to: Point) -> float:
    """Direction (rad, CCW from +x, in (-pi, pi]) of the vector p_from -> p_to.

    Both points are in the same horizontal frame (the level frame, metres).  Raises
    ValueError when the points coincide (the direction is undefined).
    """
    dx = p_to[0] - p_from[0]
    dy = p_to[1] - p_from[1]
    if dx == 0.0 and dy == 0.0:
        raise ValueError("heading of a zero-length vector is undefined")
    return wrap_angle(math.atan2(dy, dx))


def alpha_d(rc: Point, rh: Point, wp: Point) -> tuple[float, float]:
    """The paper's steering angle and distance: (alpha rad, d m).

    ``rc`` = R_c (wheel-axle centre), ``rh`` = R_h (head marker), ``wp`` = waypoint,
    all level-frame points in metres.  alpha = wrap(theta - beta) is CCW-positive: a
    waypoint to the UGV's left gives alpha > 0.  When the UGV sits on the waypoint
    (d = 0) the bearing is undefined and alpha is 0 (nothing to steer towards).
    """
    beta = heading(rc, rh)
    d = math.hypot(wp[0] - rc[0], wp[1] - rc[1])
    if d == 0.0:
        return 0.0, 0.0
    theta = math.atan2(wp[1] - rc[1], wp[0] - rc[0])
    return wrap_angle(theta - beta), d


def altitude_from_markers(rc_px: Point, rh_px: Point, camera: CameraModel, spacing_m: float,
                          roll: float = 0.0, pitch: float = 0.0) -> float:
    """Camera height (m) above the marker plane from the two markers' pixels.

    ``spacing_m`` is the true R_c-R_h distance on the UGV (m, > 0); ``roll`` and
    ``pitch`` (rad) are the UAV's attitude at the frame's time.  Exact for a flat
    marker plane (see the module docstring).  Raises ValueError when the markers
    coincide in the image or the spacing is not positive.
    """
    if not spacing_m > 0.0:
        raise ValueError(f"marker spacing must be > 0 m, got {spacing_m!r}")
    return _altitude(camera.pixel_to_level(rc_px[0], rc_px[1], 1.0, roll, pitch),
                     camera.pixel_to_level(rh_px[0], rh_px[1], 1.0, roll, pitch), spacing_m)


def _altitude(rc1: Point, rh1: Point, spacing_m: float) -> float:
    """z (m) from the markers' level-frame points at z = 1 m (see the module docstring)."""
    s1 = math.hypot(rh1[0] - rc1[0], rh1[1] - rc1[1])
    if s1 < _MIN_SPACING_AT_1M:
        raise ValueError("the two markers coincide in the image: altitude is undefined")
    return spacing_m / s1


@dataclass(frozen=True)
class Pose:
    """The UGV seen in one frame, in the level frame.

    ``rc``, ``rh``: markers R_c and R_h (m); ``beta``: UGV heading (rad, CCW,
    (-pi, pi]); ``z``: camera height above the markers (m); ``z_source``: ``"uav"``
    (reported by the UAV) or ``"markers"`` (from the marker spacing).
    """

    rc: Point
    rh: Point
    beta: float
    z: float
    z_source: str = "markers"

    def alpha_d(self, wp: Point) -> tuple[float, float]:
        """(alpha rad, d m) towards the level-frame waypoint ``wp`` (m)."""
        return alpha_d(self.rc, self.rh, wp)

    @property
    def spacing(self) -> float:
        """Measured R_c-R_h distance (m): a consistency check against the true spacing."""
        return math.hypot(self.rh[0] - self.rc[0], self.rh[1] - self.rc[1])


class PoseEstimator:
    """Detections (pixels) -> ``Pose`` (level frame, metres).

    ``camera``: the UAV camera's ``CameraModel`` (its resolution must be that of the
    frames the detections come from); ``spacing_m``: the true R_c-R_h distance (m).
    ``min_z``/``max_z`` bound a plausible altitude: a marker-derived z outside them
    (a mis-detection) gives no pose rather than a wild one.
    """

    def __init__(self, camera: CameraModel, spacing_m: float,
                 min_z: float = 0.2, max_z: float = 200.0):
        if not spacing_m > 0.0:
            raise ValueError(f"marker spacing must be > 0 m, got {spacing_m!r}")
        self.camera = camera
        self.spacing_m = float(spacing_m)
        self.min_z = float(min_z)
        self.max_z = float(max_z)

    def estimate(self, det: Any, roll: float = 0.0, pitch: float = 0.0,
                 z: float | None = None) -> Pose | None:
        """Pose of the UGV from a ``Detection`` (``found``, ``rc``, ``rh`` in pixels).

        ``roll``, ``pitch`` (rad): the UAV's attitude at the frame's capture time.
        ``z`` (m): the altitude the UAV reports, preferred when given (> 0);
        otherwise z comes from the marker spacing.  Returns None when the detection
        has not found both markers or the geometry is degenerate.
        """
        if not getattr(det, "found", False) or det.rc is None or det.rh is None:
            return None
        try:
            # Each marker's ground point at z = 1 m; pixel_to_level is linear in z, so
            # these give the altitude and, scaled by it, the points themselves.
            rc1 = self.camera.pixel_to_level(det.rc[0], det.rc[1], 1.0, roll, pitch)
            rh1 = self.camera.pixel_to_level(det.rh[0], det.rh[1], 1.0, roll, pitch)
            if z is not None and z > 0.0:
                z_m, source = float(z), "uav"
            else:
                z_m, source = _altitude(rc1, rh1, self.spacing_m), "markers"
                if not self.min_z <= z_m <= self.max_z:
                    return None
            rc = (rc1[0] * z_m, rc1[1] * z_m)
            rh = (rh1[0] * z_m, rh1[1] * z_m)
            beta = heading(rc, rh)
        except ValueError:
            return None
        return Pose(rc, rh, beta, z_m, source)
