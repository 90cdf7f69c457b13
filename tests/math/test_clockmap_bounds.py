"""``ground.core.clockmap.CausalClockMap``'s two causal bounds, as pure arithmetic:
TIMESYNC answers bound the offset from below (a request reaches the vehicle after it
left: offset >= ts1 - tc1), arrivals from above (offset <= arrival - stamp), and
what happens when the two cross (a reboot, a clock jump)."""

from __future__ import annotations

import numpy as np

from ground.core.clockmap import CausalClockMap, TimesyncClockMap


def fly_clock(remote, seconds: float = 50.0, seed: int = 5, answers: bool = True):
    """ATTITUDE every 20 ms (1-3 ms on the way), a TIMESYNC request every 100 ms for
    the first 10 s then every second (as ``LinkClock`` asks), its legs 1-2 ms and the
    answer sent 2 ms late (ArduPilot answers from its main loop).  ``remote(t)`` is the
    vehicle's clock at session time ``t``.  Yields (t, map, true offset) every step."""
    rng = np.random.default_rng(seed)
    ts = TimesyncClockMap()
    causal = CausalClockMap(ts)
    for k in range(int(round(seconds / 0.02))):
        t = 0.02 * k
        b = remote(t)
        causal.observe(b, t + 0.001 + rng.exponential(0.0005))
        if k % (5 if t < 10.0 else 50) == 0:
            up, down = 0.001 + rng.exponential(0.0003), 0.001 + rng.exponential(0.0003)
            tc1 = remote(t + up)
            if ts.update(t, tc1, t + up + 0.002 + down) and answers:
                causal.observe_answer(t, tc1)
        if ts.ready:
            yield t, causal, t - b


def test_an_early_timesync_line_is_pulled_up_to_the_answers_bound():
    """The vehicle's clock runs 3000 ppm fast for 20 s, then right (SITL catching up
    on a loaded machine): TIMESYNC's minute-long line then comes out early by over
    10 ms, which no arrival can see (it only bounds from above).  The answers' own
    bound holds the estimate within their uplink (1-2 ms) of the truth, plus what
    carrying the last answer (up to 1 s old) with the fitted drift costs while that
    drift is still wrong (2800 ppm right after the change: under 3 ms)."""
    def remote(t):
        return t + 3000e-6 * min(t, 20.0) - 30.0

    worst_primary = worst = 0.0
    for t, cm, true in fly_clock(remote):
        if t < 1.0:
            continue
        b = remote(t)
        worst_primary = min(worst_primary, cm.primary.offset(b) - true)
        err = cm.offset(b) - true
        worst = max(worst, abs(err))
        assert cm.lower_bound(b) <= cm.offset(b) <= cm.bound(b)
    assert worst_primary < -0.010          # what the lower bound is for
    assert worst < 0.005


def test_without_answers_the_same_clock_stays_early():
    """The same run with the answers kept from the bound: nothing pulls it up (the
    test above fails without the lower bound)."""
    def remote(t):
        return t + 3000e-6 * min(t, 20.0) - 30.0

    worst = 0.0
    for t, cm, true in fly_clock(remote, answers=False):
        worst = min(worst, cm.offset(remote(t)) - true)
    assert worst < -0.010


def test_lower_bound_is_the_highest_recent_ts1_minus_tc1():
    ts = TimesyncClockMap()
    cm = CausalClockMap(ts, answer_window_s=3.0)
    assert ts.update(10.0, 110.003, 10.008)     # offset in [-100.003, -99.995]
    cm.observe_answer(10.0, 110.003)
    assert cm.lower_bound(110.003) == -100.003
    assert ts.update(11.0, 111.001, 11.010)     # a faster uplink: a tighter bound
    cm.observe_answer(11.0, 111.001)
    assert cm.lower_bound(111.001) == -100.001
    # An estimate below it (here forced) is taken up to it; above it, left alone.
    ts._down.a, ts._up.a, ts._down.drift, ts._up.drift = -100.010, 100.010, 0.0, 0.0
    assert cm.offset(111.001) == -100.001
    ts._down.a, ts._up.a = -99.999, 99.999
    assert cm.offset(111.001) == -99.999
    # Answers older than answer_window_s of the vehicle's clock no longer count.
    cm.observe_answer(14.5, 114.503)
    assert cm.lower_bound(114.503) == -100.003


def test_after_a_reboot_the_newer_evidence_wins_whichever_side_comes_first():
    """The vehicle reboots (its clock restarts near 0: the offset jumps by its old
    boot time).  Whether the first TIMESYNC answer or the first ATTITUDE after it comes
    first, the bounds the old clock left behind give way and the map follows the new."""
    for answer_first in (True, False):
        ts = TimesyncClockMap()
        cm = CausalClockMap(ts)
        t = 0.0
        for k in range(100):                    # before: remote = t + 500 s
            t = 0.02 * k
            cm.observe(t + 500.0, t + 0.001)
            if k % 10 == 0:
                ts.update(t, t + 500.001, t + 0.003)
                cm.observe_answer(t, t + 500.001)
        old = cm.offset(t + 500.0)
        assert abs(old + 500.0) < 0.002
        t += 0.5                                # after: remote = t - 2.5 s

        def answer():
            assert ts.update(t, t - 2.5 + 0.001, t + 0.003)
            cm.observe_answer(t, t - 2.5 + 0.001)

        if answer_first:
            answer()
            assert cm.lower_bound(t - 2.5) > cm.bound(t - 2.5) or not cm._recent
        cm.observe(t - 2.5, t + 0.001)
        if not answer_first:
            answer()
        assert cm.lower_bound(t - 2.5) <= cm.bound(t - 2.5)
        assert abs(cm.offset(t - 2.5) - 2.5) < 0.002, answer_first


def test_a_clock_jump_forward_drops_the_contradicted_answers():
    """The vehicle's clock jumps 0.3 s ahead (not a reboot: it did not go back).  The
    answers before the jump bound the offset from below by the old value, the
    arrivals after it from above by the new one -- they cross; the older evidence
    (the answers) gives way, and the map never places a sample after it arrived."""
    ts = TimesyncClockMap()
    cm = CausalClockMap(ts)
    for k in range(50):
        t = 0.02 * k
        cm.observe(t + 10.0, t + 0.001)
        if k % 10 == 0:
            ts.update(t, t + 10.001, t + 0.003)
            cm.observe_answer(t, t + 10.001)
    assert cm.dropped == 0
    t = 1.0
    b = t + 10.3                                 # the jump
    cm.observe(b, t + 0.001)
    assert cm.dropped > 0                        # contradicted answers given up
    assert cm.lower_bound(b) <= cm.bound(b)
    assert cm.to_session(b) <= t + 0.001 + 1e-12     # not after its arrival
    assert abs(cm.offset(b) - (t - b)) < 0.002
