"""The UAV camera model: pinhole intrinsics and the pixel <-> ground geometry.

Intrinsics follow OpenCV (and the paper's G_x = f/dx, G_y = f/dy): fx, fy in pixels,
principal point (cx, cy) in pixels, image size in pixels, distortion coefficients
(k1, k2, p1, p2, k3).  Frame conventions are those of ``ground.frames``.

``pixel_to_level`` is the tilt compensation every control law relies on: the ray
through a pixel is rotated from the camera to the UAV body, de-rotated by the UAV's
roll and pitch at the frame's capture time, and intersected with the ground plane
``z`` metres below the camera.  ``level_to_pixel`` is its exact inverse (used by the
simulator's renderer and by the tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ground.frames import R_BODY_CAM, body_to_level


@dataclass
class CameraModel:
    """Pinhole camera: ``fx``, ``fy``, ``cx``, ``cy`` in pixels; ``width``, ``height`` in pixels."""

    fx: float = 1000.0
    fy: float = 1000.0
    cx: float = 640.0
    cy: float = 360.0
    width: int = 1280
    height: int = 720
    dist: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))
    calibrated: bool = False

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> "CameraModel":
        """The same lens at another resolution (intrinsics scale with the image)."""
        sx, sy = width / self.width, height / self.height
        return CameraModel(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy,
                           width, height, tuple(self.dist), self.calibrated)

    def has_distortion(self) -> bool:
        return any(abs(c) > 0.0 for c in self.dist)

    def undistort(self, u: float, v: float) -> tuple[float, float]:
        """Normalised, undistorted image coordinates ((u-cx)/fx, (v-cy)/fy) of a pixel."""
        xn, yn = (u - self.cx) / self.fx, (v - self.cy) / self.fy
        if not self.has_distortion():
            return xn, yn
        k1, k2, p1, p2, k3 = (list(self.dist) + [0.0] * 5)[:5]
        x, y = xn, yn
        # Fixed-point iteration as in OpenCV's undistortPoints; converges in a few
        # steps for the mild distortion of phone and action cameras.
        for _ in range(8):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            x, y = (xn - dx) / radial, (yn - dy) / radial
        return x, y

    def distort(self, x: float, y: float) -> tuple[float, float]:
        """Pixel of normalised undistorted coordinates (x, y)."""
        if self.has_distortion():
            k1, k2, p1, p2, k3 = (list(self.dist) + [0.0] * 5)[:5]
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            x, y = (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)
        return self.fx * x + self.cx, self.fy * y + self.cy

    def pixel_to_level(self, u: float, v: float, z: float,
                       roll: float = 0.0, pitch: float = 0.0) -> tuple[float, float]:
        """Ground point seen at pixel (u, v), in the level frame (m, x forward, y left).

        ``z`` is the camera's height above the ground (m, > 0); ``roll`` and ``pitch``
        (rad, ``ground.frames`` convention) are the UAV's attitude when the frame was
        captured.  Raises ValueError if the ray does not hit the ground.
        """
        xn, yn = self.undistort(u, v)
        ray = body_to_level(roll, pitch) @ (R_BODY_CAM @ np.array([xn, yn, 1.0]))
        if ray[2] >= -1e-9:
            raise ValueError("pixel ray does not reach the ground (camera tilted past the horizon)")
        s = z / -ray[2]
        return float(s * ray[0]), float(s * ray[1])

    def level_to_pixel(self, x: float, y: float, z: float,
                       roll: float = 0.0, pitch: float = 0.0) -> tuple[float, float]:
        """Pixel (u, v) at which the ground point (x, y) of the level frame appears.

        Inverse of ``pixel_to_level``; raises ValueError for points behind the camera.
        """
        p_level = np.array([x, y, -z])
        p_cam = R_BODY_CAM.T @ (body_to_level(roll, pitch).T @ p_level)
        if p_cam[2] <= 1e-9:
            raise ValueError("point is behind the camera")
        u, v = self.distort(float(p_cam[0] / p_cam[2]), float(p_cam[1] / p_cam[2]))
        return float(u), float(v)

    def ground_footprint_m(self, z: float) -> tuple[float, float]:
        """Width and height (m) of the ground seen by a level camera at height z (m)."""
        return self.width * z / self.fx, self.height * z / self.fy


def default_camera(width: int = 1280, height: int = 720) -> CameraModel:
    """A phone camera at 1280x720 (fx = fy = 1000 px), scaled to ``width`` x ``height``."""
    return CameraModel().scaled(width, height) if (width, height) != (1280, 720) else CameraModel()


def _selfcheck() -> None:  # pragma: no cover - quick manual check
    cam = default_camera()
    for (x, y) in [(1.0, 0.0), (0.0, 1.0), (-0.5, 0.3)]:
        u, v = cam.level_to_pixel(x, y, 3.0, 0.1, -0.05)
        xb, yb = cam.pixel_to_level(u, v, 3.0, 0.1, -0.05)
        assert math.isclose(x, xb, abs_tol=1e-9) and math.isclose(y, yb, abs_tol=1e-9)
