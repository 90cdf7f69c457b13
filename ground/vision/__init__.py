"""Marker tracking in the UAV's video: the UGV's red R_c and blue R_h markers.

``make_tracker(kind, colors, **opts)`` builds a tracker with ``.update(frame_bgr) ->
Detection`` and ``.reset()``:

- ``"color"`` (default): ``ground.vision.color_tracker.ColorTracker``, HSV thresholds
  from a ``ColorConfig`` (``ground.vision.colors``), ROI tracking, sub-pixel centroids.
- ``"aruco"``: ``ground.vision.aruco_tracker.ArucoTracker``, one ArUco tag on the UGV
  giving position and heading, reported as the same two points so that pose works
  unchanged.

Pixel coordinates are in the full image with OpenCV's centroid convention.
"""

from __future__ import annotations

from ground.errors import ConfigError
from ground.vision.colors import ColorConfig, HSVRange, default_colors, load_colors, save_colors
from ground.vision.detection import Detection

BACKENDS = ("color", "aruco")


def make_tracker(kind: str = "color", colors: ColorConfig | None = None, **opts):
    """A marker tracker of backend ``kind`` ("color" or "aruco"); ``opts`` go to its constructor."""
    if kind == "color":
        from ground.vision.color_tracker import ColorTracker
        return ColorTracker(colors, **opts)
    if kind == "aruco":
        from ground.vision.aruco_tracker import ArucoTracker
        return ArucoTracker(**opts)
    raise ConfigError(f"unknown tracker backend {kind!r}: use one of {', '.join(BACKENDS)}")


__all__ = ["make_tracker", "Detection", "ColorConfig", "HSVRange", "default_colors",
           "load_colors", "save_colors", "BACKENDS"]
