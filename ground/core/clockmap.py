"""Mapping a remote clock (an autopilot's ``time_boot_ms``) onto the session clock.

A message stamped ``b`` seconds after the autopilot booted arrives at session time
``a = b + offset(b) + latency``, with ``latency >= 0`` (radio, serial, scheduling)
and an offset that drifts slowly (the two crystals differ by tens of ppm).  Since the
latency is never negative, the *lower envelope* of ``a - b`` is the offset: the
fastest messages sit on it, the others above it.

``BootClockMap`` keeps the minimum of ``a - b`` per ``bucket_s`` of remote time over
the last ``window_s``, fits a line (offset and drift) through those minima by least
squares and then lowers it until no minimum lies below it, so the line is the lower
envelope.  ``to_session(b)`` is then the session time of the remote instant ``b``:
the time the sample was *taken*, not when it happened to arrive.  A remote clock
that jumps back by more than ``reboot_s`` (the autopilot rebooted) restarts the fit.

The envelope cannot see a delay every message shares: an autopilot that sends each
reading 30 ms after the instant it stamps it, or a radio with a fixed 20 ms latency,
shifts the whole envelope by that much.  ``TimesyncClockMap`` measures the offset
instead from MAVLink TIMESYNC round trips (https://mavlink.io/en/services/timesync.html):
the ground sends a request stamped ``ts1`` on its clock, the vehicle answers with its
own clock ``tc1`` at the moment it received it, and on the reply's arrival ``r``

    offset = (ts1 + r) / 2 - tc1,   rtt = r - ts1,

exact when the two legs take equally long; the error is half their difference, at most
rtt / 2.  A queue on either leg biases a sample, so (as PX4's lib/timesync drops
samples over MAX_RTT_SAMPLE = 10 ms, and the MAVLink guide asks for samples
"filtered/averaged") the map keeps only the fastest: per ``bucket_s`` of remote time,
the shortest uplink and the shortest downlink seen (the minimum-RTT sample has both
short), fits offset and drift through them, and ignores answers slower than
``max_rtt_s``.  The same ``offset``/``to_session`` interface
as ``BootClockMap``, so the link uses whichever is ready.

Pure arithmetic, no I/O; times in seconds.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any


def _line_fit(pts: list[tuple[float, float]]) -> tuple[float, float]:
    """(intercept, slope) of the least-squares line y = a + s x through (x, y) points;
    slope 0 below three points (two buckets say too little about a drift)."""
    n = len(pts)
    slope = 0.0
    mx = sum(p[0] for p in pts) / n
    my = sum(p[1] for p in pts) / n
    if n >= 3:
        sxx = sum((p[0] - mx) ** 2 for p in pts)
        if sxx > 0:
            slope = sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx
    return my - slope * mx, slope


class BootClockMap:
    """Lower-envelope offset + drift estimate of ``session = remote + offset``."""

    __slots__ = ("bucket_s", "window_s", "reboot_s", "_buckets", "_last_b", "a", "drift",
                 "samples")

    def __init__(self, bucket_s: float = 1.0, window_s: float = 30.0, reboot_s: float = 1.0):
        if not (bucket_s > 0 and window_s >= bucket_s):
            raise ValueError("bucket_s must be > 0 and window_s >= bucket_s")
        self.bucket_s = float(bucket_s)
        self.window_s = float(window_s)
        self.reboot_s = float(reboot_s)
        self._buckets: dict[int, tuple[float, float]] = {}  # index -> (b, a - b) at the minimum
        self._last_b = -math.inf
        self.a = math.nan       # offset at b = 0 (s)
        self.drift = 0.0        # d(offset)/db (s/s)
        self.samples = 0

    def reset(self) -> None:
        self._buckets.clear()
        self._last_b = -math.inf
        self.a = math.nan
        self.drift = 0.0
        self.samples = 0

    @property
    def ready(self) -> bool:
        return self.samples > 0

    def update(self, remote_s: float, arrival_s: float) -> None:
        """Take in one message: its remote stamp and its arrival on the session clock."""
        b, off = float(remote_s), float(arrival_s) - float(remote_s)
        if b < self._last_b - self.reboot_s:
            self.reset()  # the remote clock went back: a reboot
        self._last_b = max(self._last_b, b)
        self.samples += 1
        k = int(math.floor(b / self.bucket_s))
        cur = self._buckets.get(k)
        changed = cur is None or off < cur[1]
        if changed:
            self._buckets[k] = (b, off)
        old = k - int(self.window_s / self.bucket_s)
        for j in [j for j in self._buckets if j < old]:
            del self._buckets[j]
            changed = True
        if changed:
            self._fit()

    def _fit(self) -> None:
        pts = list(self._buckets.values())
        _, slope = _line_fit(pts)
        # Lower the line onto the envelope: no minimum may lie below it.
        self.drift = slope
        self.a = min(p[1] - slope * p[0] for p in pts)

    def offset(self, remote_s: float) -> float:
        """Estimated ``session - remote`` at remote time ``remote_s`` (s)."""
        if not self.ready:
            raise ValueError("no sample yet: the offset is unknown")
        return self.a + self.drift * remote_s

    def to_session(self, remote_s: float) -> float:
        """Session time (s) of the remote instant ``remote_s``."""
        return remote_s + self.offset(remote_s)


class TimesyncClockMap:
    """Offset + drift of ``session = remote + offset`` from TIMESYNC round trips.

    ``update(ts1_s, tc1_s, recv_s)``: one answered request -- ``ts1_s`` when it was sent
    and ``recv_s`` when the answer came (session clock), ``tc1_s`` the vehicle's clock
    when it received it (s, converted from the message's nanoseconds).  Returns
    whether the sample was used.  See the module docstring for the filter.

    Each answer bounds the offset on both sides: the request took ``up >= 0`` to get
    there and the answer ``down >= 0`` to come back, so ``ts1 - tc1 <= offset <= recv -
    tc1``.  The shortest uplink tightens the lower bound and the shortest downlink the
    upper one, each a lower envelope of its own (``BootClockMap``: minima per bucket,
    offset and drift); the estimate is their middle, exact when the fastest legs each
    way take equally long.  The minimum-RTT sample gives one such interval; the
    envelopes take the best leg of every sample, so a queue on either leg alone costs
    nothing.
    """

    __slots__ = ("max_rtt_s", "_down", "_up", "samples", "rtt_min_s")

    def __init__(self, bucket_s: float = 2.0, window_s: float = 60.0, max_rtt_s: float = 0.5,
                 reboot_s: float = 1.0):
        if not max_rtt_s > 0:
            raise ValueError("max_rtt_s must be > 0")
        self.max_rtt_s = float(max_rtt_s)
        self._down = BootClockMap(bucket_s, window_s, reboot_s)  # recv - tc1 = offset + down
        self._up = BootClockMap(bucket_s, window_s, reboot_s)    # tc1 - ts1 = up - offset
        self.samples = 0
        self.rtt_min_s = math.nan

    def reset(self) -> None:
        self._down.reset()
        self._up.reset()
        self.samples = 0
        self.rtt_min_s = math.nan

    @property
    def ready(self) -> bool:
        return self.samples > 0

    @property
    def drift(self) -> float:
        return 0.5 * (self._down.drift - self._up.drift)

    def update(self, ts1_s: float, tc1_s: float, recv_s: float) -> bool:
        rtt = float(recv_s) - float(ts1_s)
        if not (0.0 <= rtt <= self.max_rtt_s) or not math.isfinite(tc1_s):
            return False  # an answer to a lost request, or queued far too long
        b = float(tc1_s)
        if b < self._down._last_b - self._down.reboot_s:
            self.reset()  # the vehicle's clock went back: a reboot
        self._down.update(b, float(recv_s))
        self._up.update(b, 2.0 * b - float(ts1_s))
        self.samples += 1
        self.rtt_min_s = rtt if not rtt >= self.rtt_min_s else self.rtt_min_s
        return True

    def bounds(self, remote_s: float) -> tuple[float, float]:
        """(lowest, highest) offset the round trips allow at ``remote_s``."""
        return -self._up.offset(remote_s), self._down.offset(remote_s)

    def offset(self, remote_s: float) -> float:
        """Estimated ``session - remote`` at remote time ``remote_s`` (s)."""
        if not self.ready:
            raise ValueError("no TIMESYNC answer yet: the offset is unknown")
        lo, hi = self.bounds(remote_s)
        return 0.5 * (lo + hi)

    def to_session(self, remote_s: float) -> float:
        """Session time (s) of the remote instant ``remote_s``."""
        return remote_s + self.offset(remote_s)


class CausalClockMap:
    """``primary``'s estimate of ``session = remote + offset``, bounded by causality on
    both sides.

    *From above, by the arrivals.*  A message cannot arrive before it was stamped, so
    every arrival bounds the offset from above: ``offset <= arrival - stamp``.
    ``observe`` takes each arrival; the bound is the lowest of those of the last
    ``window_s`` of remote time (carried to the asked-for time with the primary's
    drift).  A primary estimate above it would place samples after they arrived; it
    is then taken down to the bound (the nearest offset the arrivals allow).  The
    window is short on purpose: a line fitted under a long window's minima
    (``BootClockMap``) undershoots wherever the remote clock's rate changed -- SITL's
    clock lags a loaded machine unevenly, and such a line came out 80 ms early there.

    *From below, by the TIMESYNC answers.*  The vehicle stamps ``tc1`` (its clock) when
    our request, sent at session time ``ts1``, reached it -- after it left -- so
    ``tc1 + offset >= ts1``: ``offset >= ts1 - tc1``.  ``observe_answer`` takes each
    answered request; the bound is the highest of those of the last
    ``answer_window_s`` of remote time, carried with the drift as the upper one.  (The
    window is longer than ``window_s`` because the link asks only once a second,
    ``ground.links.mavlink_time.LinkClock.PERIOD_S``: it must hold more than one
    answer.)  A primary estimate below it is taken up to it: on ArduCopter SITL
    under load the map was measured up to 97 ms early (samples placed that long
    before they arrived on loopback, tools/sitl_paper.py) with nothing to stop it.

    *Inconsistent bounds* (lower > upper: no offset satisfies both) mean the clock
    relation changed under the evidence -- a reboot, a clock jump, or a rate change
    the drift did not carry.  Then the newer evidence wins: each side keeps the
    session time its samples were taken in, and while the bounds at the newest
    sample contradict, the side whose binding sample is the older one loses it (and
    everything before it on that side; ``dropped`` counts them).  Both sides are
    carried with the same drift, so bounds that agree at one instant agree at all;
    only a drift refitted between two samples could make them cross again, and then
    the arrivals' bound wins (the estimate is clamped to the lower bound first, then
    to the upper one): placing a sample after it arrived is the one error the
    arrivals prove, and they are the fresher evidence (every message, against one
    answer a second).  Either way the old samples simply stop counting; nothing is
    reset, and the primary (which detects a reboot itself) goes on as it was.

    What the lower bound cannot see: a ``tc1`` read off a clock that is momentarily
    behind (a SITL or simulator stalled by a loaded machine when it handled the
    request) lifts it by that lag for up to ``answer_window_s``; the arrivals expose
    it (crossing bounds, above) only when the downlink is faster than the lag -- on
    loopback always, behind a radio with tens of ms of latency not.  (The arrivals'
    bound has the mirror weakness: a stamp from a clock momentarily ahead.)

    Why it is needed: ``TimesyncClockMap`` takes the middle of its interval, exact
    only when the fastest legs each way take equally long -- ArduPilot stamps ``tc1``
    when a request arrives but answers from its main loop, so its answer leg is the
    longer one and the middle comes out late (on SITL by up to 6 ms after the
    samples' own arrival); and its line is fitted over a minute, so it comes out
    early or late wherever the vehicle's clock rate changed within it.
    """

    __slots__ = ("primary", "window_s", "answer_window_s", "_recent", "_answers", "dropped")

    def __init__(self, primary: Any, window_s: float = 1.0, answer_window_s: float = 3.0):
        self.primary = primary
        self.window_s = float(window_s)
        self.answer_window_s = float(answer_window_s)
        # (remote s, bound on the offset, session s the evidence was taken)
        self._recent: deque[tuple[float, float, float]] = deque()    # arrivals: upper
        self._answers: deque[tuple[float, float, float]] = deque()   # TIMESYNC: lower
        self.dropped = 0     # samples given up to resolve inconsistent bounds

    @staticmethod
    def _push(r: deque, b: float, bound: float, t: float, window: float) -> None:
        if r and b < r[-1][0] - 1.0:
            r.clear()                  # the remote clock went back: a reboot
        r.append((b, bound, t))
        while r and r[0][0] < b - window:
            r.popleft()

    def observe(self, remote_s: float, arrival_s: float) -> None:
        """One message stamped ``remote_s`` (vehicle clock) that arrived at ``arrival_s``."""
        b, a = float(remote_s), float(arrival_s)
        self._push(self._recent, b, a - b, a, self.window_s)
        self._resolve(b)

    def observe_answer(self, ts1_s: float, tc1_s: float) -> None:
        """One TIMESYNC answer: our request sent at session time ``ts1_s``, received
        when the vehicle's clock read ``tc1_s`` (s)."""
        ts1, b = float(ts1_s), float(tc1_s)
        if not (math.isfinite(ts1) and math.isfinite(b)):
            return
        self._push(self._answers, b, ts1 - b, ts1, self.answer_window_s)
        self._resolve(b)

    @property
    def ready(self) -> bool:
        return self.primary.ready

    @property
    def drift(self) -> float:
        return self.primary.drift

    def _carried(self, r: deque, remote_s: float) -> list[float]:
        d = self.primary.drift if self.primary.ready else 0.0
        return [off + d * (remote_s - b) for b, off, _t in r]

    def bound(self, remote_s: float) -> float:
        """The highest offset the recent arrivals allow at ``remote_s`` (inf without any)."""
        return min(self._carried(self._recent, remote_s), default=math.inf)

    def lower_bound(self, remote_s: float) -> float:
        """The lowest offset the recent TIMESYNC answers allow at ``remote_s`` (-inf
        without any)."""
        return max(self._carried(self._answers, remote_s), default=-math.inf)

    def _resolve(self, remote_s: float) -> None:
        """Drop the older side's binding evidence while the bounds cross (see above)."""
        while self._recent and self._answers:
            hi = self._carried(self._recent, remote_s)
            lo = self._carried(self._answers, remote_s)
            i_hi = min(range(len(hi)), key=hi.__getitem__)
            i_lo = max(range(len(lo)), key=lo.__getitem__)
            if lo[i_lo] <= hi[i_hi]:
                return
            side, i = (self._recent, i_hi) \
                if self._recent[i_hi][2] < self._answers[i_lo][2] else (self._answers, i_lo)
            for _ in range(i + 1):
                side.popleft()
            self.dropped += i + 1

    def offset(self, remote_s: float) -> float:
        """Estimated ``session - remote`` at remote time ``remote_s`` (s): the primary's,
        clamped into [lower_bound, bound]."""
        return min(max(self.primary.offset(remote_s), self.lower_bound(remote_s)),
                   self.bound(remote_s))

    def to_session(self, remote_s: float) -> float:
        """Session time (s) of the remote instant ``remote_s``."""
        return remote_s + self.offset(remote_s)
