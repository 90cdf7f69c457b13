"""Video-to-attitude time alignment: the delay of a video stream, estimated in flight.

Why it can be measured.  A camera fixed under the UAV sees a ground point move in the
image whenever the UAV tilts: z * tan(tilt) on the ground, 5 cm per degree at 3 m,
against a marker's pixel noise of a few millimetres.  De-rotating each frame's pixel
rays by the attitude of the instant the frame was exposed leaves the point's level-frame
track (``ground.core.frames``) as smooth as the UAV and the UGV translate, accelerations
of a few m/s^2.  De-rotating by the attitude of an instant dtau off adds about
z * omega * dtau, which follows the attitude rates omega: the track jitters with every
tilt change.  So the delay is the one that makes the de-rotated track smoothest.

Method.  For each candidate delay tau on a grid (``taus``), every frame stamped t_k
(its arrival on the session clock, less whatever the video source already took off) is
de-rotated by the attitude at t_k - tau; the track's high-frequency part is its
second difference at a lag of ``lag_frames`` frames (the value at frame k less the
straight line through frames k - lag and k + lag, so uneven frame spacing and any
constant velocity cancel exactly); its energy, summed over frames, markers and axes,
is the cost of tau.  Costs add up block after block (older blocks fade with a
half-life), the minimum of the grid is refined by a least-squares parabola through its
neighbourhood, and the curvature of that parabola against the residual energy gives a
standard error (Gauss-Newton), which decides when the estimate is trusted.

The attitude is smoothed with a Gaussian kernel of one sample interval before it is
interpolated: linear interpolation of a noisy series has less noise between samples
than on them (half the variance midway), which would pull the minimum to a multiple of
the sample interval; the smoothed series has the same noise at every phase.

Pure math: numpy arrays in, numbers out; no clock, no I/O.  Units: s, rad, m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ground.core.camera import CameraModel
from ground.core.frames import R_BODY_CAM, rotate_body_to_level


def gaussian_smooth(t: np.ndarray, x: np.ndarray, sigma: float) -> np.ndarray:
    """``x`` (shape (M,) or (M, C), sampled at increasing times ``t``) smoothed by a
    normalised Gaussian kernel of ``sigma`` seconds, evaluated at the same times.

    Symmetric, so it adds no delay; ``sigma`` <= 0 returns ``x`` unchanged.
    """
    x = np.asarray(x, dtype=float)
    if sigma <= 0 or len(t) < 2:
        return x
    t = np.asarray(t, dtype=float)
    d = (t[:, None] - t[None, :]) / sigma
    w = np.exp(-0.5 * d * d)
    w[np.abs(d) > 4.0] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    return w @ x


def second_difference(t: np.ndarray, y: np.ndarray, lag: int) -> np.ndarray:
    """High-pass of a track: y_k less the straight line through y_{k-lag} and y_{k+lag}.

    ``t`` (N,) increasing times; ``y`` of shape (..., N, C).  Returns (..., N - 2 lag, C)
    for k = lag .. N - lag - 1.  A track moving at constant velocity gives zeros, whatever
    the spacing of the times.
    """
    n = len(t)
    if n < 2 * lag + 1:
        return np.zeros(y.shape[:-2] + (0, y.shape[-1]))
    t0, t1, t2 = t[: n - 2 * lag], t[lag: n - lag], t[2 * lag:]
    w_after = ((t1 - t0) / (t2 - t0))[:, None]
    return (y[..., lag: n - lag, :]
            - (1.0 - w_after) * y[..., : n - 2 * lag, :] - w_after * y[..., 2 * lag:, :])


def pixel_rays(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Each pixel's ray (undistorted) in the UAV body frame: (..., 2) pixels -> (..., 3)."""
    px = np.asarray(pixels, dtype=float)
    flat = px.reshape(-1, 2)
    norm = np.array([camera.undistort(float(u), float(v)) for u, v in flat])
    cam = np.concatenate([norm, np.ones((len(flat), 1))], axis=1)
    return (cam @ R_BODY_CAM.T).reshape(px.shape[:-1] + (3,))


def derotate(rays: np.ndarray, z: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Ground points (level frame, m) of body-frame ``rays`` (..., 3) seen from height
    ``z`` at ``roll``, ``pitch`` (all broadcast): (..., 2).  Rays that miss the ground
    give NaN."""
    lv = rotate_body_to_level(roll, pitch, rays)
    down = -lv[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(down > 1e-9, z / down, np.nan)
    return lv[..., :2] * s[..., None]


def track_cost(t: np.ndarray, rays: np.ndarray, z: np.ndarray, att_t: np.ndarray,
               att_roll: np.ndarray, att_pitch: np.ndarray, taus: np.ndarray,
               lag: int = 3) -> tuple[np.ndarray, int]:
    """Cost of each candidate delay for one contiguous run of frames.

    ``t`` (N,): the frames' stamps; ``rays`` (N, P, 3): body-frame rays of P ground
    points (markers) per frame (``pixel_rays``); ``z`` (N,): height (m);
    ``att_t``, ``att_roll``, ``att_pitch`` (M,): the attitude history, already
    smoothed, covering every t - tau; ``taus`` (T,) candidate delays (s).
    Returns (cost (T,), number of residual scalars that went into each cost).
    """
    tq = t[None, :] - taus[:, None]                                  # (T, N)
    roll = np.interp(tq, att_t, att_roll)[:, :, None]                # (T, N, 1)
    pitch = np.interp(tq, att_t, att_pitch)[:, :, None]
    pts = derotate(rays[None, :, :, :], z[None, :, None], roll, pitch)  # (T, N, P, 2)
    T, N, P, _ = pts.shape
    track = pts.transpose(0, 2, 1, 3)                                # (T, P, N, 2)
    hp = second_difference(t, track, lag)                            # (T, P, N - 2 lag, 2)
    ok = np.isfinite(hp).all(axis=(0, 3))                            # (P, n)
    hp = np.where(ok[None, :, :, None], hp, 0.0)
    return (hp * hp).sum(axis=(1, 2, 3)), int(ok.sum()) * 2


def refine_minimum(taus: np.ndarray, cost: np.ndarray, half_width: int = 8
                   ) -> tuple[float, float, bool]:
    """(tau at the minimum, curvature a of cost ~ c0 + a (tau - tau_min)^2, interior).

    A least-squares parabola through the ``half_width`` grid points either side of the
    grid minimum; ``interior`` is False when the minimum sits at the grid's edge (the
    true delay may lie outside it) or the parabola does not open upwards.
    """
    i = int(np.argmin(cost))
    lo, hi = max(0, i - half_width), min(len(taus), i + half_width + 1)
    interior = half_width <= i < len(taus) - half_width
    x = taus[lo:hi] - taus[i]
    a, b, _ = np.polyfit(x, cost[lo:hi], 2)
    if a <= 0:
        return float(taus[i]), 0.0, False
    tau = float(taus[i] - b / (2 * a))
    return min(max(tau, float(taus[lo])), float(taus[hi - 1])), float(a), interior


@dataclass(frozen=True)
class LatencyEstimate:
    """A delay estimate: ``delay_s``, its standard error ``std_s``, whether it is
    ``trusted``, and how many frames went into it."""

    delay_s: float
    std_s: float
    trusted: bool
    frames: int


class LatencyEstimator:
    """Accumulates frames of marker pixels and estimates the video delay (see above).

    ``add_frame(t, pixels, z)``: a frame stamped ``t`` (s, session clock) in which the
    P ground points (markers) were seen at ``pixels`` (P x 2, raw image pixels) from
    height ``z`` (m).  ``update(att_t, att_roll, att_pitch)`` with the attitude history
    (times s, rad) processes every frame the history now covers and returns the
    current ``LatencyEstimate`` (or None before there is any).

    Grid ``lo_s``..``hi_s`` in steps of ``step_s``; high-pass lag ``lag_frames``;
    frames further apart than ``max_gap_s`` break a run (a lost track);
    ``half_life_s``: how fast old blocks fade (the delay of a radio link can change);
    trusted once ``min_frames`` frames are in and the standard error is at most
    ``max_std_s`` (the Gauss-Newton value times ``std_inflation``, for the
    correlation the high-pass and the smoothing put between residuals).
    """

    def __init__(self, camera: CameraModel, lo_s: float = -0.05, hi_s: float = 0.45,
                 step_s: float = 0.001, lag_frames: int = 3, max_gap_s: float = 0.15,
                 half_life_s: float = 120.0, min_frames: int = 60, max_std_s: float = 0.004,
                 std_inflation: float = 3.0):
        if not hi_s > lo_s or step_s <= 0:
            raise ValueError("the delay grid needs hi_s > lo_s and step_s > 0")
        self.camera = camera
        self.taus = np.arange(lo_s, hi_s + 0.5 * step_s, step_s)
        self.lag = int(lag_frames)
        self.max_gap = float(max_gap_s)
        self.half_life = float(half_life_s)
        self.min_frames = int(min_frames)
        self.max_std = float(max_std_s)
        self.inflation = float(std_inflation)
        self.cost = np.zeros_like(self.taus)
        self.n_resid = 0.0
        self.frames_used = 0
        self._t: list[float] = []
        self._rays: list[np.ndarray] = []
        self._z: list[float] = []
        self._next = 0          # index (in the kept frames) of the next frame to score
        self._last_t: float | None = None
        self.estimate: LatencyEstimate | None = None

    def add_frame(self, t: float, pixels, z: float) -> None:
        if self._t and t <= self._t[-1]:
            return  # not after the last one: a repeat, ignored
        if self._t and t - self._t[-1] > self.max_gap:
            self._drop_run()
        self._t.append(float(t))
        self._rays.append(pixel_rays(self.camera, np.asarray(pixels, dtype=float)))
        self._z.append(float(z))

    def _drop_run(self) -> None:
        # A gap ends the run: frames of the old run can no longer be scored.
        self._t.clear()
        self._rays.clear()
        self._z.clear()
        self._next = 0

    def update(self, att_t, att_roll, att_pitch) -> LatencyEstimate | None:
        att_t = np.asarray(att_t, dtype=float)
        if len(att_t) < 4 or len(self._t) < 2 * self.lag + 1:
            return self.estimate
        t = np.asarray(self._t)
        # Frames k can be scored when k - lag .. k + lag all have attitude at every
        # candidate delay (plus the smoothing kernel's reach).
        sigma = float(np.median(np.diff(att_t)))
        margin = 4.0 * sigma
        first = max(self._next, self.lag)
        # The first frame the history reaches back to (older ones are skipped for good).
        oldest_ok = att_t[0] + margin + self.taus[-1]
        while first < len(t) and t[first - self.lag] < oldest_ok:
            first += 1
        newest_ok = att_t[-1] - margin + self.taus[0]
        last = len(t) - 1 - self.lag
        while last >= first and t[last + self.lag] > newest_ok:
            last -= 1
        if last < first:
            self._next = first
            return self.estimate
        seg = slice(first - self.lag, last + self.lag + 1)
        ts = t[seg]
        keep = (att_t >= ts[0] - self.taus[-1] - 2 * margin) & (att_t <= ts[-1] - self.taus[0] + 2 * margin)
        at = att_t[keep]
        sm = gaussian_smooth(at, np.stack([np.asarray(att_roll, float)[keep],
                                           np.asarray(att_pitch, float)[keep]], axis=1), sigma)
        cost, n = track_cost(ts, np.stack(self._rays[seg]), np.asarray(self._z[seg]),
                             at, sm[:, 0], sm[:, 1], self.taus, self.lag)
        if self._last_t is not None and self.half_life > 0:
            fade = 0.5 ** ((ts[-1] - self._last_t) / self.half_life)
            self.cost *= fade
            self.n_resid *= fade
        self._last_t = float(ts[-1])
        self.cost += cost
        self.n_resid += n
        self.frames_used += last - first + 1
        self._next = last + 1
        # Keep only what the next update needs (lag frames of context).
        cut = max(0, self._next - self.lag)
        if cut:
            del self._t[:cut], self._rays[:cut], self._z[:cut]
            self._next -= cut
        self.estimate = self._estimate()
        return self.estimate

    def _estimate(self) -> LatencyEstimate:
        tau, a, interior = refine_minimum(self.taus, self.cost)
        c0 = float(np.min(self.cost))
        if a > 0 and self.n_resid > 0:
            std = self.inflation * math.sqrt(c0 / self.n_resid / a)
        else:
            std = math.inf
        trusted = interior and self.frames_used >= self.min_frames and std <= self.max_std
        return LatencyEstimate(tau, std, trusted, self.frames_used)
