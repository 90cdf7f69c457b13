"""``agc bench protocol``: frame sizes, link load, codec speed and allocation.

Link figures come from the message definitions: SETPOINT and TELEMETRY frame bytes, and
the fraction of a 9600-baud 8N1 line (10 bits per byte) that SETPOINT uses at the 50 Hz
control rate (TELEMETRY at 10 Hz on the return direction).

Codec figures are measured in the real ``micropython`` interpreter (the unix port; the
board's speed differs, its allocation does not): a script imports ``protocol.codec``
and times, with ``time.ticks_us`` over many iterations, (a) ``Encoder.encode`` of one
SETPOINT, (b) ``Decoder.feed`` + ``Decoder.poll`` of one whole SETPOINT frame, and the
same for TELEMETRY; each figure is the best of several repeats (the machine is shared)
and includes the loop's own overhead, which is printed too.  Allocation per frame is the
``gc.mem_alloc()`` growth over the loop with the collector disabled, divided by the
iterations (at most 2000), and the decode loop is also run under ``micropython.heap_lock()``.

Baseline, in the same run and interpreter: the obvious implementation of the same
frame -- a bit-by-bit CRC and ``struct.unpack_from`` into a tuple, the payload sliced
out of the buffer.  Optional variant: the same codec with ``@micropython.native`` on the
hot functions (a generated copy; the shipped codec stays bytecode because not every board
build has the native emitter).  ``cpython_*`` time the same codec and the SI host layer
under CPython (``time.perf_counter``).
"""

from __future__ import annotations

import json
import pathlib
import re
import shutil
import subprocess
import tempfile
import time

import click

from ground.errors import AgcError
from ground.infra.firmware_files import protocol_dir, repo_root
from ground.infra.sil import micropython_command
from protocol import host
from protocol import messages as m
from protocol.codec import Decoder, Encoder

BAUD = 9600
BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop
SETPOINT_HZ = 50
TELEMETRY_HZ = 10

SETPOINT_VALUES = [1500, 3000, 2, m.SP_PREDICTED]
TELEMETRY_VALUES = [m.ST_DRIVING, 0, 2, 120, 80, 500, 1, 0, 0, 2, 850, 61234, 0, 0, 0]

# Runs inside micropython.  argv: root, iterations, repeats.
MPY_SCRIPT = r"""
import sys, gc, time, json, struct, micropython
sys.path.insert(0, sys.argv[1])
N = int(sys.argv[2]); R = int(sys.argv[3])
from protocol import messages as m
from protocol.codec import Encoder, Decoder
SP = %(sp)r
TE = %(te)r
enc = Encoder(); dec = Decoder()

def t_loop(n):
    t = time.ticks_us()
    for i in range(n):
        pass
    return time.ticks_diff(time.ticks_us(), t)

def t_encode(mid, vals, n):
    e = enc
    t = time.ticks_us()
    for i in range(n):
        e.encode(mid, vals)
    return time.ticks_diff(time.ticks_us(), t)

def t_decode(frame, k, n):
    d = dec
    t = time.ticks_us()
    for i in range(n):
        d.feed(frame, k)
        d.poll()
    return time.ticks_diff(time.ticks_us(), t)

def crc_bitwise(b, i, end, extra):
    c = 0xFFFF
    while i <= end:
        x = b[i] if i < end else extra
        x ^= c & 0xFF
        x ^= (x << 4) & 0xFF
        c = ((c >> 8) ^ (x << 8) ^ (x << 3) ^ (x >> 4)) & 0xFFFF
        i += 1
    return c

EXTRA = m.CRC_EXTRA[m.SETPOINT]
def naive_decode(buf):
    # the obvious decoder: find SYNC, slice, bitwise CRC, unpack_from into a tuple
    i = buf.find(b"\xa5")
    if i < 0 or len(buf) - i < 7:
        return None
    ln = buf[i + 4]
    frame = buf[i:i + 7 + ln]
    c = crc_bitwise(frame, 1, 5 + ln, EXTRA)
    if frame[5 + ln] | (frame[6 + ln] << 8) != c:
        return None
    d, a, x = struct.unpack_from("<HhB", frame, 5)
    return (frame[2], frame[3], d, a, x & 15, x >> 4)

def t_naive(frame, n):
    t = time.ticks_us()
    for i in range(n):
        naive_decode(frame)
    return time.ticks_diff(time.ticks_us(), t)

def alloc(fn, *args):
    gc.collect(); gc.disable()
    a = gc.mem_alloc()
    fn(*args)
    a = gc.mem_alloc() - a
    gc.enable()
    return a

def best(fn, *args):
    out = []
    for r in range(R):
        out.append(fn(*args))
    out.sort()
    return out[0], out[len(out) // 2]

n = enc.encode(m.SETPOINT, SP)
spf = bytes(enc.buf[:n])
n = enc.encode(m.TELEMETRY, TE)
tef = bytes(enc.buf[:n])
res = {}
res["loop"] = best(t_loop, N)
res["enc_sp"] = best(t_encode, m.SETPOINT, SP, N)
res["dec_sp"] = best(t_decode, spf, len(spf), N)
res["enc_te"] = best(t_encode, m.TELEMETRY, TE, N)
res["dec_te"] = best(t_decode, tef, len(tef), N)
res["naive_sp"] = best(t_naive, spf, N)
t_encode(m.SETPOINT, SP, 10); t_decode(spf, len(spf), 10)
NA = min(N, 2000)  # the collector is off while counting: keep the naive loop's garbage small
res["alloc_n"] = NA
res["alloc_enc"] = alloc(t_encode, m.SETPOINT, SP, NA)
res["alloc_dec"] = alloc(t_decode, spf, len(spf), NA)
res["alloc_dec_te"] = alloc(t_decode, tef, len(tef), NA)
res["alloc_loop"] = alloc(t_loop, NA)
res["alloc_naive"] = alloc(t_naive, spf, NA)
ok = dec.counters[m.C_OK]
micropython.heap_lock()
try:
    t_decode(spf, len(spf), N)
    t_encode(m.SETPOINT, SP, N)
    locked = 1
except MemoryError:
    locked = 0
micropython.heap_unlock()
res["heap_lock_ok"] = locked
res["decoded"] = dec.counters[m.C_OK]
res["rejected"] = sum(dec.counters[1:5])
print("@@" + json.dumps(res))
"""

_NATIVE_FUNCS = r"^(def (_crc|_put|_fields|_unpack|_classify)\(|    def (encode|feed|poll|_accept|_skip)\()"


def run_mpy(root: pathlib.Path, iterations: int, repeats: int) -> dict:
    script = MPY_SCRIPT % {"sp": SETPOINT_VALUES, "te": TELEMETRY_VALUES}
    try:
        proc = subprocess.run([micropython_command(), "-c", script, str(root), str(iterations), str(repeats)],
                              capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        raise AgcError("the MicroPython benchmark took over 10 minutes; lower --iterations") from None
    for line in proc.stdout.splitlines():
        if line.startswith("@@"):
            return json.loads(line[2:])
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    raise AgcError(f"the MicroPython benchmark failed: {tail[0]}")


def native_copy(dst: pathlib.Path) -> pathlib.Path:
    """A copy of protocol/ whose hot codec functions carry @micropython.native."""
    pkg = dst / "protocol"
    shutil.copytree(protocol_dir(), pkg, ignore=shutil.ignore_patterns("__pycache__"))
    src = (pkg / "codec.py").read_text()
    src = re.sub(_NATIVE_FUNCS, lambda mt: ("    " if mt.group(0).startswith(" ") else "")
                 + "@micropython.native\n" + mt.group(0), src, flags=re.M)
    src = src.replace("from array import array", "from array import array\nimport micropython", 1)
    (pkg / "codec.py").write_text(src)
    return dst


def time_cpython(iterations: int, repeats: int) -> dict:
    enc, dec = Encoder(), Decoder()
    n = enc.encode(m.SETPOINT, SETPOINT_VALUES)
    frame = bytes(enc.buf[:n])

    def best(fn) -> float:
        out = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
        return min(out) / iterations * 1e6

    def enc_loop():
        for _ in range(iterations):
            enc.encode(m.SETPOINT, SETPOINT_VALUES)

    def dec_loop():
        for _ in range(iterations):
            dec.feed(frame)
            dec.poll()

    host_n = max(1, iterations // 10)

    def host_loop():
        for _ in range(host_n):
            host.decode(frame)

    enc_us, dec_us = best(enc_loop), best(dec_loop)
    host_us = best(host_loop) * iterations / host_n
    return {"cpython_encode_us": enc_us, "cpython_decode_us": dec_us, "cpython_host_decode_us": host_us}


def per(total_us: int, n: int) -> float:
    return round(total_us / n, 3)


@click.command("protocol")
@click.option("--iterations", type=click.IntRange(1, 10_000_000), default=20000, show_default=True,
              help="Frames per timed loop.")
@click.option("--repeats", type=click.IntRange(1, 100), default=5, show_default=True,
              help="Timed loops per figure; the best is reported (the machine is shared).")
@click.option("--native/--no-native", default=True, show_default=True,
              help="Also time a @micropython.native copy of the codec (not shipped).")
@click.option("--json", "as_json", is_flag=True, help="End with one JSON line of the figures.")
def bench_protocol(iterations: int, repeats: int, native: bool, as_json: bool) -> None:
    """Frame sizes, 9600-baud link load, codec speed and allocation on MicroPython."""
    sp_bytes = m.payload_len(m.SETPOINT) + m.OVERHEAD
    te_bytes = m.payload_len(m.TELEMETRY) + m.OVERHEAD
    uplink = SETPOINT_HZ * sp_bytes * BITS_PER_BYTE / BAUD
    downlink = TELEMETRY_HZ * te_bytes * BITS_PER_BYTE / BAUD
    r = run_mpy(repo_root(), iterations, repeats)
    if r["decoded"] < iterations or r["rejected"]:
        raise AgcError(f"the MicroPython decode loop accepted {r['decoded']} of its frames "
                       f"and rejected {r['rejected']}: the codec is broken")
    nat = None
    if native:
        with tempfile.TemporaryDirectory() as tmp:
            try:
                nat = run_mpy(native_copy(pathlib.Path(tmp)), iterations, repeats)
            except AgcError as exc:
                click.echo(f"native variant not measured: {exc}")
    cp = time_cpython(iterations, repeats)
    N = iterations
    out = {
        "setpoint_frame_bytes": sp_bytes,
        "telemetry_frame_bytes": te_bytes,
        "uplink_load_9600": round(uplink, 4),
        "downlink_load_9600": round(downlink, 4),
        "mpy_encode_us": per(r["enc_sp"][0], N),
        "mpy_decode_us": per(r["dec_sp"][0], N),
        "mpy_encode_median_us": per(r["enc_sp"][1], N),
        "mpy_decode_median_us": per(r["dec_sp"][1], N),
        "mpy_loop_overhead_us": per(r["loop"][0], N),
        "mpy_telemetry_encode_us": per(r["enc_te"][0], N),
        "mpy_telemetry_decode_us": per(r["dec_te"][0], N),
        "mpy_encode_alloc_bytes": round(max(0, r["alloc_enc"] - r["alloc_loop"]) / r["alloc_n"], 3),
        "mpy_decode_alloc_bytes": round(max(0, r["alloc_dec"] - r["alloc_loop"]) / r["alloc_n"], 3),
        "mpy_telemetry_decode_alloc_bytes": round(max(0, r["alloc_dec_te"] - r["alloc_loop"]) / r["alloc_n"], 3),
        "mpy_heap_lock_ok": bool(r["heap_lock_ok"]),
        "mpy_baseline_decode_us": per(r["naive_sp"][0], N),
        "mpy_baseline_decode_alloc_bytes": round(max(0, r["alloc_naive"] - r["alloc_loop"]) / r["alloc_n"], 3),
        "mpy_native_encode_us": per(nat["enc_sp"][0], N) if nat else None,
        "mpy_native_decode_us": per(nat["dec_sp"][0], N) if nat else None,
        **{k: round(v, 3) for k, v in cp.items()},
        "iterations": N,
        "repeats": repeats,
    }
    out["mpy_total_us"] = round(out["mpy_encode_us"] + out["mpy_decode_us"], 3)
    click.echo(f"frames: SETPOINT {sp_bytes} B, TELEMETRY {te_bytes} B (target SETPOINT <= 12 B)")
    click.echo(f"link at 9600 baud 8N1: SETPOINT @ {SETPOINT_HZ} Hz uses {uplink:.3f} of the uplink "
               f"(target <= 0.65); TELEMETRY @ {TELEMETRY_HZ} Hz uses {downlink:.3f} of the downlink")
    click.echo(f"micropython (unix port), best of {repeats} x {N} frames, loop overhead "
               f"{out['mpy_loop_overhead_us']} us included:")
    click.echo(f"  SETPOINT encode {out['mpy_encode_us']} us (median {out['mpy_encode_median_us']}), "
               f"decode {out['mpy_decode_us']} us (median {out['mpy_decode_median_us']}), "
               f"total {out['mpy_total_us']} us (target <= 20)")
    click.echo(f"  TELEMETRY encode {out['mpy_telemetry_encode_us']} us, "
               f"decode {out['mpy_telemetry_decode_us']} us")
    click.echo(f"  allocation per frame: encode {out['mpy_encode_alloc_bytes']} B, decode "
               f"{out['mpy_decode_alloc_bytes']} B (target 0); under heap_lock: "
               f"{'no MemoryError' if out['mpy_heap_lock_ok'] else 'MemoryError'}")
    click.echo(f"  baseline (bitwise CRC + unpack_from): decode {out['mpy_baseline_decode_us']} us, "
               f"{out['mpy_baseline_decode_alloc_bytes']} B allocated per frame")
    if nat:
        click.echo(f"  @micropython.native copy (not shipped): encode {out['mpy_native_encode_us']} us, "
                   f"decode {out['mpy_native_decode_us']} us")
    click.echo(f"cpython: encode {out['cpython_encode_us']} us, decode {out['cpython_decode_us']} us, "
               f"host.decode (SI, allocating) {out['cpython_host_decode_us']} us per SETPOINT")
    if as_json:
        click.echo(json.dumps(out))
