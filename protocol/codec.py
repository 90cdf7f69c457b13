"""Allocation-free frame encoder and streaming decoder (CPython and MicroPython).

``Encoder.encode(msg_id, values)`` writes one frame into the preallocated ``Encoder.buf``
and returns its length; ``Decoder.feed(data, n)`` takes received bytes in any chunking,
``Decoder.poll()`` returns the id of the next valid message (its wire integers in
``Decoder.values``) or -1.  The decoder never raises on any input, counts what it rejects
in ``Decoder.counters`` (indexes ``C_*`` from ``protocol.messages``) and resynchronises
by rescanning from the byte after a rejected frame start.

Steady-state calls allocate nothing on MicroPython: only byte indexing, small-int
arithmetic and slice *assignment* into preallocated buffers (which MicroPython performs
without a heap slice).  Values are wire integers; ``protocol.host`` converts SI units.
The frame layout, CRC and versioning rules are in ``protocol/SPEC.md``.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

from array import array

from protocol import messages as _m

RX_CAP = const(256)  # receive buffer bytes: > 3 * MAX_FRAME so compaction always frees room
_SYNC = const(0xA5)
_OK_MASK = const(0x3FFFFFFF)  # counters wrap at 2**30: they stay small ints on 32-bit ports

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


# Per-id tables (index = message id byte, 256 entries, so no bounds check is needed).
# _PLEN: full payload length of this side's definition, 255 = unknown id.
# _BLEN: shortest accepted payload (the base fields, before any minor-version extension).
_PLEN = bytearray(b"\xff" * 256)
_BLEN = bytearray(256)
_EXTRA = bytearray(256)
_TYPES = [None] * 256
_LO = [None] * 256
_HI = [None] * 256
_WRAP = [None] * 256
for _mid in _m.MESSAGES:
    _fields = _m.MESSAGES[_mid][1]
    _PLEN[_mid] = _m.payload_len(_mid)
    _BLEN[_mid] = _m.payload_len(_mid, _m.EXTENSIONS.get(_mid, len(_fields)))
    _EXTRA[_mid] = _m.CRC_EXTRA[_mid]
    _TYPES[_mid] = bytes([f[1] for f in _fields])
    _LO[_mid] = tuple([f[2] for f in _fields])
    _HI[_mid] = tuple([f[3] for f in _fields])
    _WRAP[_mid] = bytes([f[4] for f in _fields])


def _put(b, p, t, v):
    """Write wire integer v of type t at b[p]; return the next offset."""
    if t == 2 or t == 3:  # T_U16, T_I16
        b[p] = v & 0xFF
        b[p + 1] = (v >> 8) & 0xFF
        return p + 2
    if t <= 1:  # T_U8, T_I8
        b[p] = v & 0xFF
        return p + 1
    if t == 5:  # T_U4: a new byte, low nibble
        b[p] = v & 0x0F
        return p + 1
    if t == 6:  # T_U4H: high nibble of the previous byte
        b[p - 1] = (b[p - 1] & 0x0F) | ((v & 0x0F) << 4)
        return p
    # T_U30
    b[p] = v & 0xFF
    b[p + 1] = (v >> 8) & 0xFF
    b[p + 2] = (v >> 16) & 0xFF
    b[p + 3] = (v >> 24) & 0x3F
    return p + 4


class Encoder:
    """Writes frames into the preallocated ``buf`` (MAX_FRAME bytes); see ``encode``."""

    def __init__(self):
        self.buf = bytearray(_m.MAX_FRAME)
        self.seq = 0  # sequence number of the next frame

    def encode(self, msg_id, values, seq=-1):
        """Write one frame of msg_id with wire ints `values` (field order); return its length.

        Values are saturated to each field's range (or wrapped for WRAP fields); missing
        trailing values are sent as 0.  seq=-1 uses and advances ``self.seq``.  Returns 0
        (and writes nothing) for an id this side does not define.
        """
        if msg_id < 0 or msg_id > 255 or _PLEN[msg_id] == 255:
            return 0
        if seq < 0:
            seq = self.seq
            self.seq = (seq + 1) & 0xFF
        b = self.buf
        b[0] = _SYNC
        b[1] = _VER
        b[2] = msg_id
        b[3] = seq & 0xFF
        b[4] = _PLEN[msg_id]
        p = self._fields(b, msg_id, values)
        c = crc16(b, 1, p)
        c = (c >> 8) ^ CRC_TABLE[(c ^ _EXTRA[msg_id]) & 0xFF]
        b[p] = c & 0xFF
        b[p + 1] = c >> 8
        return p + 2

    def _fields(self, b, msg_id, values):
        types = _TYPES[msg_id]
        lo = _LO[msg_id]
        hi = _HI[msg_id]
        wrap = _WRAP[msg_id]
        nv = len(values)
        p = 5
        i = 0
        while i < len(types):
            v = values[i] if i < nv else 0
            if wrap[i]:
                v &= hi[i]
            elif v < lo[i]:
                v = lo[i]
            elif v > hi[i]:
                v = hi[i]
            p = _put(b, p, types[i], v)
            i += 1
        return p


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
        self.nfields = 0  # number of entries of `values` the last message filled
        self._last_seq = -1
        self.base = 0  # stream offset of buf[0] (mod 2**30), for tools that report offsets
        self.on_reject = None  # optional callable(counter_index, buf_offset) for tools

    def reset(self):
        """Drop buffered bytes and forget the last sequence number (counters are kept)."""
        self.base = (self.base + self._w) & _OK_MASK
        self._r = 0
        self._w = 0
        self._last_seq = -1

    def feed(self, data, n=-1):
        """Append n bytes of data (all when n < 0); return how many were taken.

        Bytes that do not fit (call ``poll`` between feeds of more than ~180 bytes) are
        dropped and counted in ``counters[C_OVERRUN]``.
        """
        ld = len(data)
        if n < 0 or n > ld:
            n = ld
        b = self.buf
        w = self._w
        if w + n > RX_CAP and self._r > 0:
            r = self._r
            self.base = (self.base + r) & _OK_MASK
            k = 0
            while r < w:  # move the unparsed tail to the front, byte by byte (no slice)
                b[k] = b[r]
                k += 1
                r += 1
            self._r = 0
            w = k
        k = RX_CAP - w
        if k > n:
            k = n
        if k == ld:
            b[w:w + k] = data
        else:
            i = 0
            while i < k:
                b[w + i] = data[i]
                i += 1
        self._w = w + k
        if k < n:
            self.counters[7] = (self.counters[7] + n - k) & _OK_MASK  # C_OVERRUN
        return k

    def poll(self):
        """Return the id of the next valid message in the buffered bytes, or -1."""
        b = self.buf
        w = self._w
        r = self._r
        while r < w:
            if b[r] != _SYNC:
                r = self._skip(r, 6)  # C_SKIPPED
                continue
            if r + 5 > w:
                if r + 1 < w and b[r + 1] != _VER:
                    r = self._reject_ver(r)
                    continue
                break
            r2 = self._check(b, r)
            if r2 == r:
                break  # a complete-looking header: wait for the rest of the frame
            if r2 > r:
                self._r = r2
                return self.msg_id
            r = -r2
        if r >= w:
            self.base = (self.base + w) & _OK_MASK
            r = w = 0
            self._w = 0
        self._r = r
        return -1

    def _skip(self, r, c):
        self.counters[c] = (self.counters[c] + 1) & _OK_MASK
        if self.on_reject is not None:
            self.on_reject(c, r)
        return r + 1

    def _reject_ver(self, r):
        v = self.buf[r + 1]
        if (v >> 4) == (~v & 0x0F):  # shaped like a version byte: another major
            return self._skip(r, 2)  # C_VERSION
        return self._skip(r, 6)  # C_SKIPPED: the SYNC was just a data byte

    def _check(self, b, r):
        """Validate the frame starting at b[r] (header present).

        Returns r (incomplete: wait), the offset after the frame (valid: decoded into
        values), or -(r + 1) after counting a rejection.
        """
        if b[r + 1] != _VER:
            return -self._reject_ver(r)
        mid = b[r + 2]
        ln = b[r + 4]
        if _PLEN[mid] == 255:
            return -self._skip(r, 3)  # C_UNKNOWN
        if ln < _BLEN[mid] or ln > _MAXP:
            return -self._skip(r, 4)  # C_LENGTH
        end = r + 5 + ln
        if end + 2 > self._w:
            return r
        c = crc16(b, r + 1, end)
        c = (c >> 8) ^ CRC_TABLE[(c ^ _EXTRA[mid]) & 0xFF]
        if b[end] != (c & 0xFF) or b[end + 1] != (c >> 8):
            return -self._skip(r, 1)  # C_CRC
        self._unpack(b, r + 5, mid, ln)
        s = b[r + 3]
        if self._last_seq >= 0:
            g = (s - self._last_seq - 1) & 0xFF
            if g != 255:  # 255: the same seq again (a duplicate), not a gap
                self.counters[5] = (self.counters[5] + g) & _OK_MASK  # C_SEQ_GAP
        self._last_seq = s
        self.seq = s
        self.msg_id = mid
        self.length = ln
        self.counters[0] = (self.counters[0] + 1) & _OK_MASK  # C_OK
        return end + 2

    def _unpack(self, b, p, mid, ln):
        types = _TYPES[mid]
        vals = self.values
        end = p + ln
        n = len(types)
        self.nfields = n
        i = 0
        while i < n:
            t = types[i]
            if t == 2:  # T_U16
                v = (b[p] | (b[p + 1] << 8)) if p + 2 <= end else 0
                p += 2
            elif t == 3:  # T_I16
                v = (b[p] | (b[p + 1] << 8)) if p + 2 <= end else 0
                if v > 32767:
                    v -= 65536
                p += 2
            elif t == 0:  # T_U8
                v = b[p] if p < end else 0
                p += 1
            elif t == 5:  # T_U4
                v = (b[p] & 0x0F) if p < end else 0
                p += 1
            elif t == 6:  # T_U4H
                v = (b[p - 1] >> 4) if p <= end else 0
            elif t == 1:  # T_I8
                v = b[p] if p < end else 0
                if v > 127:
                    v -= 256
                p += 1
            else:  # T_U30: the two reserved top bits are ignored
                v = (b[p] | (b[p + 1] << 8) | (b[p + 2] << 16) | ((b[p + 3] & 0x3F) << 24)) \
                    if p + 4 <= end else 0
                p += 4
            vals[i] = v
            i += 1
