"""Fakes for the board: a ``machine`` module (Pin, PWM, UART, WDT) and a byte-queue UART."""

import sys
import types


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


class PWM:
    def __init__(self, pin):
        self.pin = pin
        self.hz = None
        self.duty = None
        LOG.append(("PWM", pin.n))

    def freq(self, hz=None):
        if hz is None:
            return self.hz
        self.hz = hz

    def duty_u16(self, v=None):
        if v is None:
            return self.duty
        self.duty = v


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


class WDT:
    def __init__(self, timeout=5000):
        self.timeout = timeout
        self.feeds = 0
        LOG.append(("WDT", timeout))

    def feed(self):
        self.feeds += 1


def install():
    """Put the fake ``machine`` module in sys.modules; returns it."""
    m = types.ModuleType("machine")
    m.Pin, m.PWM, m.UART, m.WDT = Pin, PWM, UART, WDT
    sys.modules["machine"] = m
    LOG.clear()
    return m
