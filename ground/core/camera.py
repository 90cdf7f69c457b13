"""The UAV camera model: pinhole intrinsics and the pixel <-> ground geometry.

Intrinsics follow OpenCV (and the paper's G_x = f/dx, G_y = f/dy): fx, fy in pixels,
principal point (cx, cy) in pixels, image size in pixels, distortion coefficients
(k1, k2, p1, p2, k3).  Frame conventions are those of ``ground.core.frames``.

``pixel_to_level`` is the tilt compensation every control law relies on: the ray
through a pixel is rotated from the camera to the UAV body, de-rotated by the UAV's
roll and pitch at the frame's capture time, and intersected with the ground plane
``z`` metres below the camera.  ``level_to_pixel`` is its exact inverse (used by the
simulator's renderer and by the tests).

Camera files (TOML, written by ``agc calibrate``)::

    [camera]
    width = 1280            # pixels, the resolution the intrinsics belong to
    height = 720
    fx = 1000.0             # pixels
    fy = 1000.0
    cx = 640.0
    cy = 360.0
    distortion = [0.0, 0.0, 0.0, 0.0, 0.0]   # OpenCV k1, k2, p1, p2, k3 (optional)
    rms_px = 0.21           # optional: calibration RMS reprojection error

``load_camera`` refuses a malformed file with a ``ConfigError`` naming the key;
``camera_or_default`` gives the default phone camera (fx = fy = 1000 px at 1280x720)
with an ``UncalibratedCameraWarning`` when no file is given.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ground.errors import ConfigError
from ground.core.frames import R_BODY_CAM, body_to_level
from ground.infra.tomlfile import read_toml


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

    def for_frame(self, width: int, height: int) -> "CameraModel":
        """This camera for frames of ``width`` x ``height`` pixels.

        The same model when the size matches; the intrinsics scaled when the frames are
        the same image at another resolution (same aspect ratio, within 1 %); a
        ``ConfigError`` otherwise (a crop or another camera: the intrinsics do not apply).
        """
        if (width, height) == (self.width, self.height):
            return self
        if abs((width / height) / (self.width / self.height) - 1.0) > 0.01:
            raise ConfigError(
                f"the camera model is for {self.width}x{self.height} images but the frames are "
                f"{width}x{height} (another aspect ratio); calibrate at this resolution with "
                "`agc calibrate`")
        return self.scaled(width, height)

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
        (rad, ``ground.core.frames`` convention) are the UAV's attitude when the frame was
        captured.  Raises ValueError if the ray does not hit the ground.
        """
        xn, yn = self.undistort(u, v)
        ray = body_to_level(roll, pitch) @ (R_BODY_CAM @ np.array([xn, yn, 1.0]))
        if ray[2] >= -1e-9:
            raise ValueError("pixel ray does not reach the ground (camera tilted past the horizon)")
        s = z / -ray[2]
        return float(s * ray[0]), float(s * ray[1])

    def pixels_to_level(self, uv: np.ndarray, z: float, roll: float = 0.0,
                        pitch: float = 0.0) -> np.ndarray:
        """``pixel_to_level`` for many pixels at once: ``uv`` (N, 2) pixels -> (N, 2) m.

        Same ray, same de-rotation (one matrix product for all points); rows whose ray
        does not reach the ground are NaN instead of raising.  Used where hundreds of
        image features are taken to the ground every frame (``ground.core.groundframe``).
        """
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        xn, yn = self.undistort(uv[:, 0], uv[:, 1])
        rays = np.stack([xn, yn, np.ones_like(xn)], axis=1) @ \
            (body_to_level(roll, pitch) @ R_BODY_CAM).T
        down = rays[:, 2] < -1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(down, z / -rays[:, 2], np.nan)
        return rays[:, :2] * s[:, None]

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
    """A phone camera at 1280x720 (fx = fy = 1000 px) for ``width`` x ``height`` frames.

    Keeps the horizontal field of view (fx = 1000 width/1280) and square pixels, with
    the principal point at the image centre: frames of another aspect ratio (640x480)
    come from another crop of the sensor, not from stretching it.  ``calibrated`` is
    False: ``camera_or_default`` warns about it.
    """
    if (width, height) == (1280, 720):
        return CameraModel()
    f = 1000.0 * width / 1280.0
    return CameraModel(f, f, width / 2.0, height / 2.0, int(width), int(height))


DISTORTION_LENGTHS = (4, 5, 8, 12, 14)   # the coefficient counts OpenCV accepts


class UncalibratedCameraWarning(UserWarning):
    """No camera file was given: the default phone camera's intrinsics are assumed."""


def _number(table: dict, key: str, where: str, positive: bool = True) -> float:
    if key not in table:
        raise ConfigError(f"{where}: missing key '{key}' in [camera] (see `agc calibrate`)")
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: key '{key}' must be a number, got {v!r}")
    if positive and not v > 0:
        raise ConfigError(f"{where}: key '{key}' must be > 0, got {v!r}")
    return float(v)


def camera_from_dict(data: dict, where: str = "camera") -> CameraModel:
    """A ``CameraModel`` from the parsed TOML document (see the module docstring)."""
    table = data.get("camera")
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: no [camera] table (expected keys width, height, fx, fy, cx, cy)")
    known = {"width", "height", "fx", "fy", "cx", "cy", "distortion", "rms_px", "views", "board",
             "square_m"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key '{unknown[0]}' in [camera] "
                          f"(known: {', '.join(sorted(known))})")
    w, h = _number(table, "width", where), _number(table, "height", where)
    if w != int(w) or h != int(h):
        raise ConfigError(f"{where}: keys 'width' and 'height' must be whole pixels, got {w}, {h}")
    fx, fy = _number(table, "fx", where), _number(table, "fy", where)
    cx, cy = _number(table, "cx", where), _number(table, "cy", where)
    if not cx < w:
        raise ConfigError(f"{where}: key 'cx' = {cx} is outside the image (width {int(w)})")
    if not cy < h:
        raise ConfigError(f"{where}: key 'cy' = {cy} is outside the image (height {int(h)})")
    dist = table.get("distortion", [0.0] * 5)
    if (not isinstance(dist, list) or len(dist) not in DISTORTION_LENGTHS
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                       for c in dist)):
        raise ConfigError(f"{where}: key 'distortion' must be a list of 4, 5, 8, 12 or 14 numbers "
                          f"(OpenCV k1, k2, p1, p2[, k3, ...]), got {dist!r}")
    dist5 = tuple(float(c) for c in (list(dist) + [0.0] * 5)[:5])
    if len(dist) > 5 and any(c != 0.0 for c in dist[5:]):
        raise ConfigError(f"{where}: key 'distortion': only k1, k2, p1, p2, k3 are supported; "
                          "recalibrate without the rational/thin-prism model")
    return CameraModel(fx, fy, cx, cy, int(w), int(h), dist5, calibrated=True)


def load_camera(path: str | Path) -> CameraModel:
    """Read a camera TOML file; ``ConfigError`` (naming the file and key) if it is bad."""
    p = Path(path)
    data, _ = read_toml(p, "camera", "make one with `agc calibrate`")
    return camera_from_dict(data, str(p))


def camera_to_dict(cam: CameraModel, **extra) -> dict:
    """The TOML document of a camera; ``extra`` keys (rms_px, views, ...) go in [camera]."""
    table = {"width": int(cam.width), "height": int(cam.height), "fx": float(cam.fx),
             "fy": float(cam.fy), "cx": float(cam.cx), "cy": float(cam.cy),
             "distortion": [float(c) for c in (list(cam.dist) + [0.0] * 5)[:5]]}
    table.update(extra)
    return {"camera": table}


def save_camera(cam: CameraModel, path: str | Path, **extra) -> None:
    """Write ``cam`` as a camera TOML file (``extra``: rms_px, views, board, square_m)."""
    import tomli_w
    p = Path(path)
    try:
        p.write_text("# agc camera intrinsics (pixels); see ground/core/camera.py\n"
                     + tomli_w.dumps(camera_to_dict(cam, **extra)), encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write camera file {p}: {exc}") from None


def camera_or_default(path: str | Path | None, width: int | None = None,
                      height: int | None = None) -> CameraModel:
    """The camera of ``path`` (fitted to ``width`` x ``height`` frames when given), or
    the default phone camera with an ``UncalibratedCameraWarning`` when path is None."""
    if path is None:
        w = width if width is not None else 1280
        h = height if height is not None else 720
        warnings.warn(f"no camera calibration given: assuming a phone camera (fx = fy = 1000 px "
                      f"at 1280x720) scaled to {w}x{h}; distances and altitudes are approximate "
                      "(run `agc calibrate`)", UncalibratedCameraWarning, stacklevel=2)
        return default_camera(w, h)
    cam = load_camera(path)
    if width is not None and height is not None:
        cam = cam.for_frame(width, height)
    return cam

