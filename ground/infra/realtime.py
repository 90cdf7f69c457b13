"""Real-time scheduling for a control loop: SCHED_FIFO for the calling thread.

Linux schedules a SCHED_FIFO thread before every ordinary (SCHED_OTHER) one, so a
browser, an encoder or a test run on the same cores cannot make the control loop late
(sched(7)).  Threads and processes the loop's thread starts afterwards inherit the
policy (the simulator's renderer, the MicroPython board); threads started before it
(the HMI's web server and JPEG encoder) keep SCHED_OTHER unless ``set_fifo`` gives
them a lower real-time priority (``HmiServer.set_realtime``).  Why that matters: the
loop shares CPython's interpreter lock with those threads, so a SCHED_OTHER HMI
thread that a browser preempts while it holds the lock makes the real-time loop wait
behind the browser (priority inversion); one priority below the loop, they still
never preempt it, but nothing ordinary preempts them either.  The
kernel's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each
second by default) keeps a runaway loop from freezing the machine.

Inside the block OpenCV runs its parallel regions in the calling thread
(``cv2.setNumThreads(0)``; restored after).  Its worker pool is created once, by the
first parallel call -- in ``agc run`` during the pre-flight checks, before the loop
turns real-time -- so its workers stay SCHED_OTHER, and a SCHED_FIFO loop that hands
them a ``cvtColor`` then spin-waits for workers a browser keeps off the CPU: measured
on 2 cores with two Chromium viewers, the loop's lateness p99 went from sub-ms to
165-465 ms and its CPU from 1.2 to 3 s per 10 s.

It needs the permission: root, CAP_SYS_NICE, or an ``rtprio`` limit (``ulimit -r``,
``/etc/security/limits.conf``).  Without it the thread stays SCHED_OTHER and
``policy`` says so; nothing fails.
"""

from __future__ import annotations

import os


def _opencv_threads(n: int) -> int | None:
    """Set OpenCV's thread count (0: none, work in the caller); the old count, or None
    without OpenCV."""
    try:
        import cv2
    except ImportError:
        return None
    old = cv2.getNumThreads()
    cv2.setNumThreads(n)
    return old


def set_fifo(tid: int, priority: int) -> str | None:
    """SCHED_FIFO ``priority`` for the thread ``tid`` (a ``Thread.native_id``; 0 = the
    calling thread); None when done, else why not (the permission, as above)."""
    if not hasattr(os, "sched_setscheduler"):
        return "this system has no sched_setscheduler (Linux only)"
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except OSError as exc:
        return (f"SCHED_FIFO {priority} refused ({exc.strerror}): run as root, give the "
                "interpreter CAP_SYS_NICE or raise `ulimit -r`")
    return None


class RealTimePriority:
    """``with RealTimePriority(priority) as rt:`` -- SCHED_FIFO ``priority`` (1..99) for
    this thread inside the block (0: unchanged); ``rt.policy`` names what it got."""

    def __init__(self, priority: int):
        self.priority = int(priority)
        self.policy = "SCHED_OTHER"
        self.error: str | None = None
        self._old = None
        self._cv_threads: int | None = None

    def __enter__(self) -> "RealTimePriority":
        if self.priority > 0 and hasattr(os, "sched_setscheduler"):
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            self.error = set_fifo(0, self.priority)
            if self.error is None:
                self._old = old
                self.policy = f"SCHED_FIFO {self.priority}"
                self._cv_threads = _opencv_threads(0)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            os.sched_setscheduler(0, self._old[0], self._old[1])
        if self._cv_threads is not None:
            _opencv_threads(self._cv_threads)
            self._cv_threads = None
