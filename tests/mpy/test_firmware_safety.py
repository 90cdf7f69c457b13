"""The firmware's safety behaviour, the same tests on MicroPython (tools/mpytest.py) and CPython.

Frames are built with the protocol's own ``Encoder`` and the board's answers read back
with its ``Decoder`` (no CPython-only helpers), so these run unchanged on the interpreter
the board runs.
"""

import sys

_here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
for _p in (_here + "/../..", _here + "/../../firmware/ugv"):
    if _p not in sys.path:
        sys.path.append(_p)

import app as app_mod  # noqa: E402
import config  # noqa: E402
import hw  # noqa: E402
import law  # noqa: E402
import unixhw  # noqa: E402
from boards import unix as board  # noqa: E402
from protocol import messages as pm  # noqa: E402
from protocol.codec import Decoder, Encoder, crc16  # noqa: E402


class QueueUart:
    def __init__(self):
        self.rx = bytearray()
        self.pos = 0
        self.tx = bytearray()

    def push(self, data):
        self.rx = self.rx[self.pos:] + bytes(data)
        self.pos = 0

    def readinto(self, buf):
        n = len(self.rx) - self.pos
        if n <= 0:
            return None
        if n > len(buf):
            n = len(buf)
        i = 0
        while i < n:
            buf[i] = self.rx[self.pos + i]
            i += 1
        self.pos += n
        return n

    def write(self, buf):
        self.tx.extend(bytes(buf))
        return len(buf)


_enc = Encoder()


def frame(mid, values):
    n = _enc.encode(mid, values)
    return bytes(_enc.buf[:n])


def sp(d_mm, alpha_e4=0, wp=1):
    return frame(pm.SETPOINT, [d_mm, alpha_e4, wp, 0])


def make(overrides=None):
    cfg = config.merged(overrides or {})
    left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
    return app_mod.App(cfg, pm.ROLE_UNIX, QueueUart(), left, right, unixhw.SimWDT())


def replies(a):
    dec = Decoder()
    dec.feed(bytes(a.uart.tx))
    a.uart.tx = bytearray()
    out = []
    mid = dec.poll()
    while mid >= 0:
        out.append((mid, list(dec.values[:dec.nfields])))
        mid = dec.poll()
    return out


def stopped(a):
    return (a.left_mm_s == 0 and a.right_mm_s == 0 and a.left.a.duty == 0 and a.left.b.duty == 0
            and a.right.a.duty == 0 and a.right.b.duty == 0)


def test_drives_with_the_law():
    a = make()
    a.uart.push(sp(1500, -4000))
    a.tick(0)
    assert a.safety.state == pm.ST_DRIVING
    assert (a.left_mm_s, a.right_mm_s) == law.wheel_speeds(1500, -4000)
    assert a.left_mm_s > a.right_mm_s  # waypoint to the right: turn clockwise


def test_failsafe_stops_within_timeout_of_the_last_byte_whatever_the_tick_phase():
    # The bytes of the last SETPOINT reach the UART at `arrive` ms, anywhere between two
    # ticks (10 ms apart); the wheels must be at duty 0 no later than timeout (100 ms)
    # after that, minus the board's own processing margin, and not much sooner.
    import safety

    worst = 0
    best = 1000
    for phase in range(1, 11):  # the last byte came `phase` ms before the reading tick
        a = make()
        a.tick(0)
        a.tick(10)
        arrive = 20 - phase
        a.uart.push(sp(1000))
        a.tick(20)
        assert a.safety.state == pm.ST_DRIVING
        t = 30
        while not stopped(a) and t < 1000:
            a.tick(t)
            t += 10
        assert a.safety.state == pm.ST_FAILSAFE
        worst = max(worst, t - 10 - arrive)
        best = min(best, t - 10 - arrive)
    assert worst <= 100 - safety.MARGIN_MS, worst
    assert best >= 100 - 2 * 10 - safety.MARGIN_MS, best


def test_a_fresh_setpoint_resumes_after_the_failsafe():
    a = make()
    a.uart.push(sp(1000))
    a.tick(0)
    t = 10
    while a.safety.state == pm.ST_DRIVING and t < 1000:
        a.tick(t)
        t += 10
    assert a.safety.state == pm.ST_FAILSAFE and stopped(a)
    a.tick(t)
    assert a.safety.state == pm.ST_FAILSAFE
    a.uart.push(sp(1000))
    a.tick(t + 10)
    assert a.safety.state == pm.ST_DRIVING and a.left_mm_s > 0


def test_config_is_refused_while_the_estop_is_latched():
    a = make()
    a.uart.push(frame(pm.STOP, [pm.STOP_ESTOP]))
    a.tick(0)
    replies(a)
    before = a.cfg["vmax_mm_s"]
    a.uart.push(frame(pm.CONFIG, [1000, 150, before + 100, 0, 100, 10]))
    a.tick(10)
    acks = [v for m, v in replies(a) if m == pm.ACK]
    assert acks[-1][:3] == [pm.CONFIG, pm.ACK_REFUSED, pm.ACK_NO_FIELD]
    assert acks[-1][5] == before and a.cfg["vmax_mm_s"] == before
    a.uart.push(frame(pm.STOP, [pm.STOP_RELEASE]))
    a.uart.push(frame(pm.CONFIG, [1000, 150, before + 100, 0, 100, 10]))
    a.tick(20)
    acks = [v for m, v in replies(a) if m == pm.ACK]
    assert acks[-1][:2] == [pm.CONFIG, pm.ACK_OK] and a.cfg["vmax_mm_s"] == before + 100


def test_stop_and_latching_estop():
    a = make()
    a.uart.push(sp(1000))
    a.tick(0)
    a.uart.push(frame(pm.STOP, [pm.STOP_NOW]))
    a.tick(10)
    assert a.safety.state == pm.ST_IDLE and stopped(a)
    assert [r for r in replies(a) if r[0] == pm.ACK][-1] == (pm.ACK, [pm.STOP, pm.ACK_OK, pm.ACK_NO_FIELD] + [a.cfg[k] for k in config.WIRE_KEYS])
    a.uart.push(frame(pm.STOP, [pm.STOP_ESTOP]))
    a.tick(20)
    t = 30
    while t < 300:
        a.uart.push(sp(1000))
        a.tick(t)
        assert a.safety.state == pm.ST_ESTOP and stopped(a)
        t += 10
    a.uart.push(frame(pm.STOP, [pm.STOP_RELEASE]))
    a.tick(t)
    assert a.safety.state == pm.ST_IDLE and stopped(a)
    a.uart.push(sp(1000))
    a.tick(t + 10)
    assert a.safety.state == pm.ST_DRIVING


def test_garbage_and_corrupted_frames_never_move_the_motors():
    a = make()
    good = sp(3000, 10000)
    x = 12345
    t = 0
    while t < 2000:
        junk = bytearray()
        for _ in range(x % 37):
            x = (x * 1103515245 + 12345) & 0x7FFFFFFF
            junk.append((x >> 16) & 0xFF)
        bad = bytearray(good)
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF
        bad[(x >> 8) % len(bad)] ^= 1 << ((x >> 4) & 7)
        a.uart.push(junk + bad)
        a.tick(t)
        assert a.safety.state != pm.ST_DRIVING and stopped(a)
        t += 10
    assert a.dec.counters[pm.C_CRC] > 50


def frozen_hello(major, crc_flip=0):
    """A HELLO as a ground station of another major frames it (SPEC section 3: HELLO's id,
    base layout and CRC_EXTRA are frozen across majors)."""
    ver = ((~major & 0x0F) << 4) | (major & 0x0F)
    body = bytes([ver, pm.HELLO, 0, 12, major, 0]) + bytes(10)
    c = crc16(body + bytes([pm.HELLO_FROZEN_EXTRA])) ^ crc_flip
    return bytes([pm.SYNC]) + body + bytes([c & 0xFF, c >> 8])


def test_another_protocol_major_refuses_to_drive():
    a = make()
    a.uart.push(frozen_hello(2))
    a.tick(0)
    a.uart.push(sp(1000))
    a.tick(10)
    assert a.safety.refusing and stopped(a)
    a.send_hello()
    a.send_telemetry()
    r = replies(a)
    hello = [v for m, v in r if m == pm.HELLO][-1]
    tel = [v for m, v in r if m == pm.TELEMETRY][-1]
    assert hello[7] & pm.HS_REFUSING and tel[1] & pm.TF_REFUSING and tel[1] & pm.TF_MISMATCH
    a.uart.push(frame(pm.HELLO, [2, 0, 0, 0, 0, 0, pm.ROLE_GROUND, 0]))  # decodable, says major 2
    a.tick(20)
    assert a.safety.refusing
    a.uart.push(frame(pm.HELLO, [pm.PROTOCOL_MAJOR, pm.PROTOCOL_MINOR, pm.FINGERPRINT, 0, 1, 0, pm.ROLE_GROUND, 0]))
    a.tick(30)
    a.uart.push(sp(1000))
    a.tick(40)
    assert not a.safety.refusing and a.safety.state == pm.ST_DRIVING


def test_watchdog_fed_only_by_a_healthy_loop():
    a = make()
    for t in range(0, 100, 10):
        a.tick(t)
    assert a.wdt.feeds == 10

    class Broken:
        def readinto(self, buf):
            raise OSError(5)

        def write(self, buf):
            return 0

    a.uart = Broken()
    for t in range(100, 300, 10):
        a.tick(t)
    assert a.safety.state == pm.ST_ERROR and a.wdt.feeds == 10 and stopped(a)


def test_config_range_checks_apply_nothing_on_error():
    a = make()
    before = [a.cfg[k] for k in config.WIRE_KEYS]
    bad = list(before)
    bad[config.WIRE_KEYS.index("l_mm")] = 5  # L below 20 mm
    a.uart.push(frame(pm.CONFIG, bad))
    a.tick(0)
    mid, v = [r for r in replies(a) if r[0] == pm.ACK][-1]
    assert mid == pm.ACK and v[1] == pm.ACK_RANGE and v[2] == config.WIRE_KEYS.index("l_mm")
    assert [a.cfg[k] for k in config.WIRE_KEYS] == before and v[3:9] == before
    good = list(before)
    good[config.WIRE_KEYS.index("k_e4")] = 2000
    a.uart.push(frame(pm.CONFIG, good))
    a.tick(10)
    mid, v = [r for r in replies(a) if r[0] == pm.ACK][-1]
    assert v[1] == pm.ACK_OK and a.cfg["k_e4"] == 2000 and a.law.k == 2000


def test_a_foreign_hello_is_answered_with_ours():
    a = make()
    a.uart.push(frozen_hello(3))
    a.tick(0)
    r = replies(a)
    hellos = [v for m, v in r if m == pm.HELLO]
    assert len(hellos) == 1 and hellos[0][0] == pm.PROTOCOL_MAJOR and hellos[0][7] & pm.HS_REFUSING


def _drive_then(a, junk):
    a.uart.push(sp(1000))
    a.tick(0)
    assert a.safety.state == pm.ST_DRIVING
    a.uart.push(junk)
    a.tick(10)
    a.uart.push(sp(1000))
    a.tick(20)
    return a.safety.state == pm.ST_DRIVING and not a.safety.refusing and a.left_mm_s > 0


def test_unproven_foreign_hellos_never_latch():
    # The triggers: noise a5 a5 01 ..., a SETPOINT with one CRC bit flipped whose
    # bytes hold "a5 0f 01", a frozen HELLO with a wrong CRC, our HELLO with 2 bits of
    # its version byte flipped.
    sp_bad = bytes([0xA5, 0xE1, 0x02, 0xC8, 0x05, 0xDC, 0x05, 0xA5, 0x0F, 0x01, 0xED, 0x9B])
    n = _enc.encode(pm.HELLO, [pm.PROTOCOL_MAJOR, pm.PROTOCOL_MINOR, pm.FINGERPRINT, 0, 0, 0, 0, 0, 0])
    ours = bytearray(_enc.buf[:n])
    ours[1] ^= 0x33  # 0xe1 -> 0xd2: shaped like major 2
    for junk in (bytes([0xA5, 0xA5, 0x01, 0, 0, 0]), sp_bad, frozen_hello(2, 0x0001), bytes(ours)):
        a = make()
        assert _drive_then(a, junk), junk
        assert not (a.status() & pm.HS_REFUSING)
