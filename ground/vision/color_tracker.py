"""Colour-marker tracker: red R_c and blue R_h by HSV thresholds, ROI tracking.

Acquisition searches the whole frame, downscaled (nearest neighbour, so a frame costs
one resize and, per marker, one colour conversion, one ``inRange`` and one labelling of
about 320 x 180 pixels); each marker's largest connected blob of its colour is kept
(never whole-mask moments: stray pixels of sensor noise would bias them), and the pair
most consistent with the recent marker-pair distance is chosen when several blobs
compete.  The coarse positions are then refined at full resolution.

Tracking looks only at a small region of interest around each marker's predicted
position (constant-velocity prediction from the last two frames), sized from the
marker's radius and speed: per marker one ``cvtColor``, one ``inRange`` and one
``connectedComponentsWithStats`` on a few hundred pixels, then a sub-pixel centroid.
A marker not found in its ROI triggers a whole-frame re-acquisition in the same frame.

Sub-pixel centroid: the blob's pixels (dilated by one pixel to take in the anti-aliased
rim that the threshold cut off) are weighted by a colour score that is linear in the
marker's area coverage of a pixel (e.g. R - max(G, B) for red), with the ground's score
measured on the ROI border subtracted; the weighted centroid of a coverage map is the
disc's centre, unlike the thresholded mask's, which moves in steps of pixels.

Red's hue wraps around 180: see ``ground.vision.colors.HSVRange.cv_bounds`` for the one
``inRange`` per marker that handles it.
"""

from __future__ import annotations

import math
from collections import deque

import cv2
import numpy as np

from ground.vision.colors import ColorConfig, HSVRange, default_colors
from ground.vision.detection import Detection


# A marker found in one frame: (u, v) full-image pixels, blob area (px), and whether
# the blob touches the image border (then part of the disc is outside the view and
# its centroid is pulled inwards).
_Blob = tuple[float, float, float, bool]

# Largest ROI half-size (px): markers up to ~200 px in radius (a UAV very low over
# the UGV) are still tracked; beyond it they are not markers but the whole view.
_MAX_HALF = 320


class _Marker:
    """Per-marker thresholds and motion state."""

    def __init__(self, name: str, rng: HSVRange):
        self.name = name
        swap, self.lo, self.hi = rng.cv_bounds()
        self.code = cv2.COLOR_RGB2HSV if swap else cv2.COLOR_BGR2HSV
        # Mean hue of the range decides the linear score used for the sub-pixel centroid.
        h_mid = ((rng.h_lo + ((rng.h_hi - rng.h_lo) % 180) / 2.0) % 180.0)
        ch = int(round(h_mid / 60.0)) % 3  # 0: red (R), 1: green, 2: blue
        # Weights on (B, G, R): twice the marker's own channel minus the other two.
        wts = [-1.0, -1.0, -1.0]
        wts[2 - ch] = 2.0
        self.score_matrix = np.array([wts], np.float32)
        self.reset()

    def reset(self) -> None:
        self.pos: tuple[float, float] | None = None
        self.vel = (0.0, 0.0)
        self.area = 0.0

    def accept(self, u: float, v: float, area: float, fresh: bool) -> None:
        if self.pos is not None and not fresh:
            # Light smoothing of the velocity: noise in one centroid should not
            # throw the next ROI off.
            vu, vv = u - self.pos[0], v - self.pos[1]
            self.vel = (0.5 * self.vel[0] + 0.5 * vu, 0.5 * self.vel[1] + 0.5 * vv)
        else:
            self.vel = (0.0, 0.0)
        self.pos = (u, v)
        self.area = area if self.area <= 0 else 0.8 * self.area + 0.2 * area


class ColorTracker:
    """Tracks the two colour markers; ``update(frame_bgr) -> Detection``.

    Options: ``min_area`` (px, full resolution) of a blob, ``acquire_width`` (width of
    the downscaled acquisition image, px), ``history`` (frames of pair distance kept for
    the quality), ``subpixel`` (weighted-centroid refinement; off = thresholded
    centroid), ``max_pair_ratio`` (largest marker-pair distance in marker radii at
    acquisition).
    """

    def __init__(self, colors: ColorConfig | None = None, min_area: float = 6.0,
                 acquire_width: int = 320, history: int = 15, subpixel: bool = True,
                 max_pair_ratio: float = 20.0):
        cfg = colors or default_colors()
        self.colors = cfg
        self.markers = (_Marker("rc", cfg.rc), _Marker("rh", cfg.rh))
        self.min_area = float(min_area)
        self.acquire_width = int(acquire_width)
        self.subpixel = bool(subpixel)
        self.max_pair_ratio = float(max_pair_ratio)
        self._dist = deque(maxlen=int(history))
        self._kernel = np.ones((3, 3), np.uint8)
        self.acquisitions = 0

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        for m in self.markers:
            m.reset()
        self._dist.clear()

    def update(self, frame: np.ndarray) -> Detection:
        """Find both markers in one BGR uint8 frame."""
        if frame is None or frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError("ColorTracker.update expects an H x W x 3 uint8 BGR image")
        rc_m, rh_m = self.markers
        res: list[_Blob | None] = [None, None]
        acquired = False
        if rc_m.pos is not None and rh_m.pos is not None:
            for i, m in enumerate(self.markers):
                res[i] = self._track(frame, m)
        if res[0] is None or res[1] is None:
            acquired = True
            res = self._acquire(frame)
        return self._finish(res, acquired)

    # --------------------------------------------------------------- internals
    def _ref_dist(self) -> float | None:
        """Median marker-pair distance (px) of the recent frames, None without history."""
        if not self._dist:
            return None
        s = sorted(self._dist)
        return s[len(s) // 2]

    def _track(self, frame: np.ndarray, m: _Marker, center=None, half: int | None = None):
        """Find marker ``m`` in a square ROI; ``(u, v, area)`` in full-image pixels or None."""
        if center is None:
            assert m.pos is not None
            px, py = m.pos[0] + m.vel[0], m.pos[1] + m.vel[1]
        else:
            px, py = center
        if half is None:
            # The ROI is centred on the constant-velocity prediction, so its margin
            # covers the prediction error (acceleration, centroid noise), not the speed.
            vu, vv = m.vel
            half = int(1.5 * math.sqrt(m.area * (1.0 / math.pi)) + 4.0 + 0.5 * (abs(vu) + abs(vv)))
            half = 8 if half < 8 else (_MAX_HALF if half > _MAX_HALF else half)
        H, W = frame.shape[:2]
        cx, cy = int(px + 0.5), int(py + 0.5)
        x0 = cx - half if cx > half else 0
        y0 = cy - half if cy > half else 0
        x1 = min(cx + half + 1, W)
        y1 = min(cy + half + 1, H)
        if x1 - x0 < 3 or y1 - y0 < 3:
            return None
        roi = frame[y0:y1, x0:x1]
        mask = cv2.inRange(cv2.cvtColor(roi, m.code), m.lo, m.hi)
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_16U)
        if n < 2:
            return None
        if n == 2:
            k = 1
        else:
            k = int(stats[1:, 4].argmax()) + 1
        bx, by, bw, bh, area = stats[k].tolist()
        if area < self.min_area:
            return None
        # A blob cut by the ROI border (but not by the image border) means the ROI was
        # too small for this frame's motion: look again, centred on the partial blob.
        if ((bx == 0 and x0 > 0) or (by == 0 and y0 > 0) or (bx + bw == x1 - x0 and x1 < W)
                or (by + bh == y1 - y0 and y1 < H)):
            if half >= _MAX_HALF:
                return None
            c = cents[k]
            return self._track(frame, m, (x0 + c[0], y0 + c[1]), min(2 * half, _MAX_HALF))
        uv = self._refine(roi, labels, k, bx, by, bw, bh, m, n == 2) if self.subpixel else None
        if uv is None:
            uv = cents[k]
        cut = (bx == 0 and x0 == 0) or (by == 0 and y0 == 0) or (bx + bw == x1 - x0 and x1 == W) \
            or (by + bh == y1 - y0 and y1 == H)
        return (x0 + float(uv[0]), y0 + float(uv[1]), float(area), bool(cut))

    def _refine(self, roi, labels, k, bx, by, bw, bh, m: _Marker, alone: bool):
        """Coverage-weighted centroid of blob ``k`` inside ``roi`` (ROI coordinates) or None."""
        H, W = roi.shape[:2]
        xa = bx - 2 if bx > 2 else 0
        ya = by - 2 if by > 2 else 0
        xb, yb = min(bx + bw + 2, W), min(by + bh + 2, H)
        # Linear colour score (e.g. 2R - G - B for red), one cv2.transform: linear in
        # the marker's coverage of a pixel, large for the paint, near zero for the
        # ground (kept clear of marker hues).
        score = cv2.transform(roi[ya:yb, xa:xb].astype(np.float32), m.score_matrix)
        lab = labels[ya:yb, xa:xb]
        blob = ((lab != 0) if alone else (lab == k)).view(np.uint8)
        near = cv2.dilate(blob, self._kernel)
        fg = cv2.mean(score, blob)[0]
        # The ground's score: median over the patch's pixels away from the blob (robust
        # to a distractor in the corner of the patch).
        ring = score[near == 0]
        if ring.size:
            mid = ring.size // 2
            ring.partition(mid)
            bg = float(ring[mid])
        else:
            bg = 0.0
        span = fg - bg
        if span < 20.0:
            return None
        w = score - np.float32(bg)
        cv2.threshold(w, span, 0.0, cv2.THRESH_TRUNC, dst=w)
        cv2.threshold(w, 0.0, 0.0, cv2.THRESH_TOZERO, dst=w)
        mo = cv2.moments(cv2.bitwise_and(w, w, mask=near))
        m00 = mo["m00"]
        if m00 <= 0:
            return None
        return xa + mo["m10"] / m00, ya + mo["m01"] / m00

    def _acquire(self, frame: np.ndarray):
        """Whole-frame search on a downscaled copy, then full-resolution refinement."""
        self.acquisitions += 1
        H, W = frame.shape[:2]
        s = max(1, int(round(W / self.acquire_width)))
        small = frame if s == 1 else cv2.resize(frame, (W // s, H // s), interpolation=cv2.INTER_NEAREST)
        cands = []
        for m in self.markers:
            mask = cv2.inRange(cv2.cvtColor(small, m.code), m.lo, m.hi)
            n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
            if n < 2:
                cands.append([])
                continue
            areas = stats[1:, cv2.CC_STAT_AREA]
            order = np.argsort(-areas)[:4]
            min_a = max(2.0, self.min_area / (s * s))
            cands.append([((cents[i + 1][0] + 0.5) * s - 0.5, (cents[i + 1][1] + 0.5) * s - 0.5,
                           float(areas[i]) * s * s) for i in order if areas[i] >= min_a])
        best = None
        ref = self._ref_dist()
        for a in cands[0]:
            for b in cands[1]:
                d = math.hypot(a[0] - b[0], a[1] - b[1])
                r = math.sqrt((a[2] + b[2]) / (2 * math.pi))
                if d > self.max_pair_ratio * r or d < 1.5 * r:
                    continue
                score = a[2] + b[2]
                if ref is not None:
                    score /= 1.0 + ((d - ref) / (0.2 * ref)) ** 2
                if best is None or score > best[0]:
                    best = (score, a, b)
        out: list[_Blob | None] = [None, None]
        if best is None:
            # One marker in view (or none): still report what is there, so a marker
            # entering the frame is picked up as soon as it appears.
            for i in range(2):
                if cands[i]:
                    a = cands[i][0]
                    out[i] = self._refine_at(frame, self.markers[i], a)
            return out
        for i, a in enumerate(best[1:]):
            out[i] = self._refine_at(frame, self.markers[i], a)
        return out

    def _refine_at(self, frame, m: _Marker, coarse):
        r = math.sqrt(coarse[2] / math.pi)
        half = min(max(int(1.5 * r + 8), 8), _MAX_HALF)
        return self._track(frame, m, (coarse[0], coarse[1]), half)

    def _finish(self, res, acquired: bool) -> Detection:
        rc_m, rh_m = self.markers
        for m, r in zip(self.markers, res):
            if r is None:
                m.pos = None
        if res[0] is None or res[1] is None:
            for m, r in zip(self.markers, res):
                if r is not None:
                    m.accept(r[0], r[1], r[2], fresh=acquired)
            which = "both markers" if res[0] is None and res[1] is None else (
                "red marker R_c" if res[0] is None else "blue marker R_h")
            return Detection(False, None if res[0] is None else (res[0][0], res[0][1]),
                             None if res[1] is None else (res[1][0], res[1][1]),
                             0.0 if res[0] is None else res[0][2], 0.0 if res[1] is None else res[1][2],
                             0.0, f"{which} not found", acquired)
        a, b = res
        quality, reason = 1.0, None
        # Area consistency: each blob against its own recent area.
        for m, r in ((rc_m, a), (rh_m, b)):
            if m.area > 0 and not acquired:
                ratio = r[2] / m.area
                qa = math.exp(-(math.log(ratio) / 0.35) ** 2)
                if qa < quality:
                    quality = qa
                    if qa < 0.5:
                        reason = f"{m.name} blob area changed x{ratio:.2f}"
        if a[3] or b[3]:
            quality = min(quality, 0.3)
            reason = "marker cut by the image border"
        d = math.hypot(a[0] - b[0], a[1] - b[1])
        ref = self._ref_dist() if len(self._dist) >= 3 else None
        if ref is not None:
            qd = math.exp(-((d - ref) / (0.15 * ref)) ** 2)
            if qd < quality:
                quality = qd
                if qd < 0.5:
                    reason = f"marker distance {d:.1f} px vs {ref:.1f} px recently"
        self._dist.append(d)
        for m, r in ((rc_m, a), (rh_m, b)):
            m.accept(r[0], r[1], r[2], fresh=acquired)
        return Detection(True, (a[0], a[1]), (b[0], b[1]), a[2], b[2], quality, reason, acquired)
