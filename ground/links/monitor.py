"""Link tools for the UGV radio: watch both directions live, and HELLO round trips.

``Direction``: one direction's decoder (``ground.links.ugv.MessageDecoder``, the
protocol's own codec) with what a person debugging a radio wants: frames per message
and their rates, rejected frames by reason (the codec's counters: crc, version,
unknown, length, seq_gap, skipped bytes, overrun), bytes, the last TELEMETRY.

``Monitor(port, relay=None)`` decodes the radio in both directions:

* **relay** (``relay`` = a pyserial URL, or ``"pty"``: a new pseudo-terminal whose path
  ``relay_port`` the ground station is pointed at): the monitor sits in the middle,
  forwarding every byte unchanged both ways, and decodes each direction on its own --
  ground -> UGV (what arrives on the relay side) and UGV -> ground (what arrives on
  ``port``);
* **listen** (no relay): it only reads ``port`` -- e.g. a third radio module on the
  link's channel, which hears both sides -- and files each decoded frame under the
  direction its message goes (SETPOINT, STOP, CONFIG and the ground's HELLO go to the
  UGV; TELEMETRY, ACK and the board's HELLO come from it); bytes that do not decode
  cannot be told apart: bytes and rejected frames are reported for both together.

``ping(link, count, interval_s, timeout_s)`` sends HELLO ``count`` times and times each
answer (the board's HELLO): round trip times in seconds, None for a lost one.
"""

from __future__ import annotations

import os
import time
import tty
from typing import Any

from ground.errors import LinkError
from ground.links.ugv import MessageDecoder, PeerInfo, UgvLink, UgvMessage
from protocol import messages as pm

TO_UGV, FROM_UGV = "ground->ugv", "ugv->ground"
_TO_UGV_IDS = {pm.SETPOINT, pm.STOP, pm.CONFIG}
STATE_NAMES = {pm.ST_IDLE: "IDLE", pm.ST_DRIVING: "DRIVING", pm.ST_FAILSAFE: "FAILSAFE",
               pm.ST_ESTOP: "ESTOP", pm.ST_ERROR: "ERROR"}


def direction_of(msg: UgvMessage) -> str:
    """Which way a decoded message goes (see the module docstring)."""
    if msg.msg_id in _TO_UGV_IDS:
        return TO_UGV
    if msg.msg_id == pm.HELLO:
        return TO_UGV if msg.values[6] == pm.ROLE_GROUND else FROM_UGV
    return FROM_UGV


class Direction:
    """Counts of one direction of the link; ``rates(now)`` per message (frames/s)."""

    def __init__(self, name: str, t0: float):
        self.name = name
        self.t0 = t0
        self.decoder = MessageDecoder()
        self.counts: dict[str, int] = {}
        self.bytes = 0
        self.last_telemetry: UgvMessage | None = None
        self.last_hello: PeerInfo | None = None

    def take(self, msg: UgvMessage) -> None:
        self.counts[msg.name] = self.counts.get(msg.name, 0) + 1
        if msg.msg_id == pm.TELEMETRY:
            self.last_telemetry = msg
        elif msg.msg_id == pm.HELLO:
            v = msg.values
            self.last_hello = PeerInfo(v[0], v[1], v[2], (v[3], v[4], v[5]), v[6], v[7])

    def rates(self, now: float) -> dict[str, float]:
        span = max(now - self.t0, 1e-9)
        return {k: v / span for k, v in self.counts.items()}

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected frames (and dropped bytes) by reason, the codec's counters but ``ok``."""
        c = self.decoder.counters
        return {k: v for k, v in c.items() if k != "ok"}

    def summary(self, now: float) -> str:
        rates = self.rates(now)
        msgs = ", ".join(f"{k} {self.counts[k]} ({rates[k]:.1f}/s)" for k in sorted(self.counts)) \
            or "no frames"
        bad = ", ".join(f"{k} {v}" for k, v in self.rejected.items() if v) or "none"
        return f"{self.name}: {msgs}; {self.bytes} bytes; rejected: {bad}"


def telemetry_text(msg: UgvMessage | None) -> str:
    """One line of a TELEMETRY: state, wheel speeds (m/s), counters, loop time."""
    if msg is None:
        return "last TELEMETRY: none yet"
    f = msg.fields
    state = STATE_NAMES.get(int(f["state"]), str(f["state"]))
    return (f"last TELEMETRY: state {state}, flags {int(f['flags']):#04x}, wp {int(f['wp_id'])}, "
            f"left {f['left']:+.3f} m/s, right {f['right']:+.3f} m/s, board rx ok {int(f['rx_ok'])} "
            f"crc {int(f['rx_crc'])} version {int(f['rx_version'])}, "
            f"loop {f['loop'] * 1e3:.2f} ms")


def _open(url: str, baud: int):
    import serial

    try:
        return serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=2.0)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise LinkError(f"cannot open {url!r}: {exc}. Give a serial port (/dev/ttyUSB0), "
                        "socket://HOST:PORT or another pyserial URL") from None


class Monitor:
    """See the module docstring.  ``step()`` moves and decodes what arrived; ``close()``."""

    def __init__(self, port: str, relay: str | None = None, baud: int = 9600,
                 clock=time.monotonic):
        self.clock = clock
        self.t0 = clock()
        self.port_url = port
        self.port = _open(port, baud)
        self.relay_port: str | None = None
        self._relay = None
        self._pty: tuple[int, int] | None = None
        try:
            if relay == "pty":
                master, slave = os.openpty()
                tty.setraw(slave)
                os.set_blocking(master, False)
                self._pty = (master, slave)
                self.relay_port = os.ttyname(slave)
            elif relay is not None:
                self._relay = _open(relay, baud)
                self.relay_port = relay
        except BaseException:
            self.close()
            raise
        self.to_ugv = Direction(TO_UGV, self.t0)
        self.from_ugv = Direction(FROM_UGV, self.t0)
        self.listening = relay is None
        self._mixed = MessageDecoder() if self.listening else None

    # -- the relay side's bytes ----------------------------------------------------------
    def _relay_read(self) -> bytes:
        if self._pty is not None:
            try:
                return os.read(self._pty[0], 4096)
            except BlockingIOError:
                return b""
            except OSError:  # no process has the slave open (yet)
                return b""
        if self._relay is not None:
            n = self._relay.in_waiting
            return self._relay.read(n) if n else b""
        return b""

    def _relay_write(self, data: bytes) -> None:
        if self._pty is not None:
            view = memoryview(data)
            while view:
                try:
                    view = view[os.write(self._pty[0], view):]
                except BlockingIOError:
                    time.sleep(0.001)
        elif self._relay is not None:
            self._relay.write(data)

    def step(self) -> int:
        """Forward and decode what arrived on either side; return the bytes seen."""
        n = self.port.in_waiting
        up = self.port.read(n) if n else b""
        down = self._relay_read() if not self.listening else b""
        if up:
            if not self.listening:
                self._relay_write(up)
            self._take(up, self.from_ugv)
        if down:
            self.port.write(down)
            self._take(down, self.to_ugv)
        return len(up) + len(down)

    def _take(self, data: bytes, side: Direction) -> None:
        if self._mixed is None:
            side.bytes += len(data)
            for msg in side.decoder.decode(data):
                side.take(msg)
            return
        for msg in self._mixed.decode(data):
            d = self.to_ugv if direction_of(msg) == TO_UGV else self.from_ugv
            d.take(msg)
        self.from_ugv.bytes += len(data)  # listening: all bytes arrive on the one port

    def report(self) -> list[str]:
        """The status lines: each direction, rejected frames, the last TELEMETRY."""
        now = self.clock()
        lines = [f"{now - self.t0:7.1f} s"]
        if self._mixed is None:
            lines += ["  " + self.to_ugv.summary(now), "  " + self.from_ugv.summary(now)]
        else:
            for d in (self.to_ugv, self.from_ugv):
                rates = d.rates(now)
                msgs = ", ".join(f"{k} {d.counts[k]} ({rates[k]:.1f}/s)"
                                 for k in sorted(d.counts)) or "no frames"
                lines.append(f"  {d.name}: {msgs}")
            bad = ", ".join(f"{k} {v}" for k, v in self._mixed.counters.items()
                            if k != "ok" and v) or "none"
            lines.append(f"  both directions (listening on one port): {self.from_ugv.bytes} "
                         f"bytes; rejected: {bad}")
        lines.append("  " + telemetry_text(self.from_ugv.last_telemetry))
        return lines

    def close(self) -> None:
        for s in (self.port, self._relay):
            if s is not None:
                try:
                    s.close()
                except Exception:  # noqa: BLE001
                    pass
        if self._pty is not None:
            for fd in self._pty:
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._pty = None

    def __enter__(self) -> "Monitor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def ping(link: UgvLink, count: int = 10, interval_s: float = 0.2,
         timeout_s: float = 1.0) -> list[float | None]:
    """HELLO round trips (s) on ``link``; None for a HELLO that got no answer in time.

    A board of another protocol version answers too, and raises ``ProtocolMismatch``
    (from ``UgvLink``'s HELLO check) with what to do."""
    out: list[float | None] = []
    for i in range(count):
        link.poll()  # drop what came before (TELEMETRY) so the answer is ours
        link.peer = None
        t0 = time.perf_counter()
        link.send_hello()
        deadline = t0 + timeout_s
        rtt = None
        while time.perf_counter() < deadline:
            link.poll()
            if link.peer is not None:
                rtt = time.perf_counter() - t0
                break
            time.sleep(0.0002)
        out.append(rtt)
        if i + 1 < count:
            time.sleep(max(0.0, interval_s - (time.perf_counter() - t0)))
    return out
