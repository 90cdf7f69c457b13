"""Signed-link benchmark that runs on any MicroPython (the unix port for ``agc bench signing``,
or a board: ``mpremote exec "import benchsign; benchsign.main(500)"``).

``main(ticks=2000, attempts=10000)`` prints ``BENCH <key> <value>`` lines:

* ``verify_us``: one ``Auth.check`` of a signed SETPOINT (HMAC-SHA256 by the engine the
  board uses, ``mac_engine``: ``protocol.sign.MAC_ENGINE``, the tag compared, the
  timestamp advanced), and ``verify_alloc_bytes`` per call; ``hashlib_verify_us`` /
  ``hashlib_verify_alloc_bytes``: the same with ``protocol.sign.HashlibMac`` (MicroPython's
  C sha256, the engine before the viper one), timed in the same run (best of 7 rounds,
  the engines alternating);
* ``signed_tick_us_median`` / ``signed_tick_alloc_bytes``: the real ``App.tick`` of a
  keyed board with one fresh signed SETPOINT per tick (``hashlib_signed_tick_*``: the
  same board with the hashlib engine, over at most 100 ticks and 100 verifies: it
  allocates, and with the collector off a board's heap holds only a few hundred), against the baseline in the same run: ``unsigned_tick_us_median`` / ``unsigned_tick_alloc_bytes`` (a board without a
  key, unsigned frames) and ``keyed_idle_tick_alloc_bytes`` (a keyed board, no frame);
* ``forged_accepted`` / ``replayed_accepted`` of ``attempts`` forged frames (tags from
  ``_tags``, a SHA-256 counter stream: uniform and the same every run, on every port --
  ``os.urandom`` is missing on some, and a board's entropy is no better here) with the
  CRC right, and replays of authentic ones fed to a keyed ``Decoder``.

Allocation is ``gc.mem_alloc()`` growth with the collector off (``micropython.mem_total``
where the build has it), divided by the calls.  The frames are signed before the timed
loop (signing allocates too), so the tick figures are the board's own.
"""

import gc
import hashlib
import time

from micropython import const

import app as app_mod
import config
import hw
import unixhw
from boards import unix as board
from protocol import messages as pm
from protocol.codec import Decoder, Encoder, crc16
from protocol import sign
from protocol.sign import Auth

from benchtick import allocated, gc_off, timed_ticks, warm

KEY = bytes([(37 * i + 11) & 0xFF for i in range(32)])
TS0 = 376000000 * 100000


class _ListUart:
    def __init__(self, frames):
        self.frames = frames
        self.i = 0

    def readinto(self, buf):
        if self.i >= len(self.frames):
            return None
        f = self.frames[self.i]
        self.i += 1
        n = len(f)
        buf[0:n] = f
        return n

    def write(self, buf):
        return len(buf)


def _frames(n, signed, ts0=TS0):
    enc = Encoder()
    auth = Auth(KEY)
    out = [b""] * n  # sized once: a growing list needs ever larger free blocks on a small heap
    for i in range(n):
        k = enc.encode(pm.SETPOINT, [1500 + (7 * i) % 5000, -20000 + (157 * i) % 40000, i & 15, 0])
        if signed:
            k = enc.sign(k, auth, 0, ts0 + 2000 * (i + 1))
        out[i] = bytes(enc.buf[:k])
    return out


def _ticks(a, n, t):
    """(median tick us, bytes allocated per tick, next t) over ``n`` timed ticks."""
    s, used, t = timed_ticks(a, n, t)
    return s[n // 2], used / n, t


def _board(frames, auth):
    cfg = config.merged({"tick_ms": 20})
    left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
    return app_mod.App(cfg, pm.ROLE_UNIX, _ListUart(frames), left, right, unixhw.SimWDT(), None, auth,
                       lambda ts: None)


def _fix_crc(f):
    c = crc16(f, 1, len(f) - 2)
    c = crc16(bytes([pm.CRC_EXTRA[f[2] & 0x7F]]), 0, 1, c)
    f[len(f) - 2] = c & 0xFF
    f[len(f) - 1] = c >> 8


def _tags(i):
    """32 bytes of the SHA-256 counter stream for attempt ``i`` (6 forged tag bytes each)."""
    return hashlib.sha256(b"agc-forged-tag" + i.to_bytes(4, "little")).digest()


def _verify_once(auth, fr, n):
    """(us, bytes allocated) of n calls of auth.check on the authentic frame fr."""
    gc_off()
    a0 = allocated()
    t0 = time.ticks_us()
    i = 0
    while i < n:
        auth.last_lo[0] = 0  # the same frame must stay "newer" for the timing loop
        auth.last_hi[0] = 0
        if auth.check(fr, 0, len(fr)) != 0:
            raise AssertionError("an authentic frame was rejected")
        i += 1
    us = time.ticks_diff(time.ticks_us(), t0)
    used = allocated() - a0
    gc.enable()
    return us, used


# The hashlib engine allocates ~440 B per verify, and with the collector off (to count the
# allocation) a board's ~150 KB heap holds about 300 of them: its loops stay at this many.
_HASHLIB_MAX = const(100)


def _verify(n, rounds=7):
    """Best us per Auth.check and bytes per call, for the board's engine and for hashlib's;
    the two alternate round by round, so both see the same load on a shared machine."""
    fr = bytearray(_frames(1, True)[0])
    auths = (Auth(KEY), Auth(KEY, 0, sign.HashlibMac))
    calls = (n, min(n, _HASHLIB_MAX))
    best = [1 << 29, 1 << 29]
    used = [0, 0]
    for _ in range(rounds):
        for j in (0, 1):
            us, u = _verify_once(auths[j], fr, calls[j])
            used[j] = u
            if us < best[j]:
                best[j] = us
    return best[0] / calls[0], used[0] / calls[0], best[1] / calls[1], used[1] / calls[1]


def main(ticks=2000, attempts=10000, warmup=50):
    # one Auth.check, the board's engine and hashlib's in the same run
    print("BENCH mac_engine_viper %d" % (1 if sign.MAC_ENGINE == "viper" else 0))
    us, per, hus, hper = _verify(min(attempts, 1000))
    print("BENCH verify_us %.1f" % us)
    print("BENCH verify_alloc_bytes %.1f" % per)
    print("BENCH hashlib_verify_us %.1f" % hus)
    print("BENCH hashlib_verify_alloc_bytes %.1f" % hper)
    # ticks: keyed board with fresh signed SETPOINTs; baselines unkeyed/unsigned and keyed idle
    a = _board(_frames(warmup + ticks, True), Auth(KEY))
    t = warm(a, warmup)
    med, per, t = _ticks(a, ticks, t)
    ok = a.safety.state == pm.ST_DRIVING and a.dec.counters[pm.C_OK] == warmup + ticks
    print("BENCH signed_tick_us_median %d" % med)
    print("BENCH signed_tick_alloc_bytes %.1f" % per)
    print("BENCH signed_frames_ok %d" % a.dec.counters[pm.C_OK])
    print("BENCH signed_healthy %d" % (1 if ok else 0))
    a.uart.frames = []
    a.uart.i = 0
    med, per, t = _ticks(a, min(ticks, 500), t)
    print("BENCH keyed_idle_tick_alloc_bytes %.1f" % per)
    a = None  # one board's frames at a time: a board's heap holds ~500 signed frames, not 3 x 500
    gc.collect()
    hticks = min(ticks, _HASHLIB_MAX)
    h = _board(_frames(warmup + hticks, True), Auth(KEY, 0, sign.HashlibMac))  # the engine before
    t = warm(h, warmup)
    med, per, t = _ticks(h, hticks, t)
    print("BENCH hashlib_signed_tick_us_median %d" % med)
    print("BENCH hashlib_signed_tick_alloc_bytes %.1f" % per)
    h = None
    gc.collect()
    b = _board(_frames(warmup + ticks, False), None)
    t = warm(b, warmup)
    med, per, t = _ticks(b, ticks, t)
    print("BENCH unsigned_tick_us_median %d" % med)
    print("BENCH unsigned_tick_alloc_bytes %.1f" % per)
    b = None
    gc.collect()
    # forgeries and replays against a keyed decoder
    dec = Decoder()
    setattr(dec, "auth", Auth(KEY))  # the decoder's optional key (None by default)
    good = _frames(64, True)
    for f in good:
        dec.feed(f)
        dec.poll()
    accepted = 0
    for i in range(attempts):
        f = bytearray(good[i & 63])
        r = _tags(i)
        k = 0
        while k < 6:
            f[len(f) - 8 + k] = r[k]
            k += 1
        f[len(f) - 9] = 0x7F  # timestamp far ahead: only the tag stands in the way
        _fix_crc(f)
        dec.feed(f)
        if dec.poll() >= 0:
            accepted += 1
    print("BENCH mpy_forged_attempts %d" % attempts)
    print("BENCH mpy_forged_accepted %d" % accepted)
    accepted = 0
    for i in range(attempts):
        dec.feed(good[(i * 7) & 63])
        if dec.poll() >= 0:
            accepted += 1
    print("BENCH mpy_replayed_attempts %d" % attempts)
    print("BENCH mpy_replayed_accepted %d" % accepted)
    print("BENCH mpy_badsig %d" % dec.counters[pm.C_BADSIG])
    print("BENCH mpy_replay %d" % dec.counters[pm.C_REPLAY])
