"""Allocation-free frame encoder and streaming decoder (CPython and MicroPython).

``Encoder.encode(msg_id, values)`` writes one frame into the preallocated ``Encoder.buf``
and returns its length; ``Decoder.feed(data, n)`` takes received bytes in any chunking,
``Decoder.poll()`` returns the id of the next valid message (its wire integers in
``Decoder.values``) or -1.  The decoder never raises on any input, counts what it rejects
in ``Decoder.counters`` (indexes ``C_*`` from ``protocol.messages``) and resynchronises
by rescanning from the byte after a rejected frame start.  The frame layout, CRC and
versioning rules are in ``protocol/SPEC.md``.

Allocation: steady-state calls allocate nothing on MicroPython.  They use only byte
indexing, small-int arithmetic and slice *assignment* into preallocated buffers (which
MicroPython does without a heap slice object).  MicroPython also puts a bytecode
function's frame on the heap when its locals plus operand stack exceed 11 words, so
every function on the hot path is kept within that budget (hence the small helper
functions and the reused local names, each marked); ``tests/mpy/test_protocol_codec.py``
proves both with ``micropython.heap_lock()`` and a probe that watches ``gc.mem_alloc()``
from inside the calls.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

from array import array

from protocol import messages as _m

RX_CAP = const(256)  # receive buffer bytes: > 3 * MAX_FRAME so compaction always frees room
_SYNC = const(0xA5)
_MASK30 = const(0x3FFFFFFF)  # counters wrap at 2**30: they stay small ints on 32-bit ports

# Copies of messages' constants that MicroPython folds into the code only when they are
# defined in this module (tests check they agree with protocol.messages).
_C_OK = const(0)
_C_CRC = const(1)
_C_VERSION = const(2)
_C_UNKNOWN = const(3)
_C_LENGTH = const(4)
_C_SEQ_GAP = const(5)
_C_SKIPPED = const(6)
_C_OVERRUN = const(7)
_T_U8 = const(0)
_T_I8 = const(1)
_T_U16 = const(2)
_T_I16 = const(3)
_T_U4 = const(5)
_T_U4H = const(6)
_HELLO = const(1)
_SIGNED = const(0x80)
_SIG_LEN = const(13)

_VER = _m.VERSION_BYTE
_MAXP = _m.MAX_PAYLOAD


def _make_crc_table():
    t = array("H", [0] * 256)
    for i in range(256):
        t[i] = _m.crc16_update(0, bytes((i,)))
    return t


# CRC-16/MCRF4XX table: crc = (crc >> 8) ^ T[(crc ^ byte) & 0xFF].
CRC_TABLE = _make_crc_table()


def crc16(data, start=0, end=-1, crc=0xFFFF):
    """CRC-16/MCRF4XX of data[start:end] (init 0xFFFF); pass crc to continue a running one."""
    t = CRC_TABLE
    if end < 0:
        end = len(data)
    while start < end:
        crc = (crc >> 8) ^ t[(crc ^ data[start]) & 0xFF]
        start += 1
    return crc


def _crc(b, i, end, extra):
    """The frame CRC of b[i:end] followed by the CRC_EXTRA byte."""
    t = CRC_TABLE
    c = 0xFFFF
    while i < end:
        c = (c >> 8) ^ t[(c ^ b[i]) & 0xFF]
        i += 1
    return (c >> 8) ^ t[(c ^ extra) & 0xFF]


# Per-id tables (index = message id byte, 256 entries, so no bounds check is needed).
# _PLEN: full payload length of this side's definition, 255 = unknown id.
# _BLEN: shortest accepted payload (the base fields, before any minor-version extension).
# _TYPES: wire types in field order; _SPEC: per field (type, lo, hi, wrap) for the encoder.
_PLEN = bytearray(b"\xff" * 256)
_BLEN = bytearray(256)
_EXTRA = bytearray(256)
_TYPES = [b""] * 256  # unknown ids never reach these two (_PLEN says 255 first)
_SPEC = [()] * 256
assert _m.CRC_EXTRA[_m.HELLO] == _m.HELLO_FROZEN_EXTRA  # HELLO is frozen (SPEC section 3)
for _mid in _m.MESSAGES:
    _fields_def = _m.MESSAGES[_mid][1]
    _PLEN[_mid] = _m.payload_len(_mid)
    _BLEN[_mid] = _m.payload_len(_mid, _m.EXTENSIONS.get(_mid, len(_fields_def)))
    _EXTRA[_mid] = _m.CRC_EXTRA[_mid]
    _TYPES[_mid] = bytes([f[1] for f in _fields_def])
    _SPEC[_mid] = tuple([(f[1], f[2], f[3], f[4] == _m.WRAP) for f in _fields_def])
_scratch = bytearray(_m.MAX_PAYLOAD)  # zero-padded payload of an older minor's frame


def _put(b, p, s, v):
    """Saturate (or wrap) v per field spec s = (type, lo, hi, wrap), write it at b[p].

    Returns the offset after the field.
    """
    if s[3]:
        v &= s[2]
    elif v < s[1]:
        v = s[1]
    elif v > s[2]:
        v = s[2]
    s = s[0]  # reused: the wire type
    if s == _T_U16 or s == _T_I16:
        b[p] = v & 0xFF
        b[p + 1] = (v >> 8) & 0xFF
        return p + 2
    if s <= _T_I8:  # or _T_U8
        b[p] = v & 0xFF
        return p + 1
    if s == _T_U4:  # a new byte, low nibble
        b[p] = v & 0x0F
        return p + 1
    if s == _T_U4H:  # the high nibble of the previous byte
        b[p - 1] = (b[p - 1] & 0x0F) | ((v & 0x0F) << 4)
        return p
    b[p] = v & 0xFF  # T_U30
    b[p + 1] = (v >> 8) & 0xFF
    b[p + 2] = (v >> 16) & 0xFF
    b[p + 3] = (v >> 24) & 0x3F
    return p + 4


def _fields(b, f, values):
    """Write every field of spec tuple f from values into b from offset 5; return the end."""
    p = 5
    i = 0
    while i < len(f):
        p = _put(b, p, f[i], values[i])
        i += 1
    return p


def _unpack(b, p, types, vals):
    """Read the fields listed in `types` from b[p:] into vals (wire ints)."""
    i = 0
    while i < len(types):
        t = types[i]
        if t == _T_U16:
            v = b[p] | (b[p + 1] << 8)
            p += 2
        elif t == _T_I16:
            v = b[p] | (b[p + 1] << 8)
            if v > 32767:
                v -= 65536
            p += 2
        elif t == _T_U8:
            v = b[p]
            p += 1
        elif t == _T_U4:
            v = b[p] & 0x0F
            p += 1
        elif t == _T_U4H:
            v = b[p - 1] >> 4
        elif t == _T_I8:
            v = b[p]
            if v > 127:
                v -= 256
            p += 1
        else:  # T_U30: the two reserved top bits are ignored
            v = b[p] | (b[p + 1] << 8) | (b[p + 2] << 16) | ((b[p + 3] & 0x3F) << 24)
            p += 4
        vals[i] = v
        i += 1


def _classify(b, r, w):
    """Look at the frame candidate starting with SYNC at b[r] (bytes up to w buffered).

    Returns the frame length when b[r:] holds a valid frame, 0 when more bytes are
    needed to decide, or -C for a rejection to be counted in counters[C].  A frame of
    another major is judged like one of ours only when it is a HELLO, whose ID, base
    layout and CRC_EXTRA are frozen across majors (SPEC section 3): so it is accepted
    only with its CRC right, never on its header alone.
    """
    if r + 5 > w:
        return 0  # judge only whole headers, so on_reject hooks can read the ID byte
    v = b[r + 1]
    if v != _VER:
        if (v >> 4) != (~v & 0x0F):
            return -_C_SKIPPED  # that SYNC was just a data byte
        if b[r + 2] != _HELLO:  # shaped like a version byte: another major's frame
            return -_C_VERSION
    v = b[r + 2] & 0x7F  # reused: the message id (ID byte bit 7: signed)
    ln = b[r + 4]
    if _PLEN[v] == 255:
        return -_C_UNKNOWN
    if ln < _BLEN[v] or ln > _MAXP:
        return -_C_LENGTH
    if b[r + 2] & _SIGNED:
        ln += _SIG_LEN  # reused: the bytes between the header and the CRC
    if r + 7 + ln > w:
        return 0
    w = r + 5 + ln  # reused: offset of the CRC
    ln = _crc(b, r + 1, w, _EXTRA[v])  # reused: the expected CRC
    if b[w] != (ln & 0xFF) or b[w + 1] != (ln >> 8):
        return -_C_CRC
    return w + 2 - r


def _inner_frame(b, j, w):
    """True when a complete valid frame starts at some b[j..w) (no side effects)."""
    while j + 7 <= w:
        if b[j] == _SYNC and _classify(b, j, w) > 0:
            return True
        j += 1
    return False


def _copy(dst, w, src, k):
    """dst[w:w + k] = src[:k] without a slice object."""
    i = 0
    while i < k:
        dst[w + i] = src[i]
        i += 1


class Encoder:
    """Writes frames into the preallocated ``buf`` (MAX_FRAME bytes); see ``encode``."""

    def __init__(self):
        self.buf = bytearray(_m.MAX_FRAME)
        self.seq = 0  # sequence number of the next frame

    def encode(self, msg_id, values, seq=-1):
        """Write one frame of msg_id with wire ints `values` (every field, field order).

        Returns the frame length (the frame is ``buf[:n]``).  Values are saturated to each
        field's range, or taken modulo its width for WRAP fields (ids, counters, flags),
        never wrapped otherwise.  seq=-1 uses and advances ``self.seq``.  Returns 0 (and
        writes nothing) for an id this side does not define.
        """
        if msg_id < 0 or msg_id > 255 or _PLEN[msg_id] == 255:
            return 0
        if len(values) < len(_SPEC[msg_id]):  # a caller of an older minor: the rest is 0
            values = list(values) + [0] * (len(_SPEC[msg_id]) - len(values))
        if seq < 0:
            seq = self.seq
            self.seq = (seq + 1) & 0xFF
        b = self.buf
        b[0] = _SYNC
        b[1] = _VER
        b[2] = msg_id
        b[3] = seq & 0xFF
        b[4] = _PLEN[msg_id]
        seq = _fields(b, _SPEC[msg_id], values)  # reused: end of payload
        msg_id = _crc(b, 1, seq, _EXTRA[msg_id])  # reused: the CRC
        b[seq] = msg_id & 0xFF
        b[seq + 1] = msg_id >> 8
        return seq + 2

    def sign(self, n, auth, link, ts):
        """Turn the unsigned frame ``buf[:n]`` into a signed one; return its new length.

        ``auth``: a ``protocol.sign.Auth`` holding the link key; ``link``: link id
        0..N_LINKS-1; ``ts``: the frame's timestamp (10 us units since 2015-01-01 UTC,
        an int below 2**48, strictly greater than the last one sent on this link).
        """
        b = self.buf
        b[2] |= _SIGNED
        p = n - 2  # the trailer replaces the CRC, which moves behind it
        b[p] = link
        i = 0
        while i < 6:
            b[p + 1 + i] = (ts >> (8 * i)) & 0xFF
            i += 1
        auth.tag(b, 1, p + 7, b, p + 7)
        p += _SIG_LEN
        i = _crc(b, 1, p, _EXTRA[b[2] & 0x7F])
        b[p] = i & 0xFF
        b[p + 1] = i >> 8
        return p + 2


class Decoder:
    """Streaming frame decoder: ``feed`` bytes, ``poll`` for message ids; never raises."""

    def __init__(self):
        self.buf = bytearray(RX_CAP)
        self._r = 0  # first unparsed byte in buf
        self._w = 0  # end of received bytes in buf
        self.values = [0] * _m.MAX_FIELDS
        self.counters = [0] * _m.N_COUNTERS
        self.msg_id = -1
        self.seq = -1
        self.length = 0  # payload length of the last message (longer = newer minor)
        self._last_seq = -1
        self.base = 0  # stream offset of buf[0] (mod 2**30), for tools that report offsets
        self.on_reject = None  # optional callable(counter_index, buf_offset); the whole header is in buf
        self.auth = None  # optional protocol.sign.Auth: signed frames are verified, see poll
        self.major = -1  # protocol major of the last message's VER byte (another one: a frozen HELLO)
        self.signed = False  # the last message was signed (and verified, when auth is set)
        self.start = 0  # buf offset of the last message's frame, valid until the next feed
        self.frame_len = 0

    @property
    def nfields(self):
        """How many entries of ``values`` the last message filled."""
        return len(_TYPES[self.msg_id]) if self.msg_id >= 0 else 0

    def reset(self):
        """Drop buffered bytes and forget the last sequence number (counters are kept)."""
        self.base = (self.base + self._w) & _MASK30
        self._r = 0
        self._w = 0
        self._last_seq = -1

    def feed(self, data, n=-1):
        """Append n bytes of data (all when n < 0); return how many were taken.

        Bytes that do not fit (call ``poll`` between feeds of more than ~180 bytes) are
        dropped and counted in ``counters[C_OVERRUN]``.
        """
        if n < 0 or n > len(data):
            n = len(data)
        w = self._w
        if w + n > RX_CAP and self._r > 0:
            w = self._compact()
        k = RX_CAP - w
        if k > n:
            k = n
        if k == len(data):
            self.buf[w:w + k] = data
        else:
            _copy(self.buf, w, data, k)
        self._w = w + k
        if k < n:
            self.counters[_C_OVERRUN] = (self.counters[_C_OVERRUN] + n - k) & _MASK30
        return k

    def _compact(self):
        """Move the unparsed bytes to the front of buf; return the new write offset."""
        b = self.buf
        r = self._r
        w = self._w
        self.base = (self.base + r) & _MASK30
        k = 0
        while r < w:
            b[k] = b[r]
            k += 1
            r += 1
        self._r = 0
        self._w = k
        return k

    def poll(self):
        """Return the id of the next valid message in the buffered bytes, or -1."""
        b = self.buf
        r = self._r
        w = self._w
        while r < w:
            if b[r] != _SYNC:
                r = self._skip(r, _C_SKIPPED)
                continue
            x = _classify(b, r, w)
            if x == 0:
                if w - r > 7 and _inner_frame(b, r + 1, w):
                    # A complete valid frame starts inside this unfinished candidate, so
                    # the candidate was cut short (or is noise): give it up now rather
                    # than wait up to MAX_FRAME bytes for its CRC to fail.
                    r = self._skip(r, _C_CRC)  # as when its CRC fails later
                    continue
                break  # wait for more bytes
            if x < 0:
                r = self._skip(r, -x)
                continue
            if b[r + 2] & _SIGNED and self.auth is not None:
                c = self.auth.check(b, r, x)  # 0 = authentic and newer, else -C_BADSIG/-C_REPLAY
                if c < 0:
                    # A whole frame with a right CRC: drop all of it, not just its SYNC.
                    self._skip(r, -c)
                    r += x
                    continue
            self._accept(b, r, x)
            self._r = r + x
            return self.msg_id
        if r >= w:
            self.base = (self.base + w) & _MASK30
            r = 0
            self._w = 0
        self._r = r
        return -1

    def _skip(self, r, c):
        self.counters[c] = (self.counters[c] + 1) & _MASK30
        if self.on_reject is not None:
            self.on_reject(c, r)
        return r + 1

    def _accept(self, b, r, n):
        """Decode the valid n-byte frame at b[r] into values, msg_id, seq, length; count it.

        A (frozen) HELLO of another major is counted as C_VERSION, not C_OK, and leaves
        the sequence tracking alone: it comes from another program.
        """
        self.start = r
        self.frame_len = n
        self.msg_id = b[r + 2] & 0x7F
        self.signed = (b[r + 2] & _SIGNED) != 0
        self.major = b[r + 1] & 0x0F
        self.length = b[r + 4]
        if self.length < _PLEN[self.msg_id]:
            self._unpack_short(b, r)
        else:  # equal, or longer from a newer minor: the tail is ignored
            _unpack(b, r + 5, _TYPES[self.msg_id], self.values)
        self.seq = b[r + 3]
        if b[r + 1] != _VER:
            self.counters[_C_VERSION] = (self.counters[_C_VERSION] + 1) & _MASK30
            return
        if self._last_seq >= 0:
            r = (self.seq - self._last_seq - 1) & 0xFF  # reused: frames missed
            if r != 255:  # 255: the same seq again (a duplicate), not a gap
                self.counters[_C_SEQ_GAP] = (self.counters[_C_SEQ_GAP] + r) & _MASK30
        self._last_seq = self.seq
        self.counters[_C_OK] = (self.counters[_C_OK] + 1) & _MASK30

    def _unpack_short(self, b, r):
        """An older minor's shorter payload: the fields it lacks read as 0."""
        s = _scratch
        n = self.length
        i = 0
        while i < len(s):
            s[i] = b[r + 5 + i] if i < n else 0
            i += 1
        _unpack(s, 0, _TYPES[self.msg_id], self.values)
