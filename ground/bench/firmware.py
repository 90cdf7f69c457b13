"""``agc bench firmware``: tick time and allocation on MicroPython, law accuracy, code size.

Figures (the last line is one JSON object with ``--json``):

* ``tick_us_median`` / ``tick_us_p99`` / ``tick_us_max``: the real ``App.tick`` on the
  ``micropython`` unix port, one SETPOINT frame per tick (``firmware/ugv/benchtick.py``);
* ``tick_alloc_bytes``: bytes allocated per steady-state tick (``micropython.mem_total``);
* baseline in the same run: the same law in floating point on MicroPython
  (``law_float_us``, ``law_float_alloc_bytes``) against the fixed-point law;
* ``law_max_error_mm_s``: fixed-point law against its float reference over a grid of
  d x alpha for the paper's configuration and the corners of the accepted ranges;
* ``mpy_bytes_armv6m`` / ``mpy_bytes_xtensawin``: total ``mpy-cross`` output of every file
  ``agc flash --mpy`` copies;
* ``sil_step_us_median``: round trip of ``ground.infra.sil.FirmwareProcess.step`` (the simulator's
  cost per firmware step, one SETPOINT every second step).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import click

from ground.errors import AgcError
from ground.infra.firmware_files import board_files, firmware_dir, load_firmware_module, repo_root, tool_command
from ground.infra.sil import FirmwareProcess, micropython_command

CONFIGS = {
    "paper": (1000, 150, 200, 500),
    "k1_l20_w1000_v5000": (10000, 20, 1000, 5000),
    "k1_l2000_w50_v5000": (10000, 2000, 50, 5000),
    "k1e-4_l20_w1000_v5000": (1, 20, 1000, 5000),
}


def law_error(d_step: int = 257, a_step: int = 131) -> tuple[float, dict[str, float]]:
    law = load_firmware_module("law")
    ds = list(range(0, 65536, d_step)) + [65535]
    alphas = list(range(-31416, 31417, a_step)) + [31416, -31415, 31415]
    per = {}
    for name, (k, l, w, vmax) in CONFIGS.items():
        lw = law.Law(k, l, w, vmax)
        worst = 0.0
        for d in ds:
            for a in alphas:
                lw.compute(d, a)
                rl, rr = law.float_reference(d / 1000, a * 1e-4, k * 1e-4, l / 1000, w / 1000, vmax / 1000)
                e = max(abs(lw.left - rl * 1000), abs(lw.right - rr * 1000))
                if e > worst:
                    worst = e
        per[name] = worst
    return max(per.values()), per


def run_mpy_bench(call: str, heap: str, timeout_s: float, what: str, lower: str) -> dict[str, float]:
    """Run ``call`` (e.g. ``benchtick.main(1000)``; its module in firmware/ugv/) under the
    real micropython with a ``heap`` (e.g. "8M") and gather its ``BENCH key value`` lines.
    ``what`` names the benchmark and ``lower`` the option that shortens it, for the errors."""
    module = call.split(".", 1)[0]
    code = ("import sys\nsys.path.append(%r)\nsys.path.append(%r)\nimport %s\n%s\n"
            % (str(repo_root()), str(firmware_dir()), module, call))
    try:
        r = subprocess.run([micropython_command(), "-X", f"heapsize={heap}", "-c", code], capture_output=True,
                           text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise AgcError(f"the {what} benchmark took over {timeout_s / 60:g} minutes under micropython; "
                       f"lower {lower}") from None
    if r.returncode != 0:
        raise AgcError(f"the {what} benchmark failed under micropython: {(r.stderr or r.stdout).strip()[-400:]}")
    out = {}
    for line in r.stdout.splitlines():
        if line.startswith("BENCH "):
            _, key, val = line.split()
            out[key] = float(val) if "." in val else int(val)
    return out


def tick_bench(ticks: int) -> dict[str, float]:
    return run_mpy_bench(f"benchtick.main({ticks})", "8M", 600, "tick", "--ticks")


def mpy_sizes() -> dict[str, int]:
    exe = tool_command("mpy-cross", "mpy_cross")
    if exe is None:
        return {}
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for arch in ("armv6m", "xtensawin"):
            total = 0
            for src, dest in board_files():
                out = Path(tmp) / (dest.replace("/", "_") + ".mpy")
                r = subprocess.run([exe, f"-march={arch}", "-o", str(out), str(src)], capture_output=True, text=True)
                if r.returncode != 0:
                    raise AgcError(f"mpy-cross failed on {src}: {r.stderr.strip()}")
                total += out.stat().st_size
            sizes[f"mpy_bytes_{arch}"] = total
    return sizes


def sil_bench(steps: int) -> dict[str, float]:
    import serial

    from protocol import host

    frame = host.encode("SETPOINT", d=1.5, alpha=0.4, wp_id=1)
    times = []
    with FirmwareProcess() as fw, serial.serial_for_url(fw.port, timeout=0) as port:
        t = 0.0
        for i in range(steps):
            if i % 2 == 0:
                port.write(frame)
            t += 0.01
            t0 = time.perf_counter()
            out = fw.step(t)
            times.append((time.perf_counter() - t0) * 1e6)
            if i % 50 == 0:
                port.read(4096)  # keep the telemetry from filling the pty
    return {"sil_step_us_median": round(statistics.median(times), 1),
            "sil_step_us_p99": round(sorted(times)[int(len(times) * 0.99)], 1),
            "sil_final_state": out.state}


@click.command("firmware")
@click.option("--ticks", type=click.IntRange(min=10), default=10000, show_default=True,
              help="Ticks to time on the micropython interpreter (>= 10,000 for the reported figure).")
@click.option("--law-step", type=click.IntRange(min=1), default=257, show_default=True,
              help="Grid step of d (mm) for the law accuracy scan; alpha uses about half of it (1e-4 rad).")
@click.option("--sil-steps", type=click.IntRange(min=0), default=2000, show_default=True,
              help="FirmwareProcess.step round trips to time (0 = skip).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_firmware(ticks: int, law_step: int, sil_steps: int, as_json: bool) -> None:
    """Firmware tick time and allocation on MicroPython; law accuracy; code size."""
    res: dict[str, float] = {}
    tb = tick_bench(ticks)
    res.update({k: tb[k] for k in ("ticks", "tick_us_median", "tick_us_p99", "tick_us_max", "tick_alloc_bytes",
                                   "law_fixed_us", "law_fixed_alloc_bytes", "law_float_us",
                                   "law_float_alloc_bytes", "healthy")})
    click.echo(f"tick on micropython (unix port), {tb['ticks']} ticks, one SETPOINT each: median "
               f"{tb['tick_us_median']} us, p99 {tb['tick_us_p99']} us, max {tb['tick_us_max']} us; "
               f"{tb['tick_alloc_bytes']} bytes allocated per tick (target 0)")
    click.echo(f"law per call: fixed point {tb['law_fixed_us']} us / {tb['law_fixed_alloc_bytes']} B; "
               f"float baseline {tb['law_float_us']} us / {tb['law_float_alloc_bytes']} B")
    worst, per = law_error(law_step, max(1, law_step // 2))
    res["law_max_error_mm_s"] = round(worst, 4)
    click.echo("law vs float reference, max |error| mm/s (target <= 1): "
               + ", ".join(f"{k} {v:.3f}" for k, v in per.items()))
    sizes = mpy_sizes()
    res.update(sizes)
    if sizes:
        click.echo(f"compiled size of the flashed files: armv6m {sizes['mpy_bytes_armv6m']} B, "
                   f"xtensawin {sizes['mpy_bytes_xtensawin']} B")
    if sil_steps:
        sb = sil_bench(sil_steps)
        res.update(sb)
        click.echo(f"FirmwareProcess.step round trip: median {sb['sil_step_us_median']} us, "
                   f"p99 {sb['sil_step_us_p99']} us ({sil_steps} steps)")
    if as_json:
        click.echo(json.dumps(res))
