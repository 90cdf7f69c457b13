"""TIMESYNC clock mapping: the pure filter, then the link against the simulated vehicle
serving in real time on a loopback UDP socket with a clock offset, a fast crystal and a
transport delay each way -- and the fallback when the vehicle does not answer."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from ground.core.clockmap import CausalClockMap, TimesyncClockMap
from ground.links.mavlink import MavlinkUavLink
from ground.sim.mavlink_vehicle import MavlinkVehicle
from ground.sim.quad import Quadcopter

from .conftest import uav_status


def test_timesync_filter_takes_the_shortest_round_trips():
    """Offset 12.5 s, drift 40 ppm, each leg 5 ms + a queueing delay (exponential, 8 ms
    mean, drawn per leg): the minimum-RTT samples recover the offset to a fraction of a ms
    where a plain average of all samples would be off by the legs' difference."""
    rng = np.random.default_rng(3)
    off0, drift = 12.5, 40e-6        # session - remote = off0 + drift * remote

    def true_offset(b):
        return off0 + drift * b

    cm = TimesyncClockMap()
    naive = []
    for k in range(120):
        ts1 = 20.0 + 0.5 * k
        up = 0.005 + rng.exponential(0.008)
        down = 0.005 + rng.exponential(0.008) + (0.02 if k % 3 == 0 else 0.0)
        tc1 = (ts1 + up - off0) / (1.0 + drift)   # the remote clock when the request came
        recv = ts1 + up + down
        assert cm.update(ts1, tc1, recv)
        naive.append(0.5 * (ts1 + recv) - tc1 - true_offset(tc1))
    for b in (10.0, 30.0, 47.0):
        assert abs(cm.offset(b) - true_offset(b)) < 1.5e-3
    assert abs(np.mean(naive)) > 3e-3          # what the filter is for
    assert cm.rtt_min_s < 0.012


def test_an_answer_sent_late_is_bounded_by_the_arrivals():
    """ArduPilot stamps tc1 when a request arrives and answers from its main loop: every
    answer leaves 10 ms late, so TIMESYNC's middle is 5 ms late and would place samples
    after their arrival.  The arrivals of ordinary messages (stamped when sent, 1-3 ms
    on the way) bound it: no sample is placed after it arrived, and the error is the
    downlink's shortest leg, not half the vehicle's answer delay."""
    rng = np.random.default_rng(7)
    off = 40.0                                  # session = remote + 40 s
    ts = TimesyncClockMap()
    causal = CausalClockMap(ts)
    late = []
    for k in range(200):
        b = 1.0 + 0.02 * k                      # an ATTITUDE every 20 ms
        arrival = b + off + 0.001 + rng.exponential(0.001)
        causal.observe(b, arrival)
        if k % 10 == 0:                         # a TIMESYNC every 200 ms
            ts1 = b + off
            up, down = 0.001 + rng.exponential(0.0005), 0.001 + rng.exponential(0.0005)
            assert ts.update(ts1, b + up, ts1 + up + 0.010 + down)  # tc1: when it came
        if ts.ready:
            late.append(causal.to_session(b) - arrival)
    b = 4.0
    assert ts.offset(b) - off > 0.004           # the middle: about 5 ms late
    assert causal.bound(b) < ts.offset(b)      # the arrivals' bound places it
    assert 0.0 <= causal.offset(b) - off < 0.0015
    assert max(late) <= 1e-12                    # never after a sample's own arrival


def test_the_causality_bound_follows_a_remote_clock_whose_rate_changes():
    """A vehicle clock that runs 0.1 % slow for 10 s, then right (SITL on a loaded
    machine): the bound comes from the last second's arrivals, so it stays within the
    downlink's spread of the truth instead of undershooting where a long line would."""
    rng = np.random.default_rng(11)
    ts = TimesyncClockMap()
    causal = CausalClockMap(ts)
    worst = 0.0
    for k in range(1500):
        t = 0.02 * k                              # session time of sending
        b = t - 0.001 * min(t, 10.0)              # the vehicle's clock: slow, then right
        true_off = t - b
        causal.observe(b, t + 0.001 + rng.exponential(0.0005))
        if k % 10 == 0:
            ts.update(t, b + 0.001, t + 0.002 + 0.010)   # answers 10 ms late, as ArduPilot's
        if k > 600:
            worst = max(worst, abs(causal.offset(b) - true_off))
    assert worst < 0.003


def test_timesync_filter_rejects_stale_answers_and_restarts_after_a_reboot():
    cm = TimesyncClockMap(max_rtt_s=0.5)
    assert not cm.update(0.0, 100.0, 0.8)       # 0.8 s round trip: an old request
    assert not cm.ready
    assert cm.update(1.0, 101.0, 1.002)
    assert cm.offset(101.0) == pytest.approx(-99.999, abs=1e-9)
    assert cm.update(2.0, 3.0, 2.002)           # the vehicle's clock went back: rebooted
    assert cm.samples == 1 and cm.offset(3.0) == pytest.approx(-0.999, abs=1e-9)


class _Live:
    """The simulated vehicle serving in real time (2 ms steps) and a link on wall time."""

    def __init__(self, **vehicle_options):
        self.vehicle = MavlinkVehicle(Quadcopter(), "udpin:127.0.0.1:0", "ardupilot",
                                      boot_s=123.4, clock_drift=50e-6, **vehicle_options)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.vehicle.run_realtime,
                                       kwargs={"stop": self.stop, "step_s": 0.002}, daemon=True)
        self.thread.start()
        self.link = MavlinkUavLink(self.vehicle.gcs_address)

    def gather(self, seconds: float) -> None:
        end = self.link.clock.now() + seconds
        while self.link.clock.now() < end:
            self.link.poll(self.link.clock.pump())

    def true_offset(self, b: float) -> float:
        """session - vehicle clock at vehicle time b: the vehicle's clock is
        (t + boot_s)(1 + drift) with t its simulated seconds since rt_t0."""
        v = self.vehicle
        t_v = b / (1.0 + v.drift) - v.boot_s
        return (v.rt_t0 + t_v - self.link.clock._t0) - b

    def sim_lag(self) -> float:
        """How far the vehicle's simulated time is behind the wall clock (a loaded
        machine): the nominal truth above is that uncertain."""
        return abs(time.monotonic() - self.vehicle.rt_t0 - self.vehicle.t)

    def close(self) -> None:
        self.link.close()
        self.stop.set()
        self.thread.join(2.0)
        self.vehicle.close()


@pytest.fixture
def live():
    made = []

    def make(**kw) -> _Live:
        x = _Live(**kw)
        made.append(x)
        return x

    yield make
    for x in made:
        x.close()


def test_timesync_recovers_the_offset_through_a_transport_delay(live):
    """25 ms each way: TIMESYNC's symmetric round trip cancels it; the arrival-time fit
    (kept as the fallback) places every sample those 25 ms late."""
    x = live(link_delay_s=0.025)
    x.gather(3.0)
    link = x.link
    assert link.clock_source == "timesync"
    assert link.time.answered >= 5
    # (In real time the delay runs on the wall clock: a round trip takes both legs.)
    assert 0.048 <= link.time.timesync.rtt_min_s <= 0.3
    b = x.vehicle.boot_ms(x.vehicle.t) * 1e-3
    tol = 0.005 + x.sim_lag()
    err_ts = link.clockmap.offset(b) - x.true_offset(b)
    err_arrival = link.time.arrival.offset(b) - x.true_offset(b)
    assert abs(err_ts) < tol, (err_ts, tol)
    assert err_arrival > 0.025 - tol, (err_arrival, tol)


def test_unanswered_timesync_falls_back_to_the_arrival_fit(live):
    x = live(timesync=False)
    x.gather(3.0)
    link = x.link
    assert link.clock_source == "arrival-time fit"
    assert link.time.answered == 0 and link.time.sent >= link.time.GIVE_UP
    b = x.vehicle.boot_ms(x.vehicle.t) * 1e-3
    assert abs(link.clockmap.offset(b) - x.true_offset(b)) < 0.015 + x.sim_lag()
    # ... and it keeps asking, slowly, in case the vehicle starts answering.
    assert link.time._next - link.clock.now() > 1.0


def test_requests_on_the_wire_are_tc1_zero_with_ns_stamps(live):
    x = live()
    x.vehicle.record = True
    x.gather(1.0)
    reqs = [(t, m) for _, t, m in x.vehicle.received if m.get_type() == "TIMESYNC"]
    assert len(reqs) >= 5
    assert all(m.tc1 == 0 for _, m in reqs)
    # ts1 is the link's clock in nanoseconds: consecutive burst requests 0.1 s apart.
    d = np.diff([m.ts1 for _, m in reqs[:5]])
    assert np.all(np.abs(d - 1e8) < 2e7)


@pytest.mark.parametrize("answers,expect", [(True, "TIMESYNC ("), (False, "arrival-time fit")])
def test_uav_status_says_which_clock_mapping_is_in_use(answers, expect):
    r = uav_status(1.5, timesync=answers)
    assert r.exit_code == 0, r.output
    row = [ln for ln in r.output.splitlines() if ln.startswith("clock")]
    assert row and expect in row[0]
    st = json.loads(r.output.strip().splitlines()[-1])
    assert st["clock_source"] == ("timesync" if answers else "arrival-time fit")
