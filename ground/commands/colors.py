"""``agc colors``: propose a marker's HSV range from a picture and write a colours TOML.

With ``--at X,Y`` the marker's pixels are the connected region around the point whose
hue is within a few units of the point's own (and saturated enough to be paint), inside
a window of ``--radius`` pixels; with ``--rect X,Y,W,H`` they are the saturated pixels
of the rectangle near its dominant hue.  The range is proposed by
``ground.vision.colors.propose_range`` (circular hue statistics, so red's wrap around
180 is handled).  ``--marker`` defaults to the one the hue looks like (red -> rc,
blue -> rh).  An existing ``--out`` file keeps the other marker's range.
"""

from __future__ import annotations

from pathlib import Path

import click

from ground.errors import AgcError, SourceError


class IntsType(click.ParamType):
    """Comma-separated integers, e.g. ``X,Y`` or ``X,Y,W,H``: the first two >= 0 (a
    pixel position), the others > 0 (sizes)."""

    def __init__(self, name: str, what: str, example: str, rule: str):
        self.name, self.what, self.example, self.rule = name, what, example, rule
        self.count = name.count(",") + 1

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = str(value).replace(" ", "").split(",")
        try:
            if len(parts) != self.count:
                raise ValueError
            vals = tuple(int(p) for p in parts)
        except ValueError:
            words = {2: "two", 4: "four"}.get(self.count, str(self.count))
            self.fail(f"{value!r} is not {self.what}: write {self.name} with {words} integers, "
                      f"e.g. {self.example}", param, ctx)
        if min(vals[:2]) < 0 or any(v <= 0 for v in vals[2:]):
            self.fail(f"{value!r}: {self.rule}", param, ctx)
        return vals


POINT = IntsType("X,Y", "a pixel position", "412,230", "pixel coordinates must be >= 0")
RECT = IntsType("X,Y,W,H", "a rectangle", "400,220,24,24", "need X, Y >= 0 and W, H > 0")


def marker_pixels(hsv, at=None, rect=None, radius: int = 20, hue_tol: int = 14, min_sat: int = 60):
    """HSV pixels (N x 3) of the marker at point ``at`` or inside ``rect``."""
    import cv2
    import numpy as np

    from ground.vision.colors import mean_hue

    H, W = hsv.shape[:2]
    if rect is not None:
        x, y, w, h = rect
        if x + w > W or y + h > H:
            raise AgcError(f"rectangle {x},{y},{w},{h} is outside the {W}x{H} image")
        region = hsv[y:y + h, x:x + w].reshape(-1, 3)
        sat = region[region[:, 1] >= min_sat]
        if len(sat) < 4:
            raise AgcError("no saturated (painted) pixels in the rectangle; draw it over the marker")
        h0 = mean_hue(sat[:, 0])
        dev = np.abs(((sat[:, 0].astype(float) - h0 + 90.0) % 180.0) - 90.0)
        return sat[dev <= hue_tol]
    if at is None:
        raise AgcError("give a point (--at) or a rectangle (--rect) on the marker")
    x, y = at
    if x >= W or y >= H:
        raise AgcError(f"point {x},{y} is outside the {W}x{H} image")
    seed = hsv[y, x]
    if seed[1] < min_sat:
        raise AgcError(f"the pixel at {x},{y} is not saturated enough to be marker paint "
                       f"(HSV {tuple(int(v) for v in seed)}); click on the marker itself")
    x0, y0, x1, y1 = max(0, x - radius), max(0, y - radius), min(W, x + radius + 1), min(H, y + radius + 1)
    win = hsv[y0:y1, x0:x1]
    dh = np.abs(((win[..., 0].astype(int) - int(seed[0]) + 90) % 180) - 90)
    mask = ((dh <= hue_tol) & (win[..., 1] >= min_sat)).astype(np.uint8)
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    lab = labels[y - y0, x - x0]
    px = win[labels == lab]
    return px


@click.command()
@click.argument("image", type=click.Path(dir_okay=False))
@click.option("--at", "at", type=POINT, help="A pixel on the marker (X,Y).")
@click.option("--rect", "rect", type=RECT, help="A rectangle over the marker (X,Y,W,H) instead of --at.")
@click.option("--marker", type=click.Choice(["auto", "rc", "rh"]), default="auto", show_default=True,
              help="Which marker: rc (red, axle) or rh (blue, head); auto = from the hue.")
@click.option("--radius", type=click.IntRange(min=2, max=200), default=20, show_default=True,
              help="With --at: search window half-size (px) around the point.")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Write/update this colours TOML (default: print the TOML).")
def colors(image, at, rect, marker, radius, out):
    """Propose an HSV range for a marker from the pixels around --at (or in --rect) of IMAGE."""
    import cv2
    from ground.vision.colors import (colors_to_toml, default_colors, hue_distance, load_colors, mean_hue,
                                      propose_range, save_colors)

    if (at is None) == (rect is None):
        raise click.UsageError("give exactly one of --at X,Y or --rect X,Y,W,H")
    if not Path(image).exists():
        raise SourceError(f"image {image} not found")
    img = cv2.imread(image, cv2.IMREAD_COLOR)
    if img is None:
        raise SourceError(f"cannot read image {image}: give a PNG or JPEG picture")
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    px = marker_pixels(hsv, at, rect, radius)
    rng = propose_range(px)
    if marker == "auto":
        h0 = mean_hue(px[:, 0])
        marker = "rc" if hue_distance(h0, 0.0) < hue_distance(h0, 112.0) else "rh"
    cfg = load_colors(out) if out and Path(out).exists() else default_colors()
    cfg = cfg.with_marker(marker, rng)
    name = {"rc": "red R_c", "rh": "blue R_h"}[marker]
    click.echo(f"{name}: {len(px)} pixels -> hue {rng.h_lo}..{rng.h_hi}"
               f"{' (wraps through 0)' if rng.wraps else ''}, saturation {rng.s_lo}..{rng.s_hi}, "
               f"value {rng.v_lo}..{rng.v_hi}")
    if out:
        save_colors(cfg, out)
        click.echo(f"wrote {out}")
    else:
        click.echo(colors_to_toml(cfg), nl=False)
