"""The servo law's signs (those of ground.core.frames), values, clamp and errors."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground.errors import ConfigError
from ground.core.servo import PointMassUav, ServoGains, servo_law, thrust_direction, tilt_of

G = ServoGains()


def test_zero_error_gives_level_attitude():
    assert servo_law((0.0, 0.0), (0.0, 0.0)) == (0.0, 0.0)


@pytest.mark.parametrize("e,roll_sign,pitch_sign", [
    ((0.3, 0.0), 0, +1),    # UGV ahead   -> pitch up (accelerate forward, +x)
    ((-0.3, 0.0), 0, -1),   # UGV behind  -> negative pitch
    ((0.0, 0.3), -1, 0),    # UGV left    -> negative roll (accelerate to +y)
    ((0.0, -0.3), +1, 0),   # UGV right   -> positive roll
])
def test_signs(e, roll_sign, pitch_sign):
    roll, pitch = servo_law(e, (0.0, 0.0))
    sign = lambda v: 0 if abs(v) < 1e-15 else (1 if v > 0 else -1)
    assert (sign(roll), sign(pitch)) == (roll_sign, pitch_sign)


def test_values_of_eq_22_23():
    # a = 1.5*0.2 + 3*0.05 = 0.45 m/s^2 forward; -0.3 + 3*0.02 = -0.24 m/s^2 to the left.
    roll, pitch = servo_law((0.2, -0.2), (0.05, 0.02))
    ux, uy = 0.45 / 9.81, -0.24 / 9.81
    assert roll == pytest.approx(math.asin(-uy))
    assert pitch == pytest.approx(math.asin(ux / math.cos(math.asin(-uy))))


def test_rate_term_damps():
    # Closing in on the UGV fast: the D term cancels the P term and reverses the pitch.
    assert servo_law((0.2, 0.0), (-0.2, 0.0))[1] < 0.0


@pytest.mark.parametrize("direction", [0.0, 0.7, 2.0, -2.5, math.pi])
def test_clamp_keeps_direction_and_limits_tilt(direction):
    e = (50.0 * math.cos(direction), 50.0 * math.sin(direction))
    roll, pitch = servo_law(e, (0.0, 0.0))
    assert tilt_of(roll, pitch) == pytest.approx(G.max_tilt, abs=1e-12)
    assert abs(roll) <= G.max_tilt + 1e-12 and abs(pitch) <= G.max_tilt + 1e-12
    ux, uy = thrust_direction(e, (0.0, 0.0))
    assert math.atan2(uy, ux) == pytest.approx(direction if direction != math.pi else math.pi)


def test_custom_tilt_limit():
    g = ServoGains(max_tilt=math.radians(5.0))
    roll, pitch = servo_law((10.0, 10.0), (1.0, 1.0), g)
    assert math.degrees(tilt_of(roll, pitch)) == pytest.approx(5.0)


finite = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(finite, finite, finite, finite)
def test_the_model_accelerates_as_the_law_asks(ex, ey, vx, vy):
    """Inverting eq. 22 with eq. 23 is exact: the paper's model (ground.core.frames,
    a = g (cos roll sin pitch, -sin roll) at U1 = m g) driven at the law's attitude
    accelerates by K1 e + K2 e_dot (clamped), in that direction."""
    roll, pitch = servo_law((ex, ey), (vx, vy))
    ux, uy = thrust_direction((ex, ey), (vx, vy))
    assert G.g * math.cos(roll) * math.sin(pitch) == pytest.approx(G.g * ux, abs=1e-9)
    assert -G.g * math.sin(roll) == pytest.approx(G.g * uy, abs=1e-9)
    a = (G.k1 * ex + G.k2 * vx, G.k1 * ey + G.k2 * vy)
    if math.hypot(*a) <= G.g * math.sin(G.max_tilt):
        assert (G.g * ux, G.g * uy) == pytest.approx(a, abs=1e-9)
    assert tilt_of(roll, pitch) <= G.max_tilt + 1e-12


def test_point_mass_moves_the_way_the_frames_say():
    uav = PointMassUav(tau=0.05)
    for _ in range(500):
        uav.step(0.001, 0.0, math.radians(5.0))       # positive pitch -> forward
    assert uav.vx > 0.0 and abs(uav.vy) < 1e-12
    uav = PointMassUav(tau=0.05)
    for _ in range(500):
        uav.step(0.001, math.radians(5.0), 0.0)       # positive roll -> right (-y)
    assert uav.vy < 0.0 and abs(uav.vx) < 1e-12
    with pytest.raises(ValueError):
        PointMassUav(tau=0.0)


def test_non_finite_input_raises():
    with pytest.raises(ValueError):
        servo_law((math.nan, 0.0), (0.0, 0.0))
    with pytest.raises(ValueError):
        servo_law((0.0, 0.0), (math.inf, 0.0))


@pytest.mark.parametrize("kw", [dict(k1=-1.0), dict(k2=math.nan), dict(max_tilt=0.0),
                                dict(max_tilt=math.radians(95)), dict(g=0.0), dict(k1="x")])
def test_bad_gains_give_config_errors(kw):
    with pytest.raises(ConfigError):
        ServoGains(**kw)
