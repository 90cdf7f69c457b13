"""`agc proto encode/decode/messages` through click's CliRunner (and one real process)."""

import subprocess
import sys

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.errors import AgcError
from protocol import host


def run(*args, stdin=None):
    return CliRunner().invoke(cli, ["proto", *args], input=stdin)


def test_encode_setpoint_prints_the_spec_frame():
    res = run("encode", "SETPOINT", "--d", "1.5", "--alpha", "0.3", "--wp-id", "2")
    assert res.exit_code == 0, res.output
    assert res.output.strip() == "a5 e1 02 00 05 dc 05 b8 0b 02 65 18"


def test_encode_enum_flags_and_seq():
    res = run("encode", "stop", "--mode", "estop", "--seq", "11")
    assert res.output.strip() == "a5 e1 03 0b 01 01 14 00"
    res = run("encode", "SETPOINT", "--d", "0", "--alpha", "-4", "--wp-id", "15",
              "--flags", "predicted|last_wp", "--seq", "7")
    assert res.stdout.strip() == "a5 e1 02 07 05 00 00 48 85 3f 0e bb"  # SPEC vector


def test_encode_decode_round_trip_in_si():
    res = run("encode", "CONFIG", "--k", "0.1", "--l", "0.15", "--vmax", "0.3",
              "--accel", "0", "--timeout", "0.1", "--telem-hz", "10")
    assert res.exit_code == 0, res.output
    out = run("decode", res.output.strip())
    assert out.exit_code == 0
    assert out.output.strip() == ("CONFIG seq=0 k=0.1000 1/s l=0.150 m vmax=0.300 m/s "
                                  "accel=0.000 m/s^2 timeout=0.100 s telem_hz=10 Hz")


def test_decode_several_frames_with_garbage_and_reasons():
    sp = host.encode("SETPOINT", seq=1, d=2, alpha=-0.5)
    bad = bytearray(sp)
    bad[6] ^= 1
    other = bytearray(sp)
    other[1] = 0xD2
    unknown = bytearray(host.encode("STOP", mode="now"))
    unknown[2] = 0x63
    data = b"\x01\x02" + sp + bytes(bad) + bytes(other) + bytes(unknown) + sp[:6]
    res = run("decode", data.hex(), stdin=None)
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert lines[0].startswith("rejected at byte 0: not a frame (2 bytes skipped)")
    assert lines[1].startswith("SETPOINT seq=1 d=2.000 m alpha=-0.5000 rad")
    assert "bad CRC" in lines[2]
    assert "other protocol version (major 2" in lines[3]
    assert "unknown message id 99" in lines[4]
    assert "truncated SETPOINT (6 of 12 bytes)" in lines[5]
    assert len(lines) == 6


def test_decode_accepts_spaced_hex_and_stdin():
    hexframe = "a5 e1 02 00 05 dc 05 b8 0b 02 65 18"
    assert run("decode", *hexframe.split()).exit_code == 0
    res = run("decode", stdin="0xa5e1020005dc05b80b026518\n")
    assert res.exit_code == 0 and res.output.startswith("SETPOINT seq=0 d=1.500 m")


@pytest.mark.parametrize("args, words", [
    (("decode", "a5 e1 zz"), "not hexadecimal: 'zz'"),
    (("decode", "a5e"), "odd number of hex digits"),
    (("decode", ""), "no bytes to decode"),
    (("encode", "NOPE"), "unknown message 'NOPE'"),
    (("encode", "SETPOINT", "--d", "1"), "needs field 'alpha'"),
    (("encode", "SETPOINT", "--d", "nan", "--alpha", "0"), "NaN"),
])
def test_bad_input_is_an_agc_error(args, words):
    res = run(*args)
    assert res.exit_code != 0
    assert isinstance(res.exception, AgcError), res.output
    assert words in str(res.exception)


def test_bad_number_is_a_usage_error():
    res = run("encode", "SETPOINT", "--d", "far", "--alpha", "0")
    assert res.exit_code == 2 and "'far' is not a number" in res.output


def test_messages_lists_every_message():
    res = run("messages")
    assert res.exit_code == 0
    for name in ("HELLO", "SETPOINT", "STOP", "CONFIG", "ACK", "TELEMETRY"):
        assert f"{name} id=" in res.output
    assert "SETPOINT id=2 frame=12 bytes" in res.output


def test_malformed_hex_is_one_line_on_the_real_entry_point():
    proc = subprocess.run([sys.executable, "-m", "ground.cli", "proto", "decode", "a5", "g1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("agc: error: not hexadecimal")


def test_encode_says_when_a_value_saturates_or_wraps():
    res = CliRunner().invoke(
        cli, ["proto", "encode", "SETPOINT", "--d", "70", "--alpha", "0.1", "--wp-id", "17"])
    assert res.exit_code == 0
    assert res.stdout.strip().startswith("a5 e1 02 00 05 ff ff")
    assert "note: d=70 is out of range, saturated to 65.535 m" in res.stderr
    assert "note: wp_id=17 is out of range, wrapped to 1" in res.stderr
