"""``agc track``: markers, pose and DES on a video; one CSV row per frame.

CSV columns (header exactly ``frame,t_s,found,x_rc,y_rc,x_rh,y_rh,beta_rad,z_m,quality``):
frame index, time (s), found (1/0), the two markers' pixels in the full image (OpenCV
centroid convention; empty when not found), beta = the UGV heading in the level frame
(rad, CCW, ``ground.core.frames``; ``ground.core.pose.PoseEstimator``), z = the camera height
above the markers from their known spacing (m), both smoothed by DES
(``ground.core.des.AngleDES`` / ``DES``), and the detection quality (0..1).
The UAV's attitude is not known from a bare video, so the frames are taken as level.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path

import click

from ground.core.pose import MARKER_SPACING_M
from ground.errors import AgcError, SourceError

HEADER = ["frame", "t_s", "found", "x_rc", "y_rc", "x_rh", "y_rh", "beta_rad", "z_m", "quality"]


def _camera_for(camera, width: int, height: int):
    """``camera`` (a loaded ``CameraModel``, or None for the default) fitted to ``width`` x
    ``height`` frames; the no-calibration warning becomes one ``agc: warning:`` line on stderr."""
    import warnings

    from ground.core.camera import camera_or_default
    if camera is not None:
        return camera.for_frame(width, height)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cam = camera_or_default(None, width, height)
    for w in caught:
        click.echo(f"agc: warning: {w.message}", err=True)
    return cam


def _fmt(x: float | None, nd: int = 3) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def annotate(frame, det, beta: float | None, z: float | None):
    """Draw the detection on ``frame`` (in place): markers, heading line, figures."""
    import cv2

    from ground.vision.overlay import draw_label
    h = frame.shape[0]

    def fx(p):  # 1/16 px fixed point (shift = 4) for sub-pixel drawing
        return (int(round(p[0] * 16)), int(round(p[1] * 16)))

    rc, rh = det.rc, det.rh
    if rc is not None:
        cv2.circle(frame, fx(rc), 12 * 16, (0, 255, 255), 2, cv2.LINE_AA, 4)
    if rh is not None:
        cv2.circle(frame, fx(rh), 12 * 16, (255, 255, 0), 2, cv2.LINE_AA, 4)
    if rc is not None and rh is not None:
        cv2.line(frame, fx(rc), fx(rh), (0, 255, 0), 2, cv2.LINE_AA, 4)
    text = (f"beta {math.degrees(beta):+.1f} deg  z {z:.2f} m  q {det.quality:.2f}"
            if det.found and beta is not None and z is not None else (det.reason or "lost"))
    draw_label(frame, text, (10, h - 12))
    return frame


def _truncated(src, n: int, max_frames: int | None) -> int:
    """The frame count a file announces when fewer frames could be decoded (else 0).

    OpenCV reads a cut or damaged file until the first undecodable packet and then
    reports the end of the stream; only the container's frame count tells them apart.
    Some containers (Matroska, WebM) estimate that count from the duration, so a
    shortfall of up to 2 frames or 2 % is not called a truncation."""
    if src.kind != "file" or not src.frame_count:
        return 0
    expected = src.frame_count if max_frames is None else min(max_frames, src.frame_count)
    return src.frame_count if expected - n > max(2, 0.02 * expected) else 0


def run_track(source: str, csv_path: str, video_path: str | None = None, camera_path: str | None = None,
              colors_path: str | None = None, spacing_m: float = MARKER_SPACING_M, backend: str = "color",
              tag_size_m: float = 0.10, max_frames: int | None = None, progress: bool = True) -> dict:
    """Track a whole source; returns a summary (frames, found, fps of the source)."""
    import cv2
    from tqdm import tqdm

    from ground.core.des import AngleDES, DES, DESParams
    from ground.core.pose import PoseEstimator
    from ground.vision import load_colors, make_tracker
    from ground.vision.source import VideoSource

    colors = load_colors(colors_path) if colors_path else None
    if backend == "aruco":
        tracker = make_tracker("aruco", tag_size_m=tag_size_m, spacing_m=spacing_m)
    else:
        tracker = make_tracker(backend, colors)
    camera = None
    if camera_path is not None:
        from ground.core.camera import load_camera
        camera = load_camera(camera_path)  # a bad camera file fails before any output is written
    src = VideoSource(source)
    # Rows go to FILE.part and replace the CSV only when the run ends (or is stopped with
    # Ctrl-C, the usual end for a camera): a failed run leaves neither a header-only CSV
    # nor a clobbered earlier one.
    final = Path(csv_path)
    part = final.with_name(final.name + ".part")
    try:
        out = open(part, "w", newline="", encoding="utf-8")
    except OSError as exc:
        src.close()
        raise AgcError(f"cannot write CSV {csv_path}: {exc.strerror}") from None
    writer = None
    found = n = 0
    keep = False
    try:
        w = csv.writer(out)
        w.writerow(HEADER)
        params = DESParams()
        beta_f, z_f = AngleDES(*params.alpha), DES(*params.d)
        pose_est = None
        last_t = -math.inf
        bar = None
        total = src.frame_count if max_frames is None else min(max_frames, src.frame_count or max_frames)
        try:
            for i, t, frame in src.frames(max_frames):
                if pose_est is None:
                    cam = _camera_for(camera, frame.shape[1], frame.shape[0])
                    pose_est = PoseEstimator(cam, spacing_m)
                    # Created after the camera warning so the bar does not swallow it.
                    bar = tqdm(total=total, unit="frame", file=sys.stderr, leave=False,
                               disable=not (progress and src.kind == "file"))
                    if video_path:
                        writer = cv2.VideoWriter(video_path, cv2.VideoWriter.fourcc(*"mp4v"), src.fps,
                                                 (frame.shape[1], frame.shape[0]))
                        if not writer.isOpened():
                            raise AgcError(f"cannot write video {video_path}: give a writable .mp4 path")
                det = tracker.update(frame)
                pose = pose_est.estimate(det) if det.found else None
                beta = z = None
                if pose is not None:
                    # A gap longer than the DES's loss time starts a new track (S_1 = m_1).
                    if t - last_t > params.lost_after:
                        beta_f.reset()
                        z_f.reset()
                    beta, z = beta_f.update(pose.beta), z_f.update(pose.z)
                    last_t = t
                n += 1
                found += bool(det.found)
                rc, rh = (det.rc, det.rh) if det.found else (None, None)
                w.writerow([i, f"{t:.4f}", int(det.found),
                            _fmt(rc[0] if rc else None), _fmt(rc[1] if rc else None),
                            _fmt(rh[0] if rh else None), _fmt(rh[1] if rh else None),
                            _fmt(beta, 5), _fmt(z, 4), f"{det.quality:.3f}"])
                if writer is not None:
                    writer.write(annotate(frame, det, beta, z))
                if bar is not None:
                    bar.update(1)
        except KeyboardInterrupt:
            keep = n > 0
            raise
        finally:
            if bar is not None:
                bar.close()
        keep = True
    finally:
        out.close()
        src.close()
        if writer is not None:
            writer.release()
        if keep:
            os.replace(part, final)
        else:
            part.unlink(missing_ok=True)
            if writer is not None and video_path:
                Path(video_path).unlink(missing_ok=True)
    truncated = _truncated(src, n, max_frames)
    return {"frames": n, "found": found, "fps": src.fps, "announced": truncated or None}


@click.command()
@click.argument("source")
@click.option("--csv", "csv_path", required=True, type=click.Path(dir_okay=False, writable=True),
              help="Write one row per frame to this CSV file.")
@click.option("--video", "video_path", type=click.Path(dir_okay=False, writable=True),
              help="Also write an annotated video (mp4v) to this file.")
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False),
              help="Camera intrinsics TOML (from `agc calibrate`); default: a phone camera.")
@click.option("--colors", "colors_path", type=click.Path(dir_okay=False),
              help="Marker colours TOML (from `agc colors`); default: the built-in ranges.")
@click.option("--marker-spacing", "spacing_m", type=click.FloatRange(min=0.001), default=MARKER_SPACING_M,
              show_default=True, help="True distance between R_c and R_h on the UGV (m); gives the "
                                      "altitude.  The default is the agc UGV's (and the simulated one's).")
@click.option("--backend", type=click.Choice(["color", "aruco"]), default="color", show_default=True,
              help="Marker backend: two colour discs, or one ArUco tag (DICT_4X4_50).")
@click.option("--tag-size", "tag_size_m", type=click.FloatRange(min=0.001), default=0.10,
              show_default=True, help="ArUco backend: side of the tag's black square (m).")
@click.option("--frames", "max_frames", type=click.IntRange(min=1), default=None,
              help="Stop after this many frames (useful for cameras and streams).")
def track(source, csv_path, video_path, camera_path, colors_path, spacing_m, backend, tag_size_m, max_frames):
    """Track the UGV's markers in SOURCE (video file, camera index or stream URL).

    A file cut short (fewer frames decoded than it announces) is an error (exit 2)
    after the rows that could be decoded are written: a script must not take half a
    flight's poses for the whole."""
    summary = run_track(source, csv_path, video_path, camera_path, colors_path, spacing_m, backend,
                        tag_size_m, max_frames)
    n, announced = summary["frames"], summary.get("announced")
    click.echo(f"{n} frames" + (f" (of {announced} announced: truncated)" if announced else "")
               + f", markers found in {summary['found']}; wrote {csv_path}"
               + (f" and {video_path}" if video_path else ""))
    if announced:
        raise SourceError(f"{source}: the file announces {announced} frames but only {n} could "
                          f"be decoded (truncated or damaged?); {csv_path} has those {n} rows: "
                          "copy the file again from the camera, or re-encode it, to track the rest")
