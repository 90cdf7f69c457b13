"""``agc bench fuzz``: millions of hostile byte streams into every frame decoder.

Decoders under test, fed the same inputs in random chunkings (every ``--deep-every``-th
input goes through the last three, which are slower):

* ``protocol.codec.Decoder`` -- the firmware's decoder (CPython here; ``--mpy`` inputs
  also through the real ``micropython``), with and without a link key;
* ``protocol.host.decode`` -- the ground's explaining decoder (Messages and Rejected);
* ``ground.links.ugv.UgvLink.poll`` -- the session's link (a memory backend);
* the firmware's ``App`` (every decoded frame handled, tick by tick).

Inputs are structure-aware, from a seeded generator (hypothesis, whose shrinking makes
it far slower per input, drives the same decoders in ``tests/protocol/test_fuzz.py``):
valid frames of every kind -- ours, signed, another major's frozen HELLO, every message
id, older and newer minors' lengths -- spliced with random bytes and mutated by bit
flips, byte replacements, insertions, deletions, truncations, LEN/ID/VER rewrites and
duplications; every input is also cut into random chunks.  Oracles: nothing raises;
each ``Rejected`` carries a reason and raw bytes that are exactly the input's bytes at
its offset; each decoded message's values lie within their wire types (a frame whose CRC
is right may carry a value outside its field's range -- the receiver takes it as sent,
SPEC section 4); the App's wheel commands are always within the speed limit and it never
falls into ERROR.
``fuzz_crashes`` is the count of inputs that broke an oracle (target 0); the first few
are printed as hex so they can join the regression corpus (``tests/protocol/corpus``).
"""

from __future__ import annotations

import json
import random
import subprocess
import time

import click

from ground.errors import AgcError
from ground.infra.firmware_files import load_firmware_module, repo_root
from ground.infra.sil import micropython_command
from protocol import host
from protocol import messages as pm
from protocol.codec import Decoder, Encoder, _crc
from protocol.sign import Auth

KEY = bytes(range(7, 39))


def _values(rng: random.Random, mid: int) -> list[int]:
    out = []
    for f in pm.MESSAGES[mid][1]:
        lo, hi = f[2], f[3]
        r = rng.random()
        out.append(lo if r < 0.15 else hi if r < 0.3 else rng.randint(lo - 5, hi + 5))
    return out


def seed_frames(rng: random.Random, enc: Encoder, auth: Auth, ts: list[int]) -> bytes:
    """One valid frame of a random kind (see the module docstring)."""
    mid = rng.choice(sorted(pm.MESSAGES))
    n = enc.encode(mid, _values(rng, mid), rng.randrange(256))
    kind = rng.random()
    if kind < 0.25:
        ts[0] += rng.randint(-3000, 5000)  # mostly increasing, sometimes older: replays
        n = enc.sign(n, auth, rng.randrange(pm.N_LINKS + 1) % pm.N_LINKS, max(1, ts[0]))
    f = bytearray(enc.buf[:n])
    if kind >= 0.25 and kind < 0.35 and mid == pm.HELLO:  # another major's frozen HELLO
        major = rng.choice([x for x in range(16) if x != pm.PROTOCOL_MAJOR])
        f[1] = ((~major & 0x0F) << 4) | major
        f[5] = major
        c = _crc(f, 1, n - 2, pm.HELLO_FROZEN_EXTRA)
        f[-2], f[-1] = c & 0xFF, c >> 8
    elif 0.35 <= kind < 0.45:  # another minor's length: shorter (older) or longer (newer)
        body = f[5:-2]
        extra = rng.randint(-len(body), 6)
        body = body[:len(body) + extra] if extra < 0 else body + bytes(rng.randrange(256) for _ in range(extra))
        f = f[:5] + body
        f[4] = len(body)
        c = _crc(f, 1, len(f), pm.CRC_EXTRA[mid])
        f += bytes((c & 0xFF, c >> 8))
    return bytes(f)


def mutate(rng: random.Random, data: bytearray) -> bytearray:
    for _ in range(rng.randint(0, 4)):
        if not data:
            break
        op = rng.randrange(9)
        i = rng.randrange(len(data))
        if op == 0:
            data[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            data[i] = rng.randrange(256)
        elif op == 2:
            data[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 3:
            del data[i:i + rng.randint(1, 8)]
        elif op == 4:
            del data[i:]
        elif op == 5:  # header rewrites
            j = data.find(pm.SYNC, i)
            if j >= 0 and j + 4 < len(data):
                k = j + rng.choice((1, 2, 4))
                data[k] = rng.choice((0, 1, 0x81, 0x7F, 0xFF, 64, 65, rng.randrange(256)))
        elif op == 6:
            data[i:i] = data[max(0, i - 30):i]
        elif op == 7:
            data[i:i] = bytes((pm.SYNC,))
        else:  # make the CRC right again after the damage, as a forger would: deeper paths
            j = data.find(pm.SYNC, i)
            if j >= 0 and j + 5 <= len(data):
                mid = data[j + 2] & 0x7F
                end = j + 5 + data[j + 4] + (pm.SIG_LEN if data[j + 2] & pm.SIGNED else 0)
                if end + 2 <= len(data):
                    extra = pm.CRC_EXTRA.get(mid, rng.randrange(256))
                    c = _crc(data, j + 1, end, extra)
                    data[end], data[end + 1] = c & 0xFF, c >> 8
    return data


def make_input(rng: random.Random, enc: Encoder, auth: Auth, ts: list[int]) -> bytes:
    out = bytearray()
    for _ in range(rng.randint(1, 6)):
        r = rng.random()
        if r < 0.6:
            out += seed_frames(rng, enc, auth, ts)
        elif r < 0.8:
            out += bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
        else:
            out += bytes((pm.SYNC, pm.VERSION_BYTE, rng.randrange(256), rng.randrange(256), rng.randrange(80)))
    return bytes(mutate(rng, out))


def chunks(rng: random.Random, data: bytes) -> list[bytes]:
    out, i = [], 0
    while i < len(data):
        k = rng.randint(1, 90)
        out.append(data[i:i + k])
        i += k
    return out


_TYPE_RANGE = {pm.T_U8: (0, 255), pm.T_I8: (-128, 127), pm.T_U16: (0, 65535), pm.T_I16: (-32768, 32767),
               pm.T_U30: (0, 0x3FFFFFFF), pm.T_U4: (0, 15), pm.T_U4H: (0, 15)}


def _in_range(mid: int, values) -> bool:
    """Every value within its wire type.  Not within the field's range: a receiver takes
    the integer as sent (SPEC section 4), which is why the App's outputs are checked too."""
    for f, v in zip(pm.MESSAGES[mid][1], values):
        lo, hi = _TYPE_RANGE[f[1]]
        if not lo <= v <= hi:
            return False
    return True


class Targets:
    """Every decoder, kept across inputs (state carries over, as on a live link)."""

    def __init__(self):
        self.plain = Decoder()
        self.keyed = Decoder()
        self.keyed.auth = Auth(KEY)
        from ground.links.ugv import UgvLink

        class MemLink(UgvLink):
            name = "fuzz"

            def __init__(self):
                super().__init__()
                self.inbox = b""

            def _write(self, data):
                pass

            def _read(self):
                d, self.inbox = self.inbox, b""
                return d

        self.link = MemLink()
        from ground.links.board import InProcessBoard

        # The firmware's App exactly as the in-process board builds it, with the key.
        self.app = InProcessBoard(key=KEY).app
        self.cfg = self.app.cfg
        self.t = 0

    def run(self, data: bytes, parts: list[bytes], deep: bool = True) -> str | None:
        """None, or what broke; ``deep``: also the host decoder, the link and the App."""
        for dec in (self.plain, self.keyed):
            for p in parts:
                k = 0
                while k < len(p):
                    k += dec.feed(p[k:k + 128])
                    mid = dec.poll()
                    while mid >= 0:
                        if mid not in pm.MESSAGES:
                            return f"decoder returned unknown id {mid}"
                        if not _in_range(mid, dec.values[:dec.nfields]):
                            return f"{pm.NAMES[mid]} values out of range: {dec.values[:dec.nfields]}"
                        mid = dec.poll()
        if not deep:
            return None
        for item in host.decode(data):
            raw = item.raw
            if data[item.offset:item.offset + len(raw)] != raw:
                return f"{type(item).__name__} at {item.offset}: raw bytes are not the input's"
            if isinstance(item, host.Rejected) and not item.reason:
                return "a rejection without a reason"
        for p in parts:
            self.link.inbox = p
            try:
                self.link.poll()
            except Exception as exc:  # noqa: BLE001 - a LinkError from a hostile HELLO is a clear error
                from ground.errors import AgcError as _E

                if not isinstance(exc, _E):
                    raise
                self.link.peer = None
        a = self.app
        for p in parts:
            a.uart.rx += p
            a.tick(self.t & 0x3FFFFFFF)
            a.uart.tx.clear()  # what the board answers is not judged: do not let it pile up
            self.t += 10
            if a.safety.state == pm.ST_ERROR:
                return "the App fell into ERROR"
            if abs(a.left_mm_s) > a.cfg["vmax_mm_s"] or abs(a.right_mm_s) > a.cfg["vmax_mm_s"]:
                return f"wheel command beyond vmax: {a.left_mm_s}, {a.right_mm_s}"
        return None


MPY_SCRIPT = r"""
import sys
sys.path.insert(0, sys.argv[1])
from protocol.codec import Decoder
from protocol.sign import Auth
from protocol import messages as m
d = Decoder(); k = Decoder(); k.auth = Auth(bytes(range(7, 39)))
n = 0
bad = 0
for line in sys.stdin:
    data = bytes.fromhex(line.strip())
    for dec in (d, k):
        i = 0
        while i < len(data):
            i += dec.feed(data[i:i + 100])
            mid = dec.poll()
            while mid >= 0:
                if mid not in m.MESSAGES:
                    bad += 1
                mid = dec.poll()
    n += 1
print("MPY %d %d %d" % (n, bad, d.counters[m.C_OK] + k.counters[m.C_OK]))
"""


def run_fuzz(inputs: int, seed: int, mpy_inputs: int, deep_every: int = 10, echo=click.echo) -> dict:
    rng = random.Random(seed)
    enc = Encoder()
    auth = Auth(KEY)
    ts = [376000000 * 100000]
    tg = Targets()
    crashes = []
    nbytes = 0
    t0 = time.perf_counter()
    for i in range(inputs):
        data = make_input(rng, enc, auth, ts)
        nbytes += len(data)
        try:
            why = tg.run(data, chunks(rng, data), i % deep_every == 0)
        except Exception as exc:  # noqa: BLE001 - that is what a fuzzer looks for
            why = f"{type(exc).__name__}: {exc}"
        if why is not None:
            crashes.append((data.hex(), why))
            if len(crashes) <= 5:
                echo(f"BROKEN input {i}: {why}: {data.hex()}")
    res = {"fuzz_inputs": inputs, "fuzz_deep_inputs": (inputs + deep_every - 1) // deep_every,
           "fuzz_bytes": nbytes, "fuzz_crashes": len(crashes),
           "fuzz_s": round(time.perf_counter() - t0, 1),
           "fuzz_frames_ok_plain": tg.plain.counters[pm.C_OK], "fuzz_frames_ok_keyed": tg.keyed.counters[pm.C_OK],
           "fuzz_badsig": tg.keyed.counters[pm.C_BADSIG], "fuzz_replay": tg.keyed.counters[pm.C_REPLAY]}
    if mpy_inputs:
        lines = "\n".join(make_input(rng, enc, auth, ts).hex() for _ in range(mpy_inputs)) + "\n"
        r = subprocess.run([micropython_command(), "-c", MPY_SCRIPT, str(repo_root())], input=lines,
                           capture_output=True, text=True, timeout=1800)
        if r.returncode != 0:
            raise AgcError(f"the MicroPython fuzz run crashed: {(r.stderr or r.stdout).strip()[-400:]}")
        line = [x for x in r.stdout.splitlines() if x.startswith("MPY ")][-1].split()
        res["fuzz_mpy_inputs"] = int(line[1])
        res["fuzz_mpy_crashes"] = int(line[2])
    return res


@click.command("fuzz")
@click.option("--inputs", type=click.IntRange(min=1), default=1_000_000, show_default=True,
              help="Hostile inputs (each into every decoder, in random chunks).")
@click.option("--mpy-inputs", type=click.IntRange(min=0), default=100_000, show_default=True,
              help="Inputs also fed to the firmware's decoder in the real micropython (0 = skip).")
@click.option("--deep-every", type=click.IntRange(min=1), default=10, show_default=True,
              help="Every Nth input also goes through host.decode, UgvLink.poll and the App (slower).")
@click.option("--seed", type=int, default=11, show_default=True, help="Seed of the input generator.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_fuzz(inputs: int, mpy_inputs: int, deep_every: int, seed: int, as_json: bool) -> None:
    """Fuzz every frame decoder (firmware, ground, link, App) with hostile byte streams."""
    res = run_fuzz(inputs, seed, mpy_inputs, deep_every)
    click.echo(f"{res['fuzz_inputs']} inputs ({res['fuzz_bytes']} bytes) into the codec (with and without "
               f"a key), {res['fuzz_deep_inputs']} of them also into host.decode, UgvLink.poll and the App, "
               f"in {res['fuzz_s']} s: {res['fuzz_crashes']} "
               f"broke an oracle (target 0)"
               + (f"; {res['fuzz_mpy_inputs']} on MicroPython: {res['fuzz_mpy_crashes']} (target 0)"
                  if "fuzz_mpy_inputs" in res else ""))
    if as_json:
        click.echo(json.dumps(res))
