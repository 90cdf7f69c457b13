"""ArUco backend: one tag on the UGV gives its position and heading.

The tag is mounted flat on the UGV with its top edge (OpenCV corner 0 -> corner 1)
towards the UGV's front and its centre over the wheel axle.  To keep pose code unchanged
the tracker reports the same two points as the colour backend:

- ``rc``: the tag's centre, the intersection of its diagonals (exact under perspective);
- ``rh``: the point ``spacing_m`` ahead of the centre along the tag's heading (from the
  centre towards its top edge, from all four edges), scaled by the tag's size in pixels
  (``spacing_m / tag_size_m`` tag sides), so ``altitude_from_markers`` on (rc, rh) gives
  the camera height from the tag's known size.

``area_rc`` is the tag's area in pixels and ``area_rh`` the same value.  After the first
detection the tracker searches a crop around the last tag (its size plus the motion
margin) and falls back to the whole frame when the tag is not there.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ground.core.pose import MARKER_SPACING_M
from ground.errors import ConfigError
from ground.vision.detection import Detection


def _dictionary(name: str):
    attr = name if name.startswith("DICT_") else "DICT_" + name.upper()
    if not hasattr(cv2.aruco, attr):
        raise ConfigError(f"unknown ArUco dictionary {name!r}: use e.g. DICT_4X4_50 or DICT_6X6_250")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, attr))


class ArucoTracker:
    """One ArUco tag -> ``Detection`` with rc = tag centre, rh = point ahead at the spacing.

    ``tag_size_m``: the tag's black square side (m); ``spacing_m``: distance of the
    reported rh ahead of rc (m; the same spacing the pose estimator is given, so its
    default is the pose's ``MARKER_SPACING_M``);
    ``dictionary``: an OpenCV predefined dictionary name; ``tag_id``: the UGV's tag id
    (None = the first tag seen); ``refine_edges``: re-fit the corners to the tag's
    outer edges (see ``_refine_edges``; off = OpenCV's sub-pixel corners).
    """

    def __init__(self, tag_size_m: float = 0.10, spacing_m: float = MARKER_SPACING_M,
                 dictionary: str = "DICT_4X4_50", tag_id: int | None = None,
                 refine_edges: bool = True):
        if not tag_size_m > 0 or not spacing_m > 0:
            raise ConfigError("ArUco tag size and marker spacing must be > 0 m")
        self.tag_size_m = float(tag_size_m)
        self.spacing_m = float(spacing_m)
        self.tag_id = tag_id
        self.refine_edges = bool(refine_edges)
        params = cv2.aruco.DetectorParameters()
        # Sub-pixel corners.  (The AprilTag refinement measures the side better but
        # reports corners half a pixel off OpenCV's centroid convention and drops
        # small tags.)
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.detector = cv2.aruco.ArucoDetector(_dictionary(dictionary), params)
        self.reset()

    def reset(self) -> None:
        self._last: tuple[float, float, float] | None = None  # centre u, v and side px
        self._vel = (0.0, 0.0)
        self._areas: list[float] = []

    def _refine_edges(self, gray: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Corners (4 x 2, crop coordinates) re-estimated from line fits to the tag's edges.

        OpenCV's corner refinement is biased on small tags (its window reaches the inner
        bits: 2 degrees of heading and 2 % of size on a 25 px tag).  Here each outer edge
        is located along its normal at 12 points between the corners, by the centroid of
        the dark-to-bright intensity step (border black inside, quiet zone white
        outside), a line is fitted to them, and adjacent lines are intersected.
        """
        centre = c.mean(axis=0)
        side = float(np.mean(np.hypot(*(np.roll(c, -1, axis=0) - c).T)))
        module = side / 6.0
        reach = min(0.6 * module, 4.0)
        if reach < 0.75:
            return c
        ts = np.linspace(0.15, 0.85, 12)
        offs = np.linspace(-reach, reach, 2 * int(np.ceil(reach / 0.25)) + 1)
        lines = []
        pts_all = []
        normals = []
        for i in range(4):
            a, b = c[i], c[(i + 1) % 4]
            d = b - a
            n = np.array([d[1], -d[0]]) / max(float(np.hypot(*d)), 1e-9)
            if np.dot(n, 0.5 * (a + b) - centre) < 0:
                n = -n
            base = a[None, :] + ts[:, None] * d[None, :]
            pts_all.append(base[:, None, :] + offs[None, :, None] * n[None, None, :])
            normals.append((base, n))
        grid = np.concatenate(pts_all, axis=0).astype(np.float32)  # (48, S, 2)
        prof = cv2.remap(gray, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        step = np.diff(prof, axis=1)
        w = np.clip(step - 0.2 * step.max(axis=1, keepdims=True), 0.0, None)
        mids = 0.5 * (offs[1:] + offs[:-1])
        tot = w.sum(axis=1)
        if np.any(tot <= 0):
            return c
        shift = (w * mids).sum(axis=1) / tot  # edge position along the normal (px)
        for i, (base, n) in enumerate(normals):
            e = base + shift[12 * i:12 * (i + 1), None] * n[None, :]
            m = e.mean(axis=0)
            _, _, vt = np.linalg.svd(e - m)
            lines.append((m, vt[0]))
        out = np.empty_like(c)
        for i in range(4):
            (m1, d1), (m2, d2) = lines[(i - 1) % 4], lines[i]
            den = d1[0] * d2[1] - d1[1] * d2[0]
            if abs(den) < 1e-6:
                return c
            t = ((m2[0] - m1[0]) * d2[1] - (m2[1] - m1[1]) * d2[0]) / den
            out[i] = m1 + t * d1
        # A refinement that moved a corner by more than a module failed (occlusion,
        # no quiet zone): keep OpenCV's corners.
        if np.max(np.hypot(*(out - c).T)) > module:
            return c
        return out

    def _detect(self, gray: np.ndarray, x0: int, y0: int):
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return None
        ids = ids.ravel()
        pick = None
        for i, tid in enumerate(ids):
            if self.tag_id is None or int(tid) == self.tag_id:
                if pick is None or (self.tag_id is None and tid < ids[pick]):
                    pick = i
        if pick is None:
            return None
        c = corners[pick].reshape(4, 2).astype(np.float64)
        if self.refine_edges:
            c = self._refine_edges(gray, c)
        return c + (x0, y0)

    def update(self, frame: np.ndarray) -> Detection:
        if frame is None or frame.ndim != 3 or frame.dtype != np.uint8:
            raise ValueError("ArucoTracker.update expects an H x W x 3 uint8 BGR image")
        H, W = frame.shape[:2]
        c = None
        acquired = self._last is None
        if self._last is not None:
            u, v, side = self._last
            u, v = u + self._vel[0], v + self._vel[1]
            half = int(1.5 * side + 10 + abs(self._vel[0]) + abs(self._vel[1]))
            x0, y0 = max(0, int(u) - half), max(0, int(v) - half)
            x1, y1 = min(W, int(u) + half + 1), min(H, int(v) + half + 1)
            if x1 - x0 > 8 and y1 - y0 > 8:
                c = self._detect(cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY), x0, y0)
        if c is None:
            acquired = True
            c = self._detect(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), 0, 0)
        if c is None:
            self.reset()
            return Detection.lost("ArUco tag not found")
        # Centre: intersection of the diagonals 0-2 and 1-3.
        p0, p1, p2, p3 = c
        d1, d2 = p2 - p0, p3 - p1
        den = d1[0] * d2[1] - d1[1] * d2[0]
        if abs(den) < 1e-9:
            return Detection.lost("degenerate ArUco tag")
        t = ((p1[0] - p0[0]) * d2[1] - (p1[1] - p0[1]) * d2[0]) / den
        centre = p0 + t * d1
        # Heading from all four edges (corners clockwise from top-left): the two side
        # edges point up, the top and bottom edges point right; right turned by -90 deg
        # in image coordinates (v down) is up.  Four edges of a full side's length
        # average the corner noise that a centre -> top-midpoint vector would keep.
        right = (p1 - p0) + (p2 - p3)
        up = (p0 + p1 - p2 - p3) + np.array([right[1], -right[0]])
        n_up = math.hypot(up[0], up[1])
        side = float(np.mean([np.hypot(*(c[(i + 1) % 4] - c[i])) for i in range(4)]))
        if n_up < 1e-6 or side < 1e-6:
            return Detection.lost("degenerate ArUco tag")
        ahead = side * self.spacing_m / self.tag_size_m
        rh = centre + up * (ahead / n_up)
        area = float(abs(cv2.contourArea(c.astype(np.float32))))
        if self._last is not None and not acquired:
            self._vel = (centre[0] - self._last[0], centre[1] - self._last[1])
        else:
            self._vel = (0.0, 0.0)
        self._last = (float(centre[0]), float(centre[1]), side)
        quality = 1.0
        reason = None
        if self._areas:
            ref = float(np.median(self._areas))
            quality = math.exp(-(math.log(area / ref) / 0.35) ** 2)
            if quality < 0.5:
                reason = f"tag area changed x{area / ref:.2f}"
        self._areas = (self._areas + [area])[-15:]
        return Detection(True, (float(centre[0]), float(centre[1])), (float(rh[0]), float(rh[1])),
                         area, area, quality, reason, acquired)
