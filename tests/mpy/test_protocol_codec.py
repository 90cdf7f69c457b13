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
    tele = [1, 0, 2, -300, 300, 1, 2, 3, 4, 5, 900, 123456]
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
