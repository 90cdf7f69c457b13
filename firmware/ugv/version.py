"""Firmware version and the oldest MicroPython it runs on (checked by ``agc flash``)."""

SW_VERSION = (0, 1, 0)
MICROPYTHON_MIN = (1, 22, 0)
