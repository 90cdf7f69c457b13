"""Marker colours: HSV ranges for the red axle marker R_c and the blue head marker R_h.

Hue, saturation and value are in OpenCV's 8-bit HSV units: hue 0..179 (degrees / 2),
saturation and value 0..255.  A hue range whose ``h_lo`` is greater than its ``h_hi``
wraps through 0: red, whose hue straddles 0/180, is written ``h_lo = 170, h_hi = 10``.

The trackers never test a wrapping range with two ``inRange`` calls: a wrapping range
is evaluated on the image converted with R and B swapped (``COLOR_RGB2HSV`` on a BGR
image), which reflects the hue circle (h -> 120 - h, modulo 180) and turns the red
range into a contiguous one around 120 (see ``HSVRange.cv_bounds``).

Colour files are TOML::

    [rc]            # red, wheel-axle centre
    h = [170, 10]   # hue low, high (wraps when low > high)
    s = [90, 255]
    v = [50, 255]

    [rh]            # blue, head
    h = [100, 126]
    s = [90, 255]
    v = [45, 255]

The defaults detect the contract's marker paint (BGR red (40, 40, 220), blue
(220, 80, 30)) under sensor noise, blur, JPEG artefacts and gains of 0.7..1.1, and
reject orange, magenta, purple and cyan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ground.errors import ConfigError
from ground.infra.tomlfile import read_toml

#: The marker paint of the contract (BGR), used by the renderer and the synthetic frames.
PAINT_RC_BGR = (40, 40, 220)
PAINT_RH_BGR = (220, 80, 30)

MARKERS = ("rc", "rh")


@dataclass(frozen=True)
class HSVRange:
    """One marker's HSV box in OpenCV units (hue 0..179, wrapping when h_lo > h_hi)."""

    h_lo: int
    h_hi: int
    s_lo: int = 90
    s_hi: int = 255
    v_lo: int = 50
    v_hi: int = 255

    def __post_init__(self) -> None:
        for name, val, top in (("h_lo", self.h_lo, 179), ("h_hi", self.h_hi, 179),
                               ("s_lo", self.s_lo, 255), ("s_hi", self.s_hi, 255),
                               ("v_lo", self.v_lo, 255), ("v_hi", self.v_hi, 255)):
            if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or not 0 <= val <= top:
                raise ConfigError(f"HSV bound {name} = {val!r} must be an integer in 0..{top}")
        if self.s_lo > self.s_hi or self.v_lo > self.v_hi:
            raise ConfigError(f"HSV range {self}: saturation and value need low <= high")
        if self.wraps and (self.h_lo <= 120 or self.h_hi > 120):
            # cv_bounds' one inRange needs it; checked here so a colour file is refused
            # when it is read, naming the file, not when a tracker is built.
            raise ConfigError(f"wrapping hue range {self.h_lo}..{self.h_hi} is too wide: "
                              "a range through 0 must keep h_lo > 120 and h_hi <= 120")

    @property
    def wraps(self) -> bool:
        """True when the hue range straddles 0/180 (red)."""
        return self.h_lo > self.h_hi

    def cv_bounds(self) -> tuple[bool, np.ndarray, np.ndarray]:
        """``(swap_rb, lower, upper)`` for a single ``cv2.inRange`` call.

        When ``swap_rb`` is true the image must be converted with ``COLOR_RGB2HSV``
        (a BGR image read as RGB): that reflects hue as h' = (120 - h) mod 180, which
        maps a range wrapping through 0 onto a contiguous one (a wrapping range keeps
        h_lo > 120 and h_hi <= 120, checked on construction: true of any sensible red).
        """
        if not self.wraps:
            lo = np.array([self.h_lo, self.s_lo, self.v_lo], np.uint8)
            hi = np.array([self.h_hi, self.s_hi, self.v_hi], np.uint8)
            return False, lo, hi
        lo = np.array([120 - self.h_hi, self.s_lo, self.v_lo], np.uint8)
        hi = np.array([300 - self.h_lo, self.s_hi, self.v_hi], np.uint8)
        return True, lo, hi

    def contains(self, h: int, s: int, v: int) -> bool:
        """Whether one HSV triple (OpenCV units) lies inside the box (hue wrap aware)."""
        hue_ok = (self.h_lo <= h <= self.h_hi) if not self.wraps else (h >= self.h_lo or h <= self.h_hi)
        return hue_ok and self.s_lo <= s <= self.s_hi and self.v_lo <= v <= self.v_hi

    def to_dict(self) -> dict:
        return {"h": [int(self.h_lo), int(self.h_hi)], "s": [int(self.s_lo), int(self.s_hi)],
                "v": [int(self.v_lo), int(self.v_hi)]}


@dataclass(frozen=True)
class ColorConfig:
    """HSV ranges for both markers: ``rc`` (red, axle centre) and ``rh`` (blue, head)."""

    rc: HSVRange = field(default_factory=lambda: HSVRange(168, 12, 90, 255, 50, 255))
    rh: HSVRange = field(default_factory=lambda: HSVRange(100, 126, 90, 255, 45, 255))

    def get(self, marker: str) -> HSVRange:
        if marker not in MARKERS:
            raise ConfigError(f"unknown marker {marker!r}: use 'rc' (red) or 'rh' (blue)")
        return getattr(self, marker)

    def with_marker(self, marker: str, rng: HSVRange) -> "ColorConfig":
        self.get(marker)
        return replace(self, **{marker: rng})

    def to_dict(self) -> dict:
        return {"rc": self.rc.to_dict(), "rh": self.rh.to_dict()}


def default_colors() -> ColorConfig:
    """The default ranges, tuned on the contract's marker paint."""
    return ColorConfig()


def _range_from_table(table: object, marker: str, where: str) -> HSVRange:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [{marker}] must be a table with keys h, s, v")
    unknown = set(table) - {"h", "s", "v"}
    if unknown:
        raise ConfigError(f"{where}: [{marker}] has unknown keys {sorted(unknown)}; allowed: h, s, v")
    defaults = default_colors().get(marker).to_dict()
    vals = []
    for key in ("h", "s", "v"):
        pair = table.get(key, defaults[key])
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in pair)):
            raise ConfigError(f"{where}: [{marker}].{key} must be a list of two integers "
                              f"[low, high], got {pair!r}")
        vals.extend(pair)
    try:
        return HSVRange(*vals)
    except ConfigError as exc:
        raise ConfigError(f"{where}: [{marker}]: {exc}") from None


def colors_from_dict(data: dict, where: str = "colours") -> ColorConfig:
    """Build a ColorConfig from a parsed TOML document; missing markers keep defaults."""
    unknown = set(data) - set(MARKERS)
    if unknown:
        raise ConfigError(f"{where}: unknown tables {sorted(unknown)}; allowed: [rc], [rh]")
    cfg = default_colors()
    for marker in MARKERS:
        if marker in data:
            cfg = cfg.with_marker(marker, _range_from_table(data[marker], marker, where))
    return cfg


def load_colors(path: str | Path) -> ColorConfig:
    """Read a colours TOML file; ConfigError with the reason when missing or malformed."""
    p = Path(path)
    data, _ = read_toml(p, "colour", f"create one with `agc colors IMAGE --at X,Y --out {p}`")
    return colors_from_dict(data, where=str(p))


def colors_to_toml(cfg: ColorConfig) -> str:
    """The TOML text of ``cfg`` (inline [low, high] pairs, one table per marker)."""
    out = []
    for marker, label in (("rc", "red, wheel-axle centre"), ("rh", "blue, head")):
        d = cfg.get(marker).to_dict()
        out.append(f"[{marker}]  # {label}")
        out.extend(f"{k} = [{d[k][0]}, {d[k][1]}]" for k in ("h", "s", "v"))
        out.append("")
    return "\n".join(out)


def save_colors(cfg: ColorConfig, path: str | Path) -> None:
    """Write ``cfg`` as TOML (overwrites ``path``)."""
    p = Path(path)
    header = ("# agc marker colours, OpenCV HSV units: hue 0..179 (wraps when low > high),\n"
              "# saturation and value 0..255.  rc = red axle marker, rh = blue head marker.\n")
    try:
        p.write_text(header + colors_to_toml(cfg), encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write colour file {p}: {exc.strerror}") from None


def hue_distance(a: float, b: float) -> float:
    """Circular distance between two OpenCV hues (units of 2 degrees, period 180)."""
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def mean_hue(hues: np.ndarray) -> float:
    """Circular mean of OpenCV hues (0..179, period 180), in [0, 180)."""
    ang = np.asarray(hues, dtype=float) * (2.0 * math.pi / 180.0)
    mean = math.atan2(float(np.sin(ang).mean()), float(np.cos(ang).mean()))
    return (mean * 180.0 / (2.0 * math.pi)) % 180.0


def propose_range(hsv_pixels: np.ndarray, margin_h: int = 6, margin_sv: int = 30,
                  coverage: float = 0.95) -> HSVRange:
    """Propose an HSV box from marker pixels (N x 3 uint8, OpenCV HSV).

    Hue is summarised on the circle (circular mean, then the ``coverage`` quantile of the
    circular deviations), so a red sample straddling 0/180 gives a wrapping range; the
    box is widened by ``margin_h`` hue units and ``margin_sv`` in saturation and value
    (lower bounds only: brighter and more saturated is still the marker).
    """
    px = np.asarray(hsv_pixels).reshape(-1, 3).astype(float)
    if len(px) < 4:
        raise ConfigError("too few marker pixels to propose a colour range; pick a larger region")
    h0 = mean_hue(px[:, 0])
    dev = np.abs(((px[:, 0] - h0 + 90.0) % 180.0) - 90.0)
    half = float(np.quantile(dev, coverage)) + margin_h
    half = min(max(half, 4.0), 29.0)
    lo = int(math.floor(h0 - half)) % 180
    hi = int(math.ceil(h0 + half)) % 180
    s_lo = int(max(0, np.quantile(px[:, 1], 1.0 - coverage) - margin_sv))
    v_lo = int(max(0, np.quantile(px[:, 2], 1.0 - coverage) - margin_sv))
    return HSVRange(lo, hi, s_lo, 255, v_lo, 255)
