"""Exact-byte tests against the test vectors printed in protocol/SPEC.md.

Runs on CPython (pytest) and MicroPython (tools/mpytest.py).  A board cannot parse SPEC.md
(minutes and most of its heap), so the vectors come from ``spec_vectors``, the module that
``python3 -m protocol.vectors --write`` makes from the spec's tables;
tests/protocol/test_spec_vectors.py checks that module against SPEC.md, so the bytes a reader of the spec sees are the bytes both implementations produce and accept.
"""

import spec_vectors as sv
from protocol import messages as m
from protocol import sign
from protocol.codec import Decoder, Encoder


def _result(dec, data):
    """The decoder's result for data: counters then the last message, as SPEC.md prints it."""
    dec.feed(data)
    last = None
    while True:
        mid = dec.poll()
        if mid < 0:
            break
        last = m.NAMES[mid]
    parts = []
    for i in range(len(m.COUNTER_NAMES)):
        if dec.counters[i]:
            parts.append("%s=%d" % (m.COUNTER_NAMES[i], dec.counters[i]))
    if last:
        parts.append(last)
    return " ".join(parts)


def test_spec_has_a_vector_for_every_message():
    names = [r[0] for r in sv.FRAMES]
    for mid in m.MESSAGES:
        assert m.NAMES[mid] in names, m.NAMES[mid]
    assert len(sv.REJECTS) >= 5 and len(sv.SIGNED) >= 5


def test_encoder_produces_spec_bytes():
    enc = Encoder()
    for name, seq, sent, _, frame in sv.FRAMES:
        n = enc.encode(m.IDS[name], list(sent), seq)
        assert bytes(enc.buf[:n]) == frame, "%s seq %d" % (name, seq)


def test_decoder_reads_spec_bytes():
    for name, seq, _, got, frame in sv.FRAMES:
        dec = Decoder()
        dec.feed(frame)
        assert dec.poll() == m.IDS[name], name
        assert dec.seq == seq
        assert dec.values[:len(got)] == list(got), name
        assert dec.poll() == -1


def test_decoder_rejections_match_spec():
    for case, data, expect in sv.REJECTS:
        assert _result(Decoder(), data) == expect, case


def test_signed_vectors_verify_on_this_interpreter():
    for case, data, expect in sv.SIGNED:
        dec = Decoder()
        dec.auth = sign.Auth(sv.SIGN_KEY)
        assert _result(dec, data) == expect, case


def test_crc_extra_and_fingerprint_match_spec():
    assert len(sv.FIELDS) == len(m.MESSAGES)
    for name, extra, plen in sv.FIELDS:
        mid = m.IDS[name]
        assert m.CRC_EXTRA[mid] == extra, name
        assert m.payload_len(mid) == plen
    assert m.FINGERPRINT == sv.FINGERPRINT
