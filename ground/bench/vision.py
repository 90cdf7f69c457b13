"""``agc bench vision``: marker tracking speed and accuracy against the naive baseline.

Synthetic frames with exact ground truth (``ground.vision.synthetic``) at 640x480 and
1280x720, one moving-UGV sequence per condition (clean, noise 4 and 12, blur, JPEG 50
and 70, gain 0.7 and 1.1, distractors).  Per resolution and condition it measures:

- tracking time per frame (both markers, once acquired): every frame timed on its own
  in ``--repeats`` identical runs, its fastest run kept (six helpers share two cores;
  a preempted call measures the machine), and the median run reported alongside;
- whole-frame acquisition time (reset, then one frame), timed the same way;
- the naive baseline (full-frame HSV + inRange + whole-mask moments, both markers) in
  the same run, for speed and accuracy;
- mean centroid error (px, against the exact disc centres) and the miss rate (frames
  with both markers fully in view where a marker was not reported).

The ArUco backend is measured too (1280x720, one moving 40 px tag): crop tracking
and full-frame acquisition time, centre and heading error.

Figures are printed; with ``--json`` the last line is one JSON object.
"""

from __future__ import annotations

import json
import math
import time

import click
import numpy as np

RESOLUTIONS = ((640, 480), (1280, 720))


def _errors(tracker, frames, truths):
    errs, miss, n = [], 0, 0
    tracker.reset()
    for f, t in zip(frames, truths):
        d = tracker.update(f)
        if not t.visible:
            continue
        n += 1
        if not d.found:
            miss += 1
            continue
        errs.append(math.dist(d.rc, t.rc))
        errs.append(math.dist(d.rh, t.rh))
    return errs, miss, n


def _per_frame_best(step, frames, repeats: int, prepare=None) -> tuple[float, float]:
    """(best, typical) seconds per frame of ``step(frame)`` over ``frames``.

    Each frame is timed on its own in each of ``repeats`` identical runs (``prepare()``
    puts the tracker back in the same state before a run).  ``best`` averages each
    frame's fastest run: six helpers share two cores, and a call that was preempted
    measures the machine, not the code.  ``typical`` is the median run's mean.
    """
    per = np.full((repeats, len(frames)), np.inf)
    clock = time.perf_counter
    for r in range(repeats):
        if prepare is not None:
            prepare()
        row = per[r]
        for i, f in enumerate(frames):
            t0 = clock()
            step(f)
            row[i] = clock() - t0
    return float(per.min(axis=0).mean()), float(np.median(per.mean(axis=1)))


def _timing_steps(tracker, first):
    """``prepare()``: the tracker reset and tracking from ``first`` (before a tracking
    run); ``acquire(frame)``: one whole-frame acquisition from a reset tracker."""
    def prepare():
        tracker.reset()
        tracker.update(first)

    def acquire(f):
        tracker.reset()
        tracker.update(f)

    return prepare, acquire


def _aruco(n_frames: int, repeats: int, echo) -> dict:
    """The ArUco backend at 1280x720 (noise 4, JPEG 80): crop tracking, full-frame
    acquisition, centre error (px) and heading error (deg) of a moving 40 px tag."""
    import cv2

    from ground.vision.aruco_tracker import ArucoTracker
    from ground.vision.synthetic import render_aruco, textured_background

    bg = textured_background(1280, 720, seed=5)
    rng = np.random.default_rng(5)
    frames, truth = [], []
    n = max(5, n_frames // 4)
    for i in range(n):
        c, hd = (400.0 + 3.3 * i, 300.0 + 1.7 * i), 0.3 + 0.02 * i
        img = render_aruco(bg, c, hd, 40.0)
        img = cv2.add(img, rng.normal(0.0, 4.0, img.shape).astype(np.int16), dtype=cv2.CV_8U)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        frames.append(cv2.imdecode(buf, cv2.IMREAD_COLOR))
        truth.append((c, hd))
    tr = ArucoTracker(tag_size_m=0.10, spacing_m=0.15)
    e_c, e_h, miss = [], [], 0
    for f, (c, hd) in zip(frames, truth):
        d = tr.update(f)
        if not d.found or d.rc is None or d.rh is None:
            miss += 1
            continue
        e_c.append(math.dist(d.rc, c))
        got = math.atan2(d.rh[1] - d.rc[1], d.rh[0] - d.rc[0])
        e_h.append(abs(math.degrees(math.remainder(got - hd, 2 * math.pi))))

    prepare, acquire = _timing_steps(tr, frames[0])
    t_track, _ = _per_frame_best(tr.update, frames[1:], repeats, prepare)
    t_acq, _ = _per_frame_best(acquire, frames[:5], max(1, repeats // 2))
    res = {"aruco_track_ms_720p": t_track * 1e3, "aruco_acquire_ms_720p": t_acq * 1e3,
           "aruco_err_px": float(np.mean(e_c)) if e_c else math.nan,
           "aruco_heading_err_deg": float(np.mean(e_h)) if e_h else math.nan,
           "aruco_miss_rate": miss / n}
    echo(f"ArUco 1280x720 (40 px tag, noise 4, JPEG 80): tracking {t_track * 1e3:.2f} ms, "
         f"acquisition {t_acq * 1e3:.1f} ms, centre error {res['aruco_err_px']:.3f} px, "
         f"heading error {res['aruco_heading_err_deg']:.3f} deg, misses {miss}/{n}")
    return res


def run(n_frames: int = 120, repeats: int = 5, echo=print) -> dict:
    from ground.vision.color_tracker import ColorTracker
    from ground.vision.naive import NaiveTracker
    from ground.vision.synthetic import CONDITIONS, sequence

    out: dict = {"frames_per_condition": n_frames, "repeats": repeats, "conditions": {}}
    all_err, all_miss, all_n, all_naive_err = [], 0, 0, []
    for (w, h) in RESOLUTIONS:
        tag = f"{h}p"
        tr = ColorTracker()
        naive = NaiveTracker()
        track_s, acq_s, naive_s, typ_s, ntyp_s = [], [], [], [], []
        echo(f"-- {w}x{h} --")
        echo(f"{'condition':12s} {'track us':>9s} {'acq ms':>7s} {'naive us':>9s} "
             f"{'err px':>7s} {'max px':>7s} {'miss':>6s} {'naive err':>9s} {'naive miss':>10s}")
        for ci, (name, _cond) in enumerate(CONDITIONS.items()):
            pairs = list(sequence(n_frames, w, h, name, kind="loop", seed=11 + ci))
            frames = [p[0] for p in pairs]
            truths = [p[1] for p in pairs]
            errs, miss, n = _errors(tr, frames, truths)
            nerrs, nmiss, _ = _errors(naive, frames, truths)

            prepare, acquire = _timing_steps(tr, frames[0])
            prepare()
            acq_before = tr.acquisitions
            t_track, t_track_typ = _per_frame_best(tr.update, frames[1:], repeats, prepare)
            reacq = tr.acquisitions - acq_before - repeats  # one per prepare()
            t_acq, _ = _per_frame_best(acquire, frames[: max(5, n_frames // 4)], repeats)
            t_naive, t_naive_typ = _per_frame_best(naive.update, frames[: max(5, n_frames // 4)],
                                                   repeats)
            typ_s.append(t_track_typ)
            ntyp_s.append(t_naive_typ)
            track_s.append(t_track)
            acq_s.append(t_acq)
            naive_s.append(t_naive)
            e = float(np.mean(errs)) if errs else math.nan
            ne = float(np.mean(nerrs)) if nerrs else math.nan
            out["conditions"][f"{name}_{tag}"] = {
                "track_us": t_track * 1e6, "acquire_ms": t_acq * 1e3, "naive_us": t_naive * 1e6,
                "mean_err_px": e, "max_err_px": float(np.max(errs)) if errs else math.nan,
                "miss_rate": miss / max(n, 1), "naive_mean_err_px": ne,
                "naive_miss_rate": nmiss / max(n, 1), "reacquisitions": int(max(reacq, 0))}
            all_err += errs
            all_naive_err += nerrs
            all_miss += miss
            all_n += n
            echo(f"{name:12s} {t_track * 1e6:9.1f} {t_acq * 1e3:7.3f} {t_naive * 1e6:9.0f} "
                 f"{e:7.3f} {out['conditions'][f'{name}_{tag}']['max_err_px']:7.3f} "
                 f"{miss:3d}/{n:<3d} {ne:9.2f} {nmiss:6d}/{n:<3d}")
        t_track = float(np.mean(track_s))
        t_naive = float(np.mean(naive_s))
        out[f"track_fps_{tag}"] = 1.0 / t_track
        out[f"acquire_ms_{tag}"] = float(np.mean(acq_s)) * 1e3
        out[f"naive_fps_{tag}"] = 1.0 / t_naive
        out[f"speedup_{tag}"] = t_naive / t_track
        # The same figures from the median run (whatever the machine's load was then).
        out[f"track_fps_{tag}_typical"] = 1.0 / float(np.mean(typ_s))
        out[f"naive_fps_{tag}_typical"] = 1.0 / float(np.mean(ntyp_s))
        echo(f"{w}x{h}: tracking {1 / t_track:.0f} fps (both markers), acquisition "
             f"{np.mean(acq_s) * 1e3:.3f} ms, naive {1 / t_naive:.0f} fps -> x{t_naive / t_track:.1f} "
             f"(median run: {out[f'track_fps_{tag}_typical']:.0f} vs {out[f'naive_fps_{tag}_typical']:.0f} fps)")
    out.update(_aruco(n_frames, repeats, echo))
    out["mean_err_px"] = float(np.mean(all_err))
    out["worst_condition_err_px"] = max(c["mean_err_px"] for c in out["conditions"].values())
    out["miss_rate"] = all_miss / max(all_n, 1)
    out["naive_mean_err_px"] = float(np.mean(all_naive_err)) if all_naive_err else math.nan
    echo(f"all conditions: mean error {out['mean_err_px']:.3f} px (worst condition "
         f"{out['worst_condition_err_px']:.3f} px), miss rate {out['miss_rate']:.4f}; "
         f"naive mean error {out['naive_mean_err_px']:.2f} px")
    return out


@click.command("vision")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
@click.option("--frames", "n_frames", type=click.IntRange(min=5), default=120, show_default=True,
              help="Frames per condition and resolution.")
@click.option("--repeats", type=click.IntRange(min=1), default=5, show_default=True,
              help="Timed runs per measurement; the best one is reported.")
def bench_vision(as_json: bool, n_frames: int, repeats: int) -> None:
    """Marker tracking: speed (ROI tracking, acquisition, naive baseline) and accuracy."""
    res = run(n_frames, repeats, echo=click.echo)
    if as_json:
        click.echo(json.dumps(res, sort_keys=True))
