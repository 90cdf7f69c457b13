"""``agc bench failsafe`` and ``agc bench signing``: the radio link measured from outside.

``failsafe`` (protocol/SPEC.md section 5, "The link timeout"):

* ``failsafe_ms_*``: the real firmware on the unix board in *real time* (``micropython
  unix_main.py`` on a pty, its own clock), driven by SETPOINTs at 50 Hz; then the ground
  stops sending.  Measured from the moment the last frame's last byte was written to
  the pty (``os.write`` returned) to the moment the board's output line saying both
  wheel speeds, hence both PWM duties, are 0 was read on its stdout -- so the figure
  includes the pipe and this process's scheduling, and is an upper bound.  Each trial
  waits a random 0-10 ms before the last frame, so the tick phase is sampled.
  Target: ``failsafe_ms_max`` <= 100 (the configured ``timeout_ms``).
* ``estop_ms_*``: the same from a STOP_ESTOP frame to both duties 0 (target <= 20).
* ``failsafe_board_ms_*`` / ``estop_board_ms_*``: from the same host time to the board's
  own ``ticks_ms`` of the tick that set duty 0 (the unix port's ticks are
  CLOCK_MONOTONIC, as this process's clock): the same event without the stdout pipe, to
  tell the board's lateness from the measurement's.  ``stalled_trials``: trials where
  the board had already failed safe before the last frame because the feed stalled.
* ``start_ms_*``, the baseline of this run: a SETPOINT written to an idle board until its
  wheels turn, i.e. the measurement's own latency (pty, tick phase, stdout).
* ``noise_latch_events``: ``--hours`` (default 1) of radio traffic simulated much faster
  than real time with the firmware's ``App`` on CPython: SETPOINTs at 50 Hz on a 9600 Bd
  line, every byte corrupted (replaced by a random byte) with probability ``--ber``
  (1e-3), and every idle byte time between frames carrying a random noise byte with the
  same probability.  A latch event is any entry into the refusal to drive, e-stop,
  ERROR or a change of configuration -- nothing in that stream asks for any of them.
  ``wrong_motion_events``: ticks whose commanded setpoint is not one that was sent;
  ``noise_frames_accepted_not_sent`` counts corrupted frames that passed every check.
* ``len_id_3bit_escapes`` of ``len_id_3bit_tried``: every 3-bit error with a bit in the
  ID or LEN byte of every frame kind (SETPOINT, STOP, HELLO, signed SETPOINT, another
  major's HELLO), decoded one by one; the CRC's distance does not cover those (they move
  the CRC), so the expected rate is that of a random error, 2^-16.

``signing`` (SPEC section 7):

* ``forged_accepted`` / ``replayed_accepted``: ``--attempts`` (10^6) forged frames --
  random tags, random payloads or timestamps under an old tag, CRC made right -- and
  replays of authentic frames (exact and reordered-older), fed to a keyed
  ``protocol.codec.Decoder`` on CPython; the same smaller (``--mpy-attempts``) on
  MicroPython (``mpy_forged_accepted``, ``mpy_replayed_accepted``).
* ``mpy_sign_verify_us``, ``signed_tick_alloc_bytes``: ``firmware/ugv/benchsign.py`` in
  the real ``micropython`` (unix port): one ``Auth.check`` with the board's engine
  (``mpy_mac_engine``: "viper", ``protocol/hmac256.py``), and ``App.tick`` with one
  signed SETPOINT per tick, against the unsigned baseline of the same run; the engine
  before it, MicroPython's C ``hashlib``, in the same run: ``mpy_sign_verify_us_hashlib``,
  ``mpy_verify_alloc_bytes_hashlib``, ``hashlib_signed_tick_alloc_bytes`` and
  ``mpy_sign_verify_ratio_viper_over_hashlib`` (time per verify, > 1: viper is slower).
* ``uplink_load_signed_9600`` / ``_19200``: the fraction of a line (8N1) a signed
  SETPOINT stream at 50 Hz takes; ``uplink_load_unsigned_9600`` is the baseline.
"""

from __future__ import annotations

import json
import os

from ground.infra.realtime import RealTimePriority
import random
import statistics
import threading
import time

import click

from ground.errors import AgcError
from ground.infra.firmware_files import load_firmware_module
from ground.infra.sil import FirmwareProcess
from protocol import messages as pm
from protocol.codec import Decoder, Encoder, _crc
from protocol.sign import Auth

SETPOINT_HZ = 50
BITS_PER_BYTE = 10


def _emit(res: dict, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps(res))


# -- failsafe, from outside ----------------------------------------------------------------
class _Watch:
    """Output changes of a real-time FirmwareProcess, with their arrival times."""

    def __init__(self, fw: FirmwareProcess):
        self.cv = threading.Condition()
        self.events: list[tuple[float, object, int]] = []
        fw.on_output = self._on

    def _on(self, t: float, out, board_ms: int) -> None:
        with self.cv:
            self.events.append((t, out, board_ms))
            self.cv.notify_all()

    def stop_after(self, t_last: float, timeout: float = 2.0) -> tuple[float, int] | None:
        """(arrival time, board ticks_ms) of the first stopped output after the board's last
        moving output made before host time t_last (by the board's own clock, so a line
        read late is judged by when the board made it), or None."""
        ms = _ms(t_last)
        deadline = time.monotonic() + timeout
        with self.cv:
            while True:
                ev = self.events
                last = -1
                for i, (t, o, b) in enumerate(ev):
                    if not _stopped(o) and _diff(b, ms) <= 1:
                        last = i
                for t, o, b in ev[last + 1:]:
                    if _stopped(o):
                        return t, b
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cv.wait(left)

    def wait(self, since: float, pred, timeout: float = 2.0) -> tuple[float, int] | None:
        """(arrival time, board ticks_ms) of the first output the board made at or after
        host time `since` (by its own clock: a line read late is still judged by when the
        board made it) satisfying pred."""
        deadline = time.monotonic() + timeout
        since_ms = _ms(since)
        with self.cv:
            while True:
                for t, o, b in self.events:
                    if _diff(b, since_ms) >= 0 and pred(o):
                        return t, b
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cv.wait(left)


def _ms(t: float) -> int:
    """A time.monotonic() time as the unix board's ticks_ms (CLOCK_MONOTONIC ms, 30 bits)."""
    return int(t * 1000.0) & 0x3FFFFFFF


def _diff(a: int, b: int) -> int:
    return ((a - b + (1 << 29)) & 0x3FFFFFFF) - (1 << 29)


def _stopped(o) -> bool:
    return o.left_mm_s == 0 and o.right_mm_s == 0 and o.left_duty == 0 and o.right_duty == 0


def failsafe_trials(trials: int, seed: int = 1) -> dict[str, list[float]]:
    rng = random.Random(seed)
    enc = Encoder()

    def frame(mid, values):
        n = enc.encode(mid, values)
        return bytes(enc.buf[:n])

    out: dict[str, list[float]] = {"failsafe": [], "estop": [], "start": [], "failsafe_board": [],
                                   "estop_board": [], "stalled": []}
    with FirmwareProcess(lockstep=False) as fw:
        watch = _Watch(fw)
        fd = os.open(fw.port, os.O_RDWR | os.O_NOCTTY)  # the ground's end of the pty
        try:
            def drive(seconds: float) -> None:
                t_next = time.monotonic()
                for i in range(int(seconds * SETPOINT_HZ)):
                    os.write(fd, frame(pm.SETPOINT, [1500, 0, 1, 0]))
                    t_next += 1.0 / SETPOINT_HZ
                    time.sleep(max(0.0, t_next - time.monotonic()))

            for kind in ("failsafe", "estop"):
                for _ in range(trials):
                    time.sleep(0.15 + rng.uniform(0.0, 0.01))  # idle (after a failsafe or release)
                    t0 = time.monotonic()
                    os.write(fd, frame(pm.SETPOINT, [1500, 0, 1, 0]))
                    moving = watch.wait(t0, lambda o: o.left_mm_s > 0)
                    if moving is None:
                        raise AgcError("the real-time firmware did not start its wheels within 2 s")
                    out["start"].append((moving[0] - t0) * 1000.0)
                    drive(0.3)
                    time.sleep(rng.uniform(0.0, 0.01))  # sample the tick phase
                    if kind == "failsafe":
                        os.write(fd, frame(pm.SETPOINT, [1500, 0, 1, 0]))
                    else:
                        os.write(fd, frame(pm.STOP, [pm.STOP_ESTOP]))
                    t_last = time.monotonic()  # the last byte is written
                    stop = watch.stop_after(t_last)
                    if stop is None:
                        raise AgcError(f"the real-time firmware did not stop its wheels ({kind}) within 2 s")
                    if _diff(stop[1], _ms(t_last)) < -10:  # stopped a tick or more before the last byte
                        # the feed itself stalled (the machine's load) and the board had
                        # already failed safe before the last frame: no trial of the last
                        # byte; counted, not timed
                        out["stalled"].append(1.0)
                        time.sleep(0.2)
                        if kind == "estop":
                            os.write(fd, frame(pm.STOP, [pm.STOP_RELEASE]))
                        continue
                    out[kind].append((stop[0] - t_last) * 1000.0)
                    # the board's own clock is CLOCK_MONOTONIC too: ms of the tick that set duty 0
                    out[kind + "_board"].append(float(_diff(stop[1], _ms(t_last))))
                    if kind == "estop":
                        os.write(fd, frame(pm.STOP, [pm.STOP_RELEASE]))
        finally:
            os.close(fd)
    return out


# -- noise, simulated fast ------------------------------------------------------------------
def noise_run(hours: float, ber: float, seed: int = 7, baud: int = 9600) -> dict[str, int]:
    """``hours`` of noisy 50 Hz SETPOINT traffic into the firmware's App (see the docstring)."""
    from ground.links.board import InProcessBoard

    cfg_mod = load_firmware_module("config")
    a = InProcessBoard().app  # the firmware's App on CPython, as the in-process board runs it
    uart, cfg = a.uart, a.cfg
    rng = random.Random(seed)
    enc = Encoder()
    slots = int(hours * 3600 * SETPOINT_HZ)
    slot_bytes = baud / BITS_PER_BYTE / SETPOINT_HZ  # byte times per 20 ms
    sent: set[tuple[int, int, int]] = set()
    cfg0 = dict(cfg)
    latches = wrong = corrupted = 0
    bad = [0]
    handle = a._handle

    def checked(mid):  # every frame the board accepts: was it sent?
        if mid != pm.SETPOINT or tuple(a.dec.values[:3]) not in sent:
            bad[0] += 1
        handle(mid)

    a._handle = checked
    t = 0
    was_latched = False
    # The position of the next corrupted byte (or noisy idle byte time), counted from the
    # start of the current 20 ms slot: one geometric draw per error, not one per byte.
    def gap() -> int:
        return int(rng.expovariate(ber)) if ber > 0 else 1 << 62

    nxt = gap()
    idle = 0.0
    for i in range(slots):
        d, al, wp = 200 + (i * 37) % 60000, -31000 + (i * 113) % 62000, i & 15
        sent.add((d, al, wp))
        n = enc.encode(pm.SETPOINT, [d, al, wp, 0])
        out = bytearray(enc.buf[:n])
        idle += slot_bytes - n
        k = int(idle)  # idle byte times after the frame in this slot
        idle -= k
        while nxt < n + k:
            if nxt < n:
                out[nxt] = rng.randrange(256)  # may leave the byte as it was (1 in 256)
                corrupted += 1
            else:
                out.append(rng.randrange(256))  # a noise byte in the idle time
            nxt += 1 + gap()
        nxt -= n + k
        uart.rx += out
        for _ in range(2):  # two 10 ms ticks per slot
            a.tick(t & 0x3FFFFFFF)
            uart.tx.clear()  # the board's answers are not judged: do not let an hour pile up
            t += 10
            latched = (a.safety.refusing or a.safety.state in (pm.ST_ESTOP, pm.ST_ERROR)
                       or any(a.cfg[key] != cfg0[key] for key in cfg_mod.WIRE_KEYS))
            if latched and not was_latched:
                latches += 1
            was_latched = latched
            if a.safety.drive_ok() and (a.d_mm, a.alpha_e4, a.wp_id) not in sent:
                wrong += 1
    c = a.dec.counters
    return {"noise_slots": slots, "noise_bytes_corrupted": corrupted, "noise_latch_events": latches,
            "wrong_motion_events": wrong, "noise_frames_accepted_not_sent": bad[0],
            "noise_frames_ok": c[pm.C_OK], "noise_frames_crc": c[pm.C_CRC]}


def _stats(prefix: str, xs: list[float]) -> dict[str, float]:
    return {f"{prefix}_ms_max": round(max(xs), 2), f"{prefix}_ms_mean": round(statistics.fmean(xs), 2),
            f"{prefix}_ms_min": round(min(xs), 2)}


@click.command("failsafe")
@click.option("--trials", type=click.IntRange(min=1), default=30, show_default=True,
              help="Real-time trials each of the link timeout and of the e-stop.")
@click.option("--hours", type=click.FloatRange(min=0.0), default=1.0, show_default=True,
              help="Hours of simulated noisy radio traffic (simulated fast; 0 = skip).")
@click.option("--ber", type=click.FloatRange(min=0.0, max=1.0), default=1e-3, show_default=True,
              help="Probability that a byte (or an idle byte time) is corrupted by noise.")
@click.option("--crc3/--no-crc3", default=True, show_default=True,
              help="Decode every 3-bit error touching ID or LEN of every frame kind (a few minutes).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
@click.option("--rt-priority", type=click.IntRange(min=0, max=99), default=10, show_default=True,
              help="SCHED_FIFO priority of the real-time trials (board and measurement); 0 = the "
                   "normal scheduler, at the mercy of the machine's other load.")
def bench_failsafe(trials: int, hours: float, ber: float, crc3: bool, rt_priority: int,
                   as_json: bool) -> None:
    """Failsafe and e-stop from the wire to the PWM duty (real time); latches from noise."""
    res: dict = {"trials": trials, "timeout_ms": 100}
    # SCHED_FIFO for the trials' thread (and so for the firmware process it starts and
    # the reader thread that timestamps its outputs): the unix board is a real-time
    # board the way a Linux controller would run it, and the measurement is not the
    # shared machine's scheduling.  Without the permission it stays SCHED_OTHER.
    with RealTimePriority(rt_priority) as rt:
        tr = failsafe_trials(trials)
    res["scheduling"] = rt.policy
    for k in ("failsafe", "estop", "start", "failsafe_board", "estop_board"):
        res.update(_stats(k, tr[k]))
    res["stalled_trials"] = len(tr["stalled"])
    res["failsafe_over_timeout"] = round(res["failsafe_ms_max"] / 100.0, 3)
    click.echo(f"link timeout, last byte written -> both duties 0 ({trials} trials, real time, "
               f"{rt.policy}): "
               f"max {res['failsafe_ms_max']} ms, mean {res['failsafe_ms_mean']}, min "
               f"{res['failsafe_ms_min']} (target max <= 100)")
    click.echo(f"  the same to the board's tick that set duty 0 (its CLOCK_MONOTONIC, without the stdout "
               f"pipe): max {res['failsafe_board_ms_max']} ms, mean {res['failsafe_board_ms_mean']}; "
               f"{res['stalled_trials']} trials where the feed itself stalled")
    click.echo(f"e-stop, STOP_ESTOP written -> both duties 0: max {res['estop_ms_max']} ms, mean "
               f"{res['estop_ms_mean']} (target max <= 20); board tick max {res['estop_board_ms_max']} ms")
    click.echo(f"baseline, SETPOINT written -> wheels turning (the measurement's own latency): "
               f"max {res['start_ms_max']} ms, mean {res['start_ms_mean']}")
    if crc3:
        key = bytes(range(32))
        esc = tried = 0
        per = []
        for name, f in frame_kinds(key).items():
            e, n = len_id_escapes(f, key)
            esc += e
            tried += n
            per.append(f"{name} {e}/{n}")
        res["len_id_3bit_tried"] = tried
        res["len_id_3bit_escapes"] = esc
        res["len_id_3bit_escape_rate"] = esc / tried
        click.echo(f"3-bit errors touching ID or LEN, decoded one by one: {esc} of {tried} pass "
                   f"(random: 2^-16 = {1 / 65536:.1e}); " + ", ".join(per))
    if hours > 0:
        t0 = time.perf_counter()
        nr = noise_run(hours, ber)
        res.update(nr)
        res["noise_hours"] = hours
        res["noise_ber"] = ber
        res["noise_sim_s"] = round(time.perf_counter() - t0, 1)
        click.echo(f"{hours:g} h of noise at {ber:g} per byte ({nr['noise_bytes_corrupted']} frame bytes "
                   f"corrupted, {nr['noise_frames_crc']} CRC rejects) simulated in {res['noise_sim_s']} s: "
                   f"{nr['noise_latch_events']} latch events, {nr['wrong_motion_events']} wrong-motion ticks, "
                   f"{nr['noise_frames_accepted_not_sent']} corrupted frames accepted (target 0)")
    _emit(res, as_json)


# -- 3-bit errors that move the CRC -------------------------------------------------------------
def len_id_escapes(frame: bytes, key: bytes) -> tuple[int, int]:
    """(escapes, tried) over every 3-bit error of frame with a bit in its ID or LEN byte,
    decoded one by one by a decoder holding ``key``.

    Such an error moves the CRC or changes CRC_EXTRA, so the CRC's Hamming distance does
    not apply: it is caught like a random error, missed with probability about 2**-16
    (protocol/SPEC.md section 2).
    """
    from itertools import combinations

    nbits = len(frame) * 8
    special = [b for b in range(nbits) if b // 8 in (2, 4)]
    others = {a: [b for b in range(nbits) if b != a and not (b in special and b < a)] for a in special}
    dec = Decoder()
    tried = esc = 0
    for a in special:
        for i, j in combinations(others[a], 2):
            g = bytearray(frame)
            for x in (a, i, j):
                g[x // 8] ^= 1 << (x % 8)
            tried += 1
            dec.reset()
            dec.auth = Auth(key)
            dec.feed(g)
            if dec.poll() >= 0:
                esc += 1
    return esc, tried


def frame_kinds(key: bytes) -> dict[str, bytes]:
    """One frame of every kind a receiver acts on: ours, signed, another major's HELLO."""
    enc = Encoder()
    hello = [1, pm.PROTOCOL_MINOR, pm.FINGERPRINT, 0, 1, 0, pm.ROLE_GROUND, 0, 0]
    out = {}
    for name, mid, vals, signed in (("SETPOINT", pm.SETPOINT, [1500, 3000, 2, 0], False),
                                    ("STOP", pm.STOP, [pm.STOP_ESTOP], False),
                                    ("HELLO", pm.HELLO, hello, False),
                                    ("signed SETPOINT", pm.SETPOINT, [1500, 3000, 2, 0], True),
                                    ("HELLO of major 2", pm.HELLO, [2] + hello[1:], False)):
        n = enc.encode(mid, vals, 0)
        if signed:
            n = enc.sign(n, Auth(key), 0, 376000000 * 100000)
        f = bytearray(enc.buf[:n])
        if name == "HELLO of major 2":
            f[1] = 0xD2
            c = _crc(f, 1, n - 2, pm.HELLO_FROZEN_EXTRA)
            f[-2], f[-1] = c & 0xFF, c >> 8
        out[name] = bytes(f)
    return out


# -- signing ----------------------------------------------------------------------------------
def _fix_crc(f: bytearray) -> None:
    c = _crc(f, 1, len(f) - 2, pm.CRC_EXTRA[f[2] & 0x7F])
    f[-2], f[-1] = c & 0xFF, c >> 8


def forgery_run(attempts: int, seed: int = 3) -> dict[str, int]:
    rng = random.Random(seed)
    key = bytes(rng.randrange(256) for _ in range(pm.KEY_LEN))
    signer = Auth(key)
    enc = Encoder()
    ts = 376000000 * 100000

    def signed(values, t):
        n = enc.encode(pm.SETPOINT, values)
        n = enc.sign(n, signer, 0, t)
        return bytearray(enc.buf[:n])

    dec = Decoder()
    dec.auth = Auth(key)
    pool = []
    for i in range(256):  # authentic frames, accepted once, in order
        ts += 2000
        f = signed([1000 + i, 0, i & 15, 0], ts)
        dec.feed(f)
        assert dec.poll() == pm.SETPOINT
        pool.append(bytes(f))
    forged_ok = 0
    for i in range(attempts):
        f = bytearray(pool[i & 255])
        how = i % 3
        if how == 0:  # random tag
            f[-8:-2] = rng.randbytes(6)
        elif how == 1:  # another payload under the old tag
            f[5:10] = rng.randbytes(5)
        else:  # a newer timestamp under the old tag
            f[12:16] = rng.randbytes(4)
        f[15] |= 0x40  # the timestamp far ahead, so only the tag stands in the way
        _fix_crc(f)
        dec.feed(f)
        if dec.poll() >= 0:
            forged_ok += 1
    badsig = dec.counters[pm.C_BADSIG]
    replay_ok = 0
    for i in range(attempts):
        dec.feed(pool[rng.randrange(256)])  # exact replays and reordered older frames
        if dec.poll() >= 0:
            replay_ok += 1
    return {"forged_attempts": attempts, "forged_accepted": forged_ok, "forged_counted": badsig,
            "replayed_attempts": attempts, "replayed_accepted": replay_ok,
            "replayed_counted": dec.counters[pm.C_REPLAY]}


def mpy_signing(ticks: int, attempts: int) -> dict[str, float]:
    from ground.bench.firmware import run_mpy_bench

    return run_mpy_bench(f"benchsign.main({ticks}, {attempts})", "16M", 900, "signing", "--mpy-attempts")


def link_loads() -> dict[str, float]:
    plain = pm.OVERHEAD + pm.payload_len(pm.SETPOINT)
    signed = plain + pm.SIG_LEN
    res = {"setpoint_bytes": plain, "setpoint_signed_bytes": signed}
    for baud in (9600, 19200):
        res[f"uplink_load_unsigned_{baud}"] = round(plain * BITS_PER_BYTE * SETPOINT_HZ / baud, 4)
        res[f"uplink_load_signed_{baud}"] = round(signed * BITS_PER_BYTE * SETPOINT_HZ / baud, 4)
    return res


@click.command("signing")
@click.option("--attempts", type=click.IntRange(min=1), default=1_000_000, show_default=True,
              help="Forged and replayed frames each, against the decoder on CPython.")
@click.option("--mpy-attempts", type=click.IntRange(min=0), default=10_000, show_default=True,
              help="Forged and replayed frames each on MicroPython (0 = skip MicroPython).")
@click.option("--ticks", type=click.IntRange(min=10), default=2000, show_default=True,
              help="App ticks timed on MicroPython, signed and unsigned.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_signing(attempts: int, mpy_attempts: int, ticks: int, as_json: bool) -> None:
    """Forged and replayed frames rejected; signing cost on MicroPython; link budget."""
    res: dict = link_loads()
    click.echo(f"SETPOINT {res['setpoint_bytes']} B, signed {res['setpoint_signed_bytes']} B: at 50 Hz "
               f"{res['uplink_load_signed_9600']:.3f} of 9600 Bd (unsigned {res['uplink_load_unsigned_9600']:.3f}), "
               f"{res['uplink_load_signed_19200']:.3f} of 19200 Bd"
               + ("  -> signing does not fit 9600 Bd: 19200 is the signed default"
                  if res["uplink_load_signed_9600"] > 1.0 else ""))
    t0 = time.perf_counter()
    fr = forgery_run(attempts)
    res.update(fr)
    res["cpython_attempts_s"] = round(time.perf_counter() - t0, 1)
    click.echo(f"CPython decoder: {fr['forged_accepted']} of {attempts} forged frames accepted "
               f"({fr['forged_counted']} counted as bad signatures), {fr['replayed_accepted']} of "
               f"{attempts} replays accepted ({fr['replayed_counted']} counted) (target 0)")
    if mpy_attempts:
        mp = mpy_signing(ticks, mpy_attempts)
        res["mpy_mac_engine"] = "viper" if mp["mac_engine_viper"] else "hashlib"
        res["mpy_sign_verify_us"] = mp["verify_us"]
        res["mpy_verify_alloc_bytes"] = mp["verify_alloc_bytes"]
        res["mpy_sign_verify_us_hashlib"] = mp["hashlib_verify_us"]
        res["mpy_verify_alloc_bytes_hashlib"] = mp["hashlib_verify_alloc_bytes"]
        res["mpy_sign_verify_ratio_viper_over_hashlib"] = round(mp["verify_us"] / max(mp["hashlib_verify_us"], 0.1), 2)
        res["signed_tick_alloc_bytes"] = mp["signed_tick_alloc_bytes"]
        res["signed_tick_us_median"] = mp["signed_tick_us_median"]
        res["hashlib_signed_tick_alloc_bytes"] = mp["hashlib_signed_tick_alloc_bytes"]
        res["hashlib_signed_tick_us_median"] = mp["hashlib_signed_tick_us_median"]
        res["unsigned_tick_alloc_bytes"] = mp["unsigned_tick_alloc_bytes"]
        res["unsigned_tick_us_median"] = mp["unsigned_tick_us_median"]
        res["keyed_idle_tick_alloc_bytes"] = mp["keyed_idle_tick_alloc_bytes"]
        res["signed_healthy"] = mp["signed_healthy"]
        for k in ("mpy_forged_attempts", "mpy_forged_accepted", "mpy_replayed_attempts", "mpy_replayed_accepted"):
            res[k] = mp[k]
        click.echo(f"MicroPython (unix port): Auth.check {mp['verify_us']} us and {mp['verify_alloc_bytes']} B "
                   f"per signed frame with the {res['mpy_mac_engine']} engine, {mp['hashlib_verify_us']} us and "
                   f"{mp['hashlib_verify_alloc_bytes']} B with hashlib (ratio "
                   f"{res['mpy_sign_verify_ratio_viper_over_hashlib']}); App.tick median "
                   f"{mp['signed_tick_us_median']} us signed ({mp['hashlib_signed_tick_us_median']} us with hashlib) "
                   f"vs {mp['unsigned_tick_us_median']} us unsigned; allocated per tick: signed "
                   f"{mp['signed_tick_alloc_bytes']} B ({mp['hashlib_signed_tick_alloc_bytes']} B with hashlib), "
                   f"unsigned {mp['unsigned_tick_alloc_bytes']} B, keyed idle {mp['keyed_idle_tick_alloc_bytes']} B; "
                   f"{mp['mpy_forged_accepted']} of {mp['mpy_forged_attempts']} forged and "
                   f"{mp['mpy_replayed_accepted']} of {mp['mpy_replayed_attempts']} replayed frames accepted")
    _emit(res, as_json)
