"""TIMESYNC clock mapping: the pure filter, then the link against the simulated vehicle
serving in real time on a loopback UDP socket with a clock offset, a fast crystal and a
transport delay each way -- and the fallback when the vehicle does not answer."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.core.clockmap import TimesyncClockMap
from ground.links.mavlink import MavlinkUavLink
from ground.sim.mavlink_vehicle import MavlinkVehicle
from ground.sim.quad import Quadcopter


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
    veh = MavlinkVehicle(Quadcopter(), "udpin:127.0.0.1:0", "ardupilot", timesync=answers)
    stop = threading.Event()
    th = threading.Thread(target=veh.run_realtime, kwargs={"stop": stop}, daemon=True)
    th.start()
    try:
        r = CliRunner().invoke(cli, ["uav", "status", veh.gcs_address, "--listen", "1.5",
                                     "--json"])
    finally:
        stop.set()
        th.join(2.0)
        veh.close()
    assert r.exit_code == 0, r.output
    row = [ln for ln in r.output.splitlines() if ln.startswith("clock")]
    assert row and expect in row[0]
    st = json.loads(r.output.strip().splitlines()[-1])
    assert st["clock_source"] == ("timesync" if answers else "arrival-time fit")
