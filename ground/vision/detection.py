"""The result of one frame of marker tracking, shared by every tracker backend."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Detection:
    """Both markers in one frame.

    ``rc`` (red, axle centre) and ``rh`` (blue, head) are (u, v) pixel coordinates in the
    full image with OpenCV's centroid convention (the centre of pixel (col, row) is at
    (col, row)), or None when that marker was not found.  ``found`` is true only when
    both are.  ``area_rc`` / ``area_rh`` are blob areas in full-resolution pixels (0 when
    lost).  ``quality`` is in 0..1 (0 when not found): how consistent the blob areas and
    the marker-pair distance are with the last frames.  ``reason`` says why a frame is
    not found or of low quality, else None.
    """

    found: bool
    rc: tuple[float, float] | None
    rh: tuple[float, float] | None
    area_rc: float = 0.0
    area_rh: float = 0.0
    quality: float = 0.0
    reason: str | None = None
    acquired: bool = False  # true when this frame needed a whole-frame search

    @staticmethod
    def lost(reason: str) -> "Detection":
        return Detection(False, None, None, 0.0, 0.0, 0.0, reason)
