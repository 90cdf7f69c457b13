"""Fakes for the board: a ``machine`` module (Pin, PWM, UART, WDT) and a byte-queue UART.

PWM and WDT are the unix board's recording fakes (``firmware/ugv/unixhw.py``) with the
constructor signature of ``machine`` and an entry in ``LOG``.
"""

import sys
import types

import unixhw


class Log(list):
    pass


LOG = Log()


class Pin:
    OUT = 1
    IN = 0

    def __init__(self, n, mode=None, value=None):
        self.n = n
        self.v = value
        LOG.append(("Pin", n, mode, value))

    def value(self, v=None):
        if v is None:
            return self.v
        self.v = v
        LOG.append(("value", self.n, v))


class PWM(unixhw.SimPWM):
    def __init__(self, pin):
        super().__init__(pin)
        LOG.append(("PWM", pin.n))


class UART:
    def __init__(self, uid, baudrate=9600, tx=None, rx=None, timeout=0, rxbuf=64):
        self.uid = uid
        self.baudrate = baudrate
        self.rxq = bytearray()
        self.tx = bytearray()
        LOG.append(("UART", uid, baudrate))

    def readinto(self, buf):
        if not self.rxq:
            return None
        n = min(len(buf), len(self.rxq))
        buf[:n] = self.rxq[:n]
        del self.rxq[:n]
        return n

    def write(self, buf):
        self.tx += bytes(buf)
        return len(buf)


class WDT(unixhw.SimWDT):
    def __init__(self, timeout=5000):
        super().__init__(timeout)
        LOG.append(("WDT", timeout))


def install():
    """Put the fake ``machine`` module in sys.modules; returns it."""
    m = types.ModuleType("machine")
    m.Pin, m.PWM, m.UART, m.WDT = Pin, PWM, UART, WDT
    sys.modules["machine"] = m
    LOG.clear()
    return m
