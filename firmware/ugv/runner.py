"""Start-up and the real-time loop shared by every board (``main.py``, ``unix_main.py``).

``start(board, cfg_path, make_hw)`` loads ``config.json`` (a bad file leaves the board in
ERROR with the defaults, refusing to drive) and the link key with its high-water mark
(``keystore``: ``sign.key``, ``sign.hw``; an unusable one is an ERROR too), builds the hardware with
``make_hw(board, cfg) -> (uart, left, right, wdt)`` and returns the ``App`` after sending
its boot HELLO.  ``run(app, on_output=None)`` ticks every ``tick_ms`` on the board's
clock forever, measuring each tick into ``app.loop_us``; leaving it (Ctrl-C) stops the
motors.
"""

import time

import app as _app
import config
import keystore


def start(board, cfg_path, make_hw, key_path=keystore.KEY_FILE, hw_path=keystore.HW_FILE):
    error = None
    try:
        cfg = config.load(cfg_path)
    except ValueError as exc:
        cfg = config.merged()
        error = str(exc)
    auth, why = keystore.load(key_path, hw_path)
    if why is not None and error is None:
        error = why
    if error is not None:
        cfg["wdt_ms"] = 0  # a bad config must not become a reset loop
    uart, left, right, wdt = make_hw(board, cfg)
    a = _app.App(cfg, board.ROLE, uart, left, right, wdt, error, auth, keystore.saver(hw_path))
    a.send_hello()
    return a


def run(a, on_output=None):
    """Tick forever.  On Ctrl-C (``mpremote`` taking over the REPL) the motors stop and a
    timer keeps feeding the watchdog, which on the RP2040 and ESP32 cannot be disabled,
    so the board stays at the REPL for flashing instead of resetting under it."""
    try:
        _loop(a, on_output)
    except KeyboardInterrupt:
        keep_alive(a)
        raise
    finally:
        a.left.stop()
        a.right.stop()


def keep_alive(a):
    if a.wdt is None:
        return
    try:
        from machine import Timer
    except ImportError:  # the unix port: no Timer, and its watchdog is a recording fake
        return

    wdt = a.wdt
    period = a.cfg["wdt_ms"] // 4 or 1
    try:
        a.keepalive = Timer(-1, period=period, mode=Timer.PERIODIC, callback=lambda t: wdt.feed())
    except (ValueError, TypeError):
        a.keepalive = Timer(0, period=period, mode=Timer.PERIODIC, callback=lambda t: wdt.feed())


def _loop(a, on_output):
    tick_ms = a.cfg["tick_ms"]
    nxt = time.ticks_ms()
    while True:
        t0 = time.ticks_us()
        a.tick(time.ticks_ms())
        us = time.ticks_diff(time.ticks_us(), t0)
        a.loop_us = us if us < 65535 else 65535
        if on_output is not None:
            on_output(a)
        nxt = time.ticks_add(nxt, tick_ms)
        wait = time.ticks_diff(nxt, time.ticks_ms())
        if wait > 0:
            time.sleep_ms(wait)
        elif wait < -10 * tick_ms:
            nxt = time.ticks_ms()  # far behind (e.g. a long flash write): do not catch up
