"""Real-time scheduling for a control loop: SCHED_FIFO for the calling thread.

Linux schedules a SCHED_FIFO thread before every ordinary (SCHED_OTHER) one, so a
browser, an encoder or a test run on the same cores cannot make the control loop late
(sched(7)).  Threads and processes the loop's thread starts afterwards inherit the
policy (the simulator's renderer, the MicroPython board); threads started before it
(the HMI's web server and JPEG encoder) keep SCHED_OTHER and get what is left.  The
kernel's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each
second by default) keeps a runaway loop from freezing the machine.

It needs the permission: root, CAP_SYS_NICE, or an ``rtprio`` limit (``ulimit -r``,
``/etc/security/limits.conf``).  Without it the thread stays SCHED_OTHER and
``policy`` says so; nothing fails.
"""

from __future__ import annotations

import os


class RealTimePriority:
    """``with RealTimePriority(priority) as rt:`` -- SCHED_FIFO ``priority`` (1..99) for
    this thread inside the block (0: unchanged); ``rt.policy`` names what it got."""

    def __init__(self, priority: int):
        self.priority = int(priority)
        self.policy = "SCHED_OTHER"
        self.error: str | None = None
        self._old = None

    def __enter__(self) -> "RealTimePriority":
        if self.priority > 0 and hasattr(os, "sched_setscheduler"):
            try:
                self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
                self.policy = f"SCHED_FIFO {self.priority}"
            except OSError as exc:
                self._old = None
                self.error = (f"SCHED_FIFO {self.priority} refused ({exc.strerror}): run as "
                              "root, give the interpreter CAP_SYS_NICE or raise `ulimit -r`")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            os.sched_setscheduler(0, self._old[0], self._old[1])
