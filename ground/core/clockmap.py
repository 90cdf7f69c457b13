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

Pure arithmetic, no I/O; times in seconds.
"""

from __future__ import annotations

import math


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
        n = len(pts)
        slope = 0.0
        if n >= 3:
            mb = sum(p[0] for p in pts) / n
            mo = sum(p[1] for p in pts) / n
            sbb = sum((p[0] - mb) ** 2 for p in pts)
            if sbb > 0:
                slope = sum((p[0] - mb) * (p[1] - mo) for p in pts) / sbb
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
