"""The UGV's safety state machine: pure (times are passed in, ms), allocation-free.

States (``protocol.messages`` ``ST_*``):

* IDLE: stopped, waiting for a SETPOINT (at boot and after ``STOP_NOW``).
* DRIVING: a valid SETPOINT arrived less than ``timeout_ms`` ago.
* FAILSAFE: no valid SETPOINT for ``timeout_ms`` while driving; the wheels stop and
  driving resumes only on a fresh SETPOINT (one received after the failsafe fired).
* ESTOP: ``STOP_ESTOP`` latched; SETPOINTs are ignored until ``STOP_RELEASE`` (which
  leaves the board IDLE, wheels still stopped, until the next SETPOINT).
* ERROR: the main loop failed (exception, bad config); wheels stopped, the watchdog is
  no longer fed, so the board resets.

Independently of the state, ``refusing`` is set by a HELLO of another protocol major:
the board then ignores SETPOINTs (wheels stopped) and reports HS_REFUSING /
TF_REFUSING until a HELLO of its own major arrives.

Times wrap like MicroPython's ``time.ticks_ms`` (period 2**30); ``diff`` is
``time.ticks_diff`` in pure arithmetic so the same code runs on CPython and in lockstep.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

from protocol import messages as _pm

_PERIOD_MASK = const(0x3FFFFFFF)
MARGIN_MS = const(2)  # time from a tick's clock reading to its motor outputs, with room
_HALF_PERIOD = const(0x20000000)

IDLE = _pm.ST_IDLE
DRIVING = _pm.ST_DRIVING
FAILSAFE = _pm.ST_FAILSAFE
ESTOP = _pm.ST_ESTOP
ERROR = _pm.ST_ERROR


def diff(a, b):
    """a - b in ms for tick counts that wrap at 2**30 (like time.ticks_diff)."""
    return ((a - b + _HALF_PERIOD) & _PERIOD_MASK) - _HALF_PERIOD


class Safety:
    """See the module docstring; ``drive_ok`` says whether the wheels may turn now."""

    def __init__(self, timeout_ms=100, lead_ms=0):
        self.timeout_ms = timeout_ms
        # The failsafe fires lead_ms early: the app sets one tick (the next check comes a
        # tick later) plus MARGIN_MS (the rest of the tick until the motors are set), so
        # the wheels stop within timeout_ms of the SETPOINT's arrival time in the worst
        # case, and no sooner than timeout_ms - 2 ticks - MARGIN_MS after its last byte.
        self.lead_ms = lead_ms
        self.state = IDLE
        self.refusing = False
        self.last_sp_ms = 0
        self.timeouts = 0  # times the link timeout fired (wraps at 2**30)

    def setpoint(self, now_ms):
        """A valid SETPOINT arrived; returns True when it may drive the wheels."""
        s = self.state
        if s == ESTOP or s == ERROR or self.refusing:
            return False
        self.last_sp_ms = now_ms
        self.state = DRIVING
        return True

    def stop(self, mode):
        """Apply a STOP frame's mode; returns False for an unknown mode (nothing done)."""
        s = self.state
        if mode == _pm.STOP_NOW:
            if s == DRIVING or s == FAILSAFE:
                self.state = IDLE
            return True
        if mode == _pm.STOP_ESTOP:
            if s != ERROR:
                self.state = ESTOP
            return True
        if mode == _pm.STOP_RELEASE:
            if s == ESTOP:
                self.state = IDLE
            return True
        return False

    def hello(self, major):
        """A HELLO from the ground station: refuse to drive unless it speaks our major."""
        self.refusing = major != _pm.PROTOCOL_MAJOR
        if self.refusing and (self.state == DRIVING or self.state == FAILSAFE):
            self.state = IDLE

    def fault(self):
        """The loop failed: stop for good (the watchdog will reset the board)."""
        self.state = ERROR

    def tick(self, now_ms):
        """Advance time; fires the failsafe lead_ms before timeout_ms without a SETPOINT."""
        if self.state == DRIVING and diff(now_ms, self.last_sp_ms) >= self.timeout_ms - self.lead_ms:
            self.state = FAILSAFE
            self.timeouts = (self.timeouts + 1) & _PERIOD_MASK
        return self.state

    def drive_ok(self):
        return self.state == DRIVING and not self.refusing
