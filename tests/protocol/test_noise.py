"""No state is ever latched on an unproven frame, and the CRC's error detection holds for
every frame kind a receiver acts on (protocol/SPEC.md section 2): ours, signed, and
another major's (frozen) HELLO.

1-2 bit errors are decoded exhaustively.  For 3 bits the CRC's linearity makes an
exhaustive check cheap: with the frame's length and CRC_EXTRA fixed, the decoder's
"CRC right" test of frame ^ e is linear in e, so every 3-bit error is found from the
syndromes of the single bits (an error is missed iff three syndromes XOR to 0).  A
3-bit error with a bit in ID or LEN moves the CRC or changes CRC_EXTRA; those are
decoded one by one (for STOP here, for every kind in ``agc bench failsafe``) and must
be missed no more often than random errors (2**-16).  The latch properties feed the firmware's App random noise and damaged
frames (hypothesis) and assert it never refuses, e-stops, errs, reconfigures or drives
on a command that was not sent.
"""

from itertools import combinations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground.bench.radio import len_id_escapes
from ground.infra.firmware_files import load_firmware_module
from protocol import messages as m
from protocol.codec import Decoder, Encoder, _crc
from protocol.sign import Auth

SETTINGS = settings(max_examples=100, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
KEY = bytes(range(32))


def _frame(mid, values, seq=0, signed=False, ver=None):
    enc = Encoder()
    n = enc.encode(mid, values, seq)
    if signed:
        n = enc.sign(n, Auth(KEY), 0, 376000000 * 100000)
    f = bytearray(enc.buf[:n])
    if ver is not None:  # another major's VER; HELLO is frozen, so its CRC_EXTRA is the same
        f[1] = ver
        c = _crc(f, 1, n - 2, m.HELLO_FROZEN_EXTRA)
        f[-2], f[-1] = c & 0xFF, c >> 8
    return bytes(f)


HELLO = [1, m.PROTOCOL_MINOR, m.FINGERPRINT, 0, 1, 0, m.ROLE_GROUND, 0, 0]
FRAMES = {
    "SETPOINT": _frame(m.SETPOINT, [1500, 3000, 2, 0]),
    "STOP": _frame(m.STOP, [m.STOP_ESTOP], 9),
    "HELLO": _frame(m.HELLO, HELLO),
    "signed SETPOINT": _frame(m.SETPOINT, [1500, 3000, 2, 0], 4, signed=True),
    "signed STOP": _frame(m.STOP, [m.STOP_RELEASE], 5, signed=True),
    "HELLO of major 2": _frame(m.HELLO, [2] + HELLO[1:], ver=0xD2),
}


def _decoder():
    d = Decoder()
    d.auth = Auth(KEY)
    return d


def _accepts(dec, data):
    dec.reset()
    dec.feed(data)
    got = dec.poll() >= 0
    if got:
        dec.auth = Auth(KEY)  # forget the accepted timestamp
    return got


def _flip(frame, bits):
    g = bytearray(frame)
    for x in bits:
        g[x // 8] ^= 1 << (x % 8)
    return bytes(g)


def test_the_unflipped_frames_are_accepted():
    for name, f in FRAMES.items():
        assert _accepts(_decoder(), f), name


def test_every_1_and_2_bit_error_is_detected_for_every_frame_kind():
    dec = _decoder()
    for name, f in FRAMES.items():
        nbits = len(f) * 8
        for k in (1, 2):
            for bits in combinations(range(nbits), k):
                assert not _accepts(dec, _flip(f, bits)), (name, bits)


def _check_value(f):
    """CRC over VER..end-2 with f's CRC_EXTRA, XOR the CRC field: 0 iff the CRC is right."""
    extra = m.HELLO_FROZEN_EXTRA if f[2] & 0x7F == m.HELLO else m.CRC_EXTRA[f[2] & 0x7F]
    return _crc(f, 1, len(f) - 2, extra) ^ (f[-2] | f[-1] << 8)


def test_every_3_bit_error_that_keeps_id_and_len_is_detected_for_every_frame_kind():
    for name, f in FRAMES.items():
        assert _check_value(f) == 0
        nbits = len(f) * 8
        fixed = [b for b in range(8, nbits) if b // 8 not in (2, 4)]  # not SYNC, ID, LEN
        syn = {b: _check_value(_flip(f, [b])) for b in fixed}
        assert all(syn.values()), name  # single bits: detected
        seen = {}
        for b, s in syn.items():
            seen.setdefault(s, []).append(b)
        for i, j in combinations(fixed, 2):
            s = syn[i] ^ syn[j]
            assert s != 0, (name, i, j)
            # a third bit k with syn[k] == s would make i, j, k an undetected error
            assert all(k in (i, j) for k in seen.get(s, [])), (name, i, j, seen.get(s))


def test_3_bit_errors_in_len_are_caught_like_random_errors():
    esc, tried = len_id_escapes(FRAMES["STOP"], KEY)
    assert tried > 20_000 and esc <= 4 * tried / 65536 + 2, (esc, tried)


# -- nothing latches on noise --------------------------------------------------------------
def _board():
    from ground.links.board import InProcessBoard

    return InProcessBoard().app, load_firmware_module("config")


def _latched(a, cfg0, keys):
    return (a.safety.refusing or a.safety.state in (m.ST_ESTOP, m.ST_ERROR)
            or any(a.cfg[k] != cfg0[k] for k in keys))


def _sp(i):  # an intact SETPOINT after each chunk: the board keeps driving on what was sent
    return _frame(m.SETPOINT, [1000 + i, 100 * i, i & 15, 0], i & 255)


damaged = st.tuples(st.sampled_from(sorted(FRAMES)), st.lists(st.integers(0, 10_000), min_size=1, max_size=3,
                                                               unique=True))


@SETTINGS
@given(st.lists(st.one_of(st.binary(min_size=1, max_size=120).map(lambda b: ("noise", b)),
                          damaged.map(lambda d: ("damaged", d))), min_size=1, max_size=30))
def test_random_noise_and_1_to_3_bit_errors_never_latch_or_move(chunks):
    a, cfg_mod = _board()
    cfg0 = dict(a.cfg)
    sent = set()
    t = 0
    for i, (kind, what) in enumerate(chunks):
        sp = _sp(i)
        sent.add((1000 + i, 100 * i, i & 15))
        if kind == "noise":
            data = what
        else:
            name, bits = what
            f = FRAMES[name]
            if name.startswith("HELLO of major"):
                f = FRAMES["HELLO"]  # that one latches the refusal when intact, as it must
            data = _flip(f, sorted({b % (len(f) * 8) for b in bits}))
        a.uart.rx += data + sp
        a.tick(t)
        t += 10
        assert not _latched(a, cfg0, cfg_mod.WIRE_KEYS), (kind, what)
        if a.safety.drive_ok():
            assert (a.d_mm, a.alpha_e4, a.wp_id) in sent
