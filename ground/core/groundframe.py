"""A visual ground frame: the UAV's pose over the ground, measured from its own video.

Waypoints belong on the ground, not in the image and not in a GPS frame that wanders
by metres.  This module keeps a 2-D frame fixed to the ground ("G": metres, x and y
horizontal, angles CCW-positive in (-pi, pi], as in ``ground.core.frames``) and
estimates, frame by frame, the UAV's pose in it: the nadir position (x, y) and the
yaw, so that a level-frame point p_l (``CameraModel.pixel_to_level``: x forward,
y left, origin at the nadir) is the ground point

    g = R(yaw) p_l + (x, y)            and back   p_l = R(-yaw) (g - (x, y)).

How a frame is measured (``register``; pure, images in, numbers out):

1. the frame, converted to grey and scaled to at most ``work_width`` pixels wide (the
   camera model scaled with it), gives ORB keypoints and descriptors (OpenCV), with the
   UGV and its shadow masked out: a disc of ``ugv_mask_spacings`` marker spacings
   around the middle of the two markers, whose pixels the tracker knows;
2. every keypoint is taken to the level frame with the attitude of the frame's capture
   time and the altitude (``CameraModel.pixels_to_level``).  That is the frame
   de-rotated to level and scaled by altitude, done on the keypoints instead of on
   every pixel (a warp of the whole image would cost more than the registration), so
   a tilted UAV sees the same metric ground as a level one;
3. descriptors are matched (Hamming, Lowe's ratio test) to a keyframe -- a stored
   frame whose keypoints were put in G when it was taken -- and a similarity
   (rotation, translation, scale) from the level points to their G points is fitted
   with RANSAC (``cv2.estimateAffinePartial2D``).  Its translation is the nadir in G,
   its angle the yaw in G; its scale is the ratio of the true altitude to the one used
   (p_l is linear in z), so a wrong altitude shows up instead of biasing the pose.

Quality (each check reported with the figures it used, ``Registration.reason``):
a Laplacian variance well below the keyframe's ("blur"), too little texture at a
quarter of the resolution, where sensor noise has averaged out, or too few keypoints
("featureless ground"), most candidate matches failing the ratio test ("repetitive
texture"), too few RANSAC inliers or too low an inlier ratio ("lost registration"),
an inlier reprojection error above ``max_rms_px``, a scale far from 1, and a pose
far from the prediction by the reported motion ("large motion").

``GroundFrame`` is the state machine around it (pure: the caller hands in frames,
attitudes and reports with their times and gets poses and events back; no clock, no
files): it initialises G on the first good frame (aligned with the UAV's reported
ENU position and yaw when it has them, else at the nadir with the reported yaw or 0),
keeps a bounded set of keyframes and registers to the nearest one (a new keyframe when
the UAV has travelled ``keyframe_travel`` of the footprint from it, or when the
inliers thin out, so the reference follows a UAV that travels; a drift of at most one
registration error per keyframe), and fuses the measurement with the UAV's reported
velocity and yaw in a small Kalman filter (prediction by the reported motion, update
by vision, per axis).  It also tracks the offset between G and the reported ENU frame
(a low-pass of their difference while vision is good).  When registration fails the
pose falls back to the reported position through that offset (``source="reported"``;
without any report, to the prediction, ``source="predicted"``), and an event says so;
when it succeeds again another event says that.  Clicked waypoints (``to_ground``)
and waypoint files live in G, so they stay on the ground point while the UAV drifts,
turns and follows the UGV.  A waypoint file's metres are east/north of the UGV's start
(``ground.mission.waypoints``); ``agc run`` places them at the start measured in the
reported ENU frame at pre-flight, ``agc sim`` at the scenario's ``ugv.start``, and the
session takes those ENU points as G points -- G is the reported ENU frame at its
initialisation, so a GPS error at that instant shifts the whole route with it, and
a GPS wander after it moves nothing.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Iterable

import cv2
import numpy as np

from ground.core.camera import CameraModel
from ground.core.frames import wrap_angle

Point = tuple[float, float]

VISION, PREDICTED, REPORTED = "vision", "predicted", "reported"


@dataclass(frozen=True)
class GroundFrameParams:
    """Tuning of the registration and of the filter (units in the names; px at the
    work resolution).

    ``min_texture``: the Laplacian variance (grey levels^2) of the frame at a quarter of
    the work resolution below which the ground is featureless (sensor noise alone
    gives a few units there, a field hundreds).
    ``work_width``: frames wider than this are scaled down before feature detection
    (registration cost grows with the pixels; 640 px keeps ~1 cm ground resolution at
    3 m with a 90 deg lens).  ``n_features``: ORB keypoints per frame.  ``ratio``: Lowe's
    ratio test.  ``min_features``, ``min_inliers``, ``min_inlier_ratio``,
    ``max_rms_px``, ``max_scale_error``: acceptance of a registration.
    ``blur_ratio``: a frame whose Laplacian variance is below this fraction of its
    keyframe's is blurred.  ``max_ambiguity``: fraction of candidate matches failing
    the ratio test above which the texture is called repetitive.  ``ransac_px``: the
    RANSAC inlier threshold.  ``ugv_mask_spacings``: radius of the UGV mask in marker
    spacings.  ``keyframe_travel``: new keyframe after this fraction of the smaller
    footprint side; ``keyframe_scale``: or once the footprint differs from the
    keyframe's by this fraction (a climb: features at another scale stop matching).
    ``max_keyframes``.  ``jump_m``: the largest disagreement (m,
    beyond 3 sigma of the prediction) with the predicted pose that is accepted.
    ``offset_tau_s``: time constant of the G <-> ENU offset estimate.
    ``sigma_v_reported`` / ``sigma_v_unknown`` (m/s) and ``sigma_yaw_rate_reported`` /
    ``sigma_yaw_rate_unknown`` (rad/s): process noise of the prediction with and
    without a reported velocity / yaw.
    ``register_hz``: how often a frame is registered (frames per second, at most the
    video's rate; 0 = every frame); the frames between are carried by the reported
    velocity and yaw (``GroundFrame.propagate``).  ``register_travel_m`` /
    ``register_turn_deg``: register sooner once the UAV has moved this far (m) or
    turned this much (deg) since the last registration, by the reported motion.
    Without a reported velocity every frame is registered (nothing would carry the
    pose between registrations).
    """

    work_width: int = 640
    n_features: int = 400
    ratio: float = 0.8
    min_features: int = 40
    min_texture: float = 40.0
    min_inliers: int = 20
    min_inlier_ratio: float = 0.25
    max_rms_px: float = 2.0
    max_scale_error: float = 0.15
    blur_ratio: float = 0.35
    max_ambiguity: float = 0.9
    ransac_px: float = 2.5
    ugv_mask_spacings: float = 2.0
    keyframe_travel: float = 0.25
    keyframe_inliers: int = 60
    keyframe_scale: float = 0.2
    max_keyframes: int = 32
    jump_m: float = 0.5
    offset_tau_s: float = 20.0
    sigma_v_reported: float = 0.3
    sigma_v_unknown: float = 1.5
    sigma_yaw_rate_reported: float = 0.02
    sigma_yaw_rate_unknown: float = 1.0
    register_hz: float = 3.0
    register_travel_m: float = 0.10
    register_turn_deg: float = 3.0


@dataclass(frozen=True)
class Features:
    """One frame's keypoints: ``level`` (N, 2) m in the frame's level frame, ``desc``
    (N, 32) ORB descriptors, ``sharpness`` (Laplacian variance, grey levels^2),
    ``texture`` (the same at a quarter of the resolution: texture, not noise), ``z`` (m, the altitude used), ``m_per_px`` (ground size of a work pixel at the
    image centre, m)."""

    level: np.ndarray
    desc: np.ndarray | None
    sharpness: float
    texture: float
    z: float
    m_per_px: float

    @property
    def count(self) -> int:
        return 0 if self.desc is None else len(self.desc)


@dataclass
class Keyframe:
    """A reference of the ground: keypoints ``ground`` (N, 2) m in G, their ``desc``,
    the nadir ``center`` (m, G) and ``yaw`` (rad, G) of the UAV when it was taken."""

    ident: int
    t: float
    ground: np.ndarray
    desc: np.ndarray
    center: Point
    yaw: float
    sharpness: float
    footprint_m: float


@dataclass(frozen=True)
class Registration:
    """The outcome of registering one frame to one keyframe.

    ``ok``; ``reason`` (why not, or ""); ``x``, ``y`` (m) and ``yaw`` (rad): the nadir
    and heading in G; ``scale``: true altitude / altitude used; ``n_features``,
    ``n_matches`` (after the ratio test), ``inliers``, ``inlier_ratio`` (inliers /
    matches), ``rms_px`` (inlier residual, work pixels), ``ambiguity`` (fraction of
    candidates failing the ratio test), ``sharpness`` and the keyframe's id."""

    ok: bool
    reason: str = ""
    x: float = math.nan
    y: float = math.nan
    yaw: float = math.nan
    scale: float = math.nan
    n_features: int = 0
    n_matches: int = 0
    inliers: int = 0
    inlier_ratio: float = 0.0
    rms_px: float = math.nan
    ambiguity: float = 0.0
    sharpness: float = 0.0
    keyframe: int = -1
    inlier_mask: np.ndarray | None = field(default=None, repr=False, compare=False)


class FeatureExtractor:
    """ORB keypoints of frames, taken to the level frame.  Holds the detector and one
    mask buffer per work size (allocated once, reused every frame)."""

    def __init__(self, camera: CameraModel, params: GroundFrameParams | None = None):
        self.camera = camera
        self.p = params or GroundFrameParams()
        # Two pyramid levels cover the altitude changes of a hovering UAV (+-20 %) at
        # 2/3 of the cost of four; FAST at a low threshold because a field's texture is
        # low in contrast.
        self.orb = cv2.ORB_create(nfeatures=self.p.n_features, scaleFactor=1.2, nlevels=2,
                                  edgeThreshold=19, patchSize=19, fastThreshold=8)
        self._mask: np.ndarray | None = None
        self._work_cam: dict[tuple[int, int], tuple[CameraModel, float]] = {}

    def _work(self, image: np.ndarray) -> tuple[np.ndarray, CameraModel, float]:
        """Grey work image, the camera model at its size, and its scale (work/full)."""
        h, w = image.shape[:2]
        key = (w, h)
        if key not in self._work_cam:
            cam = self.camera.for_frame(w, h)
            s = min(1.0, self.p.work_width / float(w))
            ww, wh = int(round(w * s)), int(round(h * s))
            self._work_cam[key] = (cam.scaled(ww, wh) if s < 1.0 else cam, s)
        cam, s = self._work_cam[key]
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if s < 1.0:
            gray = cv2.resize(gray, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        return gray, cam, s

    def extract(self, image: np.ndarray, z: float, roll: float = 0.0, pitch: float = 0.0,
                ugv_px: tuple[Point, Point] | None = None) -> Features:
        """Features of ``image`` (BGR or grey, full resolution) seen from ``z`` m with
        the attitude ``roll``, ``pitch`` (rad) of its capture time; ``ugv_px`` = the
        markers' pixels (R_c, R_h; full resolution) to mask out, or None."""
        gray, cam, s = self._work(image)
        lap = cv2.Laplacian(gray, cv2.CV_16S, ksize=1)
        sharp = float(cv2.meanStdDev(lap)[1][0, 0] ** 2)
        small = cv2.resize(gray, (max(1, gray.shape[1] // 4), max(1, gray.shape[0] // 4)),
                           interpolation=cv2.INTER_AREA)
        texture = float(cv2.meanStdDev(cv2.Laplacian(small, cv2.CV_16S, ksize=1))[1][0, 0] ** 2)
        m_per_px = z / cam.fx
        if texture < self.p.min_texture:
            # Featureless ground (``featureless`` says so first): no keypoint of it would
            # be used, so none is looked for -- ORB is most of a registration's cost.
            return Features(np.zeros((0, 2)), None, sharp, texture, z, m_per_px)
        mask = None
        if ugv_px is not None:
            if self._mask is None or self._mask.shape != gray.shape:
                self._mask = np.empty(gray.shape, np.uint8)
            mask = self._mask
            mask.fill(255)
            (u1, v1), (u2, v2) = ugv_px
            spacing = math.hypot(u2 - u1, v2 - v1) * s
            r = max(8.0, self.p.ugv_mask_spacings * spacing)
            cv2.circle(mask, (int(round((u1 + u2) * 0.5 * s)), int(round((v1 + v2) * 0.5 * s))),
                       int(math.ceil(r)), 0, -1)
        kps, desc = self.orb.detectAndCompute(gray, mask)
        if desc is None or not kps:
            return Features(np.zeros((0, 2)), None, sharp, texture, z, m_per_px)
        uv = np.array([k.pt for k in kps], np.float64)
        level = cam.pixels_to_level(uv, z, roll, pitch)
        keep = np.isfinite(level[:, 0])
        if not np.all(keep):
            level, desc = level[keep], desc[keep]
        return Features(level, desc, sharp, texture, z, m_per_px)


def featureless(feat: Features, params: GroundFrameParams) -> str:
    """Why the frame's ground cannot be registered at all ("" if it can)."""
    if feat.texture < params.min_texture:
        return (f"featureless ground (texture {feat.texture:.0f} < {params.min_texture:g} "
                "grey levels^2)")
    if feat.count < params.min_features:
        return f"featureless ground ({feat.count} keypoints < {params.min_features})"
    return ""


def make_keyframe(feat: Features, x: float, y: float, yaw: float, camera: CameraModel,
                  ident: int = 0, t: float = 0.0) -> Keyframe:
    """A keyframe of ``feat`` taken with the UAV's nadir at (x, y) m and yaw ``yaw``
    rad in G: each level point becomes its ground point, g = R(yaw) p_l + (x, y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    ground = feat.level @ np.array([[c, s], [-s, c]]) + np.array([x, y])
    fw, fh = camera.ground_footprint_m(feat.z)
    return Keyframe(ident, t, ground, feat.desc, (float(x), float(y)), float(yaw),
                    feat.sharpness, min(fw, fh))


_MATCHER = cv2.BFMatcher(cv2.NORM_HAMMING)


def register(feat: Features, kf: Keyframe, params: GroundFrameParams,
             predicted: tuple[float, float, float] | None = None,
             gate_m: float = math.inf) -> Registration:
    """Register a frame's features to a keyframe (see the module docstring).

    ``predicted``: (x, y, yaw) in G expected for this frame, with ``gate_m``: matches
    whose G points lie farther than that from where the prediction puts the keypoint
    are dropped before RANSAC (a repetitive texture's wrong twins).  Pure function.
    """
    p = params
    n = feat.count
    common = dict(n_features=n, sharpness=feat.sharpness, keyframe=kf.ident)
    if feat.sharpness < p.blur_ratio * kf.sharpness:
        return Registration(False, f"blur (Laplacian variance {feat.sharpness:.0f} < "
                            f"{p.blur_ratio:g} x the keyframe's {kf.sharpness:.0f})", **common)
    why = featureless(feat, p)
    if why:
        return Registration(False, why, **common)
    pairs = _MATCHER.knnMatch(feat.desc, kf.desc, k=2)
    src, dst = [], []
    candidates = 0
    for m in pairs:
        if len(m) < 2:
            continue
        candidates += 1
        a, b = m
        if a.distance < p.ratio * b.distance:
            src.append(a.queryIdx)
            dst.append(a.trainIdx)
    ambiguity = 1.0 - len(src) / candidates if candidates else 1.0
    common["ambiguity"] = ambiguity
    if not src:
        return Registration(False, "repetitive texture (no unambiguous match)"
                            if candidates else "lost registration (no match)", **common)
    ps = feat.level[src]
    pd = kf.ground[dst]
    if predicted is not None and math.isfinite(gate_m):
        c, s = math.cos(predicted[2]), math.sin(predicted[2])
        g = ps @ np.array([[c, s], [-s, c]]) + np.array(predicted[:2])
        near = np.hypot(*(g - pd).T) <= gate_m
        ps, pd = ps[near], pd[near]
    nm = len(ps)
    common["n_matches"] = nm
    if nm < p.min_inliers:
        reason = (f"repetitive texture ({ambiguity:.0%} of matches ambiguous)"
                  if ambiguity > p.max_ambiguity else
                  f"lost registration ({nm} matches < {p.min_inliers})")
        return Registration(False, reason, **common)
    thr = p.ransac_px * feat.m_per_px
    m, inl = cv2.estimateAffinePartial2D(ps, pd, method=cv2.RANSAC, ransacReprojThreshold=thr,
                                         maxIters=1000, confidence=0.995, refineIters=10)
    if m is None:
        return Registration(False, "lost registration (no consistent motion)", **common)
    inl = inl.ravel().astype(bool)
    k = int(inl.sum())
    scale = math.hypot(m[0, 0], m[1, 0])
    yaw = math.atan2(m[1, 0], m[0, 0])
    res = ps[inl] @ m[:, :2].T + m[:, 2] - pd[inl]
    rms_px = math.sqrt(float(np.mean(np.sum(res * res, axis=1)))) / feat.m_per_px if k else math.inf
    out = Registration(True, "", float(m[0, 2]), float(m[1, 2]), wrap_angle(yaw), scale,
                       inliers=k, inlier_ratio=k / nm, rms_px=rms_px, inlier_mask=inl, **common)
    if k < p.min_inliers or k / nm < p.min_inlier_ratio:
        why = (f"repetitive texture ({ambiguity:.0%} of matches ambiguous, {k} inliers)"
               if ambiguity > p.max_ambiguity else
               f"lost registration ({k} inliers of {nm} matches)")
        return replace(out, ok=False, reason=why)
    if rms_px > p.max_rms_px:
        return replace(out, ok=False, reason=f"poor registration (residual {rms_px:.2f} px "
                       f"> {p.max_rms_px:g} px)")
    if abs(scale - 1.0) > p.max_scale_error:
        return replace(out, ok=False, reason=f"inconsistent scale {scale:.2f} (altitude wrong "
                       "or a false registration)")
    return out


@dataclass(frozen=True)
class GroundPose:
    """The UAV's pose in G at time ``t`` (s): nadir ``x``, ``y`` (m), ``yaw`` (rad),
    altitude ``z`` (m); ``source``: "vision" (this frame registered, or carried from
    the last frame that registered by the reported motion), "reported" (the UAV's
    reported position through the G <-> ENU offset), "predicted" (dead reckoning);
    ``reason``: why not vision; ``sigma_m``: 1-sigma position uncertainty;
    ``registration``: the frame's own registration, None for a frame that was not
    registered (``GroundFrame.propagate``; see ``registered``)."""

    t: float
    x: float
    y: float
    yaw: float
    z: float
    source: str
    reason: str = ""
    sigma_m: float = 0.0
    registration: Registration | None = field(default=None, repr=False, compare=False)

    @property
    def registered(self) -> bool:
        """True if this frame itself was registered (successfully or not)."""
        return self.registration is not None

    def to_ground(self, p_level: Point) -> Point:
        """Ground point (m, G) of a level-frame point (m) of this pose's frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * p_level[0] - s * p_level[1] + self.x, s * p_level[0] + c * p_level[1] + self.y)

    def to_level(self, g: Point) -> Point:
        """Level-frame point (m) of this pose's frame at which ground point ``g`` lies."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = g[0] - self.x, g[1] - self.y
        return (c * dx + s * dy, -s * dx + c * dy)


def visual_velocity(poses: "Iterable[GroundPose]", t_end: float, window_s: float = 0.4,
                    min_frames: int = 4) -> tuple[float, float, float, float, float] | None:
    """(t_mid, x, y, vx, vy): the least-squares line through the nadir positions of
    the frames *registered* (``source`` vision, their own registration good) captured in
    [``t_end`` - ``window_s``, ``t_end``] at their mean time t_mid (s): its position
    (m) and slope (m/s, G axes) -- where a UAV that reports none (no GPS) was and how
    fast it moved.  None with fewer than ``min_frames`` such frames or a span under
    0.1 s.  A line over N frames spread over the window averages their registration
    noise (mm) down to cm/s; it describes t_mid, half a window older than the newest
    frame."""
    ts, xs, ys = [], [], []
    for p in poses:
        reg = p.registration
        if p.source == VISION and reg is not None and reg.ok and t_end - window_s <= p.t <= t_end:
            ts.append(p.t)
            xs.append(p.x)
            ys.append(p.y)
    if len(ts) < min_frames or ts[-1] - ts[0] < 0.1:
        return None
    n = len(ts)
    tm = sum(ts) / n
    xm, ym = sum(xs) / n, sum(ys) / n
    stt = sum((t - tm) ** 2 for t in ts)
    vx = sum((t - tm) * (x - xm) for t, x in zip(ts, xs)) / stt
    vy = sum((t - tm) * (y - ym) for t, y in zip(ts, ys)) / stt
    return tm, xm, ym, vx, vy


@dataclass(frozen=True)
class Report:
    """What the UAV reported for a frame's time (any part may be None): position
    ``x``, ``y`` (m, ENU), velocity ``vx``, ``vy`` (m/s, ENU), ``yaw`` (rad, ENU)."""

    x: float | None = None
    y: float | None = None
    vx: float | None = None
    vy: float | None = None
    yaw: float | None = None

    @property
    def has_position(self) -> bool:
        return self.x is not None and self.y is not None

    @property
    def has_velocity(self) -> bool:
        return self.vx is not None and self.vy is not None


@dataclass(frozen=True)
class RegistrationJob:
    """One frame's registration, opened by ``GroundFrame.begin``: its capture time ``t``
    (s) and ``report``, the pose ``predicted`` for it (x, y, yaw in G; None before G
    is set up) with the match ``gate`` (m), and the ``keyframes`` to try, nearest first.
    Immutable: ``GroundFrame.measure`` may run it on another thread."""

    t: float
    report: Report
    predicted: tuple[float, float, float] | None
    gate: float
    keyframes: tuple[Keyframe, ...]


class GroundFrame:
    """The ground frame's state across frames (see the module docstring).

    ``update(t, image, z, roll, pitch, report, ugv_px)`` once per frame, in time order,
    returns the ``GroundPose`` of that frame; ``events`` collects (t, level, message)
    for the caller to log (drain it); ``counts`` tallies the poses by source and
    ``registered`` the frames registered.

    A caller with a frame budget registers only the frames ``due`` says (at
    ``register_hz``, sooner when the UAV moves or turns) and carries the pose through
    the others with ``propagate`` (the reported velocity and yaw, no pixels).  The
    registration itself splits in three for a caller that runs it off its own
    thread: ``begin`` (state in, an immutable ``RegistrationJob`` out), ``measure``
    (the pixels: features, matching, RANSAC; pure, any thread, one at a time) and
    ``finish`` (the result applied to the frame it was computed for).  Nothing else
    may touch the state between ``begin`` and ``finish`` (``update``, ``propagate``
    and another ``begin`` refuse); ``update`` is the three in a row.
    """

    def __init__(self, camera: CameraModel, params: GroundFrameParams | None = None):
        self.p = params or GroundFrameParams()
        self.extractor = FeatureExtractor(camera, self.p)
        self.keyframes: list[Keyframe] = []
        self._next_id = 0
        self.x = np.zeros(3)               # x, y (m), yaw (rad) in G
        self.P = np.zeros(3)               # per-axis variances (m^2, m^2, rad^2)
        self.t: float | None = None
        self._last_report: Report | None = None
        self.offset_yaw = 0.0              # G = R(offset_yaw) ENU + offset_xy
        self.offset_xy = np.zeros(2)
        self.initialised = False
        self._candidate: tuple[float, float, float, Report] | None = None
        self.source = ""
        self.events: list[tuple[float, str, str]] = []
        self.counts = {VISION: 0, PREDICTED: 0, REPORTED: 0}
        self.history: deque[GroundPose] = deque(maxlen=128)
        self.last: GroundPose | None = None
        self.registered = 0
        self._job: RegistrationJob | None = None
        self._t_reg: float | None = None     # capture time of the last registered frame
        self.t_good: float | None = None     # ... and of the last one registered well
        self._x_reg = np.zeros(3)            # the pose after it

    def translate(self, dx: float, dy: float) -> None:
        """Move G's origin so every point of it moves by (``dx``, ``dy``) m: the pose,
        the keyframes, the history, the G <-> ENU offset.  For a G set up before the
        point it should be anchored on was seen (no GPS: the UGV's start, seen after
        the take-off).  Not while a registration is open."""
        self._check_no_job()
        d = np.array([float(dx), float(dy)])
        self.x[:2] += d
        self._x_reg[:2] += d
        self.offset_xy += d
        for kf in self.keyframes:
            kf.ground = kf.ground + d
            kf.center = (kf.center[0] + d[0], kf.center[1] + d[1])
        if self._candidate is not None:
            x0, y0, yaw0, r0 = self._candidate
            self._candidate = (x0 + d[0], y0 + d[1], yaw0, r0)
        self.history = deque((replace(p, x=p.x + d[0], y=p.y + d[1]) for p in self.history),
                             maxlen=self.history.maxlen)
        if self.last is not None:
            self.last = replace(self.last, x=self.last.x + d[0], y=self.last.y + d[1])

    @property
    def open_job(self) -> bool:
        """A registration is open (``begin`` without its ``finish``)."""
        return self._job is not None

    # ---- reported frame <-> G
    def enu_to_ground(self, x: float, y: float) -> Point:
        """A reported ENU point (m) in G, through the current offset estimate."""
        c, s = math.cos(self.offset_yaw), math.sin(self.offset_yaw)
        return (c * x - s * y + self.offset_xy[0], s * x + c * y + self.offset_xy[1])

    def _reported_pose(self, r: Report) -> tuple[float, float, float] | None:
        if not r.has_position:
            return None
        gx, gy = self.enu_to_ground(r.x, r.y)
        yaw = wrap_angle(r.yaw + self.offset_yaw) if r.yaw is not None else float(self.x[2])
        return gx, gy, yaw

    # ---- the filter
    def _predict(self, t: float, r: Report) -> None:
        p = self.p
        dt = max(0.0, t - self.t) if self.t is not None else 0.0
        last = self._last_report
        if r.has_velocity and last is not None and last.has_velocity:
            c, s = math.cos(self.offset_yaw), math.sin(self.offset_yaw)
            vx, vy = 0.5 * (r.vx + last.vx), 0.5 * (r.vy + last.vy)
            self.x[0] += (c * vx - s * vy) * dt
            self.x[1] += (s * vx + c * vy) * dt
            qv = p.sigma_v_reported
        else:
            qv = p.sigma_v_unknown
        if r.yaw is not None and last is not None and last.yaw is not None:
            self.x[2] = wrap_angle(self.x[2] + wrap_angle(r.yaw - last.yaw))
            qw = p.sigma_yaw_rate_reported
        else:
            qw = p.sigma_yaw_rate_unknown
        self.P[:2] += (qv * dt) ** 2
        self.P[2] += (qw * dt) ** 2

    def _correct(self, reg: Registration, feat: Features) -> None:
        # Measurement noise from the fit: residual per point over sqrt(inliers), floored
        # (texture and interpolation limit any registration to a fraction of a pixel).
        sig = max(0.3, reg.rms_px) * feat.m_per_px / math.sqrt(max(1, reg.inliers)) * 3.0
        sig = max(sig, 0.002)
        spread = max(0.5, 0.25 * self.extractor.camera.ground_footprint_m(feat.z)[0])
        meas = np.array([reg.x, reg.y, reg.yaw])
        rv = np.array([sig * sig, sig * sig, (sig / spread) ** 2])
        k = self.P / (self.P + rv)
        innov = meas - self.x
        innov[2] = wrap_angle(innov[2])
        self.x += k * innov
        self.x[2] = wrap_angle(self.x[2])
        self.P = (1.0 - k) * self.P

    def _update_offset(self, t: float, r: Report, dt: float) -> None:
        """Low-pass of the offset that maps the reported ENU pose onto the visual one."""
        if not r.has_position:
            return
        a = min(1.0, dt / self.p.offset_tau_s) if dt > 0 else 0.0
        if r.yaw is not None:
            self.offset_yaw = wrap_angle(self.offset_yaw + a * wrap_angle(
                self.x[2] - r.yaw - self.offset_yaw))
        c, s = math.cos(self.offset_yaw), math.sin(self.offset_yaw)
        meas = self.x[:2] - np.array([c * r.x - s * r.y, s * r.x + c * r.y])
        self.offset_xy += a * (meas - self.offset_xy)

    # ---- keyframes
    def _add_keyframe(self, t: float, feat: Features) -> None:
        kf = make_keyframe(feat, float(self.x[0]), float(self.x[1]), float(self.x[2]),
                           self.extractor.camera, self._next_id, t)
        self._next_id += 1
        self.keyframes.append(kf)
        if len(self.keyframes) > self.p.max_keyframes:
            # Forget the keyframe farthest from here (the UAV is least likely to return).
            far = max(self.keyframes, key=lambda k: math.hypot(k.center[0] - self.x[0],
                                                               k.center[1] - self.x[1]))
            self.keyframes.remove(far)

    def _nearest(self, n: int = 2) -> list[Keyframe]:
        """The ``n`` keyframes nearest the pose -- of those taken at about the current
        height when there are any (``keyframe_scale``): after a climb, the keyframes of
        lower heights see the same spot at another scale and hardly match."""
        kfs = self.keyframes
        if self.last is not None and self.last.z > 0:
            fw, fh = self.extractor.camera.ground_footprint_m(self.last.z)
            near_z = [k for k in kfs
                      if abs(min(fw, fh) / k.footprint_m - 1.0) <= self.p.keyframe_scale]
            kfs = near_z or kfs
        return sorted(kfs, key=lambda k: math.hypot(k.center[0] - self.x[0],
                                                    k.center[1] - self.x[1]))[:n]

    # ---- one frame
    def update(self, t: float, image: np.ndarray, z: float, roll: float = 0.0,
               pitch: float = 0.0, report: Report | None = None,
               ugv_px: tuple[Point, Point] | None = None) -> GroundPose:
        """The pose in G of the frame captured at ``t`` (s), registered: ``image``
        (BGR), altitude ``z`` (m) and attitude ``roll``, ``pitch`` (rad) of that instant,
        what the UAV reported for it (``Report``; None: nothing), the UGV's marker
        pixels to mask.  ``begin``, ``measure`` and ``finish`` in a row."""
        job = self.begin(t, report)
        return self.finish(job, *self.measure(job, image, z, roll, pitch, ugv_px))

    def due(self, t: float, report: Report | None = None) -> bool:
        """Whether the frame captured at ``t`` (s) should be registered: always while G
        is not set up (its candidate reference waits for the next frame), when nothing
        carries the pose between frames (no reported velocity) or ``register_hz`` is
        0; else once ``1 / register_hz`` s have passed since the last registered frame,
        or sooner when the reported motion has taken the pose ``register_travel_m``
        or ``register_turn_deg`` from where that frame put it."""
        p = self.p
        r = report or Report()
        if p.register_hz <= 0 or not self.initialised or self._t_reg is None \
                or not r.has_velocity:
            return True
        # (a millisecond's slack: frame times on a 30 fps grid do not add up exactly)
        if t - self._t_reg >= 1.0 / p.register_hz - 1e-3:
            return True
        travel = math.hypot(self.x[0] - self._x_reg[0], self.x[1] - self._x_reg[1])
        turned = abs(wrap_angle(self.x[2] - self._x_reg[2]))
        return travel >= p.register_travel_m or turned >= math.radians(p.register_turn_deg)

    def propagate(self, t: float, z: float, report: Report | None = None) -> GroundPose:
        """The pose of a frame captured at ``t`` (s) at altitude ``z`` (m) that is not
        registered: the state carried to ``t`` by the reported velocity and yaw (the
        filter's prediction, its uncertainty growing), or, while registration is lost,
        the reported position through the offset.  The source is the last
        registration's ("vision" stays vision until a registration fails)."""
        self._check_no_job()
        r = report or Report()
        if self.initialised:
            self._predict(t, r)
        self.t, self._last_report = t, r
        source = self.source if self.source == VISION else PREDICTED
        if source != VISION:
            rep = self._reported_pose(r)
            if rep is not None:
                self.x[:] = rep
                source = REPORTED
        reason = self.last.reason if self.last is not None else ""
        return self._emit(t, z, source, reason, None)

    def begin(self, t: float, report: Report | None = None) -> RegistrationJob:
        """Open the registration of the frame captured at ``t`` (s): the pose predicted
        for it, the gate and the keyframes to try (the state is left as it was)."""
        self._check_no_job()
        r = report or Report()
        if self.initialised:
            saved = (self.x.copy(), self.P.copy(), self.t, self._last_report)
            try:
                self._predict(t, r)
                pred = (float(self.x[0]), float(self.x[1]), float(self.x[2]))
                gate = 3.0 * math.sqrt(max(self.P[0], self.P[1])) + self.p.jump_m
                kfs = tuple(self._nearest())
            finally:
                self.x, self.P, self.t, self._last_report = saved
            job = RegistrationJob(t, r, pred, gate, kfs)
        else:
            # Setting up: the candidate reference (if any) is the one to confirm.
            kfs = (self.keyframes[0],) if self._candidate is not None else ()
            job = RegistrationJob(t, r, None, math.inf, kfs)
        self._job = job
        return job

    def measure(self, job: RegistrationJob, image: np.ndarray, z: float, roll: float = 0.0,
                pitch: float = 0.0, ugv_px: tuple[Point, Point] | None = None
                ) -> tuple[Features, Registration | None]:
        """The pixels' part of ``job``: the frame's features (``image`` BGR, ``z`` m,
        ``roll``, ``pitch`` rad of its capture, the markers to mask) registered to its
        keyframes, nearest first, until one fits or the frame itself is unusable.
        Reads only ``job`` and the frame (the feature extractor's buffers: one
        measurement at a time), so it may run on a worker thread."""
        feat = self.extractor.extract(image, z, roll, pitch, ugv_px)
        reg = None
        for kf in job.keyframes:
            reg = register(feat, kf, self.p, job.predicted, job.gate)
            if reg.ok or reg.reason.startswith(("featureless", "blur")):
                break
        return feat, reg

    def finish(self, job: RegistrationJob, feat: Features,
               reg: Registration | None) -> GroundPose:
        """Apply ``measure``'s result to the frame of ``job``: the pose of that frame."""
        if job is not self._job:
            raise RuntimeError("finish() takes the job of the last begin()")
        self._job = None
        t_prev = self._t_reg
        pose = self._apply(job, feat, reg, t_prev)
        self.registered += 1
        self._t_reg = job.t
        self._x_reg[:] = self.x
        return pose

    def _check_no_job(self) -> None:
        if self._job is not None:
            raise RuntimeError(f"the registration of the frame at t = {self._job.t:.3f} s is "
                               "open: finish() it first")

    def _apply(self, job: RegistrationJob, feat: Features, reg: Registration | None,
               t_prev: float | None) -> GroundPose:
        t, r, z = job.t, job.report, feat.z
        if not self.initialised:
            return self._initialise(t, feat, r, reg)
        # The offset's low-pass runs on the time between registrations (not frames).
        dt = max(0.0, t - t_prev) if t_prev is not None else 0.0
        self._predict(t, r)
        pred = (float(self.x[0]), float(self.x[1]), float(self.x[2]))
        gate = job.gate
        assert reg is not None
        if reg.ok:
            # The gate already dropped matches far from the prediction; a fit that still
            # lands far from it means the frame moved more than the report allows.
            jump = math.hypot(reg.x - pred[0], reg.y - pred[1])
            if jump > gate:
                reg = replace(reg, ok=False, reason=f"large motion ({jump:.2f} m from the "
                              f"prediction, gate {gate:.2f} m)")
        self._last_report = r
        self.t = t
        if reg.ok:
            self._correct(reg, feat)
            self._update_offset(t, r, dt)
            self.t_good = t
            kf = next(k for k in self.keyframes if k.ident == reg.keyframe)
            travel = math.hypot(self.x[0] - kf.center[0], self.x[1] - kf.center[1])
            turned = abs(wrap_angle(self.x[2] - kf.yaw))
            # Re-reference when the UAV has travelled (or turned) far from the keyframe,
            # or when the overlap thins out -- but not on every frame of a poor texture.
            fw, fh = self.extractor.camera.ground_footprint_m(z)
            rescaled = abs(min(fw, fh) / kf.footprint_m - 1.0) > self.p.keyframe_scale
            if travel > self.p.keyframe_travel * kf.footprint_m or turned > math.radians(60) \
                    or rescaled or (reg.inliers < self.p.keyframe_inliers
                        and travel > 0.1 * kf.footprint_m):
                if self._nearest(1)[0].ident == kf.ident:
                    self._add_keyframe(t, feat)
            return self._emit(t, z, VISION, "", reg)
        # Not registered: the reported position through the offset, else dead reckoning.
        rep = self._reported_pose(r)
        if rep is not None:
            self.x[:] = rep
            self.P[:2] = max(self.P[0], 1.0)
            source = REPORTED
        else:
            source = PREDICTED
        # Far from every keyframe (the UAV travelled while lost) and the frame itself is
        # good: start a new reference here so registration can resume.
        if feat.count >= self.p.min_features and not reg.reason.startswith("blur"):
            near = self._nearest(1)[0]
            if math.hypot(self.x[0] - near.center[0], self.x[1] - near.center[1]) > \
                    0.5 * near.footprint_m:
                self._add_keyframe(t, feat)
        return self._emit(t, z, source, reg.reason, reg)

    def _initialise(self, t: float, feat: Features, r: Report,
                    reg: Registration | None) -> GroundPose:
        """Set G up: a candidate keyframe from one frame, confirmed by the next one
        registering to it (``reg``: the frame registered to the candidate, None if there
        was none; a ground whose features do not repeat -- noise on a featureless
        field -- never confirms), the pose meanwhile from the report."""
        cand = self._candidate
        self._candidate = None
        if cand is not None:
            x0, y0, yaw0, r0 = cand
            self.x[:] = (x0, y0, yaw0)
            self.P[:] = 0.0
            self._last_report, self.t = r0, self.keyframes[0].t
            self._predict(t, r)
            assert reg is not None
            if reg.ok:
                self.t, self._last_report = t, r
                self._correct(reg, feat)
                self.initialised = True
                self.t_good = t
                origin = "the reported ENU frame" if r0.has_position else "the first nadir"
                self.events.append((t, "info", f"ground frame set up: {reg.inliers} ground "
                                    f"features registered, origin and axes those of {origin}"))
                return self._emit(t, feat.z, VISION, "", reg)
            self.keyframes.clear()
        self.t = t
        self._last_report = r
        why = featureless(feat, self.p) or (reg.reason if reg is not None else "")
        if not featureless(feat, self.p):
            # A candidate reference: this frame, at the reported pose (else the origin).
            x, y = (r.x, r.y) if r.has_position else (0.0, 0.0)
            self.x[:] = (x, y, r.yaw if r.yaw is not None else 0.0)
            self.offset_yaw, self.offset_xy[:] = 0.0, 0.0
            self._add_keyframe(t, feat)
            self._candidate = (float(self.x[0]), float(self.x[1]), float(self.x[2]), r)
        why = why or "setting up the ground frame (waiting for a second frame)"
        rep = self._reported_pose(r)
        if rep is not None:
            self.x[:] = rep
        return self._emit(t, feat.z, REPORTED if rep is not None else PREDICTED, why, None)

    def _emit(self, t: float, z: float, source: str, reason: str,
              reg: Registration | None) -> GroundPose:
        if source != self.source:
            if source == VISION and self.source:
                self.events.append((t, "info", "ground frame registration regained: waypoints "
                                    "anchored on the ground again"))
            elif source != VISION:
                fallback = ("the UAV's reported position" if source == REPORTED else
                            "dead reckoning (no position reported)")
                self.events.append((t, "warning", f"ground frame registration lost ({reason}): "
                                    f"waypoints placed from {fallback}"))
            self.source = source
        self.counts[source] += 1
        pose = GroundPose(t, float(self.x[0]), float(self.x[1]), float(self.x[2]), float(z),
                          source, reason, math.sqrt(max(self.P[0], self.P[1])), reg)
        self.history.append(pose)
        self.last = pose
        return pose

    def predicted(self, t: float, report: Report | None = None) -> GroundPose | None:
        """The pose expected at ``t`` (s) from the last ``update`` and the motion reported
        since, without changing the state (None before the first frame).  A session
        places this frame's waypoint with it and registers the frame after sending its
        SETPOINT: over one frame period the prediction is good to millimetres, and the
        registration's milliseconds then never delay the command."""
        if self.t is None or self.last is None:
            return None
        r = report or Report()
        if self.source == REPORTED:
            rep = self._reported_pose(r)
            if rep is not None:
                return replace(self.last, t=t, x=rep[0], y=rep[1], yaw=rep[2],
                               registration=None)
        saved = (self.x.copy(), self.P.copy(), self.t, self._last_report)
        try:
            self._predict(t, r)
            return replace(self.last, t=t, x=float(self.x[0]), y=float(self.x[1]),
                           yaw=float(self.x[2]), sigma_m=math.sqrt(max(self.P[0], self.P[1])),
                           registration=None)
        finally:
            self.x, self.P, self.t, self._last_report = saved

    def velocity(self, window_s: float = 0.4
                 ) -> tuple[float, float, float, float, float] | None:
        """The UAV's ground velocity measured by vision alone: ``visual_velocity`` of
        the frames registered in the ``window_s`` (s) up to the last good one."""
        t_end = next((p.t for p in reversed(self.history) if p.source == VISION
                      and p.registration is not None and p.registration.ok), None)
        if t_end is None:
            return None
        return visual_velocity(self.history, t_end, window_s)

    def pose_at(self, t: float) -> GroundPose | None:
        """The pose of the frame captured closest to ``t`` (s), from the recent history."""
        if not self.history:
            return None
        return min(self.history, key=lambda p: abs(p.t - t))

    def to_ground(self, p_level: Point, t: float) -> Point | None:
        """The ground point (m, G) of a level-frame point of the frame captured at ``t``
        (a click, taken to the level frame with that frame's attitude and altitude)."""
        pose = self.pose_at(t)
        return pose.to_ground(p_level) if pose is not None else None
