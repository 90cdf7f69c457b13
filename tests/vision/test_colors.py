"""Colour configuration: TOML round trip, hue wrap, proposals and the agc colors command."""

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.errors import ConfigError
from ground.vision.colors import (PAINT_RC_BGR, PAINT_RH_BGR, ColorConfig, HSVRange, default_colors,
                                  load_colors, propose_range, save_colors)
from ground.vision.synthetic import CONDITIONS, SyntheticCamera


def test_toml_round_trip(tmp_path):
    cfg = ColorConfig(rc=HSVRange(172, 9, 80, 250, 40, 255), rh=HSVRange(98, 127, 70, 255, 30, 240))
    p = tmp_path / "colors.toml"
    save_colors(cfg, p)
    assert load_colors(p) == cfg
    assert "h = [172, 9]" in p.read_text()


def test_partial_file_keeps_defaults(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[rh]\nh = [95, 130]\n")
    cfg = load_colors(p)
    assert cfg.rh.h_lo == 95 and cfg.rh.s_lo == default_colors().rh.s_lo
    assert cfg.rc == default_colors().rc


@pytest.mark.parametrize("text,match", [
    ("[rc]\nh = [10]\n", "two integers"),
    ("[rc]\nh = [10, 300]\n", "0..179"),
    ("[rc]\nhue = [1, 2]\n", "unknown keys"),
    ("[green]\nh = [1, 2]\n", "unknown tables"),
    ("[rc\n", "not valid TOML"),
    ("[rc]\ns = [200, 100]\n", "low <= high"),
    ("[rc]\nh = [100, 10]\n", r"bad\.toml: \[rc\]: wrapping hue range 100\.\.10 is too wide"),
])
def test_malformed_files(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_colors(p)


def test_missing_file():
    with pytest.raises(ConfigError, match="not found"):
        load_colors("/nonexistent/colors.toml")


def _hsv(bgr):
    return cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0]


def test_wrap_handling_matches_two_sided_test():
    """The single-inRange trick for a wrapping range equals the plain two-sided test on every hue."""
    rng = HSVRange(165, 14, 50, 255, 50, 255)
    swap, lo, hi = rng.cv_bounds()
    assert swap and rng.wraps
    hsv = np.stack(np.meshgrid(np.arange(180), [200], [200]), -1).reshape(-1, 1, 3).astype(np.uint8)
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    got = cv2.inRange(cv2.cvtColor(bgr, cv2.COLOR_RGB2HSV), lo, hi).ravel() > 0
    true_h = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)[:, 0, 0]
    want = np.array([rng.contains(int(h), 200, 200) for h in true_h])
    assert (got == want).all()


def test_defaults_take_paint_and_reject_near_colours():
    from ground.vision.synthetic import DISTRACTOR_BGR
    cfg = default_colors()
    for gain in (0.7, 1.0, 1.1):
        rc = _hsv([min(255, int(c * gain)) for c in PAINT_RC_BGR])
        rh = _hsv([min(255, int(c * gain)) for c in PAINT_RH_BGR])
        assert cfg.rc.contains(*map(int, rc)) and cfg.rh.contains(*map(int, rh))
    for bgr in DISTRACTOR_BGR.values():
        h = tuple(map(int, _hsv(bgr)))
        assert not cfg.rc.contains(*h) and not cfg.rh.contains(*h)


def test_propose_red_wraps_blue_does_not():
    red = np.array([[178, 200, 200], [2, 210, 190], [1, 190, 220], [177, 205, 210]] * 5, np.uint8)
    r = propose_range(red)
    assert r.wraps and r.contains(179, 200, 200) and r.contains(3, 200, 200) and not r.contains(20, 200, 200)
    blue = np.array([[110, 200, 200], [114, 210, 190], [112, 190, 220]] * 5, np.uint8)
    b = propose_range(blue)
    assert not b.wraps and b.contains(112, 200, 200) and not b.contains(90, 200, 200)


@pytest.fixture
def picture(tmp_path):
    cam = SyntheticCamera(640, 480, CONDITIONS["noise4"], seed=7)
    frame, truth = cam.render((300.4, 200.2), (318.6, 200.2))
    p = tmp_path / "frame.png"
    cv2.imwrite(str(p), frame)
    return p, truth


def test_colors_command_writes_and_updates(tmp_path, picture):
    img, truth = picture
    out = tmp_path / "colors.toml"
    r = CliRunner().invoke(cli, ["colors", str(img), "--at", "300,200", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "red R_c" in r.output and "wraps" in r.output
    cfg = load_colors(out)
    assert cfg.rc.wraps and cfg.rh == default_colors().rh
    x, y = int(truth.rh[0]) - 3, int(truth.rh[1]) - 3
    r = CliRunner().invoke(cli, ["colors", str(img), "--rect", f"{x},{y},6,6", "--out", str(out)])
    assert r.exit_code == 0, r.output
    cfg2 = load_colors(out)
    assert cfg2.rc == cfg.rc and cfg2.rh != default_colors().rh and not cfg2.rh.wraps
    # The proposed ranges still track the markers of the picture.
    from ground.vision import make_tracker
    det = make_tracker("color", cfg2).update(cv2.imread(str(img)))
    assert det.found


@pytest.mark.parametrize("args,match", [
    (["--at", "3;4"], "is not a pixel position"),
    (["--at", "-3,4"], ">= 0"),
    (["--rect", "1,2,3"], "is not a rectangle"),
    (["--rect", "1,2,0,5"], "W, H > 0"),
    ([], "exactly one of"),
])
def test_colors_bad_arguments(picture, args, match):
    img, _ = picture
    r = CliRunner().invoke(cli, ["colors", str(img)] + args)
    assert r.exit_code == 2 and match in r.output


def test_colors_errors(picture):
    img, _ = picture
    r = CliRunner().invoke(cli, ["colors", "/nonexistent.png", "--at", "1,1"])
    assert r.exit_code != 0 and "not found" in str(r.exception)
    r = CliRunner().invoke(cli, ["colors", str(img), "--at", "5,5"])  # ground, not paint
    assert r.exit_code != 0 and "not saturated" in str(r.exception)
    r = CliRunner().invoke(cli, ["colors", str(img), "--at", "5000,5"])
    assert r.exit_code != 0 and "outside" in str(r.exception)
