"""The naive marker detector the benchmark compares against.

Full-frame ``cvtColor`` to HSV, ``inRange`` per marker (two for red's wrapping hue,
OR-ed) and the moments of the whole mask.  It is what a first colour tracker does, and
it is both slow (every pixel of every frame) and biased: every stray pixel of noise or
of a near-colour distractor inside the thresholds pulls the centroid.
"""

from __future__ import annotations

import cv2
import numpy as np

from ground.vision.colors import ColorConfig, HSVRange, default_colors
from ground.vision.detection import Detection


def _mask(hsv: np.ndarray, r: HSVRange) -> np.ndarray:
    if not r.wraps:
        return cv2.inRange(hsv, (r.h_lo, r.s_lo, r.v_lo), (r.h_hi, r.s_hi, r.v_hi))
    return cv2.bitwise_or(cv2.inRange(hsv, (r.h_lo, r.s_lo, r.v_lo), (179, r.s_hi, r.v_hi)),
                          cv2.inRange(hsv, (0, r.s_lo, r.v_lo), (r.h_hi, r.s_hi, r.v_hi)))


class NaiveTracker:
    """Whole-frame HSV threshold + whole-mask moments, for both markers, every frame."""

    def __init__(self, colors: ColorConfig | None = None):
        self.colors = colors or default_colors()

    def reset(self) -> None:
        pass

    def update(self, frame: np.ndarray) -> Detection:
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        pts, areas = [], []
        for r in (self.colors.rc, self.colors.rh):
            m = cv2.moments(_mask(hsv, r), True)
            if m["m00"] > 0:
                pts.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
            else:
                pts.append(None)
            areas.append(m["m00"])
        found = pts[0] is not None and pts[1] is not None
        return Detection(found, pts[0], pts[1], areas[0], areas[1], 1.0 if found else 0.0,
                         None if found else "marker colour not in the frame", True)
