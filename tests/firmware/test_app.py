"""The firmware's main loop on CPython with fake hardware: wheel commands, safety, link."""

import random

import pytest

import app as app_mod
import config
import law
from protocol import host
from protocol import messages as pm
from protocol.codec import crc16

from . import fakes  # noqa: F401  (importlib mode: relative import of the sibling)


class Uart(fakes.UART):
    def __init__(self):
        super().__init__(0)


def make(overrides=None, wdt=True):
    import hw
    import unixhw
    from boards import unix as board

    cfg = config.merged(overrides or {})
    left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
    a = app_mod.App(cfg, pm.ROLE_UNIX, Uart(), left, right, fakes.WDT() if wdt else None)
    return a


def sp(d_m, alpha=0.0, wp=1):
    return host.encode("SETPOINT", d=d_m, alpha=alpha, wp_id=wp)


def frames(a, name=None):
    out = host.decode(bytes(a.uart.tx))
    a.uart.tx.clear()
    msgs = [m for m in out if hasattr(m, "fields")]
    return [m for m in msgs if name is None or m.name == name]


def run(a, t0, t1, step=10, feed=None):
    t = t0
    while t <= t1:
        if feed is not None:
            a.uart.rxq += feed
        a.tick(t)
        t += step
    return t


def test_setpoint_drives_with_the_law():
    a = make()
    a.uart.rxq += sp(1.0, 0.3)
    a.tick(0)
    assert a.safety.state == pm.ST_DRIVING
    assert (a.left_mm_s, a.right_mm_s) == law.wheel_speeds(1000, 3000)
    assert a.left.a.duty > 0 and a.left.b.duty == 0  # 2-PWM forward: A driven, B low


def test_failsafe_fires_within_timeout_plus_one_tick_and_needs_a_fresh_setpoint():
    a = make()
    a.uart.rxq += sp(1.0)
    a.tick(0)
    t = 10
    while a.safety.state == pm.ST_DRIVING:
        a.tick(t)
        t += 10
    fired = t - 10
    assert fired <= 100 + 10
    assert a.safety.state == pm.ST_FAILSAFE
    assert (a.left_mm_s, a.right_mm_s) == (0, 0) and a.left.a.duty == 0 and a.right.a.duty == 0
    for _ in range(5):  # stays stopped without a new frame
        a.tick(t)
        t += 10
    assert a.safety.state == pm.ST_FAILSAFE
    a.uart.rxq += sp(1.0)
    a.tick(t)
    assert a.safety.state == pm.ST_DRIVING and a.left_mm_s > 0


def test_setpoints_at_50hz_keep_driving():
    a = make()
    for t in range(0, 2000, 10):
        if t % 20 == 0:
            a.uart.rxq += sp(2.0)
        a.tick(t)
        assert a.safety.state == pm.ST_DRIVING


def test_stop_now_then_next_setpoint_drives():
    a = make()
    a.uart.rxq += sp(1.0)
    a.tick(0)
    a.uart.rxq += host.encode("STOP", mode=pm.STOP_NOW)
    a.tick(10)
    assert a.safety.state == pm.ST_IDLE and a.left_mm_s == 0
    ack = frames(a, "ACK")[-1]
    assert ack.fields["msg_id"] == pm.STOP and ack.fields["result"] == pm.ACK_OK
    a.uart.rxq += sp(1.0)
    a.tick(20)
    assert a.safety.state == pm.ST_DRIVING


def test_estop_latches_until_release():
    a = make()
    a.uart.rxq += sp(1.0)
    a.tick(0)
    a.uart.rxq += host.encode("STOP", mode=pm.STOP_ESTOP)
    a.tick(10)
    for t in range(20, 300, 20):
        a.uart.rxq += sp(1.0)
        a.tick(t)
        assert a.safety.state == pm.ST_ESTOP and a.left_mm_s == a.right_mm_s == 0
    a.uart.rxq += host.encode("STOP", mode=pm.STOP_RELEASE)
    a.tick(300)
    assert a.safety.state == pm.ST_IDLE and a.left_mm_s == 0
    a.uart.rxq += sp(1.0)
    a.tick(310)
    assert a.safety.state == pm.ST_DRIVING


def test_garbage_and_corrupted_frames_never_move_the_motors():
    rng = random.Random(7)
    a = make()
    good = sp(3.0, 1.0)
    for t in range(0, 3000, 10):
        junk = bytearray(rng.randbytes(rng.randrange(0, 40)))
        bad = bytearray(good)
        bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
        a.uart.rxq += junk + bad
        a.tick(t)
        assert a.safety.state != pm.ST_DRIVING
        assert a.left_mm_s == a.right_mm_s == 0
        assert a.left.a.duty == a.left.b.duty == a.right.a.duty == a.right.b.duty == 0
    assert a.dec.counters[pm.C_CRC] > 100


def foreign_hello(major, crc_ok=True):
    """A HELLO framed by a ground station of another protocol major, built from SPEC.md:
    its own VER byte, HELLO's frozen id, base layout and CRC_EXTRA (section 3)."""
    ver = ((~major & 0x0F) << 4) | (major & 0x0F)
    payload = bytes([major, 0]) + bytes(10)  # 11 base bytes + one appended by that major
    body = bytes([ver, pm.HELLO, 0, len(payload)]) + payload
    c = crc16(body + bytes([pm.HELLO_FROZEN_EXTRA]))
    if not crc_ok:
        c ^= 0x0100
    return bytes([pm.SYNC]) + body + bytes([c & 0xFF, c >> 8])


@pytest.mark.parametrize("how", ["framed", "field"])
def test_version_mismatch_refuses_to_drive_and_says_so(how):
    a = make()
    if how == "framed":
        a.uart.rxq += foreign_hello(2)
    else:
        a.uart.rxq += host.encode("HELLO", major=2, minor=0, fingerprint=1, sw_major=0, sw_minor=0,
                                  sw_patch=0, role=pm.ROLE_GROUND, status=0)
    a.tick(0)
    assert a.safety.refusing
    for t in range(10, 200, 20):
        a.uart.rxq += sp(1.0)
        a.tick(t)
        assert a.left_mm_s == a.right_mm_s == 0
    a.send_hello()
    msgs = frames(a)
    tel = [m for m in msgs if m.name == "TELEMETRY"]
    assert tel and all(m.fields["flags"] & pm.TF_REFUSING for m in tel)
    assert [m for m in msgs if m.name == "HELLO"][-1].fields["status"] & pm.HS_REFUSING
    # a HELLO of our own major lifts the refusal
    a.uart.rxq += host.encode("HELLO", major=pm.PROTOCOL_MAJOR, minor=pm.PROTOCOL_MINOR,
                              fingerprint=pm.FINGERPRINT, sw_major=0, sw_minor=1, sw_patch=0,
                              role=pm.ROLE_GROUND, status=0)
    a.tick(300)
    a.uart.rxq += sp(1.0)
    a.tick(310)
    assert a.safety.state == pm.ST_DRIVING and a.left_mm_s > 0


@pytest.mark.parametrize("chunk", [1, 2, 3, 5])
def test_a_foreign_hello_is_noticed_however_the_bytes_are_chunked(chunk):
    a = make()
    data = foreign_hello(3)
    t = 0
    for i in range(0, len(data), chunk):
        a.uart.rxq += data[i:i + chunk]
        a.tick(t)
        t += 10
    assert a.safety.refusing and a.peer_major == 3


def test_watchdog_is_fed_only_by_a_healthy_loop():
    a = make()
    run(a, 0, 90)
    assert a.wdt.feeds == 10

    def broken(duty):
        raise OSError("PWM gone")

    a.uart.rxq += sp(1.0)
    a.left.set = broken
    a.tick(100)
    assert a.safety.state == pm.ST_ERROR
    fed = a.wdt.feeds
    run(a, 110, 500, feed=sp(1.0))
    assert a.wdt.feeds == fed == 10
    assert a.right_mm_s == 0 and a.right.a.duty == 0


def config_frame(**si):
    base = dict(k=0.1, l=0.15, vmax=0.5, accel=0.0, timeout=0.1, telem_hz=10)
    base.update(si)
    return host.encode("CONFIG", **base)


def test_config_applies_and_acks_the_values():
    a = make()
    a.uart.rxq += config_frame(k=0.2, timeout=0.2)
    a.tick(0)
    ack = frames(a, "ACK")[-1]
    assert ack.fields["result"] == pm.ACK_OK
    assert a.cfg["k_e4"] == 2000 and a.safety.timeout_ms == 200
    a.uart.rxq += sp(1.15)
    a.tick(10)
    assert a.left_mm_s == 200


def test_config_out_of_range_is_rejected_with_the_field_and_nothing_applied():
    a = make()
    before = dict(a.cfg)
    a.uart.rxq += config_frame(k=0.15, timeout=0.001)  # 1 ms link timeout: below 20 ms
    a.tick(0)
    ack = frames(a, "ACK")[-1]
    assert ack.fields["result"] == pm.ACK_RANGE
    assert ack.fields["field"] == config.WIRE_KEYS.index("timeout_ms")
    assert a.cfg == before


def test_telemetry_rate_and_contents():
    a = make({"telem_hz": 10})
    run(a, 0, 990, feed=None)
    tel = frames(a, "TELEMETRY")
    assert len(tel) == 10
    assert tel[-1].fields["state"] == pm.ST_IDLE


def test_slew_limit_ramps_the_wheels():
    a = make({"accel_mm_s2": 1000})  # 10 mm/s per 10 ms tick
    for t in range(0, 60, 10):
        a.uart.rxq += sp(1.15)
        a.tick(t)
    assert a.left_mm_s == 60
