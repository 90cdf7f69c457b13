"""Synthetic UAV frames of the UGV's two markers with exact ground truth.

Used by the vision tests and by ``agc bench vision``.  A frame is a textured,
low-saturation ground (kept clear of the marker hues, as the contract asks of every
renderer) with the two marker discs painted in the contract's colours
(``ground.vision.colors.PAINT_RC_BGR`` / ``PAINT_RH_BGR``), optionally distractor
blobs of near colours (orange, magenta, purple, cyan; one of them riding next to the
UGV), then the degradations of a real camera in the order they happen: optical blur,
gain (exposure), sensor noise, JPEG compression.

Ground truth is exact: every disc is drawn with its area coverage per pixel computed by
16 x 16 supersampling, so the coverage-weighted centroid of a disc is its geometric
centre (to within 0.004 px, two orders below the accuracy targets).  Coordinates follow OpenCV's centroid convention (pixel (col, row) has its
centre at (u, v) = (col, row)), the same as the trackers report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import cv2
import numpy as np

from ground.vision.colors import PAINT_RC_BGR, PAINT_RH_BGR

#: Near colours that a marker detector must ignore (BGR).
DISTRACTOR_BGR = {
    "orange": (20, 130, 245),
    "magenta": (200, 40, 215),
    "purple": (170, 40, 120),
    "cyan": (210, 200, 30),
}


@dataclass(frozen=True)
class Conditions:
    """Camera degradations: blur sigma (px), gain, noise sigma (DN), JPEG quality (None = off)."""

    noise_sigma: float = 0.0
    blur_sigma: float = 0.0
    jpeg_quality: int | None = None
    gain: float = 1.0
    distractors: bool = False


#: The conditions every accuracy test and the benchmark go through.
CONDITIONS: dict[str, Conditions] = {
    "clean": Conditions(),
    "noise4": Conditions(noise_sigma=4.0),
    "noise12": Conditions(noise_sigma=12.0),
    "blur": Conditions(blur_sigma=1.5),
    "jpeg50": Conditions(jpeg_quality=50),
    "jpeg70": Conditions(jpeg_quality=70),
    "gain0.7": Conditions(gain=0.7),
    "gain1.1": Conditions(gain=1.1),
    "distractors": Conditions(distractors=True, noise_sigma=4.0),
}


@dataclass
class Truth:
    """Exact marker centres (px, OpenCV convention) and whether each is fully in view."""

    rc: tuple[float, float]
    rh: tuple[float, float]
    visible_rc: bool
    visible_rh: bool

    @property
    def visible(self) -> bool:
        return self.visible_rc and self.visible_rh


def disc_coverage(cx: float, cy: float, r: float, x0: int, y0: int, w: int, h: int,
                  ss: int = 16) -> np.ndarray:
    """Area coverage (0..1, float32, h x w) of a disc over the pixels of a patch.

    The patch's top-left pixel is (x0, y0); a pixel (x, y) covers [x-0.5, x+0.5] x
    [y-0.5, y+0.5].  ``ss`` x ``ss`` supersampling per pixel.
    """
    off = (np.arange(ss, dtype=np.float64) + 0.5) / ss - 0.5
    xs = (x0 + np.arange(w, dtype=np.float64))[:, None] + off[None, :]  # w x ss
    ys = (y0 + np.arange(h, dtype=np.float64))[:, None] + off[None, :]  # h x ss
    dx2 = (xs - cx) ** 2
    dy2 = (ys - cy) ** 2
    inside = (dy2[:, None, :, None] + dx2[None, :, None, :]) <= r * r  # h, w, ss, ss
    return inside.mean(axis=(2, 3)).astype(np.float32)


def textured_background(width: int, height: int, seed: int = 0) -> np.ndarray:
    """A ground texture (BGR uint8): multi-scale noise in grey, olive and sand, low saturation."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((height, width), np.float32)
    for cells, amp in ((6, 1.0), (24, 0.5), (96, 0.25), (width // 3, 0.12)):
        small = rng.standard_normal((max(2, cells * height // width), cells)).astype(np.float32)
        acc += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    acc = (acc - acc.mean()) / (acc.std() + 1e-6)
    tint = cv2.resize(rng.standard_normal((4, 6)).astype(np.float32), (width, height),
                      interpolation=cv2.INTER_CUBIC)
    base = 140.0 + 28.0 * acc                           # brightness 80..200
    t = np.clip(0.5 + 0.5 * tint, 0.0, 1.0)
    # Olive-grey to sand-grey; channel spread kept small so saturation stays < ~60.
    b = base * (0.86 - 0.06 * t)
    g = base * (0.98 + 0.00 * t)
    r = base * (0.90 + 0.08 * t)
    img = np.stack([b, g, r], axis=-1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _blend_disc(img: np.ndarray, cx: float, cy: float, r: float, color, pad: int) -> None:
    """Paint a coverage-weighted disc of ``color`` into ``img`` (in place, clipped to the image)."""
    H, W = img.shape[:2]
    x0, y0 = int(math.floor(cx - r)) - pad, int(math.floor(cy - r)) - pad
    x1, y1 = int(math.ceil(cx + r)) + pad + 1, int(math.ceil(cy + r)) + pad + 1
    cx0, cy0, cx1, cy1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
    if cx0 >= cx1 or cy0 >= cy1:
        return
    cov = disc_coverage(cx, cy, r, cx0, cy0, cx1 - cx0, cy1 - cy0)[..., None]
    patch = img[cy0:cy1, cx0:cx1].astype(np.float32)
    paint = np.asarray(color, np.float32)[None, None, :]
    img[cy0:cy1, cx0:cx1] = np.clip(patch * (1.0 - cov) + paint * cov + 0.5, 0, 255).astype(np.uint8)


class SyntheticCamera:
    """Renders frames of the two markers (and distractors) over a fixed textured ground.

    ``marker_radius_px`` defaults to width / 128 (10 px at 1280 x 720: a 5 cm disc seen
    from 5 m with f = 1000 px); ``spacing_px`` (R_c to R_h) to 3.6 radii.
    """

    def __init__(self, width: int = 1280, height: int = 720, conditions: Conditions = Conditions(),
                 seed: int = 0, marker_radius_px: float | None = None,
                 spacing_px: float | None = None):
        self.width, self.height = int(width), int(height)
        self.cond = conditions
        self.radius = float(marker_radius_px or width / 128.0)
        self.spacing = float(spacing_px or 3.6 * self.radius)
        self.rng = np.random.default_rng(seed + 1000)
        bg = textured_background(self.width, self.height, seed)
        if conditions.blur_sigma > 0:
            bg = cv2.GaussianBlur(bg, (0, 0), conditions.blur_sigma)
        self.background = bg
        self._pad = int(math.ceil(3 * conditions.blur_sigma)) + 1
        self._noise = np.empty((self.height, self.width, 3), np.int16)
        # Static distractors scattered over the frame (fixed per scene).
        self.static_distractors: list[tuple[float, float, float, tuple]] = []
        if conditions.distractors:
            names = list(DISTRACTOR_BGR)
            for i in range(12):
                self.static_distractors.append((
                    float(self.rng.uniform(0.05, 0.95) * self.width),
                    float(self.rng.uniform(0.05, 0.95) * self.height),
                    float(self.radius * self.rng.uniform(0.8, 2.0)),
                    DISTRACTOR_BGR[names[i % len(names)]]))

    def _blobs(self, rc, rh, heading: float):
        """All discs of a frame: (cx, cy, r, colour)."""
        # A static distractor under a marker would be an occlusion, not a distractor:
        # the UGV drives over it, so it is hidden while the markers overlap it.
        blobs = [b for b in self.static_distractors
                 if min(math.hypot(b[0] - p[0], b[1] - p[1]) for p in (rc, rh)) > b[2] + self.radius + 3]
        if self.cond.distractors:
            # A distractor riding beside the UGV, close to both markers: one marker
            # radius of clear ground between it and the red disc.
            nx, ny = -math.sin(heading), math.cos(heading)
            d = 3.0 * self.radius
            blobs.append((rc[0] + d * nx, rc[1] + d * ny, 0.9 * self.radius, DISTRACTOR_BGR["orange"]))
            blobs.append((rh[0] - d * nx, rh[1] - d * ny, 0.9 * self.radius, DISTRACTOR_BGR["purple"]))
        blobs.append((rc[0], rc[1], self.radius, PAINT_RC_BGR))
        blobs.append((rh[0], rh[1], self.radius, PAINT_RH_BGR))
        return blobs

    def render(self, rc: tuple[float, float], rh: tuple[float, float]) -> tuple[np.ndarray, Truth]:
        """One degraded BGR frame with R_c at ``rc`` and R_h at ``rh`` (px), and its truth."""
        c = self.cond
        img = self.background.copy()
        heading = math.atan2(rh[1] - rc[1], rh[0] - rc[0])
        pad = self._pad
        H, W = self.height, self.width
        for cx, cy, r, col in self._blobs(rc, rh, heading):
            if c.blur_sigma > 0:
                # Blur is linear: outside a blob's neighbourhood the frame equals the
                # pre-blurred ground, so painting on the unblurred ground and blurring
                # only the neighbourhood is exact there.
                x0, y0 = max(0, int(cx - r) - 2 * pad), max(0, int(cy - r) - 2 * pad)
                x1, y1 = min(W, int(cx + r) + 2 * pad + 2), min(H, int(cy + r) + 2 * pad + 2)
                if x0 >= x1 or y0 >= y1:
                    continue
                ex0, ey0 = max(0, x0 - pad), max(0, y0 - pad)
                ex1, ey1 = min(W, x1 + pad), min(H, y1 + pad)
                raw = self._raw_patch(ex0, ey0, ex1, ey1, img)
                _blend_disc(raw, cx - ex0, cy - ey0, r, col, 0)
                blurred = cv2.GaussianBlur(raw, (0, 0), c.blur_sigma)
                img[y0:y1, x0:x1] = blurred[y0 - ey0:y1 - ey0, x0 - ex0:x1 - ex0]
            else:
                _blend_disc(img, cx, cy, r, col, 1)
        if c.gain != 1.0:
            img = cv2.convertScaleAbs(img, alpha=c.gain)
        if c.noise_sigma > 0:
            cv2.randn(self._noise, np.zeros(3), np.full(3, c.noise_sigma))
            img = cv2.add(img, self._noise, dtype=cv2.CV_8U)
        if c.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(c.jpeg_quality)])
            dec = cv2.imdecode(buf, cv2.IMREAD_COLOR)
            assert ok and dec is not None
            img = dec
        m = self.radius + 1.0
        vis = lambda p: m <= p[0] <= W - 1 - m and m <= p[1] <= H - 1 - m
        return img, Truth((float(rc[0]), float(rc[1])), (float(rh[0]), float(rh[1])), vis(rc), vis(rh))

    def _raw_patch(self, x0, y0, x1, y1, img) -> np.ndarray:
        # The unblurred ground under a patch, with earlier blobs already in it: take
        # the current (blurred) image, which is what the earlier blobs left behind.
        return img[y0:y1, x0:x1].copy()


def trajectory(n: int, width: int, height: int, spacing_px: float, kind: str = "loop",
               seed: int = 0, speed_px: float | None = None) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Marker positions (rc, rh) for ``n`` frames of a UGV driving in the image.

    ``loop``: a smooth closed curve (Lissajous) with the head leading along the
    tangent, ``speed_px`` (default 3 px at 1280 wide) per frame, sub-pixel positions
    everywhere.
    ``exit``: drives out of the right edge, stays out, then comes back (re-acquisition);
    its speed follows from ``n``.
    ``static``: parked, with a new random sub-pixel position and heading per frame
    (each frame an independent acquisition).
    """
    rng = np.random.default_rng(seed)
    out = []
    cxm, cym = width / 2.0, height / 2.0
    if kind == "loop":
        ax, ay = 0.33 * width, 0.30 * height
        ph = rng.uniform(0, 2 * math.pi)
        step = (speed_px or 3.0 * width / 1280.0) / max(ax, ay)
        for i in range(n):
            s = ph + i * step
            x, y = cxm + ax * math.sin(s), cym + ay * math.sin(2 * s + 0.5)
            dx, dy = ax * math.cos(s), 2 * ay * math.cos(2 * s + 0.5)
            hd = math.atan2(dy, dx)
            out.append(((x, y), (x + spacing_px * math.cos(hd), y + spacing_px * math.sin(hd))))
    elif kind == "exit":
        y = cym + rng.uniform(-0.1, 0.1) * height
        x_out = width + 4 * spacing_px
        for i in range(n):
            # out and back along a line; pause outside for 20 % of the run
            half = n / 2.0
            if i < 0.4 * n:
                x = cxm + (x_out - cxm) * i / (0.4 * n)
            elif i < 0.6 * n:
                x = x_out
            else:
                x = x_out - (x_out - cxm) * (i - 0.6 * n) / (0.4 * n)
            hd = 0.0 if i < half else math.pi
            yy = y + 0.37 * i
            out.append(((x, yy), (x + spacing_px * math.cos(hd), yy + spacing_px * math.sin(hd))))
    elif kind == "static":
        for _ in range(n):
            x = rng.uniform(0.15, 0.85) * width
            y = rng.uniform(0.15, 0.85) * height
            hd = rng.uniform(-math.pi, math.pi)
            out.append(((x, y), (x + spacing_px * math.cos(hd), y + spacing_px * math.sin(hd))))
    else:
        raise ValueError(f"unknown trajectory kind {kind!r}: loop, exit or static")
    return out


def sequence(n: int, width: int = 1280, height: int = 720, condition: str | Conditions = "clean",
             kind: str = "loop", seed: int = 0, **camera_opts) -> Iterator[tuple[np.ndarray, Truth]]:
    """Frames and truths of a UGV driving ``kind`` under ``condition`` (a CONDITIONS key)."""
    cond = CONDITIONS[condition] if isinstance(condition, str) else condition
    cam = SyntheticCamera(width, height, cond, seed=seed, **camera_opts)
    for rc, rh in trajectory(n, width, height, cam.spacing, kind, seed):
        yield cam.render(rc, rh)


def render_aruco(background: np.ndarray, centre: tuple[float, float], heading: float,
                 side_px: float, tag_id: int = 7, dictionary: int | None = None) -> np.ndarray:
    """The ground with one ArUco tag (white quiet zone of one module) pasted in.

    ``centre`` (px, OpenCV convention) is the tag centre, ``heading`` (rad, image
    frame: atan2(dv, du)) the direction from the centre to the midpoint of the tag's
    top edge, ``side_px`` the black square's side.  The tag is warped with bilinear
    interpolation of a 16x supersampled image, so its geometry is sub-pixel exact.
    """
    d = cv2.aruco.getPredefinedDictionary(dictionary if dictionary is not None else cv2.aruco.DICT_4X4_50)
    modules = 6  # 4x4 bits plus the black border
    scale = 16
    tag = cv2.aruco.generateImageMarker(d, tag_id, modules * scale)
    q = scale  # quiet zone of one module
    tag = cv2.copyMakeBorder(tag, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    n = tag.shape[0]
    s = side_px / (modules * scale)  # output px per tag image px
    # Tag image "up" is -v; rotate it so that up points along ``heading``.
    rot = heading + math.pi / 2.0
    ca, sa = math.cos(rot) * s, math.sin(rot) * s
    c_src = (n - 1) / 2.0
    M = np.array([[ca, -sa, centre[0] - (ca * c_src - sa * c_src)],
                  [sa, ca, centre[1] - (sa * c_src + ca * c_src)]])
    # Warp into a 4x supersampled patch around the tag, then area-average it down:
    # plain bilinear warping of a sharp edge would alias by up to 0.1 px.
    H, W = background.shape[:2]
    ss = 4
    half = int(math.ceil(n * s * 0.75)) + 2
    x0, y0 = int(centre[0]) - half, int(centre[1]) - half
    pw = 2 * half + 1
    to_super = np.array([[ss, 0.0, -ss * x0 + (ss - 1) / 2.0], [0.0, ss, -ss * y0 + (ss - 1) / 2.0], [0, 0, 1]])
    Ms = (to_super @ np.vstack([M, [0, 0, 1]]))[:2]
    warped = cv2.warpAffine(tag, Ms, (pw * ss, pw * ss), flags=cv2.INTER_LINEAR, borderValue=0)
    alpha = cv2.warpAffine(np.full_like(tag, 255), Ms, (pw * ss, pw * ss), flags=cv2.INTER_LINEAR,
                           borderValue=0)
    warped = cv2.resize(warped.astype(np.float32), (pw, pw), interpolation=cv2.INTER_AREA)
    a = cv2.resize(alpha.astype(np.float32), (pw, pw), interpolation=cv2.INTER_AREA) / 255.0
    out = background.copy()
    cx0, cy0, cx1, cy1 = max(0, x0), max(0, y0), min(W, x0 + pw), min(H, y0 + pw)
    if cx0 >= cx1 or cy0 >= cy1:
        return out
    sl = (slice(cy0 - y0, cy1 - y0), slice(cx0 - x0, cx1 - x0))
    a = a[sl][..., None]
    patch = out[cy0:cy1, cx0:cx1].astype(np.float32) * (1 - a) + warped[sl][..., None] * a
    out[cy0:cy1, cx0:cx1] = np.clip(patch + 0.5, 0, 255).astype(np.uint8)
    return out
