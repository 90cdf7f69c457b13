#!/usr/bin/env python3
"""The UGV firmware on an emulated Raspberry Pi Pico: MicroPython's real rp2 port in rp2040js.

    npm ci --prefix tools/rp2040        # rp2040js, pinned (once)
    python3 tools/rp2040check.py --firmware MP/ports/rp2/build-RPI_PICO/firmware.bin --bootrom B1.bin

Neither binary is in this repository: ``firmware.bin`` is MicroPython's ``ports/rp2``
built for ``BOARD=RPI_PICO`` (the team's recipe is described in the issue's report), the
bootrom is the RP2040's B1 ROM (raspberrypi/pico-bootrom; rp2040js's demo carries it).
``tools/rp2040/sim.mjs`` runs them with the REPL (USB CDC) and UART0 on loopback TCP
sockets; then, as a user would:

1. ``agc flash --port socket://127.0.0.1:REPL --board pico --mpy`` puts the firmware
   on the emulated board's flash file system and checks its HELLO;
2. the board is reset into ``main.py``: ``boards/pico.py``'s pins, the real ``machine.UART``
   (GP0/GP1) and ``machine.PWM`` (GP2/GP3, GP6/GP7);
3. ``agc link ping socket://127.0.0.1:UART`` -- agc's link over the emulated UART;
4. SETPOINT frames from ``ground.links.ugv.SerialUgvLink`` at 50 Hz, and the wheel
   duty read from the PWM slices' CC/TOP registers by the emulator, against the same
   firmware's ``App`` on CPython driving recording PWM fakes (the duty each PWM must
   show, converted to a CC count as ports/rp2/machine_pwm.c does); then a STOP and
   both motors back to 0;
5. the cycles one control tick costs: ``benchtick`` is not run there (the board's loop
   owns the UART); instead TELEMETRY's ``loop_us`` (the firmware's own measure of a
   tick, ``runner._loop``) times rp2040js's 125 MHz cycle clock.

Status: written against rp2040js 1.4.3's API (tools/rp2040/package.json) and
MicroPython's rp2 sources, but not yet run end to end: the session that wrote it could
not finish building the rp2 port (see the issue's report for the blocking step).

rp2040js executes Cortex-M0+ instructions with their documented cycle counts and
drives the timers from them, but models no XIP flash cache misses, bus contention or
the second core, so cycles are an estimate, not silicon.  Prints ``PASS``/``FAIL`` per
step, then one JSON line; exit status 1 when any step failed.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM = ROOT / "tools" / "rp2040" / "sim.mjs"
RP2040JS = ROOT / "tools" / "rp2040" / "node_modules" / "rp2040js"
PWM_PINS = {"left_a": (1, 0), "left_b": (1, 1), "right_a": (3, 0), "right_b": (3, 1)}  # pin: (slice, channel)
CPU_HZ = 125_000_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Emulator:
    """sim.mjs as a child process; its PWM lines collected by a thread."""

    def __init__(self, firmware: str, bootrom: str):
        self.repl, self.uart = free_port(), free_port()
        self.proc = subprocess.Popen(["node", str(SIM), firmware, bootrom, str(self.repl), str(self.uart)],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.pwm: dict[int, tuple[int, int, int, int, int]] = {}  # slice: (cycles, csr, div, cc, top)
        self.lines: list[str] = []
        self.ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        if not self.ready.wait(60):
            raise RuntimeError("rp2040js did not start: " + " | ".join(self.lines[-3:]))

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.strip()
            if line == "READY":
                self.ready.set()
            elif line.startswith("PWM "):
                w = line.split()
                self.pwm[int(w[2])] = (int(w[1]), *(int(x, 16) for x in w[3:7]))
            else:
                self.lines.append(line)

    def duty_cc(self) -> dict[str, tuple[int, int]]:
        """(CC count, TOP) of each motor pin, from the registers as last reported."""
        out = {}
        for pin, (sl, ch) in PWM_PINS.items():
            if sl in self.pwm:
                _, _, _, cc, top = self.pwm[sl]
                out[pin] = ((cc >> (16 * ch)) & 0xFFFF, top & 0xFFFF)
        return out

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def agc(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    exe = shutil.which("agc") or str(pathlib.Path(sys.executable).with_name("agc"))
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout)


def expected_cc(d_m: float, alpha: float, ticks: int, tops: dict[str, int]) -> dict[str, int]:
    """The CC count each motor pin must show: the firmware's App on CPython, same config."""
    sys.path[:0] = [str(ROOT), str(ROOT / "firmware" / "ugv")]
    import app as app_mod
    import config
    import hw
    import unixhw
    from boards import pico
    from protocol import host

    frame = host.encode("SETPOINT", d=d_m, alpha=alpha, wp_id=1)

    class Uart:
        def readinto(self, buf):
            buf[0:len(frame)] = frame
            return len(frame)

        def write(self, buf):
            return len(buf)

    cfg = config.merged()
    left, right = hw.motors(pico, cfg, unixhw.SimPWM, unixhw.SimPin)
    a = app_mod.App(cfg, pico.ROLE, Uart(), left, right, unixhw.SimWDT())
    for i in range(ticks):
        a.tick(i * cfg["tick_ms"])
    duty = {"left_a": left.a.duty, "left_b": left.b.duty, "right_a": right.a.duty, "right_b": right.b.duty}
    # ports/rp2/machine_pwm.c, mp_machine_pwm_duty_set_u16: cc = (duty_u16 * (top + 1) + 65535 / 2) / 65535
    return {p: (duty[p] * (tops[p] + 1) + 65535 // 2) // 65535 for p in duty}


def wait_for(cond, timeout: float, step: float = 0.2) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()


class Checks:
    def __init__(self):
        self.failed = 0
        self.figures: dict = {}

    def check(self, name: str, ok: bool, detail: str) -> bool:
        print(f"{'PASS' if ok else 'FAIL'} {name}: {detail}", flush=True)
        self.failed += 0 if ok else 1
        return ok


def reset_into_main(port: int) -> None:
    """Ctrl-C, Ctrl-B (friendly REPL), Ctrl-D: a soft reset that runs boot.py and main.py."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(b"\x03\x03\x02")
        time.sleep(0.5)
        s.sendall(b"\x04")
        time.sleep(0.5)


def drive(em: Emulator, url: str, d_m: float, alpha: float, seconds: float, chk: Checks) -> None:
    from ground.links.ugv import SerialUgvLink
    from protocol import messages as pm

    with SerialUgvLink(url, 9600) as link:
        link.handshake(timeout=30.0)
        t_end = time.monotonic() + seconds
        loops = []
        while time.monotonic() < t_end:
            link.send_setpoint(d=d_m, alpha=alpha, wp_id=1)
            for m in link.poll():
                if m.name == "TELEMETRY":
                    loops.append(m.fields["loop_us"])  # SI: seconds (wire us x 1e-6)
            time.sleep(0.02)
        got = em.duty_cc()
        tops = {p: got[p][1] for p in got}
        if len(got) < 4:
            chk.check("PWM registers", False, f"only {sorted(got)} of the four motor pins were ever configured")
            return
        want = expected_cc(d_m, alpha, 400, tops)
        cc = {p: got[p][0] for p in got}
        chk.figures.update(pwm_cc=cc, pwm_top=tops, pwm_cc_expected=want)
        chk.check("SETPOINT in -> PWM duty out", all(abs(cc[p] - want[p]) <= 1 for p in want),
                  f"d {d_m} m, alpha {alpha} rad: CC {cc} (TOP {tops}), the firmware on CPython: {want}")
        link.send_stop(pm.STOP_NOW)
        stopped = wait_for(lambda: all(v[0] == 0 for v in em.duty_cc().values()), 20)
        chk.check("STOP -> both motors at duty 0", stopped, f"CC {({p: v[0] for p, v in em.duty_cc().items()})}")
        if loops:
            loops.sort()
            med = loops[len(loops) // 2]
            chk.figures.update(telemetry_frames=len(loops), tick_loop_us_median=round(med * 1e6),
                               tick_cycles_median=round(med * CPU_HZ))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--firmware", required=True, help="MicroPython's rp2 port for RPI_PICO: firmware.bin")
    ap.add_argument("--bootrom", required=True, help="the RP2040 B1 bootrom, 16384 bytes")
    ap.add_argument("--d", type=float, default=1.5, help="SETPOINT distance, m")
    ap.add_argument("--alpha", type=float, default=0.3, help="SETPOINT steering angle, rad")
    ap.add_argument("--seconds", type=float, default=8.0, help="wall-clock seconds of 50 Hz SETPOINTs")
    args = ap.parse_args(argv)
    for what, p in (("--firmware", args.firmware), ("--bootrom", args.bootrom)):
        if not os.path.isfile(p):
            ap.error(f"{what} {p}: no such file")
    if not (RP2040JS / "package.json").is_file():
        ap.error("rp2040js is not installed: run `npm ci --prefix tools/rp2040`")
    chk = Checks()
    t0 = time.monotonic()
    em = Emulator(args.firmware, args.bootrom)
    repl, uart = f"socket://127.0.0.1:{em.repl}", f"socket://127.0.0.1:{em.uart}"
    try:
        r = agc("flash", "--port", repl, "--board", "pico", "--mpy")
        if chk.check("agc flash over the emulated USB REPL", r.returncode == 0,
                     (r.stdout + r.stderr).strip().splitlines()[-1] if (r.stdout + r.stderr).strip() else "no output"):
            reset_into_main(em.repl)
            r = agc("link", "ping", uart, "--count", "5", timeout=300)
            chk.check("agc link ping over the emulated UART0", r.returncode == 0,
                      " / ".join((r.stdout + r.stderr).strip().splitlines()[-2:]))
            drive(em, uart, args.d, args.alpha, args.seconds, chk)
    except Exception as exc:  # noqa: BLE001 - the step that broke is the finding
        chk.check("run", False, f"stopped by {type(exc).__name__}: {exc}")
    finally:
        em.close()
    chk.figures.update(seconds=round(time.monotonic() - t0), load_average=[round(x, 2) for x in os.getloadavg()],
                       emulator_output_tail=em.lines[-5:])
    print("PASS" if chk.failed == 0 else "FAIL")
    print(json.dumps(chk.figures))
    return 1 if chk.failed else 0


if __name__ == "__main__":
    sys.exit(main())
