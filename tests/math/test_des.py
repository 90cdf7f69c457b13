"""DES: hand-computed sequences, the paper's literal initialisation, ramps, the angle
channel across +-pi, the time-based bank on irregular intervals, gaps and loss."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground.core.des import DES, AngleDES, DESBank, DESParams
from ground.errors import ConfigError
from ground.core.frames import wrap_angle

PI = math.pi


def test_hand_computed_sequence():
    f = DES(0.5, 0.5)
    assert f.update(1.0) == 1.0 and f.trend == 0.0
    assert f.update(3.0) == 3.0 and f.trend == 2.0          # S = m_2, b = m_2 - m_1
    # S_3 = .5*4 + .5*(3 + 2) = 4.5;  b_3 = .5*(4.5 - 3) + .5*2 = 1.75
    assert f.update(4.0) == pytest.approx(4.5) and f.trend == pytest.approx(1.75)
    # S_4 = .5*8 + .5*(4.5 + 1.75) = 7.125;  b_4 = .5*(7.125 - 4.5) + .5*1.75 = 2.1875
    assert f.update(8.0) == pytest.approx(7.125) and f.trend == pytest.approx(2.1875)
    assert f.predict(2) == pytest.approx(7.125 + 2 * 2.1875)
    assert f.predict(0.5) == pytest.approx(7.125 + 0.5 * 2.1875)


def test_hand_computed_sequence_uneven_parameters():
    f = DES(0.8, 0.1)
    for m in (2.0, 2.0):
        f.update(m)
    # S_3 = .8*3 + .2*(2 + 0) = 2.8;  b_3 = .1*0.8 + .9*0 = 0.08
    assert f.update(3.0) == pytest.approx(2.8) and f.trend == pytest.approx(0.08)
    # S_4 = .8*1 + .2*(2.8 + .08) = 1.376;  b_4 = .1*(1.376 - 2.8) + .9*.08 = -0.0704
    assert f.update(1.0) == pytest.approx(1.376) and f.trend == pytest.approx(-0.0704)


def paper_des(ms, gamma, lam):
    """The paper's eq. 16-17 written literally, from S_1 = m_1, b_1 = m_2 - m_1."""
    s, b = ms[0], ms[1] - ms[0]
    out = [s]
    for m in ms[1:]:
        s_new = gamma * m + (1 - gamma) * (s + b)
        b = lam * (s_new - s) + (1 - lam) * b
        s = s_new
        out.append(s)
    return out, b


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-100, 100), min_size=2, max_size=40),
       st.floats(0.01, 1.0), st.floats(0.0, 1.0))
def test_matches_the_papers_literal_recursion(ms, gamma, lam):
    f = DES(gamma, lam)
    got = [f.update(m) for m in ms]
    want, b = paper_des(ms, gamma, lam)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert f.trend == pytest.approx(b, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("gamma,lam", [(0.1, 0.1), (0.5, 0.3), (1.0, 1.0), (0.9, 0.0)])
def test_a_ramp_is_tracked_exactly(gamma, lam):
    f = DES(gamma, lam)
    for n in range(20):
        f.update(3.0 - 0.25 * n)
    assert f.value == pytest.approx(3.0 - 0.25 * 19)
    assert f.trend == pytest.approx(-0.25)
    assert f.predict(4) == pytest.approx(3.0 - 0.25 * 23)


def test_angle_channel_crosses_plus_minus_pi():
    # A heading turning CCW at 0.1 rad per frame through +pi, with a wobble.
    unwrapped = [2.7 + 0.1 * n + 0.03 * (-1) ** n for n in range(30)]
    wrapped = [wrap_angle(a) for a in unwrapped]
    assert any(w < 0 for w in wrapped) and any(w > 3 for w in wrapped)
    fa, fu, fn = AngleDES(0.5, 0.3), DES(0.5, 0.3), DES(0.5, 0.3)
    worst_naive = worst = 0.0
    for a, w in zip(unwrapped, wrapped):
        va = fa.update(w)
        vu = fu.update(a)
        worst_naive = max(worst_naive, abs(wrap_angle(fn.update(w) - a)))
        worst = max(worst, abs(wrap_angle(va - a)))
        assert -PI < va <= PI
        # The wrapped filter is the filter of the unwrapped signal, wrapped.
        assert wrap_angle(va - vu) == pytest.approx(0.0, abs=1e-9)
    assert fa.trend == pytest.approx(fu.trend, abs=1e-9)
    assert wrap_angle(fa.predict(3) - fu.predict(3)) == pytest.approx(0.0, abs=1e-9)
    # A plain DES on the wrapped measurements swings the long way round.
    assert worst < 0.1 and worst_naive > 1.0


def test_angle_hand_computed_across_pi():
    f = AngleDES(0.5, 0.5)
    f.update(math.radians(178))
    f.update(math.radians(-178))                    # +4 deg, through +-pi
    assert f.value == pytest.approx(math.radians(-178))
    assert f.trend == pytest.approx(math.radians(4))
    # Prediction -174 deg; measurement -176 deg: S = -175 deg, b = .5*3 + .5*4 = 3.5 deg.
    f.update(math.radians(-176))
    assert f.value == pytest.approx(math.radians(-175))
    assert f.trend == pytest.approx(math.radians(3.5))


def test_bank_on_a_regular_interval_is_the_papers_filter_per_channel():
    p = DESParams(d=(0.4, 0.2), alpha=(0.6, 0.5), x_rc=(0.3, 0.1), y_rc=(0.9, 0.7))
    bank = DESBank(p)
    fs = [DES(*p.d), AngleDES(*p.alpha), DES(*p.x_rc), DES(*p.y_rc)]
    T = 1.0 / 30.0
    for n in range(40):
        m = (2.0 - 0.03 * n + 0.01 * math.sin(n), wrap_angle(3.0 + 0.07 * n), 0.2 * math.cos(0.3 * n),
             -0.1 + 0.001 * n * n)
        bank.update(n * T, *m)
        for f, x in zip(fs, m):
            f.update(x)
    for got, f in zip(bank.value, fs):
        assert got == pytest.approx(f.value, abs=1e-9)
    for got, f in zip(bank.trend, fs):
        assert got * T == pytest.approx(f.trend, abs=1e-9)     # trend per second
    pred = bank.predict_to(39 * T + 2.5 * T)
    for i, (got, f) in enumerate(zip(pred, fs)):
        want = f.predict(2.5)
        if i == 1:
            assert wrap_angle(got - want) == pytest.approx(0.0, abs=1e-9)
        else:
            assert got == pytest.approx(want, abs=1e-9)


def test_bank_hand_computed_on_an_irregular_interval():
    bank = DESBank(DESParams(d=(0.5, 0.5)))
    bank.update(0.0, 1.0, 0.0, 0.0, 0.0)
    bank.update(0.1, 2.0, 0.0, 0.0, 0.0)            # S = 2, b = 10 /s
    assert bank.value[0] == 2.0 and bank.trend[0] == pytest.approx(10.0)
    bank.update(0.3, 3.0, 0.0, 0.0, 0.0)            # dt = 0.2 s
    # P = 2 + 10*0.2 = 4;  S = 4 + .5*(3 - 4) = 3.5;  b = 10 + .5*((3.5 - 2)/0.2 - 10) = 8.75
    assert bank.value[0] == pytest.approx(3.5)
    assert bank.trend[0] == pytest.approx(8.75)
    assert bank.predict_to(0.4)[0] == pytest.approx(3.5 + 8.75 * 0.1)


def test_bank_tracks_ramps_exactly_whatever_the_frame_timing():
    bank = DESBank(DESParams(lost_after=1.0))
    ts = [0.0, 0.031, 0.07, 0.1, 0.166, 0.2, 0.2001, 0.35, 0.36, 0.5, 0.52, 0.9]
    ramp = lambda t: (1.5 - 0.4 * t, wrap_angle(3.0 + 2.0 * t), 0.1 + 0.25 * t, -0.3 * t)
    for t in ts:
        assert bank.update(t, *ramp(t))
    assert bank.trend == pytest.approx((-0.4, 2.0, 0.25, -0.3), abs=1e-9)
    for t in (0.9, 0.92, 1.0, 1.3):
        got, want = bank.predict_to(t), ramp(t)
        assert got[0] == pytest.approx(want[0]) and got[2:] == pytest.approx(want[2:])
        assert wrap_angle(got[1] - want[1]) == pytest.approx(0.0, abs=1e-9)


def test_bank_predicts_through_a_gap_then_declares_the_track_lost():
    bank = DESBank(DESParams(lost_after=0.4))
    assert bank.predict_to(0.0) is None and bank.lost and not bank.initialised
    for n in range(10):
        bank.update(n / 30.0, 1.0 + 0.3 * n / 30.0, 0.5, 0.0, 0.0)
    t_last = 9 / 30.0
    # Frames missing: the control keeps getting extrapolated values ...
    for h in (0.05, 0.2, 0.39):
        p = bank.predict_to(t_last + h)
        assert p is not None and p[0] == pytest.approx(1.0 + 0.3 * (t_last + h))
        assert not bank.lost
    # ... until lost_after has passed without a measurement.
    assert bank.predict_to(t_last + 0.41) is None
    assert bank.lost and bank.is_lost(t_last + 0.41) and not bank.is_lost(t_last + 0.3)
    # The next measurement starts a fresh track: no stale trend.
    bank.update(t_last + 1.0, 5.0, -0.5, 0.2, 0.1)
    assert not bank.lost
    assert bank.value == (5.0, -0.5, 0.2, 0.1) and bank.trend == (0.0, 0.0, 0.0, 0.0)
    assert bank.predict_to(t_last + 1.1) == pytest.approx((5.0, -0.5, 0.2, 0.1))


def test_bank_refuses_stale_frames_and_resets():
    bank = DESBank()
    assert bank.update(1.0, 1.0, 0.0, 0.0, 0.0)
    assert not bank.update(1.0, 9.0, 0.0, 0.0, 0.0)      # duplicate timestamp
    assert bank.update(1.1, 2.0, 0.0, 0.0, 0.0)
    assert not bank.update(1.05, 9.0, 0.0, 0.0, 0.0)     # out of order
    assert bank.value[0] == 2.0
    bank.reset()
    assert not bank.initialised and bank.predict_to(1.2) is None


def test_bank_smooths_an_angle_crossing_pi():
    bank = DESBank(DESParams(alpha=(0.5, 0.3)))
    ref = DES(0.5, 0.3)
    for n in range(30):
        a = 2.9 + 0.05 * n + 0.02 * (-1) ** n
        bank.update(n * 0.04, 1.0, wrap_angle(a), 0.0, 0.0)
        ref.update(a)
        assert -PI < bank.value[1] <= PI
        assert wrap_angle(bank.value[1] - ref.value) == pytest.approx(0.0, abs=1e-9)
    assert bank.trend[1] * 0.04 == pytest.approx(ref.trend, abs=1e-9)


@pytest.mark.parametrize("bad", [dict(d=(0.0, 0.2)), dict(alpha=(1.5, 0.2)), dict(x_rc=(0.5, -0.1)),
                                 dict(y_rc=("a", 0.1)), dict(lost_after=0.0)])
def test_bad_parameters_give_a_clear_config_error(bad):
    with pytest.raises(ConfigError) as e:
        DESBank(DESParams(**bad))
    name = next(iter(bad))
    assert (name if name != "lost_after" else "lost_after") in str(e.value)


def test_single_channel_parameter_errors():
    with pytest.raises(ConfigError):
        DES(1.2, 0.1)
    with pytest.raises(ConfigError):
        AngleDES(0.5, 2.0)
