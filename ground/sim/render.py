"""The simulated cameras: the UAV's down-looking camera and the UGV's forward camera.

UAV camera: the pinhole ``ground.core.camera.CameraModel`` of the scenario, fixed under
the UAV looking down (image top = UAV nose), tilting with the UAV's roll and pitch,
with the mounting and angle conventions of ``ground.core.frames``.  A ground point is
drawn exactly where ``CameraModel.level_to_pixel`` puts it, so the renderer and the
tilt compensation ``pixel_to_level`` agree to floating-point precision (pixel
centres at integer coordinates, OpenCV's convention).

How a frame is made (about 1 ms at 640x480 on a loaded 2-core machine):
- a ground texture is generated once per (seed, extent, resolution, kind): "field"
  (multi-octave value noise mapped to muted greens, greys and browns, with grass
  streaks, gravel stones and asphalt speckle and cracks at centimetre scale, so that
  image registration works anywhere) or "featureless" (a flat colour, to show the
  ground frame's fallback); saturation <= 0.3, hues far from the marker paint,
  100 px/m by default;
- each frame is one ``cv2.warpPerspective`` of that texture by the homography from
  texture pixels to image pixels (ground plane -> level frame -> camera -> pixels),
  nearest-neighbour while a texel covers <= 1.5 pixels (``camera.ground_filter``);
- obstacles (boxes, cylinders: side walls and a lit top face at their height) and
  the UGV (body, wheels, the red R_c disc at the axle centre and the blue R_h disc
  ``marker_spacing`` ahead, at ``marker_height``) are projected with the same
  3x4 matrix and filled as anti-aliased polygons with 1/16 px vertex precision;
- lens distortion, if the camera has any, is one ``cv2.remap`` of a padded ideal
  image; sensor noise adds a randomly offset window of a precomputed noise tile
  (no fresh Gaussian draws per frame); blur and JPEG are optional.

The UGV's forward camera is a simple perspective view from ``camera_height`` above
the axle centre along the heading: textured ground below the horizon, a sky
gradient above, obstacles as filled projected solids drawn far to near.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from ground.core.camera import CameraModel
from ground.core.frames import R_BODY_CAM, body_to_level

from ground.sim.scenario import PAINT_RC_BGR, PAINT_RH_BGR, Scenario

BODY_BGR = (52, 55, 58)         # charcoal chassis
WHEEL_BGR = (24, 24, 24)
SKY_TOP_BGR = np.array([205, 190, 170], np.float32)     # pale, desaturated sky
SKY_HORIZON_BGR = np.array([225, 222, 215], np.float32)
MIN_CAMERA_HEIGHT = 0.05        # m: the lens sits this far above the ground at rest
_CIRCLE_N = 24                  # vertices of a marker disc polygon
_SHIFT = 4                      # fillPoly fractional bits (1/16 px)
_SCALE = float(1 << _SHIFT)


# ----------------------------------------------------------------------------- texture

TEXTURES = ("field", "featureless")


@lru_cache(maxsize=4)
def ground_texture(seed: int, extent: tuple[float, float, float, float],
                   px_per_m: float, kind: str = "field") -> np.ndarray:
    """The procedural ground texture (BGR uint8, row 0 = north edge, col 0 = west edge).

    ``kind`` "field": what a real field shows a camera at a few metres -- patches of
    grass (blade-scale streaks and clumps), gravel (scattered stones of mixed greys),
    asphalt (fine aggregate speckle and a few cracks) and bare dirt, over metre-scale
    colour and brightness variation; detail down to 2-3 cm, so image registration
    (``ground.core.groundframe``) finds features anywhere.  "featureless": one flat
    colour with only a faint metre-scale shading (a mown lawn in flat light, a snow
    field): registration must fail there and report it.
    Deterministic in ``seed``; muted colours only (saturation <= 0.3, hues far from the
    marker paint).  The array is shared between callers: treat it as read-only.
    """
    if kind not in TEXTURES:
        raise ValueError(f"unknown ground texture {kind!r}: use one of {', '.join(TEXTURES)}")
    x0, y0, x1, y1 = extent
    w = max(16, int(round((x1 - x0) * px_per_m)))
    h = max(16, int(round((y1 - y0) * px_per_m)))
    rng = np.random.default_rng(seed)
    # The colour fields vary over metres: build them at a quarter of the resolution;
    # only the brightness has centimetre detail and is built at full resolution.
    q = 4
    lw, lh = -(-w // q), -(-h // q)

    def octave(cell_m: float, ww: int, hh: int, ppm: float) -> np.ndarray:
        cell = max(2.0, cell_m * ppm)
        gw, gh = int(ww / cell) + 3, int(hh / cell) + 3
        g = rng.random((gh, gw), dtype=np.float32)
        big = cv2.resize(g, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
        return big[:hh, :ww]

    def fbm(cells: tuple[float, ...], weights: tuple[float, ...], ww: int, hh: int,
            ppm: float) -> np.ndarray:
        acc = np.zeros((hh, ww), np.float32)
        for c, wt in zip(cells, weights):
            cv2.scaleAdd(octave(c, ww, hh, ppm), wt, acc, dst=acc)
        lo, hi = float(acc.min()), float(acc.max())
        return (acc - lo) * (1.0 / max(1e-6, hi - lo))

    lppm = px_per_m / q
    if kind == "featureless":
        shade = 0.94 + 0.12 * fbm((8.0,), (1.0,), lw, lh, lppm)
        shade = cv2.resize(shade, (lw * q, lh * q), interpolation=cv2.INTER_LINEAR)[:h, :w]
        base = np.array([84, 112, 100], np.float32)
        img = cv2.merge([np.clip(base[i] * shade, 0, 255).astype(np.uint8) for i in range(3)])
        img.setflags(write=False)
        return img
    veg = fbm((6.0, 2.0, 0.7), (0.55, 0.3, 0.15), lw, lh, lppm)     # grass vs bare ground
    gravel = fbm((3.0, 0.5), (0.6, 0.4), lw, lh, lppm)               # grey gravel patches
    asphalt = fbm((5.0, 1.0), (0.7, 0.3), lw, lh, lppm)              # asphalt patches
    bright = fbm((1.5, 0.3, 0.08, 0.03), (0.35, 0.3, 0.2, 0.15), w, h, px_per_m)
    grass = np.array([78, 118, 98], np.float32)           # BGR, hue ~85 deg, s 0.34
    grass_dark = np.array([62, 92, 80], np.float32)
    dirt = np.array([98, 116, 128], np.float32)           # BGR, hue ~35 deg, s 0.23
    grey = np.array([122, 124, 124], np.float32)
    tar = np.array([70, 72, 74], np.float32)
    t = np.clip((veg - 0.35) * 3.0, 0.0, 1.0)[..., None]
    gmix = np.clip((gravel - 0.62) * 5.0, 0.0, 1.0)[..., None]
    amix = np.clip((asphalt - 0.7) * 6.0, 0.0, 1.0)[..., None]
    base = dirt * (1 - t) + (grass * 0.6 + grass_dark * 0.4) * t
    base = base * (1 - gmix) + grey * gmix
    base = base * (1 - amix) + tar * amix
    # Cap saturation (never paint-like) without touching hue; the shading below
    # scales all channels alike, which keeps saturation.
    hsv = cv2.cvtColor(base.astype(np.uint8), cv2.COLOR_BGR2HSV)
    np.minimum(hsv[..., 1], 72, out=hsv[..., 1])   # 76 after the darkest shading rounds
    base = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR).astype(np.float32)
    base = cv2.resize(base, (lw * q, lh * q), interpolation=cv2.INTER_LINEAR)[:h, :w]

    # Centimetre detail, each kind where its patches are (brightness only: hue and
    # saturation stay those of the colour fields).  Where each kind lies is known at
    # the quarter resolution; one resize brings the four weights to full size.
    ppm = px_per_m
    t0, g0, a0 = t[..., 0], gmix[..., 0], amix[..., 0]
    weights = np.stack([t0 * (1 - g0) * (1 - a0), g0 * (1 - a0), a0,
                        (1 - t0) * (1 - g0) * (1 - a0), fbm((2.5,), (1.0,), lw, lh, lppm)],
                       axis=-1).astype(np.float32)
    size = (lw * q, lh * q)
    wg, wv, wa, wd = (c[:h, :w] for c in cv2.split(cv2.resize(
        np.ascontiguousarray(weights[..., :4]), size, interpolation=cv2.INTER_LINEAR)))
    turn = cv2.resize(np.ascontiguousarray(weights[..., 4]), size,
                      interpolation=cv2.INTER_LINEAR)[:h, :w]
    # grass: blade-scale streaks, noise smeared along a direction that turns over metres
    blades = rng.standard_normal((h, w), dtype=np.float32)
    kl = max(3, int(round(0.04 * ppm)) | 1)
    kernel = np.full((1, kl), 1.0 / kl, np.float32)
    streak_a = cv2.filter2D(blades, -1, kernel)
    streak_b = cv2.filter2D(blades, -1, kernel.T)
    streaks = streak_b + turn * (streak_a - streak_b)
    streaks *= 0.16 / max(1e-6, float(streaks.std()))
    # gravel: scattered stones, 1-3 cm, each a flat grey blob lighter or darker
    # (impulses grown by a small disc: no per-stone drawing call)
    stones = np.zeros((h, w), np.float32)
    n_st = int(w * h / (ppm * ppm) * 1500)
    stones[rng.integers(0, h, n_st), rng.integers(0, w, n_st)] = rng.uniform(-1.0, 1.0, n_st)
    r_px = max(1, int(round(0.01 * ppm)))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_px + 1, 2 * r_px + 1))
    stones = cv2.GaussianBlur(cv2.dilate(stones, disc) + cv2.erode(stones, disc), (0, 0), 0.5)
    # asphalt: fine aggregate speckle and a few thin dark cracks; dirt: the same speckle
    # at lower contrast (clods, pebbles)
    speckle = cv2.GaussianBlur(rng.standard_normal((h, w), dtype=np.float32), (0, 0), 0.6)
    speckle *= 1.0 / max(1e-6, float(speckle.std()))
    cracks = np.zeros((h, w), np.float32)
    for _ in range(max(1, int(w * h / (ppm * ppm) / 4))):
        p = np.array([rng.uniform(0, w), rng.uniform(0, h)])
        ang = rng.uniform(0, 2 * math.pi)
        pts = [p.copy()]
        for _ in range(12):
            ang += rng.normal(0.0, 0.5)
            p = p + 0.05 * ppm * np.array([math.cos(ang), math.sin(ang)])
            pts.append(p.copy())
        cv2.polylines(cracks, [np.round(np.array(pts)).astype(np.int32)], False, -1.0, 1,
                      cv2.LINE_AA)
    shade = 0.72 + 0.56 * bright
    shade += streaks * wg
    shade += 0.22 * stones * wv
    shade += speckle * (0.10 * wa + 0.08 * wd)
    shade += 0.35 * cracks * wa
    np.clip(shade, 0.45, 1.4, out=shade)
    img = np.clip(base * shade[..., None], 0, 255).astype(np.uint8)
    img.setflags(write=False)
    return img


# ----------------------------------------------------------------------------- geometry

def _world_to_level(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """3x4 matrix: homogeneous world point (X, Y, Z, 1) -> level-frame vector from the
    camera at (x, y, z) with yaw ``yaw`` (m; x forward, y left, z up)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0, -(c * x + s * y)],
                     [-s, c, 0.0, s * x - c * y],
                     [0.0, 0.0, 1.0, -z]])


def uav_projection(cam: CameraModel, position, attitude, k: np.ndarray | None = None) -> np.ndarray:
    """3x4 projection (undistorted) of world points into the UAV camera's pixels.

    Same chain as ``CameraModel.level_to_pixel``: world -> level (yaw) -> body
    (roll, pitch) -> camera (``R_BODY_CAM``) -> intrinsics.
    """
    x, y, z = position
    roll, pitch, yaw = attitude
    z = max(float(z), MIN_CAMERA_HEIGHT)
    a = R_BODY_CAM.T @ body_to_level(roll, pitch).T
    kk = cam.K if k is None else k
    return kk @ a @ _world_to_level(x, y, z, yaw)


def _project(p34: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths (N,) of world points ``pts`` (N, 3)."""
    q = pts @ p34[:, :3].T + p34[:, 3]
    depth = q[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = q[:, :2] / depth[:, None]
    return uv, depth


def _fill(img: np.ndarray, uv: np.ndarray, color, aa: bool = True) -> None:
    pts = np.round(uv * _SCALE).astype(np.int32)
    cv2.fillPoly(img, [pts], color, lineType=cv2.LINE_AA if aa else cv2.LINE_8, shift=_SHIFT)


def _shade(color, f: float) -> tuple[int, int, int]:
    b, g, r = (int(max(0, min(255, c * f))) for c in color)
    return b, g, r


class _Solid:
    """An obstacle as a prism: footprint polygon (world, m) extruded to ``height``."""

    def __init__(self, footprint: np.ndarray, height: float, color):
        self.height = height
        self.color = tuple(int(c) for c in color)
        n = len(footprint)
        self.pts = np.zeros((2 * n, 3))
        self.pts[:n, :2] = footprint
        self.pts[n:, :2] = footprint
        self.pts[n:, 2] = height
        self.n = n
        self.side_color = _shade(self.color, 0.7)    # walls darker than the lit top
        self.center = footprint.mean(axis=0)


def _obstacle_solids(sc: Scenario) -> list[_Solid]:
    out = []
    for ob in sc.world.obstacles:
        cx, cy = ob.center
        if ob.kind == "cylinder":
            a = np.linspace(0.0, 2 * math.pi, 32, endpoint=False)
            foot = np.stack([cx + ob.radius * np.cos(a), cy + ob.radius * np.sin(a)], axis=1)
        else:
            hx, hy = ob.size[0] / 2.0, ob.size[1] / 2.0
            c, s = math.cos(ob.yaw), math.sin(ob.yaw)
            corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
            foot = np.stack([cx + c * corners[:, 0] - s * corners[:, 1],
                             cy + s * corners[:, 0] + c * corners[:, 1]], axis=1)
        out.append(_Solid(foot, ob.height, ob.color))
    return out


def _ugv_shapes(sc: Scenario) -> tuple[np.ndarray, list[tuple[slice, tuple]]]:
    """UGV outline points in the body frame (x forward, y left; m) and the polygons
    (slices into them, colour) in drawing order."""
    u = sc.ugv
    pts: list[np.ndarray] = []
    polys: list[tuple[slice, tuple]] = []

    def add(arr: np.ndarray, color) -> None:
        start = sum(len(p) for p in pts)
        pts.append(arr)
        polys.append((slice(start, start + len(arr)), color))

    front, rear, hw = u.body_length - u.body_rear, -u.body_rear, u.body_width / 2.0
    add(np.array([[front, hw], [rear, hw], [rear, -hw], [front, -hw]]), BODY_BGR)
    wr, ww = u.wheel_radius, min(0.04, u.track_width * 0.2)
    for side in (1.0, -1.0):
        yc = side * u.track_width / 2.0
        add(np.array([[wr, yc + ww / 2], [-wr, yc + ww / 2], [-wr, yc - ww / 2], [wr, yc - ww / 2]]),
            WHEEL_BGR)
    a = np.linspace(0.0, 2 * math.pi, _CIRCLE_N, endpoint=False)
    rad = u.marker_diameter / 2.0
    disc = np.stack([rad * np.cos(a), rad * np.sin(a)], axis=1)
    add(disc, PAINT_RC_BGR)
    add(disc + np.array([u.marker_spacing, 0.0]), PAINT_RH_BGR)
    return np.concatenate(pts, axis=0), polys


# ----------------------------------------------------------------------------- renderer

class Renderer:
    """Renders the scenario's world as seen by the UAV camera and by the UGV camera.

    ``camera`` overrides the scenario's UAV camera (e.g. another resolution);
    ``seed`` seeds the noise (used when ``render`` gets no ``rng``).
    """

    def __init__(self, scenario: Scenario, camera: CameraModel | None = None, seed: int = 0,
                 noise: bool = True):
        self.scenario = scenario
        self.cam = camera if camera is not None else scenario.camera.model()
        self.fps = scenario.camera.fps
        w = scenario.world
        self.extent = tuple(float(v) for v in w.extent)
        self.ppm = float(w.texture_px_per_m)
        self.texture = ground_texture(int(w.texture_seed), self.extent, self.ppm, w.texture)
        x0, _, _, y1 = self.extent
        # texture pixel (col, row, 1) -> world (X, Y, 1); pixel centres at integers
        self._tex_to_world = np.array([[1.0 / self.ppm, 0.0, x0 + 0.5 / self.ppm],
                                       [0.0, -1.0 / self.ppm, y1 - 0.5 / self.ppm],
                                       [0.0, 0.0, 1.0]])
        self._off_map = tuple(float(c) for c in np.median(self.texture[::16, ::16].reshape(-1, 3), axis=0))
        self.solids = _obstacle_solids(scenario)
        self._solid_pts = (np.concatenate([o.pts for o in self.solids]) if self.solids
                           else np.zeros((0, 3)))
        bounds = np.cumsum([0] + [len(o.pts) for o in self.solids])
        self._solid_slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        self._ugv_pts, self._ugv_polys = _ugv_shapes(scenario)
        self._ugv_h = float(scenario.ugv.marker_height)
        self.ground_filter = scenario.camera.ground_filter
        self._rng = np.random.default_rng(seed)
        nz = scenario.noise
        self.sensor_sigma = float(nz.sensor_sigma) if noise else 0.0
        self.blur_sigma = float(nz.blur_sigma_px) if noise else 0.0
        self.jpeg_quality = int(nz.jpeg_quality) if noise else 0
        self._noise_pos = self._noise_neg = None
        if self.sensor_sigma > 0.0:
            self._make_noise(seed)
        self._distort_setup()
        self._k_ideal_inv = np.linalg.inv(self._k_ideal)
        # Largest angle between the optical axis and a corner ray: below a tilt of
        # 90 deg minus that, no pixel can see the sky.
        iw, ih = self._ideal_size
        corners = np.array([[0, 0, 1], [iw - 1, 0, 1], [0, ih - 1, 1], [iw - 1, ih - 1, 1]], float)
        rays = corners @ self._k_ideal_inv.T
        half_fov = float(np.max(np.arctan(np.hypot(rays[:, 0], rays[:, 1]))))
        self._safe_tilt = math.pi / 2 - half_fov - 0.01
        self._ugv_cam = self._ugv_camera()

    # ---- setup helpers
    def _make_noise(self, seed: int) -> None:
        h, w = self.cam.height, self.cam.width
        pad = 64
        g = np.random.default_rng(seed + 0x5EED).normal(0.0, self.sensor_sigma, (h + pad, w + pad, 3))
        g = np.clip(np.round(g), -255, 255)
        self._noise_pos = np.clip(g, 0, 255).astype(np.uint8)
        self._noise_neg = np.clip(-g, 0, 255).astype(np.uint8)
        self._noise_pad = pad

    def _distort_setup(self) -> None:
        cam = self.cam
        self._maps = None
        self._k_ideal = cam.K
        self._ideal_size = (cam.width, cam.height)
        if not cam.has_distortion():
            return
        # For each distorted output pixel, the ideal (undistorted) pixel it shows.
        uu, vv = np.meshgrid(np.arange(cam.width, dtype=np.float64),
                             np.arange(cam.height, dtype=np.float64))
        # CameraModel.undistort itself (it is elementwise, so it takes the whole grid):
        # the image then matches pixel_to_level's own undistortion exactly.
        x, y = cam.undistort(uu, vv)
        iu, iv = cam.fx * x + cam.cx, cam.fy * y + cam.cy
        pad_l = int(math.ceil(max(0.0, -iu.min()))) + 2
        pad_t = int(math.ceil(max(0.0, -iv.min()))) + 2
        pad_r = int(math.ceil(max(0.0, iu.max() - (cam.width - 1)))) + 2
        pad_b = int(math.ceil(max(0.0, iv.max() - (cam.height - 1)))) + 2
        k = cam.K.copy()
        k[0, 2] += pad_l
        k[1, 2] += pad_t
        self._k_ideal = k
        self._ideal_size = (cam.width + pad_l + pad_r, cam.height + pad_t + pad_b)
        self._maps = cv2.convertMaps((iu + pad_l).astype(np.float32), (iv + pad_t).astype(np.float32),
                                     cv2.CV_16SC2)

    def _ugv_camera(self) -> CameraModel:
        c = self.scenario.camera
        return CameraModel(c.ugv_fx, c.ugv_fx, (c.ugv_width - 1) / 2.0, (c.ugv_height - 1) / 2.0,
                           c.ugv_width, c.ugv_height)

    # ---- UAV camera
    def projection(self, uav_position, uav_attitude) -> np.ndarray:
        """3x4 matrix taking world points (m, ENU) to ideal UAV-camera pixels."""
        return uav_projection(self.cam, uav_position, uav_attitude)

    def render(self, uav_position, uav_attitude, ugv_pose, rng: np.random.Generator | None = None,
               noise: bool = True) -> np.ndarray:
        """The UAV camera's frame (BGR uint8, height x width x 3).

        ``uav_position`` (x, y, z) m ENU, ``uav_attitude`` (roll, pitch, yaw) rad
        (``ground.core.frames``), ``ugv_pose`` (x, y, yaw) of the axle centre, or None for
        a frame without the UGV.  ``rng`` draws the noise window (defaults to the
        renderer's own seeded generator); ``noise=False`` gives the clean frame.
        """
        p34 = uav_projection(self.cam, uav_position, uav_attitude, self._k_ideal)
        hom = p34[:, [0, 1, 3]] @ self._tex_to_world
        # Beyond the world's extent the ground is a plain "off the map" colour; a
        # constant border is also markedly cheaper than a reflected one.
        img = cv2.warpPerspective(self.texture, hom, self._ideal_size,
                                  flags=self._ground_flags(uav_position[2]),
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=self._off_map)
        self._sky_down(img, uav_attitude)
        self._draw_solids_down(img, p34)
        if ugv_pose is not None:
            self._draw_ugv(img, p34, ugv_pose)
        if self._maps is not None:
            img = cv2.remap(img, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        if noise:
            img = self._post(img, rng if rng is not None else self._rng)
        return img

    def _ground_flags(self, z: float) -> int:
        """Interpolation of the ground texture: see ``CameraConfig.ground_filter``."""
        f = self.ground_filter
        if f == "linear":
            return cv2.INTER_LINEAR
        if f == "nearest":
            return cv2.INTER_NEAREST
        # image pixels per texel at the image centre, for a level camera
        mag = max(self.cam.fx, self.cam.fy) / (max(float(z), MIN_CAMERA_HEIGHT) * self.ppm)
        return cv2.INTER_NEAREST if mag <= 1.5 else cv2.INTER_LINEAR

    def _sky_down(self, img: np.ndarray, uav_attitude) -> None:
        """Paint sky where pixel rays miss the ground (only at extreme tilts).

        A pixel's ray in the level frame has a vertical component linear in (u, v);
        where it is >= 0 the homography would show mirrored ground from behind."""
        roll, pitch = uav_attitude[0], uav_attitude[1]
        if math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))) < self._safe_tilt:
            return  # every corner ray still points below the horizon
        row = (body_to_level(roll, pitch) @ R_BODY_CAM)[2] @ self._k_ideal_inv  # (a, b, c)
        h, w = img.shape[:2]
        corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
        up = corners @ row[:2] + row[2]
        if np.all(up < -1e-6):
            return
        if np.all(up >= -1e-6):
            img[:] = SKY_HORIZON_BGR.astype(np.uint8)
            return
        # clip the image rectangle to the half-plane a u + b v + c >= 0
        poly = []
        for i in range(4):
            p0, p1, s0, s1 = corners[i], corners[(i + 1) % 4], up[i], up[(i + 1) % 4]
            if s0 >= 0:
                poly.append(p0)
            if (s0 >= 0) != (s1 >= 0):
                poly.append(p0 + (p1 - p0) * (s0 / (s0 - s1)))
        _fill(img, np.array(poly), tuple(int(c) for c in SKY_HORIZON_BGR), aa=False)

    def _draw_solids_down(self, img: np.ndarray, p34: np.ndarray) -> None:
        if not self.solids:
            return
        uv_all, depth_all = _project(p34, self._solid_pts)   # one product for all
        h, w = img.shape[:2]
        for s, sl in zip(self.solids, self._solid_slices):
            depth = depth_all[sl]
            if depth.min() <= 1e-3:
                continue  # at or above the camera: not drawable from here
            uv = uv_all[sl]
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            if hi[0] < -1.0 or hi[1] < -1.0 or lo[0] > w or lo[1] > h:
                continue  # entirely outside the frame
            if s.height > 0.0:
                hull = cv2.convexHull(np.round(uv * _SCALE).astype(np.int32))
                cv2.fillPoly(img, [hull], s.side_color, lineType=cv2.LINE_AA, shift=_SHIFT)
            _fill(img, uv[s.n:], s.color)

    def _draw_ugv(self, img: np.ndarray, p34: np.ndarray, ugv_pose) -> None:
        x, y, yaw = ugv_pose
        c, s = math.cos(yaw), math.sin(yaw)
        b = self._ugv_pts
        pts = np.empty((len(b), 3))
        pts[:, 0] = x + c * b[:, 0] - s * b[:, 1]
        pts[:, 1] = y + s * b[:, 0] + c * b[:, 1]
        pts[:, 2] = self._ugv_h
        uv, depth = _project(p34, pts)
        if np.any(depth <= 1e-3):
            return
        for sl, color in self._ugv_polys:
            _fill(img, uv[sl], color)

    def _post(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.blur_sigma > 0.0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma)
        if self._noise_pos is not None and self._noise_neg is not None:
            h, w = img.shape[:2]
            ox, oy = (int(v) for v in rng.integers(0, self._noise_pad, 2))
            cv2.add(img, self._noise_pos[oy:oy + h, ox:ox + w], dst=img)
            cv2.subtract(img, self._noise_neg[oy:oy + h, ox:ox + w], dst=img)
        if self.jpeg_quality > 0:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            dec = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
            if dec is not None:
                img = dec
        return img

    # ---- UGV camera
    def ugv_projection(self, ugv_pose) -> np.ndarray:
        """3x4 matrix taking world points to the UGV forward camera's pixels.

        Camera at ``camera_height`` above the axle centre, looking along the heading:
        x_c = right (-y_body), y_c = down (-z), z_c = forward (x_body).
        """
        x, y, yaw = ugv_pose
        h = self.scenario.ugv.camera_height
        r_cam_level = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
        return self._ugv_cam.K @ r_cam_level @ _world_to_level(x, y, h, yaw)

    def render_ugv_view(self, ugv_pose) -> np.ndarray:
        """The UGV's forward camera frame (BGR uint8, ``ugv_height`` x ``ugv_width``)."""
        cam = self._ugv_cam
        w, h = cam.width, cam.height
        p34 = self.ugv_projection(ugv_pose)
        hom = p34[:, [0, 1, 3]] @ self._tex_to_world
        img = cv2.warpPerspective(self.texture, hom, (w, h), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=self._off_map)
        # Above the horizon (and a row below it, where the ground is a smear of far
        # texture) draw sky: rows v <= cy see no ground for a level camera.
        hz = int(math.floor(cam.cy)) + 1
        if hz > 0:
            t = np.linspace(0.0, 1.0, hz, dtype=np.float32)[:, None]
            sky = (SKY_TOP_BGR * (1 - t) + SKY_HORIZON_BGR * t).astype(np.uint8)
            img[:hz] = sky[:, None, :]
        # Obstacles far to near (painter's algorithm), only those fully in front.
        cam_xy = np.array(ugv_pose[:2], dtype=float)
        order = sorted(self.solids, key=lambda s: -float(np.hypot(*(s.center - cam_xy))))
        for s in order:
            uv, depth = _project(p34, s.pts)
            if np.any(depth <= 0.05) or np.any(np.abs(uv) > 1e5):
                continue
            hull = cv2.convexHull(np.round(uv * _SCALE).astype(np.int32))
            cv2.fillPoly(img, [hull], _shade(s.color, 0.85), lineType=cv2.LINE_AA, shift=_SHIFT)
            if s.height < self.scenario.ugv.camera_height:
                _fill(img, uv[s.n:], s.color)
            cv2.polylines(img, [np.round(uv[s.n:] * _SCALE).astype(np.int32)], True,
                          _shade(s.color, 0.55), 1, cv2.LINE_AA, _SHIFT)
        return img
