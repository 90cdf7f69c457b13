"""``agc calibrate``: the UAV camera's intrinsics from chessboard views (OpenCV).

SOURCE is a folder of images, a glob pattern (``'shots/*.jpg'``), one image, or a
video file (frames sampled evenly).  ``--board CxR`` counts the board's *inner*
corners (a 10 x 7-square board is ``9x6``); ``--square`` is a square's side in metres
(it fixes the board poses' scale, not the intrinsics).  The result -- fx, fy, cx, cy
and the distortion k1, k2, p1, p2, k3 in pixels -- is written as a camera TOML file
(``ground.core.camera``) with the RMS reprojection error, which is also printed.
"""

from __future__ import annotations

import glob as globmod
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator

import click

from ground.errors import AgcError, ConfigError, SourceError

if TYPE_CHECKING:
    from ground.core.camera import CameraModel

IMAGE_EXTS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
VIDEO_EXTS = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".mjpeg"}
MIN_VIEWS = 3


class BoardSize(click.ParamType):
    """``CxR``: inner corners per row and per column of the chessboard (each >= 2)."""

    name = "CxR"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = str(value).lower().replace("*", "x").split("x")
        try:
            cols, rows = (int(p) for p in parts)
        except ValueError:
            self.fail(f"{value!r} is not a board size: give inner corners as COLSxROWS, "
                      "e.g. 9x6 for a board of 10 x 7 squares", param, ctx)
        if cols < 2 or rows < 2:
            self.fail(f"{value!r}: a board needs at least 2x2 inner corners", param, ctx)
        if cols == rows:
            # A square pattern is ambiguous under 90 degree rotations: OpenCV may number
            # the corners differently from view to view and ruin the calibration.
            self.fail(f"{value!r}: use a board with different corner counts per side "
                      "(e.g. 9x6), a square one is ambiguous", param, ctx)
        return cols, rows


@dataclass
class Calibration:
    """What ``calibrate_views`` found: the camera, its RMS error (px) and the views."""

    camera: "CameraModel"
    rms_px: float
    used: list[str]
    skipped: list[str]
    per_view_px: list[float] = field(default_factory=list)


def iter_source(source: str, max_frames: int = 40) -> Iterator[tuple[str, Any]]:
    """(name, BGR image) of every view in SOURCE (see the module docstring)."""
    import cv2
    p = Path(source)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_EXTS)
        if not files:
            raise SourceError(f"no images ({', '.join(sorted(IMAGE_EXTS))}) in folder {p}")
    elif any(ch in source for ch in "*?["):
        files = sorted(Path(f) for f in globmod.glob(source) if Path(f).suffix.lower() in IMAGE_EXTS)
        if not files:
            raise SourceError(f"no image matches {source!r}")
    elif not p.exists():
        raise SourceError(f"{source}: no such file or folder (give a folder of images, "
                          "a glob pattern in quotes, or a video file)")
    elif p.suffix.lower() in IMAGE_EXTS:
        files = [p]
    else:
        yield from _iter_video(source, max_frames)
        return
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise SourceError(f"{f}: cannot be read as an image")
        yield f.name, img


def _iter_video(source: str, max_frames: int) -> Iterator[tuple[str, Any]]:
    import cv2
    cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise SourceError(f"{source}: cannot be opened as an image or a video")
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        step = max(1, n // max_frames) if n > 0 else 1
        i = yielded = 0
        while yielded < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            if i % step == 0:
                yielded += 1
                yield f"frame {i}", frame
            i += 1
        if i == 0:
            raise SourceError(f"{source}: the video has no readable frames")
    finally:
        cap.release()


def find_corners(gray, board: tuple[int, int]):
    """Sub-pixel inner corners of the chessboard in a grey image, or None."""
    import cv2
    import numpy as np
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board, None, flags)
    if not found:
        return None
    # The refinement window must stay inside one square: half the smallest corner spacing.
    pts = corners.reshape(-1, 2)
    grid = pts.reshape(board[1], board[0], 2)
    spacing = min(np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
                  np.linalg.norm(np.diff(grid, axis=0), axis=2).min())
    win = int(max(2, min(11, spacing * 0.4)))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), crit)


def calibrate_views(views: Iterable[tuple[str, Any]], board: tuple[int, int],
                    square_m: float, fit_k3: bool = False) -> Calibration:
    """Calibrate from (name, BGR or grey image) views; AgcError if too few boards.

    k3 stays 0 unless ``fit_k3``: with views that do not reach the image corners (the
    usual case) a free k3 overfits and extrapolates wildly at the edges.
    """
    import cv2
    import numpy as np
    from ground.core.camera import CameraModel

    if not square_m > 0.0:
        raise ConfigError(f"--square must be > 0 m, got {square_m}")
    cols, rows = board
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    obj_pts, img_pts, used, skipped = [], [], [], []
    size = None
    for name, img in views:
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        hw = gray.shape[1], gray.shape[0]
        if size is None:
            size = hw
        elif hw != size:
            raise SourceError(f"{name} is {hw[0]}x{hw[1]} but the first view is "
                              f"{size[0]}x{size[1]}: calibrate one resolution at a time")
        corners = find_corners(gray, board)
        if corners is None:
            skipped.append(name)
            continue
        obj_pts.append(obj)
        img_pts.append(corners)
        used.append(name)
    if size is None:
        raise SourceError("the source has no images")
    if len(used) < MIN_VIEWS:
        raise AgcError(f"found a {cols}x{rows} board in only {len(used)} of "
                       f"{len(used) + len(skipped)} views; need at least {MIN_VIEWS} "
                       "(check --board counts inner corners, and show the whole board at "
                       "several tilts)")
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None,
                                                     flags=flags)
    per_view = []
    for o, i, r, t in zip(obj_pts, img_pts, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        # projectPoints gives (N, 1, 2), find_corners (N, 2): flatten both, or the
        # difference broadcasts to (N, N, 2) and every view looks hundreds of px off.
        err = proj.reshape(-1, 2) - np.asarray(i, dtype=np.float64).reshape(-1, 2)
        per_view.append(float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))))
    d = [float(c) for c in dist.ravel()[:5]] + [0.0] * max(0, 5 - dist.size)
    cam = CameraModel(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                      size[0], size[1], tuple(d), calibrated=True)
    return Calibration(cam, float(rms), used, skipped, per_view)


@click.command()
@click.argument("source")
@click.option("--board", type=BoardSize(), default="9x6", show_default=True, metavar="COLSxROWS",
              help="Inner corners of the chessboard, COLSxROWS (10 x 7 squares = 9x6).")
@click.option("--square", type=float, default=0.025, show_default=True,
              help="Side of one chessboard square in metres.")
@click.option("--out", "out", type=click.Path(dir_okay=False), default="camera.toml",
              show_default=True, help="Camera TOML file to write.")
@click.option("--max-frames", type=click.IntRange(MIN_VIEWS, 1000), default=40, show_default=True,
              help="For a video SOURCE: how many frames to sample, evenly spread.")
@click.option("--fit-k3/--no-fit-k3", default=False, show_default=True,
              help="Also fit the 6th-order radial term k3 (wide-angle lenses, views reaching the corners).")
def calibrate(source: str, board: tuple[int, int], square: float, out: str, max_frames: int,
              fit_k3: bool) -> None:
    """Calibrate the UAV camera from chessboard images or a video; write a camera TOML.

    SOURCE: a folder of images, a glob pattern in quotes ('shots/*.jpg'), an image
    or a video file.  Prints the RMS reprojection error (px).
    """
    from ground.core.camera import save_camera
    if not (square > 0.0 and math.isfinite(square)):
        raise click.BadParameter(f"must be a positive length in metres, got {square}",
                                 param_hint="--square")
    result = calibrate_views(iter_source(source, max_frames), board, square, fit_k3)
    cam = result.camera
    save_camera(cam, out, rms_px=round(result.rms_px, 4), views=len(result.used),
                board=f"{board[0]}x{board[1]}", square_m=square)
    click.echo(f"board found in {len(result.used)} of {len(result.used) + len(result.skipped)} views"
               + (f" (not in: {', '.join(result.skipped[:5])}{' ...' if len(result.skipped) > 5 else ''})"
                  if result.skipped else ""))
    click.echo(f"image {cam.width}x{cam.height}: fx {cam.fx:.2f}  fy {cam.fy:.2f}  "
               f"cx {cam.cx:.2f}  cy {cam.cy:.2f} px")
    click.echo("distortion k1 k2 p1 p2 k3: " + " ".join(f"{c:+.5f}" for c in cam.dist))
    worst = max(range(len(result.per_view_px)), key=result.per_view_px.__getitem__)
    click.echo(f"worst view: {result.used[worst]} ({result.per_view_px[worst]:.3f} px)")
    click.echo(f"RMS reprojection error: {result.rms_px:.3f} px")
    if result.rms_px > 1.0:
        click.echo("agc: warning: RMS error above 1 px: blurred or mis-detected views; "
                   "retake them or drop the worst", err=True)
    click.echo(f"wrote {out}")
