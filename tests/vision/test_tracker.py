"""Colour tracker against synthetic frames with exact ground truth."""

import math

import numpy as np
import pytest

from ground.vision import Detection, make_tracker
from ground.vision.colors import ColorConfig, HSVRange
from ground.vision.synthetic import CONDITIONS, SyntheticCamera, sequence, trajectory

# 1280x720 for every condition; 640x480 (smaller discs) for the harder ones.
CASES = [(name, 1280, 720) for name in CONDITIONS] + [
    (name, 640, 480) for name in ("noise12", "blur", "jpeg50", "distractors")]


def _run(tracker, frames):
    errs, misses, n = [], 0, 0
    for frame, truth in frames:
        det = tracker.update(frame)
        assert isinstance(det, Detection)
        if not truth.visible:
            continue
        n += 1
        if not det.found:
            misses += 1
            continue
        errs += [math.dist(det.rc, truth.rc), math.dist(det.rh, truth.rh)]
    return np.array(errs), misses, n


@pytest.mark.parametrize("name,w,h", CASES)
def test_accuracy_and_no_miss(name, w, h):
    tracker = make_tracker("color")
    errs, misses, n = _run(tracker, sequence(40, w, h, name, kind="loop", seed=5))
    assert n == 40 and misses == 0
    assert errs.mean() <= 0.3, f"{name} {w}x{h}: mean error {errs.mean():.3f} px"
    assert errs.max() <= 1.0
    # Once acquired, the markers are followed in their ROIs: one acquisition only.
    assert tracker.acquisitions == 1


def test_subpixel_beats_threshold_centroid():
    """The coverage-weighted centroid is several times more accurate than the mask's."""
    frames = list(sequence(30, 1280, 720, "noise4", seed=2))
    e_sub, _, _ = _run(make_tracker("color"), frames)
    e_bin, _, _ = _run(make_tracker("color", subpixel=False), frames)
    assert e_sub.mean() < 0.5 * e_bin.mean()


def test_acquisition_anywhere_in_the_frame():
    """Every frame a new, independent position and heading: acquisition alone finds them."""
    tracker = make_tracker("color")
    for frame, truth in sequence(25, 1280, 720, "noise12", kind="static", seed=9):
        tracker.reset()
        det = tracker.update(frame)
        assert det.found and det.acquired
        assert math.dist(det.rc, truth.rc) < 0.3 and math.dist(det.rh, truth.rh) < 0.3


def test_reacquisition_after_leaving_and_reentering():
    tracker = make_tracker("color")
    seen_lost = False
    found_after = 0
    for frame, truth in sequence(80, 640, 480, "noise4", kind="exit", seed=1):
        det = tracker.update(frame)
        if not truth.visible_rc and not truth.visible_rh:
            # Out of the frame: nothing is reported as found.
            assert not det.found and det.reason
            seen_lost = True
        elif truth.visible:
            if seen_lost:
                found_after += 1
            assert det.found
            assert math.dist(det.rc, truth.rc) < 0.5 and math.dist(det.rh, truth.rh) < 0.5
    assert seen_lost and found_after > 10


def test_distractor_close_to_markers_is_not_taken():
    """An orange and a purple disc one radius from the markers, plus near colours around."""
    cam = SyntheticCamera(1280, 720, CONDITIONS["distractors"], seed=4)
    tracker = make_tracker("color")
    for rc, rh in trajectory(30, 1280, 720, cam.spacing, "loop", seed=4):
        frame, truth = cam.render(rc, rh)
        det = tracker.update(frame)
        assert det.found
        assert math.dist(det.rc, truth.rc) < 0.3 and math.dist(det.rh, truth.rh) < 0.3


def test_largest_blob_not_mask_moments():
    """A stray cluster of red pixels far away does not move R_c (whole-mask moments would)."""
    cam = SyntheticCamera(1280, 720, CONDITIONS["clean"], seed=3)
    frame, truth = cam.render((400.3, 300.6), (436.0, 300.6))
    frame[600:604, 1100:1104] = (40, 40, 220)  # 16 stray red pixels
    det = make_tracker("color").update(frame)
    assert det.found and math.dist(det.rc, truth.rc) < 0.1


def test_quality_flags_inconsistent_pair_distance():
    cam = SyntheticCamera(1280, 720, CONDITIONS["clean"], seed=3)
    tracker = make_tracker("color")
    for i in range(8):
        frame, _ = cam.render((400.0 + 2 * i, 300.0), (436.0 + 2 * i, 300.0))
        det = tracker.update(frame)
    assert det.found and det.quality > 0.9 and det.reason is None
    # The blue marker jumps to twice the usual distance: found, but flagged.
    frame, truth = cam.render((416.0, 300.0), (488.0, 300.0))
    det = tracker.update(frame)
    assert det.found and math.dist(det.rh, truth.rh) < 0.2
    assert det.quality < 0.5 and "distance" in det.reason


def test_marker_cut_by_the_image_border_lowers_quality():
    cam = SyntheticCamera(640, 480, CONDITIONS["clean"], seed=3)
    frame, _ = cam.render((300.0, 200.0), (318.0, 200.0))
    assert make_tracker("color").update(frame).quality == 1.0
    frame, _ = cam.render((621.0, 200.0), (637.5, 200.0))  # blue disc half outside
    det = make_tracker("color").update(frame)
    assert det.found and det.quality <= 0.3 and "border" in det.reason


def test_disc_coverage_is_exact():
    """The synthetic discs' coverage has the disc's area and its centroid at the centre."""
    from ground.vision.synthetic import disc_coverage
    for cx, cy, r in ((10.37, 12.81, 5.0), (20.5, 20.0, 9.3), (15.02, 14.99, 2.6)):
        cov = disc_coverage(cx, cy, r, 0, 0, 40, 40).astype(np.float64)
        ys, xs = np.indices(cov.shape)
        assert cov.sum() == pytest.approx(math.pi * r * r, rel=2e-3)
        assert (cov * xs).sum() / cov.sum() == pytest.approx(cx, abs=5e-3)
        assert (cov * ys).sum() / cov.sum() == pytest.approx(cy, abs=5e-3)


def test_nothing_in_view():
    frame = np.full((480, 640, 3), 128, np.uint8)
    det = make_tracker("color").update(frame)
    assert not det.found and det.rc is None and det.rh is None and det.quality == 0.0
    assert "not found" in det.reason


def test_custom_colors_swap_markers():
    """Configured ranges are what is tracked: swapping the two ranges swaps the markers."""
    base = ColorConfig()
    swapped = ColorConfig(rc=base.rh, rh=base.rc)
    cam = SyntheticCamera(640, 480, CONDITIONS["clean"], seed=1)
    frame, truth = cam.render((300.2, 200.7), (318.4, 200.7))
    det = make_tracker("color", swapped).update(frame)
    assert det.found and math.dist(det.rc, truth.rh) < 0.2 and math.dist(det.rh, truth.rc) < 0.2


def test_bad_frame_is_an_error():
    with pytest.raises(ValueError):
        make_tracker("color").update(np.zeros((10, 10), np.uint8))


def test_unknown_backend():
    from ground.errors import ConfigError
    with pytest.raises(ConfigError, match="color, aruco"):
        make_tracker("sift")
