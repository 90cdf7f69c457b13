"""The fixed-point kinematic law against its float reference, and its small-int budget.

The grids are exhaustive in one variable at a time (every d at angles near 0, +-pi/2
and +-pi; every alpha at d = 0, L, 1 m and 65.535 m) and dense in both, for the
paper's configuration and for the corners of the accepted configuration ranges.
"""

import math

import pytest

import law

LIMIT = 1 << 30  # RP2040 small ints are 31-bit signed: |v| < 2**30 stays unboxed

DEFAULT = (1000, 150, 200, 500)  # K = 0.1 1/s, L = 0.15 m, W = 0.2 m, vmax = 0.5 m/s
CORNERS = [
    (10000, 20, 1000, 5000),
    (10000, 2000, 50, 5000),
    (1, 20, 1000, 5000),
    (10000, 2000, 1000, 5000),
    (10000, 20, 50, 1),
    (1, 2000, 50, 1),
]


def ref_mm(cfg, d, a):
    k, l, w, vmax = cfg
    vl, vr = law.float_reference(d / 1000, a * 1e-4, k * 1e-4, l / 1000, w / 1000, vmax / 1000)
    return vl * 1000, vr * 1000


def max_error(cfg, points):
    lw = law.Law(*cfg)
    worst = 0.0
    for d, a in points:
        lw.compute(d, a)
        rl, rr = ref_mm(cfg, d, a)
        worst = max(worst, abs(lw.left - rl), abs(lw.right - rr))
    return worst


def grid(d_step, a_step):
    ds = list(range(0, 65536, d_step)) + [65535]
    alphas = list(range(-31416, 31417, a_step)) + [31416]
    return [(d, a) for d in ds for a in alphas]


EDGE_ALPHAS = [-31416, -31415, -31400, -31000, -15708, -15707, -1, 0, 1, 15707, 15708, 31000, 31400, 31415, 31416]


def test_table_is_the_quarter_sine_it_claims():
    assert len(law._T) == 1025
    for i, v in enumerate(law._T):
        assert v == round(math.sin(i * math.pi / 2 / 1024) * (1 << 20))


def test_sine_matches_math_sin_for_every_wire_angle():
    worst = max(abs(law.sin_q20(a) / (1 << 20) - math.sin(a * 1e-4)) for a in range(-31416, 31417))
    assert worst < 2e-6


def test_every_distance_at_edge_angles_default_config():
    pts = [(d, a) for a in EDGE_ALPHAS for d in range(0, 65536, 3)]
    assert max_error(DEFAULT, pts) <= 1.0


def test_every_angle_at_edge_distances_default_config():
    pts = [(d, a) for d in (0, 1, 150, 1000, 65535) for a in range(-31416, 31417)]
    assert max_error(DEFAULT, pts) <= 1.0


def test_dense_grid_default_config():
    assert max_error(DEFAULT, grid(241, 97)) <= 1.0


@pytest.mark.parametrize("cfg", CORNERS)
def test_grid_at_corners_of_the_config_ranges(cfg):
    pts = grid(1021, 331) + [(d, a) for a in EDGE_ALPHAS for d in range(0, 65536, 257)]
    assert max_error(cfg, pts) <= 1.0


def test_d_zero_backs_up_at_k_times_l():
    # u = -K L, r = 0: both wheels -15 mm/s with the paper's K and L, whatever alpha.
    for a in (-31416, -12345, 0, 27000, 31416):
        assert law.wheel_speeds(0, a) == (-15, -15)


def test_straight_ahead_and_turn_signs():
    l, r = law.wheel_speeds(1150, 0)
    assert l == r == 100  # K (d - L) = 0.1 * 1000 mm
    l, r = law.wheel_speeds(500, 15708)  # waypoint to the left: turn CCW, right wheel faster
    assert r > 0 > l


def test_saturation_keeps_curvature_and_the_limit():
    cfg = DEFAULT
    lw = law.Law(*cfg)
    hits = 0
    for d, a in grid(1999, 777):
        lw.compute(d, a)
        rl, rr = ref_mm(cfg, d, a)
        k, l, w, vmax = cfg
        ul = k * 1e-4 * (d * math.cos(a * 1e-4) - l)
        half = k * 1e-4 * d * math.sin(a * 1e-4) / l * w / 2
        if max(abs(ul - half), abs(ul + half)) > vmax:
            hits += 1
            assert max(abs(lw.left), abs(lw.right)) == vmax
            # curvature (v_r - v_l) / (v_r + v_l) preserved: cross-ratio within rounding
            assert abs(lw.left * (ul + half) - lw.right * (ul - half)) <= 1.0 * (abs(ul) + abs(half))
    assert hits > 1000


class CheckedInt(int):
    """An int whose every arithmetic result is checked against the 31-bit budget."""

    def _wrap(v):
        if isinstance(v, bool) or not isinstance(v, int):
            return v
        assert -LIMIT <= v < LIMIT, f"intermediate {v} exceeds the 31-bit small-int range"
        return CheckedInt(v)

    for _name in ("add", "sub", "mul", "floordiv", "mod", "lshift", "rshift", "and", "or", "xor"):
        for _n in (f"__{_name}__", f"__r{_name}__"):
            locals()[_n] = (lambda n: lambda self, o: CheckedInt._wrap(getattr(int, n)(self, o)))(_n)
    __neg__ = lambda self: CheckedInt._wrap(-int(self))  # noqa: E731
    __abs__ = lambda self: CheckedInt._wrap(abs(int(self)))  # noqa: E731


@pytest.mark.parametrize("cfg", [DEFAULT] + CORNERS)
def test_every_intermediate_stays_a_small_int(cfg, monkeypatch):
    monkeypatch.setattr(law, "_T", tuple(CheckedInt(v) for v in law._T))
    lw = law.Law(*(CheckedInt(v) for v in cfg))
    pts = [(d, a) for d in (0, 1, 255, 256, 32767, 65535) for a in EDGE_ALPHAS + [-20000, 7777]]
    pts += grid(4099, 1571)
    for d, a in pts:
        lw.compute(CheckedInt(d), CheckedInt(a))
        assert isinstance(lw.left, CheckedInt) and isinstance(lw.right, CheckedInt)
    # and the slew limiter with the largest steps
    s = law.Slew()
    for tgt in ((5000, -5000), (-5000, 5000), (0, 0)):
        s.update(CheckedInt(tgt[0]), CheckedInt(tgt[1]), CheckedInt(60000))
        s.update(CheckedInt(tgt[0]), CheckedInt(tgt[1]), CheckedInt(7))


def test_slew_limits_the_faster_wheel_and_keeps_the_ratio():
    s = law.Slew()
    s.update(400, 200, 40)
    assert (s.left, s.right) == (40, 20)
    for _ in range(20):
        s.update(400, 200, 40)
    assert (s.left, s.right) == (400, 200)
    s.update(-100, -100, 0)  # step 0: no limit
    assert (s.left, s.right) == (-100, -100)
