"""Board entry point (MicroPython runs main.py at boot): motors stopped first, then the loop.

The board is chosen by ``sys.platform`` (``rp2`` -> ``boards/pico.py``, ``esp32`` ->
``boards/esp32.py``).  Every motor input is driven low before any other module is
imported, so a crash anywhere later leaves the motors stopped.
"""

import sys

from machine import Pin

if sys.platform == "esp32":
    from boards import esp32 as board
else:
    from boards import pico as board

# Straight from the pin map, before importing anything that could fail: every motor
# input low = every H-bridge coasting.
for _wiring in (board.LEFT, board.RIGHT):
    for _n in _wiring[1:]:
        if _n is not None:
            Pin(_n, Pin.OUT, value=0)

import hw  # noqa: E402  (after the motors are stopped, on purpose)
import runner  # noqa: E402

runner.run(runner.start(board, "config.json", hw.build))
