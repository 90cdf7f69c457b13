"""Operator commands: what a person (through the web HMI, or any other front end) asks
a running session to do.

A command is a small immutable value posted from any thread with
``Session.post(cmd)``; the session's control loop applies it at the start of its next
tick (ARCHITECTURE.md, "Operator commands reach the loop as events it applies at the
next tick"), so the loop's state is only ever touched by the loop's own thread.

=========  =========================================================================
op         meaning
=========  =========================================================================
add        append a waypoint (``x``, ``y``: m, the session's ground frame) to the
           route; when the UGV was waiting at the end of its route it becomes current
move       move waypoint ``index`` (0-based, over the whole route) to (``x``, ``y``)
delete     remove waypoint ``index``; deleting the current one makes the next current
start      leave the ``ready`` hold (a session started held) and drive the route
pause      the UGV stops (STOP, not latched) and waits; the UAV keeps following it
resume     drive again after a pause
stop       end the session in order (STOP to the UGV, level hover, record closed)
land       stop the UGV and hand the UAV to the autopilot's own LAND mode
           (``UavLink.action``); the session ends when the UAV is down
rtl        the same with the autopilot's RTL (back to its launch point, then down)
estop      emergency stop: a latching STOP (``STOP_ESTOP``) to the UGV at once and
           at every tick after, the UAV holds its position; only ``release`` ends it
release    clear the UGV's latch (``STOP_RELEASE``); the session stays paused
=========  =========================================================================

``source`` says where a command came from (for a click: the frame's capture time and
the pixel) and is written into the session record with the command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ground.errors import AgcError

OPS = ("add", "move", "delete", "start", "pause", "resume", "stop", "land", "rtl",
       "estop", "release")


class OperatorError(AgcError):
    """An operator command that cannot be carried out (named, with what to do)."""


@dataclass(frozen=True)
class OperatorCommand:
    """One operator command (see the module docstring); checked when made."""

    op: str
    x: float | None = None
    y: float | None = None
    index: int | None = None
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.op not in OPS:
            raise OperatorError(f"unknown operator command {self.op!r}: use one of {', '.join(OPS)}")
        if self.op in ("add", "move"):
            if not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                       for c in (self.x, self.y)):
                raise OperatorError(f"'{self.op}' needs a ground point x, y in metres, got "
                                    f"({self.x!r}, {self.y!r})")
        if self.op in ("move", "delete"):
            if not isinstance(self.index, int) or isinstance(self.index, bool) or self.index < 0:
                raise OperatorError(f"'{self.op}' needs a waypoint index >= 0, got {self.index!r}")
