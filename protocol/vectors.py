"""Generator of the generated parts of ``protocol/SPEC.md``: field tables and test vectors.

    python3 -m protocol.vectors          # print the generated sections
    python3 -m protocol.vectors --write  # rewrite them in protocol/SPEC.md and tests/mpy/spec_vectors.py
    python3 -m protocol.vectors --check  # exit 1 when either is out of date

The tables come from ``protocol.messages`` and the frames from ``protocol.codec``, so the
spec cannot drift from the code; ``tests/protocol/test_host.py`` checks SPEC.md is current, and
``tests/mpy/test_protocol_vectors.py`` decodes and re-encodes every vector on both
interpreters.  A board cannot parse SPEC.md in reasonable time (or heap), so the vectors
reach it as ``tests/mpy/spec_vectors.py``, a module of literals made from the tables
printed in SPEC.md (``spec_module``): what a reader of the spec sees is what the device
is tested against.  CPython only (it formats text with f-strings and pathlib).
"""

import pathlib
import sys

from protocol import messages as m
from protocol.codec import Decoder, Encoder
from protocol.host import ENUMS, FLAGS, SI_FIELDS

SPEC = pathlib.Path(__file__).with_name("SPEC.md")
# In a checkout only (an installed package has no tests/): the vectors as a module for devices.
SPEC_MODULE = pathlib.Path(__file__).resolve().parents[1] / "tests" / "mpy" / "spec_vectors.py"

# (message, seq, wire values sent).  Saturation and wrap cases send out-of-range values.
VECTORS = [
    ("HELLO", 0, [1, m.PROTOCOL_MINOR, m.FINGERPRINT, 0, 1, 0, m.ROLE_GROUND, 0, 0]),
    ("HELLO", 1, [1, m.PROTOCOL_MINOR, m.FINGERPRINT, 1, 2, 3, m.ROLE_PICO,
                  m.HS_REFUSING | m.HS_KEYED, 376000000]),
    ("SETPOINT", 0, [1500, 3000, 2, 0]),
    ("SETPOINT", 7, [0, -31416, 15, m.SP_PREDICTED | m.SP_LAST_WP]),
    ("SETPOINT", 255, [70000, 40000, 17, 0]),  # saturated d and alpha, wrapped wp_id
    ("SETPOINT", 3, [-5, -40000, -1, 0]),  # saturated at the low ends, wp_id -1 -> 15
    ("STOP", 10, [m.STOP_NOW]),
    ("STOP", 11, [m.STOP_ESTOP]),
    ("STOP", 12, [m.STOP_RELEASE]),
    ("CONFIG", 20, [1000, 150, 300, 0, 100, 10]),
    ("CONFIG", 21, [70000, 150, 300, 500, 250, 300]),  # k and telem_hz saturate
    ("ACK", 30, [m.CONFIG, m.ACK_OK, m.ACK_NO_FIELD, 1000, 150, 300, 0, 100, 10]),
    ("ACK", 31, [m.CONFIG, m.ACK_RANGE, 2, 1000, 150, 300, 0, 100, 10]),
    ("TELEMETRY", 40, [m.ST_DRIVING, 0, 2, 120, 80, 500, 1, 0, 0, 2, 850, 61234, 0, 0, 0]),
    ("TELEMETRY", 41, [m.ST_ESTOP, m.TF_MISMATCH | m.TF_TIMEOUT, 9, -40000, 40000,
                       65537, 3, 4, 5, 6, 70000, 0x3FFFFFFF + 2, 7, 65536 + 8, 9]),
]


def frame(name, seq, values):
    enc = Encoder()
    n = enc.encode(m.IDS[name], values, seq)
    return bytes(enc.buf[:n])


def decoded(fr):
    dec = Decoder()
    dec.feed(fr)
    assert dec.poll() >= 0, fr.hex()
    return list(dec.values[: dec.nfields])


def _setpoint(seq=5):
    return frame("SETPOINT", seq, [1500, 3000, 2, 0])


def reject_vectors():
    """(what, bytes, expected decoder result) for the rejection cases."""
    sp = _setpoint()
    bad_crc = bytearray(sp)
    bad_crc[6] ^= 0x01
    other_major = bytearray(sp)
    other_major[1] = ((~2 & 0x0F) << 4) | 2
    wrong_extra = bytearray(sp[:-2])  # CRC computed with another CRC_EXTRA
    from protocol.codec import _crc
    c = _crc(wrong_extra, 1, len(wrong_extra), m.CRC_EXTRA[m.SETPOINT] ^ 0x5A)
    wrong_extra += bytes((c & 0xFF, c >> 8))
    unknown = frame("STOP", 6, [0])
    unknown = bytearray(unknown)
    unknown[2] = 0x63
    short = bytearray(sp)
    short[4] = 4
    newer = bytearray(sp[:-2]) + b"\x2a"  # a newer minor appended one byte
    newer[4] = 6
    c = _crc(newer, 1, len(newer), m.CRC_EXTRA[m.SETPOINT])
    newer += bytes((c & 0xFF, c >> 8))
    return [
        ("bit flip in the payload", bytes(bad_crc), "crc=1 skipped=11"),
        ("definition differs (CRC_EXTRA)", bytes(wrong_extra), "crc=1 skipped=11"),
        ("protocol major 2", bytes(other_major), "version=1 skipped=11"),
        ("unknown message id 0x63", bytes(unknown), "unknown=1 skipped=7"),
        ("SETPOINT with length 4", bytes(short), "length=1 skipped=11"),
        ("garbage then a frame", b"\x00\xa5\x12\xff" + sp, "ok=1 skipped=4 SETPOINT"),
        ("truncated frame then a frame", sp[:7] + sp, "ok=1 crc=1 skipped=6 SETPOINT"),
        ("a header claiming 64 bytes, then a frame", b"\xa5\xe1\x02\x00\x40" + sp,
         "ok=1 crc=1 skipped=4 SETPOINT"),
        ("newer minor: one byte appended", bytes(newer), "ok=1 SETPOINT"),
        ("a sequence gap (seq 5 then 9)", sp + _setpoint(9), "ok=2 seq_gap=3 SETPOINT"),
        ("HELLO of major 2 (frozen layout, CRC right)", foreign_hello(2), "version=1 HELLO"),
        ("the same with one CRC bit flipped", foreign_hello(2, 0x0001), "crc=1 skipped=21"),
        ("noise shaped like a HELLO of major 5", b"\xa5\xa5\x01\x00\x00\x00", "length=1 skipped=5"),
    ]


def foreign_hello(major, crc_flip=0):
    """A HELLO framed by a sender of another major: HELLO is frozen (SPEC section 3)."""
    from protocol.codec import _crc
    enc = Encoder()
    n = enc.encode(m.HELLO, [major, 0, 0, 0, 0, 0, m.ROLE_GROUND, 0, 0], 0)
    fr = bytearray(enc.buf[:n])
    fr[1] = ((~major & 0x0F) << 4) | major
    c = _crc(fr, 1, n - 2, m.HELLO_FROZEN_EXTRA) ^ crc_flip
    fr[n - 2], fr[n - 1] = c & 0xFF, c >> 8
    return bytes(fr)


# Signed vectors: this key (never use it on a robot), link 0, these timestamps.
TEST_KEY = bytes(range(32))
TS0 = 376000000 * 100000  # 2026-12-01 (s since 2015 x 1e5)


def signed(name, seq, values, ts, link=0, key=TEST_KEY):
    from protocol.sign import Auth
    enc = Encoder()
    n = enc.encode(m.IDS[name], values, seq)
    n = enc.sign(n, Auth(key), link, ts)
    return bytes(enc.buf[:n])


def signed_vectors():
    """(case, bytes, decoder result with TEST_KEY) for signed frames."""
    sp = signed("SETPOINT", 5, [1500, 3000, 2, 0], TS0)
    sp2 = signed("SETPOINT", 6, [1500, 3000, 2, 0], TS0 + 2000)
    stop = signed("STOP", 7, [m.STOP_ESTOP], TS0 + 4000, link=1)
    forged = bytearray(sp)
    forged[-3] ^= 0x01  # last tag byte; CRC made right again, as a forger would
    from protocol.codec import _crc
    c = _crc(forged, 1, len(forged) - 2, m.CRC_EXTRA[m.SETPOINT])
    forged[-2], forged[-1] = c & 0xFF, c >> 8
    other = signed("SETPOINT", 5, [1500, 3000, 2, 0], TS0, key=bytes(32))
    return [
        ("signed SETPOINT", sp, "ok=1 SETPOINT"),
        ("signed STOP (estop), link 1", stop, "ok=1 STOP"),
        ("the same SETPOINT twice (replay)", sp + sp, "ok=1 replay=1 SETPOINT"),
        ("a newer then an older one (reordered)", sp2 + sp, "ok=1 replay=1 SETPOINT"),
        ("one tag bit flipped, CRC right (forged)", bytes(forged), "badsig=1"),
        ("signed with another key", other, "badsig=1"),
    ]


def expect_of(data, key=None):
    """The decoder's result for data as `counter=value ... [LAST MESSAGE]`."""
    dec = Decoder()
    if key is not None:
        from protocol.sign import Auth
        dec.auth = Auth(key)
    dec.feed(data)
    last = None
    while True:
        mid = dec.poll()
        if mid < 0:
            break
        last = m.NAMES[mid]
    parts = [f"{n}={c}" for n, c in zip(m.COUNTER_NAMES, dec.counters) if c]
    if last:
        parts.append(last)
    return " ".join(parts)


def _hex(b):
    return b.hex(" ")


def fields_section():
    out = ["| message | id | CRC_EXTRA | payload bytes | frame bytes |",
           "| --- | --- | --- | --- | --- |"]
    for mid in sorted(m.MESSAGES):
        pl = m.payload_len(mid)
        out.append(f"| {m.NAMES[mid]} | {mid} (0x{mid:02x}) | 0x{m.CRC_EXTRA[mid]:02x} "
                   f"| {pl} | {pl + m.OVERHEAD} |")
    out.append("")
    out.append(f"`FINGERPRINT` = {m.FINGERPRINT} (0x{m.FINGERPRINT:08x}) for protocol "
               f"{m.PROTOCOL_MAJOR}.{m.PROTOCOL_MINOR}.")
    for mid in sorted(m.MESSAGES):
        name, fields = m.MESSAGES[mid]
        out.append("")
        out.append(f"### {name} (id {mid})")
        out.append("")
        out.append("| offset | field | type | range on the wire | overflow | SI name | SI value |")
        out.append("| --- | --- | --- | --- | --- | --- | --- |")
        off = 0
        for f, si in zip(fields, SI_FIELDS[mid]):
            wname, t, lo, hi, ovf, unit, exp = f
            if t == m.T_U4:
                where = f"{off} bits 0-3"
            elif t == m.T_U4H:
                where = f"{off - 1} bits 4-7"
            else:
                where = str(off)
            off += m.TYPE_SIZE[t]
            si_val = f"wire x 1e{exp} {unit}" if unit and exp else (unit or "integer")
            if (mid, si[0]) == (m.ACK, "msg_id"):
                si_val = "message id"
            elif (mid, si[0]) in ENUMS:
                si_val = "enum: " + ", ".join(f"{w}={v}" for w, v in ENUMS[(mid, si[0])].items())
            elif (mid, si[0]) in FLAGS:
                si_val = "bits: " + ", ".join(f"{b}={w}" for b, w in FLAGS[(mid, si[0])].items())
            out.append(f"| {where} | `{wname}` | {m.TYPE_NAMES[t]} | {lo} .. {hi} "
                       f"| {'wrap mod ' + str(hi + 1) if ovf == m.WRAP else 'saturate'} "
                       f"| `{si[0]}` | {si_val} |")
    return "\n".join(out)


def vectors_section():
    out = ["| message | seq | wire values sent | values decoded | frame (hex) |",
           "| --- | --- | --- | --- | --- |"]
    for name, seq, vals in VECTORS:
        fr = frame(name, seq, vals)
        out.append(f"| {name} | {seq} | {','.join(map(str, vals))} "
                   f"| {','.join(map(str, decoded(fr)))} | {_hex(fr)} |")
    out.append("")
    out.append("Rejections (decoder counters after feeding the bytes, then the last message "
               "decoded, if any):")
    out.append("")
    out.append("| case | bytes (hex) | decoder result |")
    out.append("| --- | --- | --- |")
    for what, data, expect in reject_vectors():
        got = expect_of(data)
        if got != expect:
            raise AssertionError(f"vector {what!r}: decoder gives {got!r}, spec says {expect!r}")
        out.append(f"| {what} | {_hex(data)} | {expect} |")
    return "\n".join(out)


def signed_section():
    out = [f"Key (hex, a test key: never install it): `{TEST_KEY.hex()}`; timestamps from "
           f"{TS0} (10 us units since 2015-01-01 UTC).", "",
           "| signed case | bytes (hex) | decoder result with this key |", "| --- | --- | --- |"]
    for what, data, expect in signed_vectors():
        got = expect_of(data, TEST_KEY)
        if got != expect:
            raise AssertionError(f"signed vector {what!r}: decoder gives {got!r}, spec says {expect!r}")
        out.append(f"| {what} | {_hex(data)} | {expect} |")
    return "\n".join(out)


SECTIONS = {"fields": fields_section, "vectors": vectors_section, "signed": signed_section}


def render(text):
    """text with every generated section replaced by its current content."""
    for key, fn in SECTIONS.items():
        begin, end = f"<!-- {key}:begin -->", f"<!-- {key}:end -->"
        i, j = text.index(begin) + len(begin), text.index(end)
        text = text[:i] + "\n" + fn() + "\n" + text[j:]
    return text


def spec_rows(text, section):
    """The table cells of the generated ``section`` of SPEC.md's text, header rows included."""
    begin = f"<!-- {section}:begin -->"
    text = text[text.index(begin) + len(begin):text.index(f"<!-- {section}:end -->")]
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in text.split("\n") if line.startswith("| ") and not line.startswith("| ---")]


def _ints(cell):
    return tuple(int(x) for x in cell.split(","))


def spec_module(text):
    """tests/mpy/spec_vectors.py for SPEC.md's ``text``: its tables as Python literals."""
    unhex = bytes.fromhex
    fields = [(r[0], int(r[2], 16), int(r[3])) for r in spec_rows(text, "fields") if len(r) == 5 and r[0] in m.IDS]
    frames = [(r[0], int(r[1]), _ints(r[2]), _ints(r[3]), unhex(r[4]))
              for r in spec_rows(text, "vectors") if len(r) == 5 and r[0] != "message"]
    rejects = [(r[0], unhex(r[1]), r[2]) for r in spec_rows(text, "vectors") if len(r) == 3 and r[0] != "case"]
    signed_ = [(r[0], unhex(r[1]), r[2]) for r in spec_rows(text, "signed") if len(r) == 3 and r[0] != "signed case"]
    fp = text.index("`FINGERPRINT` = ") + len("`FINGERPRINT` = ")
    key = text.index("Key (hex, a test key: never install it): `") + len("Key (hex, a test key: never install it): `")
    out = ['"""The test vectors of protocol/SPEC.md as literals, for devices that cannot parse the spec.',
           "", "Generated by `python3 -m protocol.vectors --write` from SPEC.md's tables; do not edit.",
           '"""', "",
           f"FINGERPRINT = {int(text[fp:text.index(' ', fp)])}",
           f"SIGN_KEY = {unhex(text[key:text.index('`', key)])!r}", "",
           "# (message, CRC_EXTRA, payload bytes)", "FIELDS = ["]
    out += [f"    {r!r}," for r in fields]
    out += ["]", "", "# (message, seq, wire values sent, values decoded, frame)", "FRAMES = ["]
    out += [f"    {r!r}," for r in frames]
    out += ["]", "", "# (case, bytes, decoder result: counters then the last message decoded)", "REJECTS = ["]
    out += [f"    {r!r}," for r in rejects]
    out += ["]", "", "# (case, bytes, decoder result with SIGN_KEY)", "SIGNED = ["]
    out += [f"    {r!r}," for r in signed_]
    return "\n".join(out + ["]", ""])


def main(argv):
    text = SPEC.read_text()
    new = render(text)
    targets = [(SPEC, text, new)]
    if SPEC_MODULE.parent.is_dir():
        old = SPEC_MODULE.read_text() if SPEC_MODULE.exists() else ""
        targets.append((SPEC_MODULE, old, spec_module(new)))
    if "--write" in argv:
        for path, old, want in targets:
            if want != old:
                path.write_text(want)
        return 0
    if "--check" in argv:
        stale = [path for path, old, want in targets if want != old]
        for path in stale:
            print(f"{path} is out of date: run `python3 -m protocol.vectors --write`")
        return 1 if stale else 0
    for fn in SECTIONS.values():
        print(fn())
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
