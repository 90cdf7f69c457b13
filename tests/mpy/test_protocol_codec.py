"""Codec behaviour shared by CPython (pytest) and MicroPython (tools/mpytest.py).

Plain asserts only.  The allocation tests lock the heap on MicroPython, so any
allocation in feed/poll/encode raises MemoryError there.
"""

from protocol import messages as m
from protocol.codec import Decoder, Encoder, crc16
from protocol.compat import IS_MICROPYTHON

if IS_MICROPYTHON:
    import micropython
    import gc


def _frames(enc, items):
    out = bytearray()
    for mid, vals in items:
        n = enc.encode(mid, vals)
        out.extend(enc.buf[:n])
    return bytes(out)


def test_crc_check_value():
    assert crc16(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


def test_setpoint_frame_is_12_bytes():
    enc = Encoder()
    assert enc.encode(m.SETPOINT, (1500, 3000, 2, 1)) == 12


def test_round_trip_every_message():
    enc = Encoder()
    dec = Decoder()
    for mid in sorted(m.MESSAGES):
        fields = m.MESSAGES[mid][1]
        vals = [f[3] for f in fields]  # every field at its maximum
        n = enc.encode(mid, vals)
        dec.feed(enc.buf, n)
        assert dec.poll() == mid
        assert dec.values[:len(fields)] == vals
        assert dec.poll() == -1


def test_saturates_never_wraps():
    enc = Encoder()
    dec = Decoder()
    n = enc.encode(m.SETPOINT, (70000, -40000, 17, 0x1F))
    dec.feed(enc.buf, n)
    assert dec.poll() == m.SETPOINT
    # d and alpha saturate; wp_id wraps modulo 16; flags keep their 4 bits.
    assert dec.values[:4] == [65535, -31416, 1, 15]


def test_byte_by_byte_and_garbage():
    enc = Encoder()
    dec = Decoder()
    data = b"\x00\xa5\xa5\xe1\x07zz" + _frames(enc, [(m.STOP, (m.STOP_ESTOP,)),
                                                   (m.SETPOINT, (100, -5, 3, 0))])
    got = []
    for i in range(len(data)):
        dec.feed(data[i:i + 1])
        mid = dec.poll()
        while mid >= 0:
            got.append((mid, dec.values[0]))
            mid = dec.poll()
    assert got == [(m.STOP, m.STOP_ESTOP), (m.SETPOINT, 100)]


def test_other_major_is_counted_not_decoded():
    enc = Encoder()
    dec = Decoder()
    n = enc.encode(m.SETPOINT, (1, 2, 3, 0))
    frame = bytearray(enc.buf[:n])
    frame[1] = ((~2 & 0x0F) << 4) | 2  # major 2
    dec.feed(frame)
    assert dec.poll() == -1
    assert dec.counters[m.C_VERSION] == 1
    assert dec.counters[m.C_OK] == 0


def test_bad_crc_counted():
    enc = Encoder()
    dec = Decoder()
    n = enc.encode(m.SETPOINT, (1, 2, 3, 0))
    frame = bytearray(enc.buf[:n])
    frame[6] ^= 0x10
    dec.feed(frame)
    assert dec.poll() == -1
    assert dec.counters[m.C_CRC] == 1


def test_zero_alloc_steady_state():
    enc = Encoder()
    dec = Decoder()
    vals = [1500, 3000, 2, 1]
    tele = [1, 0, 2, -300, 300, 1, 2, 3, 4, 5, 900, 123456, 0, 0, 0]
    chunk = bytearray(8)
    # Warm up (first calls may intern or grow nothing, but be safe).
    n = enc.encode(m.SETPOINT, vals)
    dec.feed(enc.buf, n)
    dec.poll()
    if IS_MICROPYTHON:
        gc.collect()
        before = gc.mem_alloc()
        micropython.heap_lock()
    try:
        ok = 0
        for i in range(200):
            n = enc.encode(m.SETPOINT, vals)
            dec.feed(enc.buf, n)
            if dec.poll() == m.SETPOINT:
                ok += 1
            n = enc.encode(m.TELEMETRY, tele)
            # feed in 3-byte chunks via a preallocated buffer
            p = 0
            while p < n:
                k = 0
                while k < 3 and p + k < n:
                    chunk[k] = enc.buf[p + k]
                    k += 1
                dec.feed(chunk, k)
                p += k
                if dec.poll() == m.TELEMETRY:
                    ok += 1
        dec.feed(b"\xa5\xe1\x63garbage\x00", 11)
        dec.poll()
    finally:
        if IS_MICROPYTHON:
            micropython.heap_unlock()
    if IS_MICROPYTHON:
        assert gc.mem_alloc() - before == 0
    assert ok == 400


class _ProbeBuf:
    """A bytearray stand-in that records, on every element access, how much heap is in
    use compared with `base`: MicroPython heap-allocates the frame of a bytecode function
    whose locals plus stack exceed 11 words, and such a frame is live (so visible in
    gc.mem_alloc()) while the codec touches its buffer from inside that function."""

    def __init__(self, n):
        self.b = bytearray(n)
        self.peak = 0
        self.base = 0

    def arm(self):
        gc.collect()
        self.peak = 0
        self.base = gc.mem_alloc()

    def __len__(self):
        return len(self.b)

    def __getitem__(self, i):
        d = gc.mem_alloc() - self.base
        if d > self.peak:
            self.peak = d
        return self.b[i]

    def __setitem__(self, i, v):
        if isinstance(i, int):  # a slice given to a Python class is itself heap-allocated
            d = gc.mem_alloc() - self.base
            if d > self.peak:
                self.peak = d
        self.b[i] = v


def test_no_heap_frames_on_the_hot_path():
    if not IS_MICROPYTHON:
        return  # CPython frames are not the question
    enc = Encoder()
    dec = Decoder()
    enc.buf = _ProbeBuf(m.MAX_FRAME)
    dec.buf = _ProbeBuf(256)
    cases = [
        (m.SETPOINT, [1500, -3000, 2, 1]),
        (m.TELEMETRY, [1, 0, 2, -300, 300, 1, 2, 3, 4, 5, 900, 123456, 7, 8, 9]),
        (m.HELLO, [1, 0, m.FINGERPRINT, 0, 0, 0, 0, 0, 77]),
        (m.CONFIG, [1000, 150, 300, 0, 100, 10]),
    ]
    for mid, vals in cases:
        enc.buf.arm()
        n = enc.encode(mid, vals)
        assert enc.buf.peak == 0, ("encode", mid, enc.buf.peak)
        frame = bytes(enc.buf.b[:n]) + b"\x00"
        dec.buf.arm()
        dec.feed(frame, n - 3)  # partial frame: poll looks inside it, then waits
        assert dec.poll() == -1
        assert dec.buf.peak == 0, ("partial", mid, dec.buf.peak)
        dec.feed(frame[n - 3:], 3)  # (the slice is made before arming below)
        dec.buf.arm()
        got = dec.poll()
        assert got == mid
        assert dec.buf.peak == 0, ("decode", mid, dec.buf.peak)
    junk = b"\xa5\x12\xa5\xe1\x63\x00\x01zz\xa5\xd2\x02\x00\x05\xa5\xe1\x02\x00\x05\x00\x00\x00\x00\x00\x00\x00."
    dec.buf.arm()
    dec.feed(junk, len(junk) - 1)
    assert dec.poll() == -1
    assert dec.buf.peak == 0, ("reject paths", dec.buf.peak)


def test_feed_counts_overrun_and_takes_n():
    dec = Decoder()
    enc = Encoder()
    n = enc.encode(m.STOP, [m.STOP_NOW])
    assert dec.feed(enc.buf, n) == n  # only n of the 71-byte buffer
    assert dec.poll() == m.STOP
    big = bytearray(300)
    assert dec.feed(big) == 256
    assert dec.counters[m.C_OVERRUN] == 44
    assert dec.poll() == -1
    assert dec.counters[m.C_SKIPPED] == 256


def test_newer_minor_longer_payload_is_accepted():
    from protocol.codec import _crc
    enc = Encoder()
    n = enc.encode(m.SETPOINT, [1500, 3000, 2, 0])
    f = bytearray(enc.buf[:n - 2])
    f[4] += 2
    f.append(0x11)
    f.append(0x22)
    c = _crc(f, 1, len(f), m.CRC_EXTRA[m.SETPOINT])
    f.append(c & 0xFF)
    f.append(c >> 8)
    dec = Decoder()
    dec.feed(f)
    assert dec.poll() == m.SETPOINT
    assert dec.values[:4] == [1500, 3000, 2, 0]
    assert dec.length == 7


def test_sequence_gaps_and_duplicates():
    enc = Encoder()
    dec = Decoder()
    for seq in (250, 251, 251, 255, 1):
        n = enc.encode(m.STOP, [0], seq)
        dec.feed(enc.buf, n)
        assert dec.poll() == m.STOP
        assert dec.seq == seq
    # 251 again is a duplicate; 252..254 and 0 are missing.
    assert dec.counters[m.C_SEQ_GAP] == 4
    assert dec.counters[m.C_OK] == 5


def test_unknown_id_encodes_nothing():
    enc = Encoder()
    assert enc.encode(0x63, [1]) == 0
    assert enc.encode(-1, [1]) == 0
    assert enc.encode(300, [1]) == 0


def test_codec_constants_agree_with_messages():
    from protocol import codec
    for name in ("C_OK", "C_CRC", "C_VERSION", "C_UNKNOWN", "C_LENGTH", "C_SEQ_GAP",
                 "C_SKIPPED", "C_OVERRUN", "T_U8", "T_I8", "T_U16", "T_I16", "T_U4", "T_U4H"):
        if hasattr(codec, "_" + name):  # MicroPython folds _-prefixed consts away
            assert getattr(codec, "_" + name) == getattr(m, name), name
    assert m.MAX_FIELDS == max([len(f) for _, f in m.MESSAGES.values()])
    assert m.MAX_FRAME == m.OVERHEAD + m.MAX_PAYLOAD + m.SIG_LEN
    assert m.OVERHEAD == m.HEADER_LEN + m.CRC_LEN
    assert m.VERSION_BYTE & 0x0F == m.PROTOCOL_MAJOR
    assert m.N_COUNTERS == len(m.COUNTER_NAMES)


def test_on_reject_sees_the_whole_header_byte_by_byte():
    enc = Encoder()
    n = enc.encode(m.STOP, [0])
    frame = bytearray(enc.buf[:n])
    frame[1] = ((~2 & 0x0F) << 4) | 2  # a STOP of major 2 (only HELLO is judged across majors)
    dec = Decoder()
    seen = []

    def hook(counter, offset):
        if counter == m.C_VERSION:
            seen.append((dec.buf[offset + 1] & 0x0F, dec.buf[offset + 2]))

    dec.on_reject = hook
    one = bytearray(1)
    for i in range(n):
        one[0] = frame[i]
        dec.feed(one)
        assert dec.poll() == -1
    assert seen == [(2, m.STOP)]
