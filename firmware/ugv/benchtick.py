"""Tick benchmark that runs on any MicroPython (the unix port for ``agc bench firmware``, or a
real board: ``mpremote exec "import benchtick; benchtick.main(2000)"``).

``main(ticks=10000, warmup=200)`` runs the real ``App.tick`` with one SETPOINT frame per
tick (a cycle of 256 frames, so sequence numbers advance with no gaps), TELEMETRY at the
configured 10 Hz of a 20 ms tick, and recording motor fakes; it prints
``BENCH <key> <value>`` lines: tick time median / max / p99 in microseconds, bytes
allocated per steady-state tick, and the same per call for the fixed-point law against
the floating-point law (the baseline: floats allocate on MicroPython).

Its own memory: about 12 bytes per timed tick on a 32-bit board (the samples and their
sorted copy), so a board with a ~150 KB heap runs ``main(2000)``, not the default.
"""

import gc
import time
from array import array

import micropython

import app as app_mod
import config
import hw
import law
import unixhw
from boards import unix as board
from protocol import messages as pm
from protocol.codec import Encoder


class _CycleUart:
    def __init__(self, frames):
        self.frames = frames
        self.i = 0
        self.sent = 0

    def readinto(self, buf):
        f = self.frames[self.i]
        self.i = (self.i + 1) & 255
        n = len(f)
        buf[0:n] = f
        return n

    def write(self, buf):
        self.sent += len(buf)
        return len(buf)


def allocated():
    if hasattr(micropython, "mem_total"):
        return getattr(micropython, "mem_total")()  # a build option (MICROPY_MEM_STATS)
    return gc.mem_alloc()


def _frames():
    enc = Encoder()
    out = []
    for i in range(256):
        n = enc.encode(pm.SETPOINT, [1500 + 7 * i, -20000 + 157 * i, i & 15, 0])
        out.append(bytes(enc.buf[:n]))
    return out


def gc_off():
    # mem_total counts every allocation even when the collector runs; without it the
    # collector must stay off so that gc.mem_alloc only grows
    gc.collect()
    if not hasattr(micropython, "mem_total"):
        gc.disable()


def warm(a, n, t=0):
    """Run ``n`` untimed 20 ms ticks of App ``a`` from ``t`` (ms); returns the next t."""
    for _ in range(n):
        a.tick(t)
        t += 20
    return t


def timed_ticks(a, n, t):
    """Run ``n`` 20 ms ticks of App ``a`` from ``t`` (ms), each timed, with the heap
    counted around them: returns (sorted tick times in us, bytes allocated, next t)."""
    times = array("I", range(n))  # sized from len(range): no n-byte temporary on a small heap
    gc_off()
    a0 = allocated()
    i = 0
    while i < n:
        t0 = time.ticks_us()
        a.tick(t)
        times[i] = time.ticks_diff(time.ticks_us(), t0)
        t += 20
        i += 1
    used = allocated() - a0
    gc.enable()
    return sorted(times), used, t


def _per_call(fn, n):
    gc_off()
    a0 = allocated()
    t0 = time.ticks_us()
    i = 0
    while i < n:
        fn(i)
        i += 1
    us = time.ticks_diff(time.ticks_us(), t0)
    used = allocated() - a0
    gc.enable()
    return us / n, used / n


def main(ticks=10000, warmup=200):
    cfg = config.merged({"tick_ms": 20, "accel_mm_s2": 2000})
    left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
    uart = _CycleUart(_frames())
    a = app_mod.App(cfg, pm.ROLE_UNIX, uart, left, right, unixhw.SimWDT())
    t = warm(a, warmup)
    s, used, t = timed_ticks(a, ticks, t)
    ok = a.safety.state == pm.ST_DRIVING and a.dec.counters[pm.C_CRC] == 0
    print("BENCH ticks %d" % ticks)
    print("BENCH tick_us_median %d" % s[ticks // 2])
    print("BENCH tick_us_p99 %d" % s[(ticks * 99) // 100])
    print("BENCH tick_us_max %d" % s[-1])
    print("BENCH tick_alloc_bytes %d" % (used // ticks))
    print("BENCH tick_alloc_total %d" % used)
    print("BENCH frames_ok %d" % a.dec.counters[pm.C_OK])
    print("BENCH healthy %d" % (1 if ok else 0))
    lw = law.Law()
    n = min(ticks, 5000)
    us, b = _per_call(lambda i: lw.compute(i * 13, (i * 12) % 62832 - 31416), n)
    print("BENCH law_fixed_us %.2f" % us)
    print("BENCH law_fixed_alloc_bytes %.1f" % b)
    us, b = _per_call(lambda i: law.float_reference(i * 0.013, (i * 12) % 62832 * 1e-4 - 3.1416,
                                                    0.1, 0.15, 0.2, 0.5), n)
    print("BENCH law_float_us %.2f" % us)
    print("BENCH law_float_alloc_bytes %.1f" % b)
