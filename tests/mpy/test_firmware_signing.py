"""The board's signed link, on MicroPython (tools/mpytest.py) and CPython alike.

Boards are started the way a real one boots (``runner.start`` reading ``sign.key`` and
``sign.hw`` from files), fed frames signed with ``Encoder.sign`` and judged by what
they do with their wheels and what they answer: forged, replayed, reordered-old and
unsigned motion is never obeyed; the replay guard survives a reset; the flash is
written about once a minute of signed driving, not per frame.

Portable to any port and a board's heap: each board's files go in a folder of the
current directory (a board's flash root, the runner's scratch directory, pytest's
tmp_path), named by a counter, not a random source or ``/tmp``; the UART's transmit side
is read and emptied by the test as a ground station would, never left to grow.
"""

import os
import sys

_here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
for _p in (_here + "/../..", _here + "/../../firmware/ugv"):
    if _p not in sys.path:
        sys.path.append(_p)

import hw  # noqa: E402
import runner  # noqa: E402
import unixhw  # noqa: E402
from boards import unix as board  # noqa: E402
from protocol import messages as pm  # noqa: E402
from protocol.codec import Decoder, Encoder, crc16  # noqa: E402
from protocol.sign import Auth, WINDOW_TS  # noqa: E402

KEY = bytes([(7 * i + 3) & 0xFF for i in range(32)])
TS0 = 376000000 * 100000  # late 2026, 10 us units since 2015


class QueueUart:
    def __init__(self):
        self.rx = bytearray()
        self.tx = bytearray()

    def readinto(self, buf):
        n = len(self.rx)
        if n == 0:
            return None
        if n > len(buf):
            n = len(buf)
        i = 0
        while i < n:
            buf[i] = self.rx[i]
            i += 1
        self.rx = self.rx[n:]
        return n

    def write(self, buf):
        self.tx.extend(bytes(buf))
        return len(buf)


_made = [0]


def _folder():
    """A new, empty folder ``agc-sign-N`` in the current directory (a leftover of an
    earlier run in the same place is emptied: these are the test's own files)."""
    _made[0] += 1
    d = "agc-sign-%d" % _made[0]
    try:
        os.mkdir(d)
    except OSError:  # exists
        for name in os.listdir(d):
            os.remove(d + "/" + name)
    return d


def _write(path, text):
    f = open(path, "w")
    f.write(text)
    f.close()


def _exists(path):
    try:
        os.stat(path)
        return True
    except OSError:
        return False


def _make_hw(board_, cfg):
    left, right = hw.motors(board_, cfg, unixhw.SimPWM, unixhw.SimPin)
    return QueueUart(), left, right, None


class Ground:
    """A signing ground station: its own encoder, key and clock (ts in 10 us units)."""

    def __init__(self, key=KEY, link=0):
        self.enc = Encoder()
        self.auth = Auth(key)
        self.link = link
        self.ts = TS0

    def frame(self, mid, values, ts=None, signed=True):
        n = self.enc.encode(mid, values)
        if signed:
            if ts is None:
                self.ts += 2000  # 20 ms later
                ts = self.ts
            n = self.enc.sign(n, self.auth, self.link, ts)
        return bytes(self.enc.buf[:n])

    def sp(self, d_mm=1000, **kw):
        return self.frame(pm.SETPOINT, [d_mm, 0, 1, 0], **kw)


def boot(folder, saves=None):
    """A board started from folder's sign.key / sign.hw, as runner.start boots one."""
    a = runner.start(board, folder + "/config.json", _make_hw, folder + "/sign.key", folder + "/sign.hw")
    if saves is not None:
        inner = a.persist

        def counting(ts):
            saves.append(ts)
            inner(ts)

        a.persist = counting
    a.uart.tx = bytearray()
    return a


def keyed_board(saves=None):
    d = _folder()
    _write(d + "/sign.key", KEY.hex() + "\n")
    return d, boot(d, saves)


def moving(a):
    return a.left_mm_s != 0 or a.right_mm_s != 0 or a.left.a.duty != 0 or a.left.b.duty != 0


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


def test_signed_setpoints_drive_and_unsigned_ones_do_not():
    d, a = keyed_board()
    g = Ground()
    a.uart.rx += g.sp(signed=False)
    a.tick(0)
    assert not moving(a) and a.unsigned == 1
    a.uart.rx += g.sp()
    a.tick(10)
    assert moving(a) and a.safety.state == pm.ST_DRIVING


def test_forged_replayed_and_reordered_frames_are_dropped_and_counted():
    d, a = keyed_board()
    g = Ground()
    first = g.sp()
    a.uart.rx += first
    a.tick(0)
    assert moving(a)
    newer = g.sp()
    older = g.sp(ts=g.ts - 1000)  # authentic, but older than `newer`
    a.uart.rx += newer + older
    a.tick(10)
    a.uart.rx += g.frame(pm.STOP, [pm.STOP_NOW])
    a.tick(20)
    assert not moving(a)
    t = 30
    for fr in (first, newer, older):  # replays of everything seen
        a.uart.rx += fr
        a.tick(t)
        t += 10
        assert not moving(a)
    forged = bytearray(g.sp())
    forged[6] ^= 0x40  # change d; the forger cannot make the tag, only the CRC
    c = crc16(forged, 1, len(forged) - 2)
    c = crc16(bytes([pm.CRC_EXTRA[pm.SETPOINT]]), 0, 1, c)
    forged[-2] = c & 0xFF
    forged[-1] = c >> 8
    a.uart.rx += bytes(forged)
    a.tick(t)
    other = Ground(key=bytes(32)).sp()
    a.uart.rx += other
    a.tick(t + 10)
    assert not moving(a)
    c = a.dec.counters
    assert c[pm.C_REPLAY] == 4 and c[pm.C_BADSIG] == 2
    a.send_telemetry()
    tel = [v for m, v in replies(a) if m == pm.TELEMETRY][-1]
    assert tel[12] == 2 and tel[13] == 4


def test_unsigned_stop_and_estop_are_obeyed_but_release_needs_a_signature():
    d, a = keyed_board()
    g = Ground()
    a.uart.rx += g.sp()
    a.tick(0)
    a.uart.rx += g.frame(pm.STOP, [pm.STOP_ESTOP], signed=False)
    a.tick(10)
    assert a.safety.state == pm.ST_ESTOP and not moving(a)
    a.uart.rx += g.frame(pm.STOP, [pm.STOP_RELEASE], signed=False)
    a.tick(20)
    assert a.safety.state == pm.ST_ESTOP and a.unsigned == 1
    a.uart.rx += g.frame(pm.STOP, [pm.STOP_RELEASE])
    a.uart.rx += g.sp()
    a.tick(30)
    assert a.safety.state == pm.ST_DRIVING and moving(a)


def test_an_unsigned_hello_is_answered_and_may_refuse_but_never_lift_a_refusal():
    d, a = keyed_board()
    g = Ground()
    ours = [pm.PROTOCOL_MAJOR, pm.PROTOCOL_MINOR, pm.FINGERPRINT, 0, 1, 0, pm.ROLE_GROUND, 0, 0]
    a.uart.rx += g.frame(pm.HELLO, ours, signed=False)
    a.tick(0)
    h = [v for m, v in replies(a) if m == pm.HELLO]
    assert len(h) == 1 and h[0][7] & pm.HS_KEYED
    a.uart.rx += g.frame(pm.HELLO, [2] + ours[1:], signed=False)  # "major 2": refuse
    a.tick(10)
    assert a.safety.refusing
    a.uart.rx += g.frame(pm.HELLO, ours, signed=False)
    a.tick(20)
    assert a.safety.refusing
    a.uart.rx += g.frame(pm.HELLO, ours)
    a.uart.rx += g.sp()
    a.tick(30)
    assert not a.safety.refusing and moving(a)


def test_the_replay_guard_survives_a_reset_and_the_flash_is_written_once_a_minute():
    saves = []
    d, a = keyed_board(saves)
    g = Ground()
    kept = (0, 1500, 3099)  # the frames replayed after the reset: the first, one mid-way, the last
    recorded = []
    t = 0
    for i in range(3100):  # 62 s of SETPOINTs at 50 Hz, timestamps 20 ms apart
        fr = g.sp()
        if i in kept:
            recorded.append(fr)
        a.uart.rx += fr
        a.tick(t)
        a.uart.tx = bytearray()  # the ground reads the board's TELEMETRY as it comes
        t += 10
    assert moving(a)
    assert len(saves) == 2, saves  # at the first frame and once the window was used up
    assert saves[-1] >= g.ts and saves[-1] <= g.ts + WINDOW_TS
    # Reset: a new board from the same files.  Nothing recorded before is obeyed.
    b = boot(d)
    t = 0
    for fr in recorded:
        b.uart.rx += fr
        b.tick(t)
        t += 10
        assert not moving(b)
    assert b.dec.counters[pm.C_REPLAY] == 3
    b.send_hello()
    h = [v for m, v in replies(b) if m == pm.HELLO][-1]
    floor_s = h[8]
    assert floor_s * 100000 >= saves[-1]
    # the ground jumps past the floor it reads in HELLO (what protocol.sign.Signer does)
    b.uart.rx += g.sp(ts=floor_s * 100000 + 1)
    b.tick(t)
    assert moving(b)


def test_a_damaged_high_water_file_stops_the_board_instead_of_forgetting_it():
    d, a = keyed_board()
    _write(d + "/sign.hw", "zz-not-hex\n")
    b = boot(d)
    assert b.safety.state == pm.ST_ERROR
    b.uart.rx += Ground().sp()
    b.tick(0)
    assert not moving(b)


def test_a_board_without_a_key_drops_signed_motion_but_obeys_signed_stop():
    d = _folder()
    a = boot(d)
    g = Ground()
    a.uart.rx += g.sp()
    a.tick(0)
    assert not moving(a) and a.dec.counters[pm.C_BADSIG] == 1
    a.uart.rx += g.sp(signed=False)
    a.tick(10)
    assert moving(a)
    a.uart.rx += g.frame(pm.STOP, [pm.STOP_ESTOP])
    a.tick(20)
    assert a.safety.state == pm.ST_ESTOP
    assert not _exists(d + "/sign.hw")
