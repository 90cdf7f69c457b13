"""The session's time base: the ``Clock`` interface and the wall clock of real runs.

Every sample from outside (a video frame, an ATTITUDE, a TELEMETRY) is stamped on ONE
session clock at arrival.  Real runs use ``WallClock``; the simulator's ``SimClock``
(``ground.sim.rig``) advances the simulated world in lockstep behind the same
interface, and a replay's clock (``ground.hmi.replay``) plays a record's time.
"""

from __future__ import annotations

import select
import time
from typing import Any, Protocol


class Clock(Protocol):
    """The session's time base (s).  A clock may set ``lockstep = True`` (the
    simulator's): the session then waits for its background work at fixed points
    instead of taking it when done, so runs are reproducible."""

    def now(self) -> float: ...

    def wait_until(self, t: float) -> None: ...

    def pump(self) -> float:
        """Let the peers run a little (waiting for an answer); return the new time."""
        ...


class WallClock:
    """Real time: ``time.monotonic`` seconds since the clock was made.

    ``pump()`` waits a little for the peers: up to ``pump_s`` for ``fd`` (a link's
    socket or serial port, when one is set) to have data, else a plain sleep of
    ``pump_s``, so a caller polling for an answer neither spins nor oversleeps.
    """

    def __init__(self, pump_s: float = 0.005, fd: Any = None) -> None:
        self._t0 = time.monotonic()
        self.pump_s = float(pump_s)
        self.fd = fd

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0:
            time.sleep(dt)

    def pump(self) -> float:
        try:
            if self.fd is None:
                raise ValueError("no descriptor to wait on")
            select.select([self.fd], [], [], self.pump_s)
        except (OSError, ValueError, TypeError):
            time.sleep(self.pump_s)
        return self.now()
