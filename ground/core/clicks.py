"""Operator clicks on the UAV's video <-> points on the ground (pure math, no I/O).

A click names a pixel (u, v) of ONE video frame; the point the operator means is the
ground point that pixel saw when that frame was captured.  So the pixel is taken to
the ground with the camera's pose *at that frame's capture time*:

1. ``CameraModel.pixel_to_level``: the pixel's ray, de-rotated by the UAV's roll and
   pitch at the frame's time, intersected with the ground ``z`` metres below the
   camera (z = the altitude at that time) -> a point of the frame's level frame
   (m, x forward, y left, origin at the UAV's nadir; ``ground.core.frames``);
2. the level frame placed in the ground frame by the nadir's position (x, y) and the
   UAV's yaw at that time: p_ground = (x, y) + R(yaw) p_level.

``FramePose`` carries those six numbers.  Which ground frame it is expressed in is
the caller's choice: today the session's world frame from the UAV's reported
position and yaw; a visually registered ground frame gives the same six numbers in
its own coordinates and nothing here changes.

``ground_to_pixel`` is the exact inverse, used to draw waypoints on a frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ground.core.camera import CameraModel
from ground.core.frames import level_to_world_xy, world_to_level_xy


@dataclass(frozen=True)
class FramePose:
    """Where the camera was when a frame was captured, in a ground frame.

    ``x``, ``y``: the UAV's nadir (m, ground frame, ENU-like: x east, y north);
    ``z``: the camera's height above the ground (m, > 0); ``roll``, ``pitch``,
    ``yaw``: the UAV's attitude (rad, ``ground.core.frames`` ZYX convention, yaw
    CCW from the ground frame's +x).
    """

    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float


def pixel_to_ground(camera: CameraModel, pose: FramePose, u: float, v: float) -> tuple[float, float]:
    """The ground point (m, the ground frame of ``pose``) seen at pixel (u, v).

    ``camera`` is the model of the frames clicked on (pixels of that resolution).
    Raises ValueError when the pose has no height or the ray misses the ground
    (the camera tilted past the horizon), or the pixel is outside the image.
    """
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ValueError(f"pixel ({u}, {v}) is not a number")
    if not (0.0 <= u <= camera.width - 1 and 0.0 <= v <= camera.height - 1):
        raise ValueError(f"pixel ({u:.1f}, {v:.1f}) is outside the {camera.width}x{camera.height} image")
    if not pose.z > 0.05:
        raise ValueError(f"the camera is {pose.z:.2f} m above the ground: too low to place a point")
    lx, ly = camera.pixel_to_level(u, v, pose.z, pose.roll, pose.pitch)
    gx, gy = level_to_world_xy(lx, ly, pose.yaw)
    return pose.x + gx, pose.y + gy


def ground_to_pixel(camera: CameraModel, pose: FramePose, x: float, y: float) -> tuple[float, float]:
    """Pixel (u, v) at which the ground point (x, y) (m, the frame of ``pose``) appears.

    Inverse of ``pixel_to_ground``; the pixel may lie outside the image.  Raises
    ValueError for a point behind the camera or a pose without height.
    """
    if not pose.z > 0.05:
        raise ValueError(f"the camera is {pose.z:.2f} m above the ground")
    lx, ly = world_to_level_xy(x - pose.x, y - pose.y, pose.yaw)
    return camera.level_to_pixel(lx, ly, pose.z, pose.roll, pose.pitch)
