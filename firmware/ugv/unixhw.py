"""Hardware of the unix board: a UART on an inherited pty file descriptor, recording fakes.

``FdUart(fd)`` reads and writes a pty master (opened non-blocking by the parent, see
``ground/infra/sil.py``): ``readinto(buf)`` returns the byte count or None like
``machine.UART``; ``write`` drops what the pty cannot take (like a UART with nobody
listening).  ``PtyUart(path)`` opens a pty slave by path instead.  ``SimPWM`` and ``SimPin`` record what the motor drivers set, so the
outputs are data; ``SimWDT`` counts feeds.  Used only by ``unix_main.py`` and tests.
"""


class FdUart:
    def __init__(self, fd):
        self.f = open(fd, "r+b")
        self.dropped = 0

    def readinto(self, buf):
        try:
            return self.f.readinto(buf)
        except OSError:  # EAGAIN on some builds instead of None, EIO with no peer
            return None

    def write(self, buf):
        try:
            n = self.f.write(buf)
        except OSError:
            n = 0
        if n is None:
            n = 0
        if n < len(buf):
            self.dropped += len(buf) - n
        return n


class PtyUart(FdUart):
    """The slave side of a pty opened by path (e.g. one end of ``socat pty,raw pty,raw``):
    raw mode with VMIN = VTIME = 0, so ``readinto`` returns at once with what is there."""

    def __init__(self, path):
        import termios

        FdUart.__init__(self, path)  # open() takes a path as well as a descriptor
        fd = self.f.fileno()
        termios.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[6][6] = 0  # VMIN
        attrs[6][5] = 0  # VTIME
        termios.tcsetattr(fd, termios.TCSANOW, attrs)

    def readinto(self, buf):
        n = FdUart.readinto(self, buf)
        return n if n else None


class SimPWM:
    def __init__(self, pin):
        self.pin = pin
        self.hz = 0
        self.duty = 0

    def freq(self, hz=None):
        if hz is None:
            return self.hz
        self.hz = hz

    def duty_u16(self, v=None):
        if v is None:
            return self.duty
        self.duty = v


class SimPin:
    def __init__(self, pin):
        self.pin = pin
        self.v = 0

    def value(self, v=None):
        if v is None:
            return self.v
        self.v = v


class SimWDT:
    def __init__(self, timeout=0):
        self.timeout = timeout
        self.feeds = 0

    def feed(self):
        self.feeds += 1
