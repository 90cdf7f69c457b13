"""The minor/major rules of SPEC.md section 3, exercised by simulating another minor."""

import pytest

from protocol import codec, host
from protocol import messages as m
from protocol.codec import Decoder, Encoder, _crc


@pytest.fixture
def newer_setpoint(monkeypatch):
    """This process's definitions as a newer minor would have them: SETPOINT + one u16."""
    name, fields = m.MESSAGES[m.SETPOINT]
    new = dict(m.MESSAGES)
    new[m.SETPOINT] = (name, fields + (("speed_mm_s", m.T_U16, 0, 65535, m.SAT, "m/s", -3),))
    monkeypatch.setattr(m, "MESSAGES", new)
    monkeypatch.setattr(m, "EXTENSIONS", {m.SETPOINT: len(fields)})
    return new


def test_appended_fields_keep_crc_extra_but_change_the_fingerprint(newer_setpoint):
    assert m._extra(m.SETPOINT) == m.CRC_EXTRA[m.SETPOINT]
    assert m._fingerprint() != m.FINGERPRINT


def test_changed_field_changes_crc_extra(monkeypatch):
    name, fields = m.MESSAGES[m.SETPOINT]
    changed = (("d_cm",) + fields[0][1:],) + fields[1:]  # same bytes, other unit name
    monkeypatch.setattr(m, "MESSAGES", {**m.MESSAGES, m.SETPOINT: (name, changed)})
    assert m._extra(m.SETPOINT) != m.CRC_EXTRA[m.SETPOINT]


def _frame(mid, payload, extra, seq=0):
    f = bytearray([m.SYNC, m.VERSION_BYTE, mid, seq, len(payload)]) + bytes(payload)
    c = _crc(f, 1, len(f), extra)
    return bytes(f + bytes([c & 0xFF, c >> 8]))


def test_newer_minor_frame_decodes_known_fields():
    enc = Encoder()
    n = enc.encode(m.SETPOINT, [1500, 3000, 2, 0])
    payload = bytes(enc.buf[5:n - 2]) + b"\x2c\x01"  # + speed 0.3 m/s from the newer minor
    [msg] = host.decode(_frame(m.SETPOINT, payload, m.CRC_EXTRA[m.SETPOINT]))
    assert msg.values == (1500, 3000, 2, 0)


def test_older_minor_frame_reads_missing_fields_as_zero(monkeypatch):
    # Pretend TELEMETRY's uptime_ms was added by minor 1 (base = the first 11 fields):
    # a minor-0 sender's 19-byte payload must decode with uptime 0.
    blen = bytearray(codec._BLEN)
    blen[m.TELEMETRY] = m.payload_len(m.TELEMETRY, 11)
    monkeypatch.setattr(codec, "_BLEN", blen)
    enc = Encoder()
    n = enc.encode(m.TELEMETRY, [1, 0, 2, 120, 80, 500, 1, 0, 0, 2, 850, 61234])
    payload = bytes(enc.buf[5:n - 2])[:19]
    dec = Decoder()
    dec.feed(_frame(m.TELEMETRY, payload, m.CRC_EXTRA[m.TELEMETRY]))
    assert dec.poll() == m.TELEMETRY
    assert dec.length == 19
    assert dec.values[:12] == [1, 0, 2, 120, 80, 500, 1, 0, 0, 2, 850, 0]
    # shorter than the base fields: a length error, never a partial message
    dec.feed(_frame(m.TELEMETRY, payload[:18], m.CRC_EXTRA[m.TELEMETRY]))
    assert dec.poll() == -1
    assert dec.counters[m.C_LENGTH] == 1


def test_other_major_is_never_decoded_even_with_a_valid_crc():
    enc = Encoder()
    n = enc.encode(m.STOP, [m.STOP_RELEASE])
    f = bytearray(enc.buf[:n - 2])
    f[1] = ((~2 & 0x0F) << 4) | 2
    c = _crc(f, 1, len(f), m.CRC_EXTRA[m.STOP])  # a CRC that would pass
    f += bytes([c & 0xFF, c >> 8])
    dec = Decoder()
    dec.feed(f)
    assert dec.poll() == -1
    assert dec.counters[m.C_VERSION] == 1 and dec.counters[m.C_OK] == 0
