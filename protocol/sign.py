"""Signed frames: a truncated HMAC-SHA256 tag and a per-link timestamp, as MAVLink 2 signs.

Runs on CPython (ground) and MicroPython (board).  ``Auth(key, floor)`` holds a 32-byte
link key and, per link id, the newest timestamp accepted:

* ``Auth.tag(b, start, end, out, o)`` writes the first ``TAG_LEN`` bytes of
  HMAC-SHA256(key, b[start:end]) into out[o:];
* ``Auth.check(b, r, n)`` (the ``Decoder`` calls it for every signed frame whose CRC is
  right) returns 0 for an authentic frame newer than the last one of its link, else
  ``-C_BADSIG`` (wrong tag, or a link id >= N_LINKS: forged, or signed with another key)
  or ``-C_REPLAY`` (authentic but not newer: replayed, or reordered and older);
* ``Auth.reserved()``: the board persists this "reserved window ahead": whenever an
  accepted timestamp reaches it, it moves ``WINDOW_TS`` (60 s) ahead of that timestamp
  and ``dirty`` is set, so the board writes its flash about once a minute while it is
  driven, and after a reboot it starts with ``floor = reserved`` (every timestamp it
  could have accepted before is then old);
* ``Auth.floor_s()``: the value for HELLO's ``sign_floor_s`` (s since 2015-01-01,
  rounded up), from which the ground station's ``Signer`` jumps its clock forward.

HMAC is RFC 2104, computed by one of two engines with the same ``tag(b, start, end, out,
o)`` and ``verify(b, start, end)`` (``MAC_ENGINE`` names the one ``Auth`` uses):

* ``"viper"`` on MicroPython (``protocol.hmac256.HmacSha256``): SHA-256 in
  ``@micropython.viper`` over buffers allocated once, the inner and outer midstates
  computed when the key is installed; a tag allocates nothing (the unix port, RP2040
  and ESP32 all have the viper emitter);
* ``"hashlib"`` on CPython (the ground station: ``hashlib.sha256`` with the prepared
  pad states copied per tag), and the fallback on a MicroPython built without the native
  emitter, where each tag costs two fresh sha256 objects and two digests on the heap
  (MicroPython's sha256 objects cannot be copied).

``agc bench signing`` times both engines on MicroPython and measures the allocation.
Timestamps are handled as two 24-bit halves
(``hi``, ``lo``) so they stay small ints on 32-bit boards.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

import hashlib
from array import array

from protocol import messages as _m

try:  # MicroPython with the native emitter; ImportError on CPython (no micropython module)
    from protocol.hmac256 import HmacSha256 as _ViperMac
except (ImportError, SyntaxError):  # SyntaxError: a MicroPython port without the emitter
    _ViperMac = None

_C_BADSIG = const(8)
_C_REPLAY = const(9)
_TAG_LEN = const(6)
_N_LINKS = const(8)
_LO = const(0xFFFFFF)
WINDOW_TS = const(6000000)  # 60 s of timestamp units: the reserved window ahead
EPOCH_2015 = const(1420070400)  # 2015-01-01 UTC in Unix seconds (MAVLink's signing epoch)


def _split(ts):
    return ts >> 24, ts & _LO


class HashlibMac:
    """HMAC-SHA256 under ``key`` truncated to ``n`` bytes, over ``hashlib.sha256``.

    ``tag(b, start, end, out, o)`` and ``verify(b, start, end)`` as
    ``protocol.hmac256.HmacSha256``.  CPython copies the pad states prepared once;
    MicroPython (no ``copy``) hashes the pads again per tag, and its hash objects,
    digests and message view are heap-allocated.
    """

    def __init__(self, key, n=32):
        if len(key) > 64:  # RFC 2104: a long key is replaced by its hash
            key = hashlib.sha256(key).digest()
        k = bytearray(64)
        k[0:len(key)] = key
        self._ipad = bytes([x ^ 0x36 for x in k])
        self._opad = bytes([x ^ 0x5C for x in k])
        self.n = n
        inner = hashlib.sha256(self._ipad)
        self._inner = inner if hasattr(inner, "copy") else None
        self._outer = hashlib.sha256(self._opad) if self._inner is not None else None

    def tag(self, b, start, end, out, o):
        d = self._hmac(b, start, end)
        i = 0
        while i < self.n:
            out[o + i] = d[i]
            i += 1

    def verify(self, b, start, end):
        d = self._hmac(b, start, end)
        x = 0
        i = 0
        while i < self.n:
            x |= d[i] ^ b[end + i]  # every byte compared: no early exit to time
            i += 1
        return x == 0

    def _hmac(self, b, start, end):
        if self._inner is not None:
            h = self._inner.copy()
        else:  # MicroPython: no copy, the pad is hashed again
            h = hashlib.sha256(self._ipad)
        h.update(memoryview(b)[start:end])
        d = h.digest()
        h = self._outer.copy() if self._outer is not None else hashlib.sha256(self._opad)
        h.update(d)
        return h.digest()


Mac = _ViperMac or HashlibMac  # the engine Auth uses unless told otherwise
MAC_ENGINE = "viper" if _ViperMac is not None else "hashlib"


class Auth:
    """Key, tags and per-link replay state; see the module docstring.  ``mac``: the HMAC
    engine class (default ``Mac``; ``agc bench signing`` times ``HashlibMac`` against it)."""

    def __init__(self, key, floor=0, mac=None):
        if len(key) != _m.KEY_LEN:
            raise ValueError("a link key has %d bytes, not %d" % (_m.KEY_LEN, len(key)))
        self._mac = (mac or Mac)(key, _TAG_LEN)
        # Auth.tag(b, start, end, out, o) is the engine's own method: one bytecode frame
        # less per call (MicroPython takes frames over 11 words from the heap).
        self.tag = self._mac.tag
        self.last_hi = array("i", [0] * _N_LINKS)
        self.last_lo = array("i", [0] * _N_LINKS)
        self.dirty = False
        self.set_floor(floor)

    def set_floor(self, ts):
        """Accept only timestamps above ts on every link (at boot: the persisted reserve)."""
        hi, lo = _split(ts)
        i = 0
        while i < _N_LINKS:
            self.last_hi[i] = hi
            self.last_lo[i] = lo
            i += 1
        self.res_hi = hi
        self.res_lo = lo
        self.top_hi = hi
        self.top_lo = lo

    def reserved(self):
        """The timestamp to persist: every accepted timestamp is below it."""
        return (self.res_hi << 24) | self.res_lo

    def floor_s(self):
        """Seconds since 2015-01-01, rounded up, above every timestamp accepted or reserved at boot."""
        ts = (self.top_hi << 24) | self.top_lo
        return (ts + _m.TS_PER_S - 1) // _m.TS_PER_S

    def check(self, b, r, n):
        """0 when the signed n-byte frame at b[r] is authentic and newer on its link, else -C."""
        p = r + n - 2 - _m.SIG_LEN  # the trailer: link, timestamp, tag (kept small: see tag)
        if not self._mac.verify(b, r + 1, p + 7) or b[p] >= _N_LINKS:
            return -_C_BADSIG  # forged, signed with another key, or a link id out of range
        return self._advance(b, p)

    def _advance(self, b, p):
        k = b[p]
        lo = b[p + 1] | (b[p + 2] << 8) | (b[p + 3] << 16)
        hi = b[p + 4] | (b[p + 5] << 8) | (b[p + 6] << 16)
        if hi < self.last_hi[k] or (hi == self.last_hi[k] and lo <= self.last_lo[k]):
            return -_C_REPLAY
        self.last_hi[k] = hi
        self.last_lo[k] = lo
        if hi > self.top_hi or (hi == self.top_hi and lo > self.top_lo):
            self.top_hi = hi
            self.top_lo = lo
        if hi > self.res_hi or (hi == self.res_hi and lo >= self.res_lo):
            lo += WINDOW_TS
            if lo > _LO:
                lo -= _LO + 1
                hi += 1
            self.res_hi = hi
            self.res_lo = lo
            self.dirty = True
        return 0


class Signer:
    """The sending side of one link: its Auth, link id and a strictly increasing clock.

    ``next_ts()`` is the wall clock in 10 us units since 2015-01-01 UTC, or the last
    timestamp + 1 when the clock has not moved on (or went back); ``jump(floor_s)``
    (on the board's HELLO) moves it past the board's ``sign_floor_s``.
    """

    def __init__(self, key, link=0, clock=None):
        if link < 0 or link >= _N_LINKS:
            raise ValueError("link id %d is not in 0..%d" % (link, _N_LINKS - 1))
        import time

        self.auth = Auth(key)
        self.link = link
        self.clock = clock or time.time
        self.last = 0

    def next_ts(self):
        ts = int((self.clock() - EPOCH_2015) * _m.TS_PER_S)
        if ts <= self.last:
            ts = self.last + 1
        self.last = ts
        return ts

    def jump(self, floor_s):
        if floor_s * _m.TS_PER_S > self.last:
            self.last = floor_s * _m.TS_PER_S


def parse_key(text):
    """A link key from its file text: 64 hex digits (what ``agc keygen`` writes); ValueError."""
    t = text.strip()
    if len(t) != 2 * _m.KEY_LEN:
        raise ValueError("a link key file holds %d hex digits, this one %d characters"
                         % (2 * _m.KEY_LEN, len(t)))
    try:
        return bytes.fromhex(t)
    except ValueError:
        raise ValueError("a link key file holds only hex digits (0-9, a-f)")
