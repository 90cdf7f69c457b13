"""Firmware tests under the real ``micropython`` interpreter: the steady-state tick allocates nothing.

Runs with ``tools/mpytest.py`` (or ``micropython tests/mpy/test_firmware_tick.py``); pytest
collects the same module on CPython, where the behaviour is checked but not allocation.  The
tick runs under ``micropython.heap_lock()`` (any allocation raises MemoryError, which the
App turns into ERROR: the test asserts the state stays DRIVING) and the interpreter's
allocation counter (``micropython.mem_total`` when the build has it, else ``gc.mem_alloc``
with the collector off) must not move: that also catches function frames taken from
the heap, which heap_lock silently moves to the C stack.
"""

import gc
import sys

_here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
for _p in (_here + "/../..", _here + "/../../firmware/ugv"):
    if _p not in sys.path:
        sys.path.append(_p)

import app as app_mod  # noqa: E402
import config  # noqa: E402
import hw  # noqa: E402
import law  # noqa: E402
import unixhw  # noqa: E402
from boards import unix as board  # noqa: E402
from protocol import messages as pm  # noqa: E402
from protocol.codec import Encoder  # noqa: E402
from protocol.compat import IS_MICROPYTHON  # noqa: E402

if IS_MICROPYTHON:
    import micropython


class FrameUart:
    """Delivers one preencoded frame per readinto (like 50 Hz SETPOINTs at a 50 Hz tick)."""

    def __init__(self, frame):
        self.frame = frame
        self.n = len(frame)
        self.on = True
        self.sent = 0

    def readinto(self, buf):
        if not self.on:
            return None
        buf[0:self.n] = self.frame
        return self.n

    def write(self, buf):
        self.sent += len(buf)
        return len(buf)


def setpoint_frames(d_mm, alpha_e4, count):
    enc = Encoder()
    out = []
    for i in range(count):
        n = enc.encode(pm.SETPOINT, [d_mm, alpha_e4, i & 15, 0])
        out.append(bytes(enc.buf[:n]))
    return out


def make(frame, overrides=None):
    cfg = config.merged(overrides or {})
    left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
    a = app_mod.App(cfg, pm.ROLE_UNIX, FrameUart(frame), left, right, unixhw.SimWDT())
    return a


def allocated():
    if not IS_MICROPYTHON:
        return 0  # CPython: the behaviour is checked, allocation only on MicroPython
    if hasattr(micropython, "mem_total"):
        return micropython.mem_total()
    return gc.mem_alloc()


def run_ticks(a, t, n, step):
    i = 0
    while i < n:
        a.tick(t)
        t += step
        i += 1
    return t


def measure(a, t, n):
    """Bytes allocated by n ticks (heap locked as well)."""
    gc.collect()
    gc.disable()
    before = allocated()
    if IS_MICROPYTHON:
        micropython.heap_lock()
    try:
        t = run_ticks(a, t, n, 20)
    finally:
        if IS_MICROPYTHON:
            micropython.heap_unlock()
    used = allocated() - before
    gc.enable()
    return used, t


def test_steady_state_tick_allocates_nothing():
    frame = setpoint_frames(2000, 4000, 1)[0]
    a = make(frame, {"accel_mm_s2": 500})
    t = run_ticks(a, 0, 50, 20)  # warm up: first telemetry, slew settles
    used, t = measure(a, t, 1000)  # 1000 ticks incl. 100 TELEMETRY frames (10 Hz)
    assert a.safety.state == pm.ST_DRIVING, a.safety.state
    expect = law.wheel_speeds(2000, 4000, vmax_mm_s=500)
    assert (a.left_mm_s, a.right_mm_s) == expect, (a.left_mm_s, a.right_mm_s, expect)
    assert a.uart.sent > 0
    assert used == 0, used


def test_failsafe_estop_and_saturation_allocate_nothing():
    frame = setpoint_frames(60000, -31000, 1)[0]  # far away, behind: saturated
    a = make(frame)
    t = run_ticks(a, 0, 20, 20)
    used, t = measure(a, t, 200)
    assert used == 0 and a.law.saturated
    a.uart.on = False  # link lost
    used, t = measure(a, t, 20)
    assert used == 0 and a.safety.state == pm.ST_FAILSAFE
    assert a.left_mm_s == 0 and a.right_mm_s == 0


def test_law_matches_known_values_on_this_interpreter():
    assert law.wheel_speeds(1150, 0) == (100, 100)
    assert law.wheel_speeds(0, 31416) == (-15, -15)
    lw = law.Law()
    lw.compute(65535, -31416)
    assert max(abs(lw.left), abs(lw.right)) == 500


def _main():
    passed = failed = 0
    for name in sorted(globals()):
        if name.startswith("test_"):
            try:
                globals()[name]()
                passed += 1
                print("ok", name)
            except Exception as exc:  # noqa: BLE001
                failed += 1
                print("FAIL", name, repr(exc))
    print("%d passed, %d failed" % (passed, failed))


if __name__ == "__main__":
    _main()
