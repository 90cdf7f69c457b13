"""HMAC-SHA256 (RFC 2104, FIPS 180-4) for MicroPython that allocates nothing per tag.

The board's signing engine (``protocol.sign`` uses it on MicroPython; the ground station,
on CPython, uses ``hashlib``/``hmac`` and never imports this module).  MicroPython's
``hashlib.sha256`` objects cannot be copied or reset, so an HMAC over them costs two
fresh hash objects and two digests on the heap per frame (674 B on the unix port); here
every buffer is allocated once, in ``HmacSha256(key, n)``:

* ``ctx``, an ``array('I')`` of 32-bit words: the working state H, the initial value
  IV, the inner and outer midstates (SHA-256 of ``key ^ ipad`` and ``key ^ opad``, one
  compression each, computed once when the key is installed), the 64-word message
  schedule W and a few control words (where the message starts, its length, how many
  bytes were hashed before it, which midstate to start from, where the digest goes);
* ``buf``, a ``bytearray(96)``: the 64-byte block being compressed and the 32-byte
  inner digest.

``tag(b, start, end, out, o)`` writes the first ``n`` bytes of HMAC-SHA256(key,
b[start:end]) into out[o:] (``b`` any buffer, ``out`` a writable one) and ``verify(b,
start, end)`` checks the ``n`` bytes at b[end:] against it: each costs the compressions
of the message's blocks from the inner midstate plus one for the outer block -- 2 for
any message of at most 55 bytes (a signed frame), where hashlib needs 4.

The compression, padding and digest output are ``@micropython.viper`` code: native
machine words, no objects.  All three targets have the viper emitter: the unix port
(x64), RP2040 (armv6m, Thumb) and ESP32 (xtensawin).  Viper's ``int``/``uint`` are the
machine word: 64 bits on the unix port, 32 on the boards, so every value is handled as
``uint`` (logical right shifts on all three) and each sum that feeds a rotation is masked
with 0xFFFFFFFF (a no-op on 32-bit boards, the wrap-around on x64); stores into the
``array('I')`` keep the low 32 bits.  The words never become Python ints (on a 32-bit
board most of them would be heap-allocated big ints).  A port built without the native
emitter rejects this module at import (SyntaxError); ``protocol.sign`` then falls back
to hashlib (correct, but allocating), and ``protocol.sign.MAC_ENGINE`` says which one
runs.  Messages are limited to 2**29 - 64 bytes (the bit length is one 32-bit word).
"""

import micropython
from array import array
from micropython import const

# ctx word offsets
_H = const(0)  # working state, 8 words
_IV = const(8)  # FIPS 180-4 initial value
_INNER = const(16)  # state after the block key ^ ipad
_OUTER = const(24)  # state after the block key ^ opad
_W = const(32)  # message schedule, 64 words
_START = const(96)  # message start in the source buffer
_LEN = const(97)  # message length in bytes
_PRE = const(98)  # bytes hashed before the message (64: the pad block of a midstate)
_FROM = const(99)  # ctx offset of the state to start from (_IV, _INNER or _OUTER)
_OUT = const(100)  # offset of the 32-byte digest in the destination buffer
_TAGPOS = const(101)  # offset of the tag in ``out``
_TAGN = const(102)  # tag length in bytes (1..32)
_CTX_WORDS = const(103)
_DIG = const(64)  # offset of the inner digest in buf

_K = array("I", [
    0x428A2F98, 0x71374491, 0xB5C0FBCF, 0xE9B5DBA5, 0x3956C25B, 0x59F111F1, 0x923F82A4, 0xAB1C5ED5,
    0xD807AA98, 0x12835B01, 0x243185BE, 0x550C7DC3, 0x72BE5D74, 0x80DEB1FE, 0x9BDC06A7, 0xC19BF174,
    0xE49B69C1, 0xEFBE4786, 0x0FC19DC6, 0x240CA1CC, 0x2DE92C6F, 0x4A7484AA, 0x5CB0A9DC, 0x76F988DA,
    0x983E5152, 0xA831C66D, 0xB00327C8, 0xBF597FC7, 0xC6E00BF3, 0xD5A79147, 0x06CA6351, 0x14292967,
    0x27B70A85, 0x2E1B2138, 0x4D2C6DFC, 0x53380D13, 0x650A7354, 0x766A0ABB, 0x81C2C92E, 0x92722C85,
    0xA2BFE8A1, 0xA81A664B, 0xC24B8B70, 0xC76C51A3, 0xD192E819, 0xD6990624, 0xF40E3585, 0x106AA070,
    0x19A4C116, 0x1E376C08, 0x2748774C, 0x34B0BCB5, 0x391C0CB3, 0x4ED8AA4A, 0x5B9CCA4F, 0x682E6FF3,
    0x748F82EE, 0x78A5636F, 0x84C87814, 0x8CC70208, 0x90BEFFFA, 0xA4506CEB, 0xBEF9A3F7, 0xC67178F2,
])
_IV_WORDS = (0x6A09E667, 0xBB67AE85, 0x3C6EF372, 0xA54FF53A, 0x510E527F, 0x9B05688C, 0x1F83D9AB, 0x5BE0CD19)


@micropython.viper
def _compress(ctx, buf):
    """ctx[_H:_H+8] = SHA-256 compression of ctx[_H:] with the block buf[0:64]."""
    c = ptr32(ctx)
    bk = ptr8(buf)
    k = ptr32(_K)
    w = ptr32(uint(c) + 4 * _W)
    m = (uint(0xFFFF) << 16) | uint(0xFFFF)  # 0xFFFFFFFF without a big-int constant
    i = 0
    while i < 16:  # the block, big-endian words
        p = i << 2
        w[i] = (uint(bk[p]) << 24) | (uint(bk[p + 1]) << 16) | (uint(bk[p + 2]) << 8) | uint(bk[p + 3])
        i += 1
    while i < 64:
        x = uint(w[i - 15])
        y = uint(w[i - 2])
        s0 = ((x >> 7) | (x << 25)) ^ ((x >> 18) | (x << 14)) ^ (x >> 3)
        s1 = ((y >> 17) | (y << 15)) ^ ((y >> 19) | (y << 13)) ^ (y >> 10)
        w[i] = uint(w[i - 16]) + s0 + uint(w[i - 7]) + s1  # the store keeps the low 32 bits
        i += 1
    a = uint(c[0])
    b = uint(c[1])
    cc = uint(c[2])
    d = uint(c[3])
    e = uint(c[4])
    f = uint(c[5])
    g = uint(c[6])
    h = uint(c[7])
    i = 0
    while i < 64:
        s1 = ((e >> 6) | (e << 26)) ^ ((e >> 11) | (e << 21)) ^ ((e >> 25) | (e << 7))
        t1 = h + s1 + (g ^ (e & (f ^ g))) + uint(k[i]) + uint(w[i])
        s0 = ((a >> 2) | (a << 30)) ^ ((a >> 13) | (a << 19)) ^ ((a >> 22) | (a << 10))
        t2 = s0 + ((a & b) | (cc & (a | b)))
        h = g
        g = f
        f = e
        e = (d + t1) & m  # e and a are rotated next round: only the low 32 bits may be set
        d = cc
        cc = b
        b = a
        a = (t1 + t2) & m
        i += 1
    c[0] = uint(c[0]) + a
    c[1] = uint(c[1]) + b
    c[2] = uint(c[2]) + cc
    c[3] = uint(c[3]) + d
    c[4] = uint(c[4]) + e
    c[5] = uint(c[5]) + f
    c[6] = uint(c[6]) + g
    c[7] = uint(c[7]) + h


@micropython.viper
def _sha(ctx, buf, src, dst):
    """SHA-256 of src[ctx[_START]:][:ctx[_LEN]], continuing ctx[_PRE] bytes already hashed
    into the state at ctx[ctx[_FROM]:], padded and finished; the digest goes big-endian
    into dst[ctx[_OUT]:][:32].  src may be buf itself when the message lies in buf[64:]."""
    c = ptr32(ctx)
    bk = ptr8(buf)
    s = ptr8(src)
    d = ptr8(dst)
    j = int(c[_FROM])
    i = 0
    while i < 8:
        c[i] = c[j + i]
        i += 1
    p = int(c[_START])
    n = int(c[_LEN])
    bits = uint(n + int(c[_PRE])) << 3
    while n >= 64:
        i = 0
        while i < 64:
            bk[i] = s[p + i]
            i += 1
        _compress(ctx, buf)
        p += 64
        n -= 64
    i = 0
    while i < n:
        bk[i] = s[p + i]
        i += 1
    bk[n] = 0x80
    i = n + 1
    if n >= 56:  # no room for the length: it takes one more block
        while i < 64:
            bk[i] = 0
            i += 1
        _compress(ctx, buf)
        i = 0
    while i < 60:
        bk[i] = 0
        i += 1
    bk[60] = bits >> 24
    bk[61] = bits >> 16
    bk[62] = bits >> 8
    bk[63] = bits
    _compress(ctx, buf)
    p = int(c[_OUT])
    i = 0
    while i < 8:
        x = uint(c[i])
        d[p] = x >> 24
        d[p + 1] = x >> 16
        d[p + 2] = x >> 8
        d[p + 3] = x
        p += 4
        i += 1


@micropython.viper
def _digest(ctx, buf, src):
    """buf[64:96] = HMAC-SHA256 of src[ctx[_START]:][:ctx[_LEN]] (inner, then outer hash)."""
    c = ptr32(ctx)
    c[_FROM] = _INNER
    c[_PRE] = 64
    c[_OUT] = _DIG
    _sha(ctx, buf, src, buf)  # inner digest -> buf[64:96]
    c[_FROM] = _OUTER
    c[_START] = _DIG
    c[_LEN] = 32
    _sha(ctx, buf, buf, buf)


@micropython.viper
def _hmac(ctx, buf, src, out):
    """out[ctx[_TAGPOS]:][:ctx[_TAGN]] = HMAC-SHA256 of src[ctx[_START]:][:ctx[_LEN]]."""
    _digest(ctx, buf, src)
    c = ptr32(ctx)
    bk = ptr8(buf)
    o = ptr8(out)
    p = int(c[_TAGPOS])
    n = int(c[_TAGN])
    i = 0
    while i < n:
        o[p + i] = bk[_DIG + i]
        i += 1


@micropython.viper
def _verify(ctx, buf, src) -> int:
    """0 when src[ctx[_TAGPOS]:][:ctx[_TAGN]] is the tag of src[ctx[_START]:][:ctx[_LEN]].

    Every byte is compared (no early exit whose timing would tell how much of a forged
    tag was right)."""
    _digest(ctx, buf, src)
    c = ptr32(ctx)
    bk = ptr8(buf)
    s = ptr8(src)
    p = int(c[_TAGPOS])
    n = int(c[_TAGN])
    d = 0
    i = 0
    while i < n:
        d |= s[p + i] ^ bk[_DIG + i]
        i += 1
    return d


@micropython.viper
def _midstate(ctx, buf, to: int):
    """ctx[to:to+8] = the state after compressing buf[0:64] from the initial value."""
    c = ptr32(ctx)
    i = 0
    while i < 8:
        c[i] = c[_IV + i]
        i += 1
    _compress(ctx, buf)
    i = 0
    while i < 8:
        c[to + i] = c[i]
        i += 1


def _new_ctx():
    ctx = array("I", bytes(4 * _CTX_WORDS))
    for i in range(8):
        ctx[_IV + i] = _IV_WORDS[i]
    return ctx


def sha256(data):
    """SHA-256 digest (32 bytes) of ``data``; allocates (used for keys longer than 64 bytes)."""
    ctx = _new_ctx()
    buf = bytearray(96)
    out = bytearray(32)
    ctx[_FROM] = _IV
    ctx[_START] = 0
    ctx[_LEN] = len(data)
    ctx[_PRE] = 0
    ctx[_OUT] = 0
    _sha(ctx, buf, data, out)
    return bytes(out)


class HmacSha256:
    """HMAC-SHA256 under one key, truncated to ``n`` bytes (1..32); see the module docstring."""

    def __init__(self, key, n=32):
        if n < 1 or n > 32:
            raise ValueError("an HMAC-SHA256 tag has 1..32 bytes, not %d" % n)
        if len(key) > 64:  # RFC 2104: a long key is replaced by its hash
            key = sha256(key)
        self.ctx = _new_ctx()
        self.buf = bytearray(96)
        self.ctx[_TAGN] = n
        self.n = n
        for pad, to in ((0x36, _INNER), (0x5C, _OUTER)):
            for i in range(64):
                self.buf[i] = (key[i] if i < len(key) else 0) ^ pad
            _midstate(self.ctx, self.buf, to)
        for i in range(64):  # the pads are not left lying around in the block buffer
            self.buf[i] = 0

    # tag and verify keep their frames within MicroPython's 11 words on the C stack
    # (a larger bytecode frame is taken from the heap for the call): no extra locals.
    def tag(self, b, start, end, out, o):
        """out[o:o + n] = HMAC-SHA256(key, b[start:end])[:n]; allocates nothing."""
        self.ctx[_START] = start
        self.ctx[_LEN] = end - start
        self.ctx[_TAGPOS] = o
        _hmac(self.ctx, self.buf, b, out)

    def verify(self, b, start, end):
        """True when b[end:end + n] is the tag of b[start:end] (the tag follows the message,
        as in a signed frame); every byte compared; allocates nothing."""
        self.ctx[_START] = start
        self.ctx[_LEN] = end - start
        self.ctx[_TAGPOS] = end
        return _verify(self.ctx, self.buf, b) == 0
