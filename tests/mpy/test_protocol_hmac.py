"""The HMAC-SHA256 engine of the signed link, on MicroPython (tools/mpytest.py) and CPython.

On MicroPython ``protocol.sign.Mac`` is the viper engine (``protocol/hmac256.py``), on
CPython it is hashlib: the same published vectors (RFC 4231's HMAC-SHA256 cases, FIPS
180-4's SHA-256 examples) hold for both, and on MicroPython the viper engine also
agrees bit for bit with MicroPython's own C ``hashlib`` over every message length 0..200
and every key length class (short, 32, 64, longer than a block), and a keyed decoder
verifies signed frames with the heap locked and the allocation counter still.
(tests/protocol/test_hmac_micropython.py compares it with CPython's ``hmac`` on random
keys and messages.)

A MicroPython port built without the native emitter (the WebAssembly port, the nRF51's
default build) cannot compile viper code: there ``protocol.sign`` falls back to hashlib,
the published vectors are checked on that engine, and the viper-only tests are skipped
with that reason.  Whether the port has the emitter is asked of the port itself (a
two-line viper function compiled with ``exec``), never inferred from the failed import,
so a viper engine broken on a port that has the emitter still fails.
"""

import gc

from protocol import messages as pm
from protocol import sign
from protocol.codec import Decoder, Encoder
from mpyskip import skip
from protocol.compat import IS_MICROPYTHON

if IS_MICROPYTHON:
    import micropython


def _port_has_viper():
    if not IS_MICROPYTHON:
        return False
    try:
        exec("@micropython.viper\ndef _f(x: int) -> int:\n    return x\n")
    except SyntaxError:  # "invalid micropython decorator": built without MICROPY_EMIT_NATIVE
        return False
    return True


HAS_VIPER = _port_has_viper()
NO_VIPER = "this MicroPython port has no native emitter (viper): protocol.sign uses hashlib here"
if HAS_VIPER:
    from protocol import hmac256


def _unhex(s):
    return bytes([int(s[i:i + 2], 16) for i in range(0, len(s), 2)])


def _hex(b):
    return "".join(["%02x" % x for x in b])


# RFC 4231 section 4: (key, data, HMAC-SHA256); case 5's tag is truncated to 128 bits.
RFC4231 = [
    (b"\x0b" * 20, b"Hi There",
     "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?",
     "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 20, b"\xdd" * 50,
     "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (bytes(range(1, 26)), b"\xcd" * 50,
     "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (b"\x0c" * 20, b"Test With Truncation", "a3b6167473100ee06e0c796c2955552b"),
    (b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
    (b"\xaa" * 131, b"This is a test using a larger than block-size key and a larger than block-size "
                    b"data. The key needs to be hashed before being used by the HMAC algorithm.",
     "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"),
]

# FIPS 180-4 examples (one block, empty, two blocks, the length in its own block).
SHA256 = [
    (b"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
    (b"", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"),
    (b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq",
     "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"),
    (b"abcdefghbcdefghicdefghijdefghijkefghijklfghijklmghijklmnhijklmnoijklmnopjklmnopqklmnopqrlmnopqrs"
     b"mnopqrstnopqrstu", "cf5b16a778af8380036ce59e7b0492370b249b11e8f07a51afac45037afee9d1"),
]


def _sha256(data):
    if HAS_VIPER:
        return hmac256.sha256(data)
    import hashlib

    return hashlib.sha256(data).digest()


def test_the_board_uses_the_viper_engine_and_the_ground_hashlib():
    if IS_MICROPYTHON and not HAS_VIPER:
        assert sign.MAC_ENGINE == "hashlib", sign.MAC_ENGINE  # the fallback, not a crash
        skip(NO_VIPER)
    assert sign.MAC_ENGINE == ("viper" if IS_MICROPYTHON else "hashlib"), sign.MAC_ENGINE


def test_sha256_fips_examples():
    for data, want in SHA256:
        assert _hex(_sha256(data)) == want, data


def test_hmac_sha256_rfc4231_cases():
    for key, data, want in RFC4231:
        n = len(want) // 2
        out = bytearray(n)
        sign.Mac(key, n).tag(data, 0, len(data), out, 0)
        assert _hex(out) == want, want


def test_tag_reads_and_writes_only_its_ranges():
    key, data, want = RFC4231[1]
    src = b"\xff" * 7 + data + b"\xee" * 9  # the message in the middle of a larger buffer
    out = bytearray(b"\x55" * 40)
    sign.Mac(key, 32).tag(src, 7, 7 + len(data), out, 3)
    assert _hex(out[3:35]) == want
    assert out[:3] == b"\x55" * 3 and out[35:] == b"\x55" * 5


def test_verify_takes_the_right_tag_and_refuses_any_flipped_bit():
    key = bytes([(5 * i + 1) & 0xFF for i in range(32)])
    mac = sign.Mac(key, 6)
    frame = bytearray(b"\x00" + bytes(range(40, 57)) + bytes(6) + b"\x00\x00")
    mac.tag(frame, 1, 18, frame, 18)  # the tag follows the message, as in a signed frame
    assert mac.verify(frame, 1, 18)
    for i in range(1, 24):  # message and tag bytes
        for bit in (0, 3, 7):
            frame[i] ^= 1 << bit
            assert not mac.verify(frame, 1, 18), (i, bit)
            frame[i] ^= 1 << bit
    assert mac.verify(frame, 1, 18)


def test_viper_engine_equals_micropythons_hashlib_at_every_length():
    if not IS_MICROPYTHON:
        skip("CPython's Mac is HashlibMac: no viper engine to compare")
    if not HAS_VIPER:
        skip(NO_VIPER)
    msg = bytes([(11 * i + 7) & 0xFF for i in range(200)])
    for klen in (0, 1, 20, 32, 63, 64, 65, 131):
        key = bytes([(3 * i + klen) & 0xFF for i in range(klen)])
        fast, ref = hmac256.HmacSha256(key, 32), sign.HashlibMac(key, 32)
        a, b = bytearray(32), bytearray(32)
        for n in range(0, 201, 1 if klen == 32 else 13):  # every block boundary for 32-byte keys
            fast.tag(msg, 0, n, a, 0)
            ref.tag(msg, 0, n, b, 0)
            assert a == b, (klen, n)


def _signed_frames(count):
    key = bytes([(7 * i + 3) & 0xFF for i in range(32)])
    enc, auth = Encoder(), sign.Auth(key)
    out = []
    for i in range(count):
        k = enc.encode(pm.SETPOINT, [1000 + i, -i, i & 15, 0])
        k = enc.sign(k, auth, 0, 37600000000000 + 2000 * (i + 1))
        out.append(bytes(enc.buf[:k]))
    return key, out


def test_a_keyed_decoder_verifies_signed_frames_without_allocating():
    if IS_MICROPYTHON and not HAS_VIPER:
        skip(NO_VIPER + ", which allocates two hash objects per frame")
    key, frames = _signed_frames(40)
    dec = Decoder()
    dec.auth = sign.Auth(key)
    dec.feed(frames[0])
    assert dec.poll() == pm.SETPOINT  # warm up
    got = [0] * 40  # filled in place: appending would allocate
    used = 0
    if IS_MICROPYTHON:
        gc.collect()
        gc.disable()
        before = micropython.mem_total() if hasattr(micropython, "mem_total") else gc.mem_alloc()
        micropython.heap_lock()
    try:
        i = 1
        while i < 40:
            dec.feed(frames[i])
            got[i - 1] = dec.poll()
            i += 1
        dec.feed(frames[5])  # a replay: verified, then refused as old
        got[39] = dec.poll()
    finally:
        if IS_MICROPYTHON:
            micropython.heap_unlock()
            used = (micropython.mem_total() if hasattr(micropython, "mem_total") else gc.mem_alloc()) - before
            gc.enable()
    assert got[:-1] == [pm.SETPOINT] * 39 and got[-1] < 0, got
    assert dec.counters[pm.C_OK] == 40 and dec.counters[pm.C_REPLAY] == 1
    assert used == 0, used
