"""Start-up and the real-time loop shared by every board (``main.py``, ``unix_main.py``).

``start(board, cfg_path, make_hw)`` loads ``config.json`` (a bad file leaves the board in
ERROR with the defaults, refusing to drive), builds the hardware with
``make_hw(board, cfg) -> (uart, left, right, wdt)`` and returns the ``App`` after sending
its boot HELLO.  ``run(app, on_output=None)`` ticks every ``tick_ms`` on the board's
clock forever, measuring each tick into ``app.loop_us``.
"""

import time

import app as _app
import config


def start(board, cfg_path, make_hw):
    error = None
    try:
        cfg = config.load(cfg_path)
    except ValueError as exc:
        cfg = config.merged()
        error = str(exc)
    if error is not None:
        cfg["wdt_ms"] = 0  # a bad config must not become a reset loop
    uart, left, right, wdt = make_hw(board, cfg)
    a = _app.App(cfg, board.ROLE, uart, left, right, wdt, error)
    a.send_hello()
    return a


def run(a, on_output=None):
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
