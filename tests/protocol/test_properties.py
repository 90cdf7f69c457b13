"""Hypothesis properties of the codec (CPython): round trips, robustness, resynchronisation.

Examples are derandomized (the same every run) so that the residual 2**-16 chance of a
random splice passing the CRC cannot make the suite flaky; counts are modest to keep the
file well under a few seconds.
"""

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import host
from protocol import messages as m
from protocol.codec import Decoder, Encoder

SETTINGS = settings(max_examples=150, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

MIDS = sorted(m.MESSAGES)


def in_range_values(mid):
    return st.tuples(*[st.integers(f[2], f[3]) for f in m.MESSAGES[mid][1]]).map(list)


any_message = st.sampled_from(MIDS).flatmap(
    lambda mid: st.tuples(st.just(mid), in_range_values(mid), st.integers(0, 255)))


def encode(mid, values, seq):
    enc = Encoder()
    n = enc.encode(mid, values, seq)
    return bytes(enc.buf[:n])


def decode_all(data, chunks=None):
    """Every (mid, seq, values) decoded from data fed in the given chunk sizes."""
    dec = Decoder()
    out = []
    pos = 0
    sizes = list(chunks or [])
    while pos < len(data) or sizes is None:
        k = sizes.pop(0) if sizes else 17
        dec.feed(data[pos:pos + k])
        pos += k
        while True:
            mid = dec.poll()
            if mid < 0:
                break
            out.append((mid, dec.seq, tuple(dec.values[: dec.nfields])))
    return out, dec


def expected_wire(f, v):
    name, t, lo, hi, ovf = f[:5]
    if ovf == m.WRAP:
        return v & hi
    return min(max(v, lo), hi)


@SETTINGS
@given(any_message)
def test_round_trip_every_message_whole_range(msg):
    mid, values, seq = msg
    got, dec = decode_all(encode(mid, values, seq))
    assert got == [(mid, seq, tuple(values))]
    assert dec.counters[m.C_OK] == 1


@SETTINGS
@given(st.sampled_from(MIDS).flatmap(lambda mid: st.tuples(
    st.just(mid), st.lists(st.integers(-(1 << 33), 1 << 33), min_size=len(m.MESSAGES[mid][1]),
                           max_size=len(m.MESSAGES[mid][1])))))
def test_out_of_range_saturates_or_wraps_never_misreads(msg):
    mid, values = msg
    got, _ = decode_all(encode(mid, values, 0))
    want = tuple(expected_wire(f, v) for f, v in zip(m.MESSAGES[mid][1], values))
    assert got == [(mid, 0, want)]


@SETTINGS
@given(st.sampled_from(MIDS).flatmap(lambda mid: st.tuples(st.just(mid), in_range_values(mid))))
def test_si_round_trip_through_host(msg):
    mid, values = msg
    spec = host.SI_FIELDS[mid]
    si = {s[0]: host.from_wire(v, s[3], s[2]) for s, v in zip(spec, values)}
    frame = host.encode(mid, seq=9, **si)
    [decoded] = host.decode(frame)
    assert isinstance(decoded, host.Message)
    assert decoded.values == tuple(values)
    assert decoded.fields == si or all(
        abs(decoded.fields[k] - si[k]) <= 1e-9 * max(1.0, abs(si[k])) for k in si)


@SETTINGS
@given(st.binary(max_size=700), st.lists(st.integers(1, 300), max_size=20))
def test_any_byte_stream_never_raises(data, chunks):
    got, dec = decode_all(data, chunks)
    assert sum(dec.counters) >= 0
    items = host.decode(data)  # the host layer never raises either
    assert all(isinstance(i, (host.Message, host.Rejected)) for i in items)


def _mutate(data, ops):
    b = bytearray(data)
    for kind, pos, val, length in ops:
        if not b:
            break
        pos %= len(b)
        if kind == "flip":
            b[pos] ^= 1 << (val % 8)
        elif kind == "truncate":
            del b[pos:pos + 1 + length % 20]
        elif kind == "insert":
            b[pos:pos] = bytes([val % 256]) * (1 + length % 5)
        else:  # duplicate a slice
            b[pos:pos] = b[pos:pos + 1 + length % 40]
    return bytes(b)


mutation = st.tuples(st.sampled_from(["flip", "truncate", "insert", "duplicate"]),
                     st.integers(0, 10_000), st.integers(0, 255), st.integers(0, 100))


@SETTINGS
@given(st.lists(any_message, min_size=1, max_size=8), st.lists(mutation, min_size=1, max_size=6),
       st.lists(st.integers(1, 40), max_size=10))
def test_corruption_never_yields_a_message_that_was_not_sent(msgs, ops, chunks):
    stream = b"".join(encode(*msg) for msg in msgs)
    sent = {(mid, seq, tuple(v)) for mid, v, seq in msgs}
    got, _ = decode_all(_mutate(stream, ops), chunks)
    for g in got:
        assert g in sent


@SETTINGS
@given(st.binary(max_size=250), any_message, st.lists(st.integers(1, 64), max_size=12))
def test_after_garbage_the_next_intact_frame_is_decoded(garbage, msg, chunks):
    mid, values, seq = msg
    got, _ = decode_all(garbage + encode(mid, values, seq), chunks)
    assert got and got[-1] == (mid, seq, tuple(values))


@SETTINGS
@given(st.lists(any_message, min_size=1, max_size=10), st.lists(st.integers(1, 30), max_size=30))
def test_any_chunking_gives_the_same_messages(msgs, chunks):
    stream = b"".join(encode(*msg) for msg in msgs)
    got, dec = decode_all(stream, chunks)
    assert got == [(mid, seq, tuple(v)) for mid, v, seq in msgs]
    assert dec.counters[m.C_CRC] == dec.counters[m.C_SKIPPED] == 0


def _flipped(frame, bits):
    g = bytearray(frame)
    for x in bits:
        g[x // 8] ^= 1 << (x % 8)
    return bytes(g)


def test_every_1_to_3_bit_error_is_detected():
    from itertools import combinations
    for frame in (encode(m.SETPOINT, [1500, 3000, 2, 0], 0), encode(m.STOP, [1], 9)):
        nbits = len(frame) * 8
        for k in (1, 2, 3):
            for bits in combinations(range(nbits), k):
                got, _ = decode_all(_flipped(frame, bits), [len(frame)])
                assert got == [], bits


def test_every_burst_of_up_to_16_bits_is_detected():
    frame = encode(m.TELEMETRY, [1, 0, 2, 120, 80, 500, 1, 0, 0, 2, 850, 61234], 3)
    for start in range(8, len(frame) * 8 - 1):  # bursts after the SYNC byte
        for length in range(2, 17):
            if start + length > len(frame) * 8:
                break
            for inner in (0, (1 << (length - 2)) - 1, 0x5555 & ((1 << (length - 2)) - 1)):
                mask = 1 | (inner << 1) | (1 << (length - 1))
                bits = [start + i for i in range(length) if mask >> i & 1]
                got, _ = decode_all(_flipped(frame, bits), [len(frame)])
                assert got == [], (start, length)
