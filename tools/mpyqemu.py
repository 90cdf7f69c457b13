#!/usr/bin/env python3
"""tests/mpy, the firmware's benches and the fixed-point law on emulated Cortex-M boards.

    python3 tools/mpyqemu.py --board microbit   --firmware MP/ports/qemu/build-MICROBIT/firmware.elf
    python3 tools/mpyqemu.py --board mps2-an385 --firmware MP/ports/qemu/build-MPS2_AN385/firmware.elf

Runs MicroPython's qemu port (``ports/qemu`` of micropython/micropython) in
``qemu-system-arm``: ``microbit`` is a Cortex-M0 (armv6m, the RP2040's instruction set;
the port must be built with the native emitter on, as the rp2 port has it), ``mps2-an385``
a Cortex-M3 (armv7m).  Building the port is not part of this repository (the team's
recipe is described in the issue's report); this tool takes the built ``firmware.elf``.

Everything goes to the board as ``.mpy`` from ``mpy-cross -march=armv6m`` / ``armv7m``
(as ``agc flash --mpy`` puts it on a board), served from a scratch folder by
``mpremote mount`` over the emulated UART (a pty); the folder is the board's current
directory, where tests write their files.  Each step boots a fresh board (a clean heap):

* every ``tests/mpy`` module, with tools/mpytest.py's driver (one boot per module);
* the viper HMAC-SHA256: RFC 4231's seven cases through ``protocol.sign.Mac`` and the
  bytes allocated per ``verify`` (``gc.mem_alloc`` growth with the collector off);
* the fixed-point law on the device against this CPython over a grid of (d, alpha)
  pairs (``--grid-d`` x ``--grid-alpha`` steps, plus the range ends and their
  neighbours) for each configuration of ``agc bench firmware``: row digests of the
  exact integer outputs, compared row by row (bit-identical or not);
* ``firmware/ugv/benchtick.py`` and ``benchsign.py``.  qemu runs with ``-icount
  shift=0``: each guest instruction advances the virtual clock by 1 ns, so time on the
  board counts instructions; an inline-assembler loop of known length calibrates
  instructions per ``ticks_us`` (the port's SysTick conversion assumes 25 MHz; the
  nRF51's is 16 MHz).  qemu is not cycle-accurate: every instruction costs the same,
  with no pipeline, bus wait states, flash (XIP) latency or cache, so these are
  instruction counts, not cycles or time on silicon.

Prints a ``PASS``/``FAIL`` line per check and, last, one JSON object with the figures;
exit status 1 when any check failed.
"""

from __future__ import annotations

import argparse
import binascii
import hashlib
import json
import os
import pathlib
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import mpytest  # noqa: E402

ROOT = mpytest.ROOT
BOARDS = {
    # board: (mpy-cross arch, qemu machine and options as ports/qemu/boards/*/mpconfigboard.mk)
    "microbit": ("armv6m", ["-machine", "microbit", "-global", "nrf51-soc.flash-size=1048576",
                            "-global", "nrf51-soc.sram-size=262144"]),
    "mps2-an385": ("armv7m", ["-machine", "mps2-an385"]),
}
MOUNT = "/remote"  # where `mpremote mount` puts the host folder on the board
RFC_CASES = 7


class Board:
    """One boot of the qemu port: ``-serial pty``, the pty's path read from qemu's banner."""

    def __init__(self, firmware: str, board: str, icount: bool):
        self.cmd = ["qemu-system-arm", *BOARDS[board][1], "-nographic", "-monitor", "null", "-semihosting",
                    *(["-icount", "shift=0"] if icount else []), "-serial", "pty", "-kernel", firmware]
        self.proc: subprocess.Popen | None = None
        self.pty = ""

    def __enter__(self) -> "Board":
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 30
        seen = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            seen.append(line.strip())
            m = re.search(r"char device redirected to (/dev/pts/\d+)", line)
            if m:
                self.pty = m.group(1)
                return self
        self.__exit__(None, None, None)
        raise RuntimeError("qemu did not open its serial pty: " + " | ".join(seen[-3:]))

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def run(self, folder: pathlib.Path, code: str, timeout: float) -> subprocess.CompletedProcess:
        """``code`` on the board with ``folder`` mounted as its current directory."""
        prog = folder / "_agc_step.py"  # through the mount: no length limit on the command line
        prog.write_text(code)
        cmd = [mpremote(), "connect", self.pty, "mount", str(folder), "exec", "exec(open('_agc_step.py').read())"]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def mpremote() -> str:
    exe = shutil.which("mpremote") or str(pathlib.Path(sys.executable).with_name("mpremote"))
    if not os.access(exe, os.X_OK):
        raise SystemExit("mpyqemu: no `mpremote` command (pip install mpremote)")
    return exe


class Report:
    def __init__(self):
        self.figures: dict = {}
        self.failed = 0

    def check(self, name: str, ok: bool, detail: str) -> None:
        print(f"{'PASS' if ok else 'FAIL'} {name}: {detail}", flush=True)
        self.failed += 0 if ok else 1


def step(args, tree: pathlib.Path, code: str, timeout: float, icount: bool = False) -> subprocess.CompletedProcess:
    with Board(args.firmware, args.board, icount) as b:
        return b.run(tree, code, timeout)


def run_tests(args, tree: pathlib.Path, rep: Report) -> None:
    files = [pathlib.Path(f).resolve() for f in args.files] or sorted(ROOT.glob(mpytest.DEFAULT_GLOB))
    total = [0, 0, 0]
    for f in files:
        rel = os.path.relpath(f, ROOT)
        code = mpytest.driver_code(mpytest.device_paths(MOUNT, "tests/mpy"), f.stem, args.verbose, args.k)
        try:
            r = step(args, tree, code, args.timeout)
            p, n, s, shown = mpytest.parse_output(rel, r.returncode, r.stdout, r.stderr, args.verbose)
        except (subprocess.TimeoutExpired, RuntimeError) as exc:
            p, n, s, shown = 0, 1, 0, [f"FAIL {rel}: {exc}"]
        for line in shown:
            print("    " + line, flush=True)
        rep.check(f"tests {rel}", n == 0 and p + s > 0, mpytest.summary(p, n, s))
        total = [total[0] + p, total[1] + n, total[2] + s]
    rep.figures.update(tests_passed=total[0], tests_failed=total[1], tests_skipped=total[2])


HMAC_CODE = """
import gc, sys
for p in %(paths)r:
    sys.path.insert(0, p)
from protocol import sign
import test_protocol_hmac as t
ok = 0
for key, data, want in t.RFC4231:
    n = len(want) // 2
    out = bytearray(n)
    sign.Mac(key, n).tag(data, 0, len(data), out, 0)
    ok += 1 if t._hex(out) == want else 0
key = bytes([(5 * i + 1) & 0xFF for i in range(32)])
mac = sign.Mac(key, 6)
frame = bytearray(b"\\x00" + bytes(range(40, 57)) + bytes(6) + b"\\x00\\x00")
mac.tag(frame, 1, 18, frame, 18)
good = mac.verify(frame, 1, 18)
gc.collect()
gc.disable()
a0 = gc.mem_alloc()
i = 0
while i < %(n)d:
    good = mac.verify(frame, 1, 18) and good
    i += 1
used = gc.mem_alloc() - a0
gc.enable()
print("@@HMAC", sign.MAC_ENGINE, ok, len(t.RFC4231), used, %(n)d, 1 if good else 0)
"""


def run_hmac(args, tree: pathlib.Path, rep: Report) -> None:
    n = 500
    r = step(args, tree, HMAC_CODE % {"paths": mpytest.device_paths(MOUNT, "tests/mpy"), "n": n}, args.timeout)
    m = re.search(r"@@HMAC (\S+) (\d+) (\d+) (-?\d+) (\d+) (\d)", r.stdout)
    if not m:
        rep.check("viper HMAC-SHA256", False, "no result: " + (r.stderr or r.stdout).strip()[-300:])
        return
    engine, ok, cases, used, calls, good = m.group(1), *map(int, m.groups()[1:])
    rep.figures.update(mac_engine=engine, rfc4231_ok=ok, rfc4231_cases=cases,
                       viper_verify_alloc_bytes=used / calls)
    rep.check("viper engine in use", engine == "viper", f"protocol.sign.MAC_ENGINE = {engine!r}")
    rep.check("RFC 4231 HMAC-SHA256 cases", ok == cases == RFC_CASES, f"{ok}/{cases}")
    rep.check("bytes allocated per verify", used == 0 and good == 1,
              f"{used / calls:g} B ({used} B over {calls} verifies, all {'true' if good else 'NOT true'})")


def grid(d_step: int, a_step: int) -> tuple[list[int], list[int]]:
    """The (d, alpha) grid: regular steps plus both ends of each range and their neighbours."""
    ds = sorted(set(range(0, 65536, d_step)) | {0, 1, 2, 65534, 65535})
    alphas = sorted(set(range(-31416, 31417, a_step)) | {-31416, -31415, -1, 0, 1, 31415, 31416})
    return ds, alphas


LAW_CODE = """
import sys, hashlib, struct, binascii
for p in %(paths)r:
    sys.path.insert(0, p)
import law
ds = %(ds)r
alphas = %(alphas)r
buf = bytearray(8 * len(alphas))
for c, (k, l, w, v) in enumerate(%(configs)r):
    lw = law.Law(k, l, w, v)
    for d in ds:
        i = 0
        for a in alphas:
            lw.compute(d, a)
            struct.pack_into("<ii", buf, i, lw.left, lw.right)
            i += 8
        print("@@ROW", c, d, binascii.hexlify(hashlib.sha256(buf).digest()[:8]).decode())
print("@@LAWEND")
"""


def law_rows(configs: list[tuple[int, int, int, int]], ds: list[int], alphas: list[int]) -> dict:
    """The same row digests on this CPython, from the same firmware/ugv/law.py."""
    sys.path.insert(0, str(ROOT / "firmware" / "ugv"))
    sys.path.insert(1, str(ROOT))
    import law

    out = {}
    buf = bytearray(8 * len(alphas))
    for c, (k, l, w, v) in enumerate(configs):
        lw = law.Law(k, l, w, v)
        for d in ds:
            for i, a in enumerate(alphas):
                lw.compute(d, a)
                struct.pack_into("<ii", buf, 8 * i, lw.left, lw.right)
            out[(c, d)] = binascii.hexlify(hashlib.sha256(buf).digest()[:8]).decode()
    return out


def run_law(args, tree: pathlib.Path, rep: Report) -> None:
    from ground.bench.firmware import CONFIGS  # the configurations agc bench firmware scans

    configs = list(CONFIGS.values())
    ds, alphas = grid(args.grid_d, args.grid_alpha)
    code = LAW_CODE % {"paths": mpytest.device_paths(MOUNT, "tests/mpy"), "ds": ds, "alphas": alphas,
                       "configs": configs}
    r = step(args, tree, code, args.timeout * 4)
    got = {(int(c), int(d)): h for c, d, h in re.findall(r"@@ROW (\d+) (\d+) ([0-9a-f]+)", r.stdout)}
    want = law_rows(configs, ds, alphas)
    bad = sorted(k for k in want if got.get(k) != want[k])
    pairs = len(ds) * len(alphas)
    rep.figures.update(law_pairs_per_config=pairs, law_configs=len(configs), law_rows_differing=len(bad))
    detail = (f"{pairs} (d, alpha) pairs x {len(configs)} configurations ({len(ds)} d x {len(alphas)} alpha, "
              f"ends included), {len(want) - len(bad)}/{len(want)} rows identical")
    if bad:
        detail += f"; first differing row: configuration {bad[0][0]}, d = {bad[0][1]}"
        if "@@LAWEND" not in r.stdout:
            detail += "; the device stopped early: " + (r.stderr or r.stdout).strip()[-200:]
    rep.check("fixed-point law bit-identical to CPython", not bad and pairs >= 100000, detail)


CALIBRATE_CODE = """
import micropython, time
@micropython.asm_thumb
def _spin(r0):
    label(loop)
    sub(r0, 1)
    bne(loop)
n = 1000000
t0 = time.ticks_us()
_spin(n)
print("@@CAL", 2 * n, time.ticks_diff(time.ticks_us(), t0))
"""


def run_benches(args, tree: pathlib.Path, rep: Report) -> None:
    r = step(args, tree, CALIBRATE_CODE, args.timeout, icount=True)
    m = re.search(r"@@CAL (\d+) (\d+)", r.stdout)
    ipu = int(m.group(1)) / int(m.group(2)) if m and int(m.group(2)) > 0 else None
    rep.check("instruction clock calibrated", ipu is not None,
              f"{ipu:.1f} instructions per ticks_us (2 per loop turn, qemu -icount shift=0)" if ipu else
              "no result: " + (r.stderr or r.stdout).strip()[-300:])
    paths = mpytest.device_paths(MOUNT, "tests/mpy")
    for name, call in (("benchtick", f"benchtick.main({args.ticks}, 100)"),
                       ("benchsign", f"benchsign.main({args.ticks // 20}, {args.attempts}, 10)")):
        code = ("import sys, gc\nfor p in %r:\n    sys.path.insert(0, p)\nimport %s\ngc.collect()\n"
                "print('BENCH heap_free_after_import', gc.mem_free())\n%s\n") % (paths, name, call)
        r = step(args, tree, code, args.timeout * 4, icount=True)
        vals = {k: float(v) for k, v in re.findall(r"BENCH (\S+) (-?[\d.]+)", r.stdout)}
        if not vals:
            rep.check(name, False, "no BENCH lines: " + (r.stderr or r.stdout).strip()[-300:])
            continue
        for k, v in vals.items():
            rep.figures[f"{name}_{k}"] = v
            if ipu and (k.endswith("_us") or "_us_" in k):
                rep.figures[f"{name}_{k.replace('_us', '_instructions')}"] = round(v * ipu)
        want = BENCH_KEYS[name]
        missing = [k for k in want if k not in vals]
        if missing:
            rep.check(name, False, f"stopped before {missing[0]}: " + (r.stderr or r.stdout).strip()[-300:])
        elif name == "benchtick":
            ok = vals["healthy"] == 1 and vals["tick_alloc_bytes"] == 0
            rep.check(name, ok, f"healthy {vals['healthy']:g}, {vals['tick_alloc_bytes']:g} B/tick, median tick "
                      f"{vals['tick_us_median']:g} ticks_us" + (f" = {vals['tick_us_median'] * ipu:.0f} instructions"
                                                                if ipu else ""))
        else:
            ok = (vals["signed_healthy"] == 1 and vals["mpy_forged_accepted"] == 0
                  and vals["mpy_replayed_accepted"] == 0 and vals["mac_engine_viper"] == 1
                  and vals["verify_alloc_bytes"] == 0 and vals["signed_tick_alloc_bytes"] == 0)
            rep.check(name, ok, f"viper {vals['mac_engine_viper']:g}; bytes per Auth.check {vals['verify_alloc_bytes']:g} "
                      f"(hashlib {vals['hashlib_verify_alloc_bytes']:g}), per signed tick "
                      f"{vals['signed_tick_alloc_bytes']:g}; forged accepted {vals['mpy_forged_accepted']:g}, "
                      f"replayed accepted {vals['mpy_replayed_accepted']:g}")


BENCH_KEYS = {
    "benchtick": ("healthy", "tick_alloc_bytes", "tick_us_median"),
    "benchsign": ("mac_engine_viper", "verify_alloc_bytes", "hashlib_verify_alloc_bytes", "signed_healthy",
                  "signed_tick_alloc_bytes", "mpy_forged_accepted", "mpy_replayed_accepted"),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("files", nargs="*", help=f"test modules (default: {mpytest.DEFAULT_GLOB})")
    ap.add_argument("--firmware", required=True, help="the qemu port's built firmware.elf")
    ap.add_argument("--board", choices=sorted(BOARDS), required=True, help="the emulated board")
    ap.add_argument("--only", choices=("tests", "hmac", "law", "bench"), action="append",
                    help="run only these steps (repeatable; default: all)")
    ap.add_argument("--grid-d", type=int, default=163, help="d step of the law grid, mm (default 163)")
    ap.add_argument("--grid-alpha", type=int, default=241, help="alpha step of the law grid, 1e-4 rad (default 241)")
    ap.add_argument("--ticks", type=int, default=2000, help="ticks timed by benchtick (benchsign: a twentieth: its signed frames are made "
                         "beforehand, in what the imports and mpremote's mount leave of a 143 KB heap)")
    ap.add_argument("--attempts", type=int, default=1000, help="forged / replayed frames fed by benchsign")
    ap.add_argument("--timeout", type=float, default=900,
                    help="seconds per boot (the law and benches get 4x); the signing module's 3,100 signed "
                         "frames take minutes on an emulated Cortex-M when the host is loaded")
    ap.add_argument("-k", default="", help="run only tests whose name contains TEXT")
    ap.add_argument("-v", "--verbose", action="store_true", help="show every test and the device's output")
    args = ap.parse_args(argv)
    if not pathlib.Path(args.firmware).is_file():
        ap.error(f"--firmware {args.firmware}: no such file (build ports/qemu for BOARD=MICROBIT or MPS2_AN385)")
    if shutil.which("qemu-system-arm") is None:
        ap.error("qemu-system-arm is not installed (Debian: apt-get install qemu-system-arm)")
    steps = args.only or ["tests", "hmac", "law", "bench"]
    rep = Report()
    rep.figures.update(board=args.board, march=BOARDS[args.board][0], firmware=os.path.abspath(args.firmware))
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="mpyqemu-") as tmp:
        tree = mpytest.stage(pathlib.Path(tmp), BOARDS[args.board][0])
        for name, fn in (("tests", run_tests), ("hmac", run_hmac), ("law", run_law), ("bench", run_benches)):
            if name in steps:
                try:
                    fn(args, tree, rep)
                except (subprocess.TimeoutExpired, RuntimeError) as exc:
                    rep.check(name, False, f"stopped: {exc}")
    rep.figures.update(checks_failed=rep.failed, seconds=round(time.monotonic() - t0),
                       load_average=[round(x, 2) for x in os.getloadavg()])
    print("PASS" if rep.failed == 0 else "FAIL")
    print(json.dumps(rep.figures))
    return 1 if rep.failed else 0


if __name__ == "__main__":
    sys.exit(main())
