"""``agc bench des``: the DES bank against filterpy's Kalman filter, in the same run.

The signal (both filters see exactly the same numbers).  Four channels shaped like what
the session smooths -- d (m), alpha (rad, wrapped), x_rc and y_rc (m, level frame) --
each a manoeuvring-target trajectory: piecewise-constant acceleration held for a random
0.3-2 s, velocity limited, integrated at 1 kHz (alpha winds through +-pi several
times).  Frames at a nominal 30 fps with +-4 ms timing jitter and 3 % dropped frames,
so the interval is irregular.  Measurements = truth + white Gaussian noise of known
sigma per channel (vision-like: 5 mm, 0.02 rad).  A training signal (one seed) tunes
both filters; a test signal (another seed) scores them.

The Kalman filter.  A constant-velocity model per channel, all four in one filterpy
``KalmanFilter`` (8 states, 4 measurements, block-diagonal: the same estimates as four
2-state filters).  F(dt) and the discrete white-noise-acceleration Q(dt) are written
for each frame's interval (required for the irregular timing); R is the true noise
variance (an advantage DES does not get); the angle measurement is unwrapped next to
the prediction before the update.  q (per channel) is tuned by a log grid search (0.25
decade, then 1/16 decade around the best) minimising the squared error of the 1-step
prediction against the next *measurement* on the training signal (no truth needed).

DES.  ``ground.core.des.DESBank``; gamma and lambda per channel tuned on the same training
signal with the same criterion (grid of 0.05, then 0.01 around the best).

Scores on the test signal: RMSE against the *truth* of the prediction to the next
frame's time (1-step) and to 100 ms after each frame, per channel; the headline
``*_rmse_*`` is the mean over channels of RMSE / noise sigma (dimensionless: below 1
means better than a raw measurement).  Timing: microseconds per 4-channel update
(DES: one ``DESBank.update``; KF: F/Q for dt + ``predict`` + ``update``), best of
several passes over the test signal, both interleaved in the same process.  The
headline ``des_speedup`` uses the 8-state filter, the fastest way to run filterpy on
the four channels; bare predict+update with F/Q left fixed (filterpy's floor) and four
separate 2-state filters (slower, same estimates) are printed alongside.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import click

from ground.core.des import CHANNELS, DESBank, DESParams
from ground.errors import AgcError
from ground.core.frames import wrap_angle

SIGMA = (0.005, 0.02, 0.005, 0.005)           # measurement noise per channel (m, rad, m, m)
ACCEL = (0.25, 2.0, 0.6, 0.6)                 # manoeuvre acceleration sigma (per s^2)
VMAX = (0.4, 2.5, 0.8, 0.8)                   # velocity limits (per s)
FPS = 30.0
JITTER_S = 0.004
DROP = 0.03
HORIZON_S = 0.1
WARMUP = 15                                    # frames ignored by the scores (start-up)
ANGLE = 1                                      # index of the angle channel


@dataclass
class Signal:
    t: list[float]              # frame times (s)
    meas: list[tuple]           # noisy measurements per frame (alpha wrapped)
    truth_at_next: list[tuple]  # truth at the next frame's time (alpha unwrapped)
    truth_ahead: list[tuple]    # truth HORIZON_S after each frame


def make_signal(seed: int, duration: float) -> Signal:
    """The benchmark signal (see the module docstring); deterministic for a seed."""
    import numpy as np
    rng = np.random.default_rng(seed)
    dt = 0.001
    n = int((duration + HORIZON_S + 0.5) / dt)
    start = (1.5, 0.0, 0.2, -0.1)
    traj = np.empty((n, 4))
    for c in range(4):
        x, v, a, hold = start[c], 0.0, 0.0, 0.0
        for i in range(n):
            if hold <= 0.0:
                a = rng.normal(0.0, ACCEL[c])
                hold = rng.uniform(0.3, 2.0)
            hold -= dt
            v = max(-VMAX[c], min(VMAX[c], v + a * dt))
            if c == 0 and x < 0.3 and v < 0:          # d stays a distance
                v = -v
            x += v * dt
            traj[i, c] = x
    grid = np.arange(n) * dt

    def truth(t: float) -> tuple:
        return tuple(float(np.interp(t, grid, traj[:, c])) for c in range(4))

    times = []
    k = 0
    while True:
        t = k / FPS + rng.uniform(-JITTER_S, JITTER_S) + 0.1
        k += 1
        if t > duration:
            break
        if rng.random() < DROP:
            continue
        times.append(t)
    meas = []
    for t in times:
        tr = truth(t)
        m = [tr[c] + rng.normal(0.0, SIGMA[c]) for c in range(4)]
        m[ANGLE] = wrap_angle(m[ANGLE])
        meas.append(tuple(m))
    nxt = [truth(t) for t in times[1:]] + [truth(times[-1] + 1.0 / FPS)]
    ahead = [truth(t + HORIZON_S) for t in times]
    return Signal(times, meas, nxt, ahead)


# --- DES ---------------------------------------------------------------------------

def _predict(bank: DESBank, t: float) -> tuple[float, float, float, float]:
    p = bank.predict_to(t)
    if p is None:  # the signal's gaps are far shorter than lost_after
        raise RuntimeError(f"DES track lost at t = {t:.3f} s in the benchmark signal")
    return p


def _score(sig: Signal, step, predict, against_truth: bool):
    """Per-channel squared-error sums of the 1-step and 100 ms predictions, and a count.

    ``step(t, m)`` feeds a frame's measurements to the filter, ``predict(t)`` gives
    its 4-channel prediction at time t; the same loop scores DES and the KF.
    """
    s1 = [0.0] * 4
    sh = [0.0] * 4
    count = 0
    t, meas = sig.t, sig.meas
    for i in range(len(t) - 1):
        step(t[i], meas[i])
        if i < WARMUP:
            continue
        p = predict(t[i + 1])
        ref = sig.truth_at_next[i] if against_truth else meas[i + 1]
        for c in range(4):
            e = p[c] - ref[c]
            s1[c] += (wrap_angle(e) if c == ANGLE else e) ** 2
        if against_truth:
            p = predict(t[i] + HORIZON_S)
            ref = sig.truth_ahead[i]
            for c in range(4):
                e = p[c] - ref[c]
                sh[c] += (wrap_angle(e) if c == ANGLE else e) ** 2
        count += 1
    return s1, sh, count


def run_des(sig: Signal, params: DESParams, against_truth: bool = True):
    """``_score`` of a ``DESBank`` with ``params``."""
    bank = DESBank(params)
    return _score(sig, lambda t, m: bank.update(t, *m), lambda t: _predict(bank, t), against_truth)


def tune_des(sig: Signal) -> DESParams:
    """Per-channel (gamma, lambda) minimising the 1-step error against the next measurement."""
    best = [(math.inf, (0.5, 0.2)) for _ in range(4)]

    def search(gammas, lams):
        for g in gammas:
            for lm in lams:
                p = DESParams(*([(g, lm)] * 4), lost_after=0.5)
                s1, _, _ = run_des(sig, p, against_truth=False)
                for c in range(4):
                    if s1[c] < best[c][0]:
                        best[c] = (s1[c], (g, lm))

    search([0.05 * k for k in range(1, 21)], [0.05 * k for k in range(0, 21)])
    coarse = [b[1] for b in best]
    fine_g = sorted({round(min(1.0, max(0.01, g + 0.01 * k)), 4) for g, _ in coarse for k in range(-5, 6)})
    fine_l = sorted({round(min(1.0, max(0.0, lm + 0.01 * k)), 4) for _, lm in coarse for k in range(-5, 6)})
    # A full cross of the per-channel neighbourhoods would be large; search each
    # channel's own neighbourhood (the channels are independent).
    for c in range(4):
        g0, l0 = coarse[c]
        gs = [x for x in fine_g if abs(x - g0) <= 0.05 + 1e-9]
        ls = [x for x in fine_l if abs(x - l0) <= 0.05 + 1e-9]
        for g in gs:
            for lm in ls:
                pc = [(0.5, 0.2)] * 4
                pc[c] = (g, lm)
                s1, _, _ = run_des(sig, DESParams(*pc, lost_after=0.5), against_truth=False)
                if s1[c] < best[c][0]:
                    best[c] = (s1[c], (g, lm))
    return DESParams(*[b[1] for b in best], lost_after=0.5)


# --- Kalman filter -----------------------------------------------------------------

class JointKF:
    """Four constant-velocity channels in one filterpy KalmanFilter (block-diagonal)."""

    def __init__(self, q: tuple, first: tuple):
        import numpy as np
        from filterpy.kalman import KalmanFilter
        self.np = np
        kf = KalmanFilter(dim_x=8, dim_z=4)
        kf.H = np.zeros((4, 8))
        for c in range(4):
            kf.H[c, 2 * c] = 1.0
        kf.R = np.diag([s * s for s in SIGMA])
        kf.x = np.zeros((8, 1))
        for c in range(4):
            kf.x[2 * c, 0] = first[c]
        kf.P = np.diag([v for c in range(4) for v in (SIGMA[c] ** 2, VMAX[c] ** 2)])
        kf.F = np.eye(8)
        kf.Q = np.zeros((8, 8))
        self.kf = kf
        self.q = [float(v) for v in q]
        self.t: float | None = None
        self.z = np.zeros((4, 1))

    def step(self, t: float, m: tuple) -> None:
        """F(dt), Q(dt), predict, update: one 4-channel update."""
        kf = self.kf
        if self.t is None:
            self.t = t
            return
        dt = t - self.t
        self.t = t
        F, Q = kf.F, kf.Q
        d2, d3, d4 = dt * dt, dt * dt * dt / 2.0, dt ** 4 / 4.0
        for c in range(4):
            i = 2 * c
            q = self.q[c]
            F[i, i + 1] = dt
            Q[i, i] = q * d4
            Q[i, i + 1] = Q[i + 1, i] = q * d3
            Q[i + 1, i + 1] = q * d2
        kf.predict()
        z = self.z
        for c in range(4):
            z[c, 0] = m[c]
        # The angle: the measurement unwrapped next to the prediction.
        pa = kf.x[2 * ANGLE, 0]
        z[ANGLE, 0] = pa + wrap_angle(m[ANGLE] - pa)
        kf.update(z)
        kf.x[2 * ANGLE, 0] = wrap_angle(kf.x[2 * ANGLE, 0])

    def predict_to(self, t: float) -> tuple:
        x = self.kf.x
        h = t - (self.t if self.t is not None else t)
        return tuple(float(x[2 * c, 0] + x[2 * c + 1, 0] * h) for c in range(4))


def run_kf(sig: Signal, q: tuple, against_truth: bool = True):
    """``_score`` of a ``JointKF`` with per-channel ``q``."""
    f = JointKF(q, sig.meas[0])
    return _score(sig, f.step, f.predict_to, against_truth)


def tune_kf(sig: Signal) -> tuple:
    """Per-channel q (white-noise acceleration variance) by a two-stage log grid."""
    best = [(math.inf, 1.0) for _ in range(4)]

    def search(exps_per_channel):
        for k in range(len(exps_per_channel[0])):
            q = tuple(10.0 ** exps_per_channel[c][k] for c in range(4))
            s1, _, _ = run_kf(sig, q, against_truth=False)
            for c in range(4):
                if s1[c] < best[c][0]:
                    best[c] = (s1[c], q[c])

    coarse = [-4.0 + 0.25 * k for k in range(33)]          # 1e-4 .. 1e4
    search([coarse] * 4)
    fine = [[math.log10(best[c][1]) + k / 16.0 for k in range(-4, 5)] for c in range(4)]
    search(fine)
    return tuple(b[1] for b in best)


# --- timing ------------------------------------------------------------------------

def time_des(sig: Signal, params: DESParams, passes: int) -> float:
    t, meas = sig.t, sig.meas
    # Unpacked argument lists built once, outside the timed loop (as a caller's frame
    # values would already be floats in hand).
    rows = [(t[i],) + tuple(meas[i]) for i in range(len(t))]
    best = math.inf
    for _ in range(passes):
        bank = DESBank(params)
        up = bank.update
        t0 = time.perf_counter()
        for tt, d, a, x, y in rows:
            up(tt, d, a, x, y)
        best = min(best, (time.perf_counter() - t0) / len(rows))
    return best * 1e6


def time_kf(sig: Signal, q: tuple, passes: int, n_max: int) -> float:
    n = min(len(sig.t), n_max)
    best = math.inf
    for _ in range(passes):
        f = JointKF(q, sig.meas[0])
        f.step(sig.t[0], sig.meas[0])
        step = f.step
        t, meas = sig.t, sig.meas
        t0 = time.perf_counter()
        for i in range(1, n):
            step(t[i], meas[i])
        best = min(best, (time.perf_counter() - t0) / (n - 1))
    return best * 1e6


def time_kf_fixed(sig: Signal, q: tuple, passes: int, n_max: int) -> float:
    """filterpy's bare predict + update with F, Q fixed (no per-frame rebuild): its floor."""
    import numpy as np
    f = JointKF(q, sig.meas[0])
    f.step(sig.t[0], sig.meas[0])
    f.step(sig.t[1], sig.meas[1])
    kf = f.kf
    n = min(len(sig.t), n_max)
    zs = [np.array(m, dtype=float).reshape(4, 1) for m in sig.meas[:n]]
    best = math.inf
    for _ in range(passes):
        t0 = time.perf_counter()
        for z in zs:
            kf.predict()
            kf.update(z)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def time_kf_per_channel(sig: Signal, q: tuple, passes: int, n_max: int) -> float:
    """Four separate 2-state filterpy filters (one per channel), F/Q(dt) each frame."""
    import numpy as np
    from filterpy.kalman import KalmanFilter
    n = min(len(sig.t), n_max)
    best = math.inf
    for _ in range(passes):
        kfs = []
        for c in range(4):
            kf = KalmanFilter(dim_x=2, dim_z=1)
            kf.x = np.array([[sig.meas[0][c]], [0.0]])
            kf.H = np.array([[1.0, 0.0]])
            kf.R = np.array([[SIGMA[c] ** 2]])
            kf.P = np.diag([SIGMA[c] ** 2, VMAX[c] ** 2])
            kfs.append(kf)
        t, meas = sig.t, sig.meas
        t0 = time.perf_counter()
        for i in range(1, n):
            dt = t[i] - t[i - 1]
            d2, d3, d4 = dt * dt, dt * dt * dt / 2.0, dt ** 4 / 4.0
            m = meas[i]
            for c in range(4):
                kf = kfs[c]
                kf.F[0, 1] = dt
                qc = q[c]
                kf.Q[0, 0] = qc * d4
                kf.Q[0, 1] = kf.Q[1, 0] = qc * d3
                kf.Q[1, 1] = qc * d2
                kf.predict()
                z = m[c]
                if c == ANGLE:
                    pa = kf.x[0, 0]
                    z = pa + wrap_angle(z - pa)
                kf.update(z)
        best = min(best, (time.perf_counter() - t0) / (n - 1))
    return best * 1e6


def _rmse(sums, count):
    per = [math.sqrt(s / count) for s in sums]
    norm = sum(p / s for p, s in zip(per, SIGMA)) / 4.0
    return per, norm


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
@click.option("--duration", type=click.FloatRange(5.0, 3600.0), default=60.0, show_default=True,
              help="Length of the training and of the test signal (s of 30 fps video).")
@click.option("--passes", type=click.IntRange(1, 100), default=5, show_default=True,
              help="Timing passes over the test signal (the best pass is reported).")
@click.option("--kf-updates", type=click.IntRange(10, 10**7), default=2000, show_default=True,
              help="At most this many KF updates per timing pass (the KF is slow).")
def bench_des(as_json: bool, duration: float, passes: int, kf_updates: int) -> None:
    """DES against filterpy's KalmanFilter: us per 4-channel update, prediction RMSE."""
    try:
        import filterpy  # noqa: F401
    except ImportError:
        raise AgcError("agc bench des compares against filterpy, which is not installed: "
                       "pip install filterpy (or pip install -e '.[test]')") from None
    click.echo(f"signal: 4 channels {', '.join(CHANNELS)}; manoeuvring (piecewise-constant "
               f"acceleration, sigma {ACCEL}); {FPS:.0f} fps +-{JITTER_S * 1e3:.0f} ms jitter, "
               f"{DROP * 100:.0f} % dropped frames; noise sigma {SIGMA}; {duration:.0f} s train "
               "(seed 1) + test (seed 2)")
    train = make_signal(1, duration)
    test = make_signal(2, duration)
    t0 = time.perf_counter()
    des_p = tune_des(train)
    t_des_tune = time.perf_counter() - t0
    t0 = time.perf_counter()
    kf_q = tune_kf(train)
    t_kf_tune = time.perf_counter() - t0
    click.echo("tuning on the training signal (criterion: 1-step prediction vs next measurement):")
    for c, name in enumerate(CHANNELS):
        g, lm = getattr(des_p, name)
        click.echo(f"  {name:6s} DES gamma {g:.2f} lambda {lm:.2f}   KF q {kf_q[c]:.4g} "
                   f"(R = true sigma^2 = {SIGMA[c] ** 2:.3g})")
    click.echo(f"  grid search time: DES {t_des_tune:.1f} s, KF {t_kf_tune:.1f} s")

    d1, dh, n = run_des(test, des_p)
    k1, kh, nk = run_kf(test, kf_q)
    des1, des1n = _rmse(d1, n)
    desh, deshn = _rmse(dh, n)
    kf1, kf1n = _rmse(k1, nk)
    kfh, kfhn = _rmse(kh, nk)
    click.echo(f"prediction RMSE on the test signal ({n} frames), per channel "
               "(m, rad, m, m) and mean RMSE/sigma:")
    click.echo("  1-step  DES " + " ".join(f"{v:.5f}" for v in des1) + f"  -> {des1n:.4f}")
    click.echo("  1-step  KF  " + " ".join(f"{v:.5f}" for v in kf1) + f"  -> {kf1n:.4f}")
    click.echo("  100 ms  DES " + " ".join(f"{v:.5f}" for v in desh) + f"  -> {deshn:.4f}")
    click.echo("  100 ms  KF  " + " ".join(f"{v:.5f}" for v in kfh) + f"  -> {kfhn:.4f}")

    # Interleave the timings so both see the same machine load.
    des_us = kf_us = kf_fixed_us = kf4_us = math.inf
    for _ in range(max(1, passes // 2 + 1)):
        des_us = min(des_us, time_des(test, des_p, 2))
        kf_us = min(kf_us, time_kf(test, kf_q, 1, kf_updates))
        kf_fixed_us = min(kf_fixed_us, time_kf_fixed(test, kf_q, 1, kf_updates))
        kf4_us = min(kf4_us, time_kf_per_channel(test, kf_q, 1, max(10, kf_updates // 4)))
    click.echo("speed (us per 4-channel update, best pass):")
    click.echo(f"  DES  DESBank.update (pure Python floats)           {des_us:8.3f}")
    click.echo(f"  KF   filterpy 8-state, F/Q(dt) + predict + update  {kf_us:8.3f}  "
               f"({kf_us / des_us:.0f}x DES)")
    click.echo(f"  KF   filterpy predict + update only, fixed F/Q     {kf_fixed_us:8.3f}  "
               f"({kf_fixed_us / des_us:.0f}x DES)")
    click.echo(f"  KF   4 separate 2-state filterpy filters           {kf4_us:8.3f}  "
               f"({kf4_us / des_us:.0f}x DES; same estimates as the 8-state one, slower, "
               "so not the headline)")
    click.echo("headline: des_speedup = 8-state KF (the faster filterpy layout) / DES")
    out = {
        "des_us": round(des_us, 4), "kf_us": round(kf_us, 3),
        "des_speedup": round(kf_us / des_us, 2),
        "kf_fixed_us": round(kf_fixed_us, 3), "des_speedup_vs_fixed_kf": round(kf_fixed_us / des_us, 2),
        "kf4_us": round(kf4_us, 3), "des_speedup_vs_4kf": round(kf4_us / des_us, 2),
        "des_rmse_1step": round(des1n, 5), "kf_rmse_1step": round(kf1n, 5),
        "des_rmse_100ms": round(deshn, 5), "kf_rmse_100ms": round(kfhn, 5),
        "des_rmse_1step_per_channel": [round(v, 6) for v in des1],
        "kf_rmse_1step_per_channel": [round(v, 6) for v in kf1],
        "des_params": {name: list(getattr(des_p, name)) for name in CHANNELS},
        "kf_q": [float(f"{q:.5g}") for q in kf_q],
        "frames_test": n, "duration_s": duration,
    }
    if as_json:
        click.echo(json.dumps(out))
