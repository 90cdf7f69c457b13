"""The ground-side SI layer (protocol.host) and the generated spec sections (CPython)."""

import math
import subprocess
import sys

import pytest

from protocol import host
from protocol import messages as m
from protocol import vectors


def test_setpoint_si_to_wire():
    frame = host.encode("SETPOINT", seq=0, d=1.5, alpha=0.3, wp_id=2)
    assert frame.hex(" ") == "a5 e1 02 00 05 dc 05 b8 0b 02 65 18"
    [msg] = host.decode(frame)
    assert msg.name == "SETPOINT" and msg.seq == 0
    assert msg.fields == {"d": 1.5, "alpha": pytest.approx(0.3), "wp_id": 2, "flags": 0}


def test_saturation_in_si():
    [msg] = host.decode(host.encode("setpoint", d=100.0, alpha=-math.inf, wp_id=18))
    assert msg.fields["d"] == pytest.approx(65.535)
    assert msg.fields["alpha"] == pytest.approx(-3.1416)
    assert msg.fields["wp_id"] == 2


def test_enum_names_and_defaults():
    [msg] = host.decode(host.encode("STOP", mode="estop"))
    assert msg.values == (m.STOP_ESTOP,)
    assert "mode=estop" in msg.text()
    [hello] = host.decode(host.encode("HELLO"))
    assert hello.fields["fingerprint"] == m.FINGERPRINT
    assert hello.fields["major"] == m.PROTOCOL_MAJOR


def test_config_si_units():
    frame = host.encode("CONFIG", k=0.1, l=0.15, vmax=0.3, accel=0, timeout=0.1, telem_hz=10)
    [msg] = host.decode(frame)
    assert msg.values == (1000, 150, 300, 0, 100, 10)
    assert msg.fields["timeout"] == pytest.approx(0.1)


@pytest.mark.parametrize("call, words", [
    (lambda: host.encode("NOPE"), "unknown message"),
    (lambda: host.encode("SETPOINT", d=1.0), "needs field 'alpha'"),
    (lambda: host.encode("SETPOINT", d=1.0, alpha=0, speed=3), "no field 'speed'"),
    (lambda: host.encode("SETPOINT", d="far", alpha=0), "not a number"),
    (lambda: host.encode("SETPOINT", d=math.nan, alpha=0), "NaN"),
    (lambda: host.encode("STOP", mode="halt"), "not one of"),
])
def test_bad_input_is_one_clear_error(call, words):
    with pytest.raises(host.ProtocolError, match=words):
        call()


def test_decode_reports_rejections_in_order():
    sp = host.encode("SETPOINT", seq=1, d=1, alpha=0)
    bad = bytearray(sp)
    bad[7] ^= 4
    other = bytearray(sp)
    other[1] = 0xD2
    items = host.decode(b"zz" + bytes(bad) + sp + bytes(other) + sp[:8])
    kinds = [(type(i).__name__, i.offset) for i in items]
    assert kinds == [("Rejected", 0), ("Rejected", 2), ("Message", 14), ("Rejected", 26),
                     ("Rejected", 38)]
    reasons = [i.reason for i in items if isinstance(i, host.Rejected)]
    assert reasons[0].startswith("not a frame")
    assert reasons[1].startswith("bad CRC")
    assert reasons[2].startswith("other protocol version (major 2")
    assert reasons[3].startswith("truncated SETPOINT (8 of 12")


def test_stream_decoder_across_chunks():
    sd = host.StreamDecoder()
    data = b"".join(host.encode("STOP", seq=i, mode="now") for i in range(5))
    got = []
    for i in range(0, len(data), 3):
        got += sd.feed(data[i:i + 3])
    assert [g.seq for g in got] == [0, 1, 2, 3, 4]
    assert sd.counters["ok"] == 5


def test_spec_generated_sections_are_current():
    text = vectors.SPEC.read_text()
    assert vectors.render(text) == text, "run: python3 -m protocol.vectors --write"


def test_protocol_modules_pass_under_micropython():
    """The shared modules under the real interpreter, via the runner users run."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    files = sorted(str(p) for p in (root / "tests" / "mpy").glob("test_protocol_*.py"))
    assert files
    proc = subprocess.run([sys.executable, str(root / "tools" / "mpytest.py"), *files],
                          capture_output=True, text=True, timeout=300)
    last = proc.stdout.strip().splitlines()[-1]
    assert last.endswith(" 0 failed"), proc.stdout + proc.stderr
    assert int(last.split()[0]) >= 10
    assert proc.returncode == 0


def test_frame_encoder_numbers_its_own_frames():
    a, b = host.FrameEncoder(), host.FrameEncoder(seq=254)
    seqs = [host.decode(a.encode("STOP", mode="now"))[0].seq for _ in range(3)]
    assert seqs == [0, 1, 2]
    assert [host.decode(b.encode("STOP", mode=0))[0].seq for _ in range(3)] == [254, 255, 0]
    assert a.seq == 3


def test_stream_offsets_survive_the_codec_offset_wrap():
    sd = host.StreamDecoder(report_rejects=True)
    start = (1 << 30) - 30
    sd._dec.base = sd._abs_base = sd._tail_off = start  # as if 1 GiB had gone by
    frame = host.encode("STOP", seq=0, mode="now")
    got = []
    for _ in range(10):
        got += sd.feed(b"\x00" + frame)
    offsets = [g.offset for g in got if isinstance(g, host.Message)]
    assert offsets == [start + 1 + 9 * i for i in range(10)]
    assert all(g.raw == frame for g in got if isinstance(g, host.Message))
