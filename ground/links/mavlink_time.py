"""The MAVLink link's clock: an autopilot's ``time_boot_ms`` mapped onto the session clock.

``LinkClock`` (one per ``ground.links.mavlink.MavlinkUavLink``) keeps two estimates
of ``session = vehicle boot time + offset`` (``ground.core.clockmap``) and says which
one it uses (``source``):

* ``"timesync"`` -- MAVLink TIMESYNC round trips (https://mavlink.io/en/services/timesync.html,
  message 111): the link sends a request with ``tc1 = 0`` and ``ts1`` = the session
  clock in **nanoseconds**; the vehicle answers with ``tc1`` = its own clock in
  nanoseconds and ``ts1`` echoed.  What each autopilot puts in ``tc1``:

  - ArduPilot, ``GCS_MAVLINK::handle_timesync`` (libraries/GCS_MAVLink/GCS_Common.cpp):
    ``timesync_receive_timestamp_ns()`` -- the time the request was *received*
    (the UART's receive-time constraint, else ``AP_HAL::micros64()``), times 1000: a
    nanosecond number with microsecond resolution, on the clock behind
    ``time_boot_ms`` (``AP_HAL::millis()``).  Requests are recognised by ``tc1 == 0``;
    a message with ``tc1 != 0`` is an answer and is only taken when ``ts1`` is one it
    sent itself (``_timesync_request.sent_ts1``).  Its reply is sent with
    ``mavlink_msg_timesync_send(chan, tc1, ts1)``: no ``target_system`` /
    ``target_component``.
  - PX4, ``MavlinkTimesync::handle_message`` (src/modules/mavlink/mavlink_timesync.cpp):
    ``tc1 = hrt_absolute_time() * 1000`` (boot time in us, as ns) at handling, ``ts1``
    echoed, and -- the MAVLink 2 extension fields of TIMESYNC -- ``target_system`` /
    ``target_component`` set to the requester's ids.  Its own filter
    (src/lib/timesync/Timesync.cpp) drops samples over MAX_RTT_SAMPLE = 10 ms and
    smooths offset and skew exponentially.

  pymavlink's message set (ArduPilot's, 2.4.x) has no such extension fields, so a
  request goes out with the two timestamps only and an answer is matched the way
  ArduPilot matches its own: it must come from the vehicle's system id and echo a
  ``ts1`` this link sent (in the last ``PENDING_S``).  Extra payload bytes (PX4's
  targets) are ignored by the parser.  Requests: a burst of ``BURST`` at 10 Hz, then
  one every ``PERIOD_S``; the offset is the minimum-RTT filter of
  ``ground.core.clockmap.TimesyncClockMap``, with the drift fitted continuously,
  bounded by causality (``CausalClockMap``): never so late that a sample would be
  placed after its own arrival (the lowest arrival - stamp of the last second), nor
  so early that a request would have reached the vehicle before it was sent (the
  highest ts1 - tc1 of the last answers).
* ``"arrival-time fit"`` -- the fallback when the vehicle never answers (after
  ``GIVE_UP`` requests; it keeps asking every ``RETRY_S`` in case it starts):
  ``BootClockMap``'s lower envelope of arrival - boot time.  It is blind to a delay
  every message shares (an autopilot stamping its readings before it sends them, a
  radio's fixed latency), which then shifts the whole attitude timeline late.

Time in seconds except on the wire (ns).
"""

from __future__ import annotations

import math
from typing import Any, Callable

from ground.core.clockmap import BootClockMap, CausalClockMap, TimesyncClockMap

TIMESYNC, ARRIVAL, NONE = "timesync", "arrival-time fit", "none yet"


class LinkClock:
    """Both clock maps of one link, the TIMESYNC requests and answers; see above."""

    BURST = 10          # requests at 10 Hz once the vehicle is known
    PERIOD_S = 1.0      # then one a second
    GIVE_UP = 8         # unanswered requests before the arrival-time fit is declared in use
    RETRY_S = 5.0       # how often an unanswering vehicle is asked again
    PENDING_S = 2.0     # an answer later than this matches nothing

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = bool(enabled)
        self.arrival = BootClockMap()
        self.timesync = TimesyncClockMap()
        self.causal = CausalClockMap(self.timesync)
        self.sent = 0
        self.answered = 0
        self._pending: dict[int, float] = {}   # ts1 (ns) -> session time sent (s)
        self._next = -math.inf

    @property
    def source(self) -> str:
        """Which map places the vehicle's samples: TIMESYNC, ARRIVAL or NONE."""
        if self.timesync.ready:
            return TIMESYNC
        return ARRIVAL if self.arrival.ready else NONE

    @property
    def active(self) -> Any:
        """The map in use: TIMESYNC (bounded by the arrivals) once any answer came."""
        return self.causal if self.timesync.ready else self.arrival

    def stamp(self, remote_s: float, arrival_s: float) -> float:
        """Session time of a sample stamped ``remote_s`` on the vehicle's boot clock that
        arrived at ``arrival_s``; the arrival feeds the fallback fit either way."""
        self.arrival.update(remote_s, arrival_s)
        self.causal.observe(remote_s, arrival_s)
        return self.active.to_session(remote_s)

    def tick(self, now: float, send: Callable[[int], None]) -> None:
        """Send a TIMESYNC request when one is due: ``send(ts1_ns)`` puts it on the wire."""
        if not self.enabled or now < self._next:
            return
        ts1 = int(round(now * 1e9))
        if ts1 in self._pending:
            return
        self._pending = {k: v for k, v in self._pending.items() if now - v <= self.PENDING_S}
        self._pending[ts1] = now
        send(ts1)
        self.sent += 1
        if self.answered == 0 and self.sent >= self.GIVE_UP:
            self._next = now + self.RETRY_S
        else:
            self._next = now + (0.1 if self.sent < self.BURST else self.PERIOD_S)

    def answer(self, tc1_ns: int, ts1_ns: int, now: float) -> bool:
        """Take an answer (``tc1`` != 0) received at ``now``; False if it answers nothing
        this link sent."""
        t_sent = self._pending.pop(int(ts1_ns), None)
        if t_sent is None:
            return False
        used = self.timesync.update(t_sent, tc1_ns * 1e-9, now)
        if used:
            self.causal.observe_answer(t_sent, tc1_ns * 1e-9)
        if used:
            self.answered += 1
        return used
