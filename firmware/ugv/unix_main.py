"""The unix board: the firmware's main loop in the MicroPython unix port, for the host.

Usage (``ground/infra/sil.py`` starts it this way; see README.md)::

    micropython firmware/ugv/unix_main.py (--fd N | --pty PATH) [--lockstep] [--config FILE]

``--fd N``: an inherited file descriptor of a pty master, opened non-blocking by the
parent; the ground side talks to the pty's slave.  ``--pty PATH``: a pty slave opened
by path (raw, non-blocking reads), e.g. one end of a ``socat`` pty pair.  The motors are ``unixhw`` fakes
whose outputs are reported on stdout as lines

    O <t_ms> <state> <left_mm_s> <right_mm_s> <left_duty_e4> <right_duty_e4>

After start-up it prints ``R <sw_major>.<sw_minor>.<sw_patch> <fingerprint> <tick_ms>``.

``--lockstep``: the caller supplies time on stdin, one command per line:
``A <t_ms>`` runs every tick due at or before t_ms (ticks at 0, tick_ms, 2 tick_ms, ...;
each drains the pty first) and answers with one ``O`` line; ``Q`` quits.  Same inputs,
same outputs: TELEMETRY's ``loop_us`` is 0 in lockstep.  Without ``--lockstep`` the
loop runs in real time on the interpreter's clock and prints an ``O`` line whenever
an output changes; it quits when its stdin reaches end of file (the parent gone, even
killed) or reads ``Q``.
"""

import select
import sys

try:
    import protocol  # noqa: F401  (flashed layout: protocol/ next to the firmware)
except ImportError:
    _here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
    sys.path.append(_here + "/../..")  # repository layout: firmware/ugv/ -> repo root

import hw
import runner
import unixhw
import version
from boards import unix as board
from protocol import messages as pm


def _args(argv):
    opts = {"fd": -1, "pty": "", "lockstep": False, "config": "config.json"}
    i = 1
    while i < len(argv):
        a = argv[i]
        if a == "--fd":
            i += 1
            opts["fd"] = int(argv[i])
        elif a == "--pty":
            i += 1
            opts["pty"] = argv[i]
        elif a == "--lockstep":
            opts["lockstep"] = True
        elif a == "--config":
            i += 1
            opts["config"] = argv[i]
        else:
            raise SystemExit("unix_main.py: unknown argument %r" % a)
        i += 1
    if opts["fd"] < 0 and not opts["pty"]:
        raise SystemExit("unix_main.py: give --fd N (an inherited pty master) or --pty PATH (a pty slave)")
    return opts


def _make_hw(opts):
    def make(board_, cfg):
        left, right = hw.motors(board_, cfg, unixhw.SimPWM, unixhw.SimPin)
        wdt = unixhw.SimWDT(cfg["wdt_ms"]) if cfg["wdt_ms"] else None
        uart = unixhw.PtyUart(opts["pty"]) if opts["pty"] else unixhw.FdUart(opts["fd"])
        return uart, left, right, wdt

    return make


def _line(a, t_ms):
    return "O %d %d %d %d %d %d\n" % (t_ms, a.safety.state, a.left_mm_s, a.right_mm_s,
                                      a.left_duty, a.right_duty)


def lockstep(a):
    tick = a.cfg["tick_ms"]
    t = 0
    inp = sys.stdin
    out = sys.stdout
    while True:
        cmd = inp.readline()
        if not cmd or cmd[0] == "Q":
            return
        if cmd[0] != "A":
            out.write("E unknown command %r\n" % cmd)
            continue
        target = int(cmd[2:])
        while t <= target:
            a.tick(t & 0x3FFFFFFF)
            t += tick
        out.write(_line(a, target))


def realtime(a):
    last = [-1, 0, 0]
    # The parent holds our stdin's write end and never writes in real time: EOF (or "Q")
    # means it is gone -- even killed by a signal -- so the board must not outlive it.
    poller = select.poll()
    poller.register(sys.stdin, select.POLLIN)

    def report(app):
        for _ in poller.ipoll(0):
            cmd = sys.stdin.readline()
            if not cmd or cmd[0] == "Q":
                raise SystemExit(0)
        if last[0] != app.safety.state or last[1] != app.left_mm_s or last[2] != app.right_mm_s:
            last[0] = app.safety.state
            last[1] = app.left_mm_s
            last[2] = app.right_mm_s
            sys.stdout.write(_line(app, app.now_ms))

    runner.run(a, report)


def main():
    opts = _args(sys.argv)
    a = runner.start(board, opts["config"], _make_hw(opts))
    v = version.SW_VERSION
    sys.stdout.write("R %d.%d.%d %d %d\n" % (v[0], v[1], v[2], pm.FINGERPRINT, a.cfg["tick_ms"]))
    if a.error:
        sys.stderr.write("unix_main.py: %s\n" % a.error)
    if opts["lockstep"]:
        lockstep(a)
    else:
        realtime(a)


main()
