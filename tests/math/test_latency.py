"""The video latency estimator (ground.core.latency) on synthetic flights of known
delay, its building blocks, and the tilt-bias estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground.core.camera import CameraModel
from ground.core.frames import body_to_level, rotate_body_to_level
from ground.core.latency import LatencyEstimator, refine_minimum, second_difference
from ground.core.tiltbias import TiltBiasEstimator, tilt_acceleration

CAM = CameraModel(320.0, 320.0, 319.5, 239.5, 640, 480, (0.0,) * 5, calibrated=True)


def test_batch_rotation_is_body_to_level():
    rng = np.random.default_rng(0)
    r, p = rng.uniform(-0.6, 0.6, 20), rng.uniform(-0.6, 0.6, 20)
    v = rng.normal(size=(20, 3))
    got = rotate_body_to_level(r, p, v)
    for k in range(20):
        assert np.allclose(got[k], body_to_level(r[k], p[k]) @ v[k])


def test_second_difference_cancels_constant_velocity_on_uneven_times():
    t = np.cumsum(np.random.default_rng(1).uniform(0.03, 0.04, 40))
    y = np.stack([2.0 + 0.3 * t, -1.0 * t], axis=1)
    assert np.allclose(second_difference(t, y, 3), 0.0, atol=1e-12)
    bumped = y.copy()
    bumped[20, 0] += 0.01
    assert abs(second_difference(t, bumped, 3)[20 - 3, 0]) == pytest.approx(0.01)


def test_refine_minimum_finds_a_parabola_vertex_between_grid_points():
    taus = np.arange(0.0, 0.3, 0.001)
    tau, a, interior = refine_minimum(taus, 5.0 + 40.0 * (taus - 0.1234) ** 2)
    assert tau == pytest.approx(0.1234, abs=1e-6) and a == pytest.approx(40.0) and interior
    _, _, interior = refine_minimum(taus, (taus - 0.5) ** 2)  # beyond the grid
    assert not interior


def _fly(delay, seconds=12.0, amp_deg=4.0, att_noise_deg=0.2, att_hz=50.0, seed=0,
         att_latency=0.03):
    """A UAV swinging in roll and pitch (``amp_deg`` and half of it, at 0.4-1.9 Hz: the
    tilts of the paper scenario's manoeuvres) over two markers moving slowly on the ground,
    filmed at 30 fps with ``delay`` between exposure and stamp; returns the estimate."""
    rng = np.random.default_rng(seed)
    a = math.radians(amp_deg)

    def att(t):
        return (a * math.sin(2 * math.pi * 0.7 * t) + 0.5 * a * math.sin(2 * math.pi * 1.9 * t + 1),
                a * math.sin(2 * math.pi * 0.4 * t + 2) + 0.5 * a * math.sin(2 * math.pi * 1.3 * t))

    est = LatencyEstimator(CAM)
    at, ar, ap = [], [], []
    step = 0.01
    att_every = max(1, round(1.0 / att_hz / step))
    sig = math.radians(att_noise_deg)
    last = None
    for k in range(int(seconds / step)):
        t = k * step
        if k % att_every == 0:
            r, p = att(t)
            at.append(t)
            ar.append(r + rng.normal(0, sig))
            ap.append(p + rng.normal(0, sig))
        if k % 3 == 0 or k % 10 == 5:  # uneven frame spacing around 30 fps
            z = 3.0
            r, p = att(t)
            pts = [(0.3 + 0.01 * t, -0.2 + 0.05 * math.sin(0.3 * t)), (0.5 + 0.01 * t, -0.2)]
            px = [np.array(CAM.level_to_pixel(x, y, z, r, p)) + rng.normal(0, 0.3, 2)
                  for x, y in pts]
            est.add_frame(t + delay, px, z + rng.normal(0, 0.05))
        if k % 25 == 0:
            tt = np.array(at)
            seen = tt <= t - att_latency  # what has reached the ground by now
            keep = slice(max(0, int(seen.sum()) - 200), int(seen.sum()))
            last = est.update(tt[keep], np.array(ar)[keep], np.array(ap)[keep])
    return last


@pytest.mark.parametrize("delay", [0.02, 0.137, 0.31])
def test_the_estimate_finds_a_known_delay(delay):
    e = _fly(delay)
    assert e is not None and e.trusted
    assert e.delay_s == pytest.approx(delay, abs=0.003)
    assert e.std_s < 0.004


def test_the_estimate_does_not_snap_to_the_attitude_sample_grid():
    # 50 Hz attitude: a naive interpolation would pull the delay to a multiple of
    # 20 ms off the truth; 0.11 s sits mid-way between such points.
    e = _fly(0.11, att_hz=50.0, seed=3)
    assert e.delay_s == pytest.approx(0.11, abs=0.003)


def test_without_tilt_there_is_nothing_to_trust():
    e = _fly(0.15, amp_deg=0.0, att_noise_deg=0.2)
    assert e is not None and not e.trusted


def test_frames_after_a_gap_start_a_new_run():
    est = LatencyEstimator(CAM, max_gap_s=0.15)
    for k in range(10):
        est.add_frame(k * 0.033, [(320.0, 240.0), (330.0, 240.0)], 3.0)
    est.add_frame(1.0, [(320.0, 240.0), (330.0, 240.0)], 3.0)
    assert len(est._t) == 1


def test_tilt_bias_is_recovered_from_tilt_against_velocity():
    rng = np.random.default_rng(2)
    bias = (math.radians(0.3), math.radians(-0.4))
    est = TiltBiasEstimator(window_s=20.0)
    vx = vy = 0.0
    dt = 0.02
    for k in range(int(40 / dt)):
        t = k * dt
        # True tilts: a manoeuvre, then a hover; velocity integrates their acceleration.
        roll = math.radians(3.0) * math.sin(0.5 * t)
        pitch = math.radians(4.0) * math.sin(0.3 * t + 1.0)
        est.add(t, roll + bias[0] + rng.normal(0, 0.0035), pitch + bias[1] + rng.normal(0, 0.0035),
                vx + rng.normal(0, 0.05), vy + rng.normal(0, 0.05))
        ax, ay = tilt_acceleration(roll, pitch)
        vx += ax * dt
        vy += ay * dt
    assert est.bias is not None
    assert est.bias[0] == pytest.approx(bias[0], abs=math.radians(0.05))
    assert est.bias[1] == pytest.approx(bias[1], abs=math.radians(0.05))


def test_tilt_bias_waits_for_a_full_window():
    est = TiltBiasEstimator(window_s=10.0)
    for k in range(400):
        est.add(k * 0.02, 0.01, 0.0, 0.0, 0.0)
    assert est.bias is None
