"""The UAV sensor-error model: seeded, the stated magnitudes, the autopilot flying on
its own estimate, the gimbal, and the scenario's [sensing] table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground.errors import ConfigError
from ground.sim.scenario import SensingConfig, load_scenario
from ground.sim.sensing import GaussMarkov, GaussMarkov2, Gimbal, UavSensing, sensing_enabled


def _series(proc, n, dt):
    return np.array([proc.at(k * dt) for k in range(n)])


def test_first_order_gauss_markov_has_its_sigma_and_correlation_time():
    x = _series(GaussMarkov(2.0, 5.0, np.random.default_rng(3)), 200_000, 0.1)
    assert np.std(x) == pytest.approx(2.0, rel=0.1)
    lag = 50  # 5 s = tau: correlation 1/e
    r = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.08)


def test_second_order_gauss_markov_wanders_metres_but_moves_centimetres_per_reading():
    dt = 0.1
    x = _series(GaussMarkov2(1.0, 60.0, np.random.default_rng(5)), 60_000, dt)  # 100 min
    assert 0.6 < np.std(x) < 1.4
    step = np.std(np.diff(x))
    assert step < 0.005  # sigma w dt = 1.7 mm per 0.1 s reading
    first = _series(GaussMarkov(1.0, 60.0, np.random.default_rng(5)), 60_000, dt)
    assert np.std(np.diff(first)) > 10 * step  # what the smooth model is for


def test_sensing_is_seeded_and_has_the_stated_bias_and_latency_range():
    cfg = SensingConfig()
    a, b, c = UavSensing(cfg, 1), UavSensing(cfg, 1), UavSensing(cfg, 2)
    assert a.bias == b.bias and a.video_latency_s == b.video_latency_s
    assert a.bias != c.bias
    for s in (a, c):
        assert math.hypot(s.bias[0], s.bias[1]) == pytest.approx(math.radians(0.5))
        assert abs(s.bias[2]) == pytest.approx(math.radians(1.0))
        assert 0.1 <= s.video_latency_s <= 0.2
    fixed = SensingConfig(video_latency_s=(0.13, 0.13))
    assert UavSensing(fixed, 7).video_latency_s == 0.13
    r1 = [a.attitude(k * 0.02, 0.0, 0.0, 0.0) for k in range(5)]
    r2 = [b.attitude(k * 0.02, 0.0, 0.0, 0.0) for k in range(5)]
    assert r1 == r2


def test_attitude_readings_are_truth_plus_bias_plus_noise_of_the_stated_sigma():
    s = UavSensing(SensingConfig(), 4)
    rolls = np.array([s.attitude(k * 0.02, 0.1, -0.05, 3.1)[0] for k in range(20_000)])
    assert np.mean(rolls) - 0.1 == pytest.approx(s.bias[0], abs=2e-4)
    assert np.std(rolls) == pytest.approx(math.radians(0.2), rel=0.05)
    yaw = s.attitude(0.0, 0.0, 0.0, math.pi - 1e-4)[2]
    assert -math.pi < yaw <= math.pi  # wrapped


def test_position_readings_carry_the_gps_and_baro_errors():
    cfg = SensingConfig(gps_noise_m=0.0, baro_noise_m=0.0, velocity_noise_m_s=0.0)
    s = UavSensing(cfg, 9)
    errs = np.array([[r.x - 1.0, r.y - 2.0, r.z - 3.0] for r in
                     (s.position(k * 0.1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)) for k in range(3000))])
    # Metre-level and wandering horizontally (not a constant), decimetres vertically.
    assert 0.05 < np.max(np.abs(errs[:, :2])) < 5.0
    assert np.ptp(errs[:, 0]) > 0.05
    assert np.max(np.abs(errs[:, 2])) < 1.5


def test_the_autopilot_flies_its_own_estimate():
    s = UavSensing(SensingConfig(), 3)
    r, p, y, z = s.autopilot_target(0.0, 0.0, 0.0, 0.5, 3.0)
    # Levelling the biased estimate tilts the airframe by minus the bias.
    assert (r, p) == (-s.bias[0], -s.bias[1])
    assert y == pytest.approx(0.5 - s.bias[2])
    assert z == pytest.approx(3.0 - s.baro_drift.at(0.0))


def test_gimbal_keeps_the_camera_level_but_for_its_lag():
    g = Gimbal(lag_s=0.02)
    for _ in range(100):
        g.step(0.01, 0.2, -0.1)  # a steady 11 degree roll
    assert max(abs(a) for a in g.camera_tilt) < 1e-6
    g.step(0.01, 0.3, -0.1)  # a sudden change: the camera sees part of it, for a moment
    assert 0.0 < g.camera_tilt[0] < 0.1


def test_sensing_is_on_by_default_through_mavlink_only():
    sc = load_scenario("paper")
    assert sc.sensing.model == "auto"
    assert sensing_enabled(sc, "mavlink") and not sensing_enabled(sc, "inprocess")
    sc.sensing.model = "errors"
    assert sensing_enabled(sc, "inprocess")
    sc.sensing.model = "truth"
    assert not sensing_enabled(sc, "mavlink")


@pytest.mark.parametrize("text, key", [
    ("[sensing]\nattitude_noise = 0.3\n", "sensing.attitude_noise"),
    ("[sensing]\nmodel = \"exact\"\n", "sensing.model"),
    ("[sensing]\nvideo_latency_s = [0.3, 0.1]\n", "sensing.video_latency_s"),
    ("[sensing]\ngps_sigma_m = -1.0\n", "sensing.gps_sigma_m"),
    ("[camera]\ngimbal = 1\n", "camera.gimbal"),
])
def test_scenario_sensing_errors_name_the_key(tmp_path, text, key):
    p = tmp_path / "s.toml"
    p.write_text('extends = "paper"\n' + text)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_scenario(p)


def test_scenario_sets_the_sensing_and_the_gimbal(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('extends = "paper"\n[sensing]\nmodel = "errors"\ngps_sigma_m = 2.0\n'
                 'video_latency_s = [0.12, 0.12]\n[camera]\ngimbal = true\n')
    sc = load_scenario(p)
    assert sc.sensing.model == "errors" and sc.sensing.gps_sigma_m == 2.0
    assert sc.sensing.video_latency_s == (0.12, 0.12) and sc.camera.gimbal
