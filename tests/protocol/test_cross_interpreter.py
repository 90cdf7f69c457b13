"""The same decoder source gives the same results on CPython and on MicroPython.

Random streams (valid frames, corrupted copies, pure noise) are decoded in the real
``micropython`` interpreter and here; messages, values and every counter must agree.
"""

import json
import random
import shutil
import subprocess
from pathlib import Path

from protocol import messages as m
from protocol.codec import Decoder, Encoder

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import sys, json
sys.path.insert(0, sys.argv[1])
from protocol.codec import Decoder
for line in open(sys.argv[2]):
    chunk, hexdata = line.split()
    chunk = int(chunk)
    data = bytes([int(hexdata[i:i + 2], 16) for i in range(0, len(hexdata), 2)])
    dec = Decoder()
    got = []
    p = 0
    while p < len(data):
        dec.feed(data[p:p + chunk])
        p += chunk
        while True:
            mid = dec.poll()
            if mid < 0:
                break
            got.append([mid, dec.seq] + dec.values[:dec.nfields])
    print(json.dumps([got, dec.counters]))
"""


def decode_here(chunk, data):
    dec = Decoder()
    got = []
    for p in range(0, len(data), chunk):
        dec.feed(data[p:p + chunk])
        while (mid := dec.poll()) >= 0:
            got.append([mid, dec.seq] + dec.values[: dec.nfields])
    return [got, dec.counters]


def random_streams(n, seed=20261212):
    rnd = random.Random(seed)
    enc = Encoder()
    out = []
    for i in range(n):
        data = bytearray()
        for _ in range(rnd.randint(0, 8)):
            mid = rnd.choice(sorted(m.MESSAGES))
            vals = [rnd.randint(f[2] - 5, f[3] + 5) for f in m.MESSAGES[mid][1]]
            k = enc.encode(mid, vals)
            data += enc.buf[:k]
        kind = i % 4
        if kind == 1:  # bit flips
            for _ in range(rnd.randint(1, 4)):
                if data:
                    data[rnd.randrange(len(data))] ^= 1 << rnd.randrange(8)
        elif kind == 2:  # noise bursts inserted
            for _ in range(rnd.randint(1, 3)):
                pos = rnd.randint(0, len(data))
                data[pos:pos] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 40)))
        elif kind == 3:  # pure noise, SYNC-rich
            data = bytearray(rnd.choice([0xA5, 0xE1, rnd.randrange(256)]) for _ in range(300))
        out.append((rnd.choice([1, 3, 7, 64]), bytes(data)))
    return out


def test_micropython_and_cpython_decoders_agree(tmp_path):
    exe = shutil.which("micropython")
    assert exe, "micropython comes with `pip install -e .`"
    streams = random_streams(160)
    src = tmp_path / "streams.txt"
    src.write_text("".join(f"{c} {d.hex() or '00'}\n" for c, d in streams))
    streams = [(c, d or b"\x00") for c, d in streams]
    proc = subprocess.run([exe, "-c", SCRIPT, str(ROOT), str(src)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    theirs = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(theirs) == len(streams)
    for (chunk, data), got in zip(streams, theirs):
        assert got == decode_here(chunk, data), data.hex()
    assert sum(len(g[0]) for g in theirs) > 100  # the streams did carry messages
