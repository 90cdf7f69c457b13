"""Motor drivers, board pin maps, config ranges and the boot order, with a fake ``machine``."""

import importlib
import json
import sys
import types

import pytest

import config
from motor import Motor

from . import fakes


def pwm():
    return fakes.PWM(fakes.Pin(0))


def test_two_pwm_wiring_directions_coast_and_brake():
    a, b = pwm(), pwm()
    m = Motor(a, b=b, freq_hz=1000)
    assert a.hz == b.hz == 1000 and a.duty == b.duty == 0
    m.set(5000)
    assert (a.duty, b.duty) == (32767, 0)
    m.set(-10000)
    assert (a.duty, b.duty) == (0, 65535)
    m.stop()
    assert (a.duty, b.duty) == (0, 0)
    mb = Motor(a, b=b, brake=True)
    mb.set(0)
    assert (a.duty, b.duty) == (65535, 65535)


def test_pwm_dir_wirings():
    p, d1, d2 = pwm(), fakes.Pin(1), fakes.Pin(2)
    m = Motor(p, dir_pin=d1, dir2_pin=d2)
    m.set(2500)
    assert (p.duty, d1.v, d2.v) == (16383, 1, 0)
    m.set(-2500)
    assert (p.duty, d1.v, d2.v) == (16383, 0, 1)
    m.stop()
    assert (p.duty, d1.v, d2.v) == (0, 0, 0)
    Motor(p, dir_pin=d1, dir2_pin=d2, brake=True).stop()
    assert (p.duty, d1.v, d2.v) == (65535, 1, 1)
    single = Motor(p, dir_pin=d1)
    single.set(-10000)
    assert (p.duty, d1.v) == (65535, 0)


def test_inversion_deadband_and_min_duty():
    a, b = pwm(), pwm()
    m = Motor(a, b=b, invert=True, min_duty_e4=2000, deadband_e4=300)
    m.set(300)
    assert (a.duty, b.duty) == (0, 0)  # inside the deadband: stopped
    m.set(301)  # inverted: reverse input, lifted above the minimum duty
    assert a.duty == 0 and b.duty == (2000 + 301 * 8000 // 10000) * 65535 // 10000
    m.set(10000)
    assert b.duty == 65535


def test_a_motor_needs_a_second_input():
    with pytest.raises(ValueError):
        Motor(pwm())


@pytest.mark.parametrize("name", ["pico", "esp32", "unix"])
def test_board_files_are_pin_maps_only(name):
    b = importlib.import_module("boards." + name)
    public = {k for k in vars(b) if not k.startswith("_")}
    assert public == {"NAME", "ROLE", "UART_ID", "UART_TX", "UART_RX", "LED", "LEFT", "RIGHT"}
    pins = [p for w in (b.LEFT, b.RIGHT) for p in w[1:] if p is not None] + [b.UART_TX, b.UART_RX]
    assert len(pins) == len(set(pins))


def test_config_defaults_are_the_papers():
    c = config.merged()
    assert (c["k_e4"], c["l_mm"], c["timeout_ms"], c["telem_hz"], c["baud"]) == (1000, 150, 100, 10, 9600)
    config.check(c)


def test_config_json_overrides_and_checks(tmp_path):
    p = tmp_path / "config.json"
    p.write_text(json.dumps({"l_mm": 200, "invert_left": True}))
    c = config.load(str(p))
    assert c["l_mm"] == 200 and c["invert_left"] is True and c["k_e4"] == 1000
    for bad, why in [({"l_mm": 5}, "out of range"), ({"speed": 1}, "unknown key"),
                     ({"brake": 1}, "true or false"), ({"k_e4": 0.1}, "integer")]:
        p.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=why):
            config.load(str(p))
    p.write_text("{nope")
    with pytest.raises(ValueError, match="not valid JSON"):
        config.load(str(p))
    assert config.load(str(tmp_path / "absent.json")) == config.DEFAULTS


def test_boot_stops_every_motor_before_anything_else(monkeypatch):
    fakes.install()
    events = fakes.LOG
    fake_runner = types.ModuleType("runner")
    fake_runner.start = lambda *a: events.append(("start",)) or "app"
    fake_runner.run = lambda a: events.append(("run", a))
    monkeypatch.setitem(sys.modules, "runner", fake_runner)
    monkeypatch.setattr(sys, "platform", "rp2")
    sys.modules.pop("main", None)
    try:
        importlib.import_module("main")
    finally:
        sys.modules.pop("main", None)
        sys.modules.pop("machine", None)
    from boards import pico

    stops = [e for e in events if e[0] == "Pin"]
    assert {e[1] for e in stops} == {2, 3, 6, 7} and all(e[3] == 0 for e in stops)
    assert events.index(("start",)) > max(events.index(e) for e in stops)
    assert events[-1] == ("run", "app")
    assert pico.LEFT == ("2pwm", 2, 3)


def test_build_makes_the_real_board_objects():
    fakes.install()
    try:
        import hw
        from boards import esp32

        cfg = config.merged({"baud": 57600, "wdt_ms": 500})
        uart, left, right, wdt = hw.build(esp32, cfg)
    finally:
        sys.modules.pop("machine", None)
    assert uart.uid == 2 and uart.baudrate == 57600 and wdt.timeout == 500
    assert left.dir is not None and left.a.hz == 20000


def test_interrupting_the_loop_stops_the_motors_and_keeps_the_watchdog_fed(monkeypatch):
    m = fakes.install()
    timers = []

    class Timer:
        PERIODIC = 1

        def __init__(self, tid, period, mode, callback):
            timers.append(self)
            self.period, self.callback = period, callback

    m.Timer = Timer
    try:
        import time as _time

        import runner
        import unixhw
        from boards import unix

        ticks = iter(range(0, 10**6, 10))
        monkeypatch.setattr(_time, "ticks_ms", lambda: next(ticks), raising=False)
        monkeypatch.setattr(_time, "ticks_us", lambda: 0, raising=False)
        monkeypatch.setattr(_time, "ticks_diff", lambda a, b: a - b, raising=False)
        monkeypatch.setattr(_time, "ticks_add", lambda a, b: a + b, raising=False)
        monkeypatch.setattr(_time, "sleep_ms", lambda ms: None, raising=False)

        def make_hw(board, cfg):
            import hw

            left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
            return fakes.UART(0), left, right, fakes.WDT(cfg["wdt_ms"])

        a = runner.start(unix, "/nonexistent/config.json", make_hw)
        from protocol import host

        a.uart.rxq += host.encode("SETPOINT", d=2.0, alpha=0.0, wp_id=1)
        calls = [0]

        def interrupt(app):
            calls[0] += 1
            if calls[0] == 3:
                assert app.left.a.duty > 0  # driving when Ctrl-C arrives
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            runner.run(a, interrupt)
    finally:
        sys.modules.pop("machine", None)
    assert a.left.a.duty == a.left.b.duty == a.right.a.duty == 0
    assert len(timers) == 1 and timers[0].period == 250
    fed = a.wdt.feeds
    timers[0].callback(timers[0])
    assert a.wdt.feeds == fed + 1
