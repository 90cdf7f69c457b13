"""Exact-byte tests against the test vectors printed in protocol/SPEC.md.

Runs on CPython (pytest) and MicroPython (tools/mpytest.py): the vectors are read from
the spec itself, so the bytes a reader of the spec sees are the bytes both
implementations produce and accept.
"""

import protocol
from protocol import messages as m
from protocol.codec import Decoder, Encoder


def _spec_rows(section):
    path = protocol.__file__.replace("\\", "/").rsplit("/", 1)[0] + "/SPEC.md"
    with open(path) as f:
        text = f.read()
    begin = "<!-- %s:begin -->" % section
    text = text[text.index(begin) + len(begin):text.index("<!-- %s:end -->" % section)]
    rows = []
    for line in text.split("\n"):
        if line.startswith("| ") and not line.startswith("| ---"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def _ints(text):
    return [int(x) for x in text.split(",")]


def _unhex(text):
    return bytes([int(x, 16) for x in text.split()])


def _frame_rows():
    return [r for r in _spec_rows("vectors") if len(r) == 5 and r[0] != "message"]


def _reject_rows():
    return [r for r in _spec_rows("vectors") if len(r) == 3 and r[0] != "case"]


def test_spec_has_a_vector_for_every_message():
    names = [r[0] for r in _frame_rows()]
    for mid in m.MESSAGES:
        assert m.NAMES[mid] in names, m.NAMES[mid]
    assert len(_reject_rows()) >= 5


def test_encoder_produces_spec_bytes():
    enc = Encoder()
    for name, seq, sent, _, hexframe in _frame_rows():
        n = enc.encode(m.IDS[name], _ints(sent), int(seq))
        assert bytes(enc.buf[:n]) == _unhex(hexframe), name + " seq " + seq


def test_decoder_reads_spec_bytes():
    for name, seq, _, got, hexframe in _frame_rows():
        dec = Decoder()
        dec.feed(_unhex(hexframe))
        assert dec.poll() == m.IDS[name], name
        assert dec.seq == int(seq)
        want = _ints(got)
        assert dec.values[:len(want)] == want, name
        assert dec.poll() == -1


def test_decoder_rejections_match_spec():
    for case, hexdata, expect in _reject_rows():
        dec = Decoder()
        dec.feed(_unhex(hexdata))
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
        assert " ".join(parts) == expect, case


def test_crc_extra_and_fingerprint_match_spec():
    rows = [r for r in _spec_rows("fields") if len(r) == 5 and r[0] in m.IDS]
    assert len(rows) == len(m.MESSAGES)
    for name, _, extra, plen, flen in rows:
        mid = m.IDS[name]
        assert m.CRC_EXTRA[mid] == int(extra, 16), name
        assert m.payload_len(mid) == int(plen)
    path = protocol.__file__.replace("\\", "/").rsplit("/", 1)[0] + "/SPEC.md"
    with open(path) as f:
        text = f.read()
    assert ("`FINGERPRINT` = %d " % m.FINGERPRINT) in text
