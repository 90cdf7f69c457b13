"""The UGV link: the agc radio protocol over a serial port, in the manner of python-can.

``UgvLink`` is the small interface the session talks to: ``send_setpoint`` /
``send_stop`` / ``send_config`` / ``send_hello`` out, ``poll()`` for the messages
that came back (TELEMETRY, ACK, HELLO), ``counters``, ``handshake()`` and
``configure()``.  Frames are built and parsed by the protocol's codec
(``protocol.codec``), the same code the firmware runs; SI values are converted to
wire integers with the scale of each field in ``protocol.messages`` (SI = wire *
10**exp) under the SI names of ``protocol.host`` (``d_mm`` -> ``d``), so no scale
factor is restated here.

Backends:

* ``SerialUgvLink(url, baud)``: anything ``serial.serial_for_url`` opens --
  ``/dev/ttyUSB0``, ``loop://``, ``socket://host:port``, ``spy://...``, and the pty
  path of the simulator's firmware process (``ground.infra.sil.FirmwareProcess.port``).
  A port that cannot be opened is one ``LinkError`` saying what to check.
* ``open_ugv_link(url, baud)``: the same, by URL.

The handshake sends our HELLO and waits for the board's.  A board of another
protocol major version or message set (fingerprint), or one that flags itself as
refusing, raises ``ProtocolMismatch`` telling the user to reflash it with
``agc flash``; a port that echoes our own HELLO (``loop://``, a loopback plug) and a
silent port are ``LinkError``s.  Waiting uses the wall clock, or -- in the
simulator's lockstep, where the firmware runs only when stepped -- a ``pump``
callable that advances the simulated world and returns the simulated time.

``tap``: an optional ``callable(direction, data)`` seeing every byte string written
("tx", one frame) and read ("rx", as received): the session records it.

Signing (protocol/SPEC.md section 7): ``use_key(key, link=0)`` makes every frame sent
signed (a truncated HMAC-SHA256 tag and a strictly increasing timestamp, as MAVLink 2
signs).  The handshake then insists on a board that has a key (``HS_KEYED``) and,
without a key, on one that has none; every HELLO of the board moves the timestamp past
its ``sign_floor_s``, so a board that reset is not locked out.  ``key_id`` (8 hex digits
of the key's SHA-256) names the key in records; the key itself is never recorded.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable

from ground.errors import LinkError, ProtocolMismatch
from protocol import messages as pm
from protocol.codec import Decoder, Encoder
from protocol.host import SI_FIELDS
from protocol.sign import Signer

Pump = Callable[[], float]

# Per message: (SI name, exp) of each field in wire order, from the protocol's own table
# (``protocol.host.SI_FIELDS``: the wire name without its unit suffix, d_mm -> d).
_FIELDS: dict[int, tuple[tuple[str, int], ...]] = {
    mid: tuple((f[0], f[3]) for f in spec) for mid, spec in SI_FIELDS.items()
}
_SCALE: dict[int, tuple[float, ...]] = {
    mid: tuple(10.0 ** f[3] for f in spec) for mid, spec in SI_FIELDS.items()
}


def to_wire(msg_id: int, **si: float) -> list[int]:
    """Wire integers (field order) of SI values given by SI field name (m, rad, s ...).

    ``to_wire(SETPOINT, d=1.5, alpha=0.1)`` -> [1500, 1000, 0, 0].  Missing fields
    are 0; the codec saturates out-of-range values (never wraps them).
    """
    names = _FIELDS[msg_id]
    scale = _SCALE[msg_id]
    out = [0] * len(names)
    for i, (name, exp) in enumerate(names):
        v = si.pop(name, None)
        if v is None:
            continue
        out[i] = int(round(v / scale[i])) if exp else int(round(v))
    if si:
        raise ValueError(f"{pm.NAMES[msg_id]} has no field(s) {sorted(si)}")
    return out


def to_si(msg_id: int, values: list[int] | tuple[int, ...], n: int | None = None) -> dict[str, float]:
    """{SI field name: SI value} of a message's wire integers (see ``to_wire``)."""
    names = _FIELDS[msg_id]
    scale = _SCALE[msg_id]
    k = len(names) if n is None else min(n, len(names))
    return {names[i][0]: (values[i] * scale[i] if names[i][1] else values[i]) for i in range(k)}


@dataclass(frozen=True)
class UgvMessage:
    """One message from the board: ``name``, ``msg_id``, ``seq``, ``values`` (wire ints)
    and ``fields`` (SI values keyed by wire field name, see ``to_si``)."""

    name: str
    msg_id: int
    seq: int
    values: tuple[int, ...]
    fields: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PeerInfo:
    """What the board's HELLO said."""

    major: int
    minor: int
    fingerprint: int
    software: tuple[int, int, int]
    role: int
    status: int
    sign_floor_s: int = 0

    @property
    def keyed(self) -> bool:
        """The board has a link key: it obeys motion only from signed frames."""
        return bool(self.status & pm.HS_KEYED)

    @property
    def role_name(self) -> str:
        return {pm.ROLE_GROUND: "ground", pm.ROLE_PICO: "pico", pm.ROLE_ESP32: "esp32",
                pm.ROLE_UNIX: "unix"}.get(self.role, f"role {self.role}")


SOFTWARE_VERSION = (0, 1, 0)


class MessageDecoder:
    """Bytes in, ``UgvMessage`` out: the protocol's ``Decoder`` fed in slices (its buffer
    is bounded) and drained between them.  ``counters``: the decoder's own, by name
    (``ok``, ``crc``, ``version``, ... see ``protocol.messages.COUNTER_NAMES``)."""

    def __init__(self) -> None:
        self.dec = Decoder()

    def decode(self, data: bytes) -> list[UgvMessage]:
        out: list[UgvMessage] = []
        dec = self.dec
        pos = 0
        while pos < len(data):
            k = dec.feed(memoryview(data)[pos:pos + 128])
            pos += k
            while True:
                mid = dec.poll()
                if mid < 0:
                    break
                n = dec.nfields or len(_FIELDS[mid])
                vals = tuple(dec.values[:n])
                out.append(UgvMessage(pm.NAMES[mid], mid, dec.seq, vals, to_si(mid, vals, n)))
            if k == 0:
                break
        return out

    @property
    def counters(self) -> dict[str, int]:
        return {name: self.dec.counters[i] for i, name in enumerate(pm.COUNTER_NAMES)}


class UgvLink(ABC):
    """A link to a UGV board speaking the agc protocol; see the module docstring."""

    name = "ugv"

    def __init__(self) -> None:
        self._enc = Encoder()
        self._rx = MessageDecoder()
        self._dec = self._rx.dec
        self.tap: Callable[[str, bytes], None] | None = None
        self.tx_counts: dict[str, int] = {}
        self.rx_counts: dict[str, int] = {}
        self.bytes_tx = 0
        self.bytes_rx = 0
        self.peer: PeerInfo | None = None
        self.last_telemetry: UgvMessage | None = None
        self.last_ack: UgvMessage | None = None
        self.closed = False
        self.signer: Signer | None = None
        self.key_id: str | None = None

    def use_key(self, key: bytes, link: int = 0) -> None:
        """Sign every frame from now on with this 32-byte link key (see the module docstring)."""
        import hashlib

        self.signer = Signer(key, link)
        self.key_id = hashlib.sha256(key).hexdigest()[:8]

    # -- a backend implements these ----------------------------------------------------
    @abstractmethod
    def _write(self, data: bytes) -> None:
        """Write one frame."""

    @abstractmethod
    def _read(self) -> bytes:
        """Return the bytes received so far (b"" when none), without blocking."""

    def _close(self) -> None:
        """Release the port."""

    def describe(self) -> str:
        return self.name

    # -- sending -----------------------------------------------------------------------
    def send(self, msg_id: int, values: list[int] | tuple[int, ...]) -> bytes:
        """Encode and send one message of wire integers; return the frame sent."""
        if self.closed:
            raise LinkError(f"the UGV link {self.describe()} is closed")
        n = self._enc.encode(msg_id, values)
        if n == 0:
            raise ValueError(f"unknown message id {msg_id}")
        sg = self.signer
        if sg is not None:
            n = self._enc.sign(n, sg.auth, sg.link, sg.next_ts())
        data = bytes(self._enc.buf[:n])
        self._write(data)
        self.bytes_tx += n
        name = pm.NAMES[msg_id]
        self.tx_counts[name] = self.tx_counts.get(name, 0) + 1
        if self.tap is not None:
            self.tap("tx", data)
        return data

    def send_setpoint(self, d: float, alpha: float, wp_id: int, flags: int = 0) -> bytes:
        """SETPOINT: distance ``d`` (m) and steering angle ``alpha`` (rad) to waypoint ``wp_id``."""
        return self.send(pm.SETPOINT, to_wire(pm.SETPOINT, d=d, alpha=alpha,
                                              wp_id=wp_id, flags=flags))

    def send_stop(self, mode: int = pm.STOP_NOW) -> bytes:
        """STOP (``STOP_NOW``, ``STOP_ESTOP`` latching, ``STOP_RELEASE``)."""
        return self.send(pm.STOP, (mode,))

    def send_config(self, k: float, l: float, vmax: float, accel: float = 0.0,
                    timeout: float = 0.1, telem_hz: float = 10.0) -> bytes:
        """CONFIG: K (1/s), L (m), wheel limit vmax (m/s), slew accel (m/s^2, 0 = none),
        link timeout (s) and telemetry rate (Hz)."""
        self._last_config = to_wire(pm.CONFIG, k=k, l=l, vmax=vmax, accel=accel,
                                    timeout=timeout, telem_hz=telem_hz)
        return self.send(pm.CONFIG, self._last_config)

    def send_hello(self) -> bytes:
        """HELLO as the ground station."""
        return self.send(pm.HELLO, (pm.PROTOCOL_MAJOR, pm.PROTOCOL_MINOR, pm.FINGERPRINT,
                                    SOFTWARE_VERSION[0], SOFTWARE_VERSION[1],
                                    SOFTWARE_VERSION[2], pm.ROLE_GROUND, 0, 0))

    # -- receiving ---------------------------------------------------------------------
    def poll(self) -> list[UgvMessage]:
        """Decode everything received so far; return the messages in order."""
        data = self._read()
        out: list[UgvMessage] = []
        if not data:
            return out
        self.bytes_rx += len(data)
        if self.tap is not None:
            self.tap("rx", data)
        for msg in self._rx.decode(data):
            self.rx_counts[msg.name] = self.rx_counts.get(msg.name, 0) + 1
            if msg.msg_id == pm.TELEMETRY:
                self.last_telemetry = msg
            elif msg.msg_id == pm.ACK:
                self.last_ack = msg
            elif msg.msg_id == pm.HELLO:
                self._check_hello(msg)
            out.append(msg)
        return out

    @property
    def counters(self) -> dict[str, int]:
        """Frames sent/received per message, bytes, and the decoder's reject counters."""
        c = {f"tx_{k}": v for k, v in self.tx_counts.items()}
        c.update({f"rx_{k}": v for k, v in self.rx_counts.items()})
        c["bytes_tx"] = self.bytes_tx
        c["bytes_rx"] = self.bytes_rx
        c.update({f"dec_{k}": v for k, v in self._rx.counters.items()})
        return c

    def board_rejections(self) -> dict[str, int]:
        """The board's own signed-link counters from its last TELEMETRY (mod 65536)."""
        t = self.last_telemetry
        if t is None or len(t.values) < 15:
            return {}
        return {"forged": t.values[12], "replayed": t.values[13], "unsigned": t.values[14]}

    # -- handshake and configuration -----------------------------------------------------
    def _check_hello(self, msg: UgvMessage) -> None:
        v = msg.values
        info = PeerInfo(v[0], v[1], v[2], (v[3], v[4], v[5]), v[6], v[7],
                        v[8] if len(v) > 8 else 0)
        if info.role == pm.ROLE_GROUND:
            raise LinkError(
                f"{self.describe()} echoes our own frames back (a loopback such as loop:// "
                "or a looped cable): connect the UGV board's serial port instead")
        if info.major != pm.PROTOCOL_MAJOR or info.fingerprint != pm.FINGERPRINT:
            raise ProtocolMismatch(
                f"the UGV board on {self.describe()} speaks protocol {info.major}.{info.minor} "
                f"(message set {info.fingerprint:#010x}); this ground station speaks "
                f"{pm.PROTOCOL_MAJOR}.{pm.PROTOCOL_MINOR} ({pm.FINGERPRINT:#010x}): reflash the "
                f"board with `agc flash` so both sides run the same protocol")
        if self.signer is not None and not info.keyed:
            raise LinkError(
                f"the UGV board on {self.describe()} has no link key, so it cannot check signed "
                "frames: install this key on it with `agc flash --key FILE`, or run without --key")
        if self.signer is None and info.keyed:
            raise LinkError(
                f"the UGV board on {self.describe()} has a link key and obeys only signed frames: "
                "give its key file with --key (made by `agc keygen`)")
        if self.signer is not None:
            self.signer.jump(info.sign_floor_s)
        if info.status & pm.HS_REFUSING:
            raise ProtocolMismatch(
                f"the UGV board on {self.describe()} refuses to drive (it saw frames of another "
                "protocol version): reflash the board with `agc flash`, then reset it")
        self.peer = info

    def _wait(self, done: Callable[[], bool], timeout: float, pump: Pump | None) -> bool:
        if pump is None:
            deadline = time.monotonic() + timeout
            while True:
                self.poll()
                if done():
                    return True
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.002)
        t0 = pump()
        while True:
            self.poll()
            if done():
                return True
            if pump() - t0 >= timeout:
                self.poll()
                return done()

    def handshake(self, timeout: float = 2.0, pump: Pump | None = None,
                  retries: int = 3) -> PeerInfo:
        """Exchange HELLOs; return the board's ``PeerInfo`` (see the module docstring)."""
        self.peer = None
        for _ in range(max(1, retries)):
            self.send_hello()
            if self._wait(lambda: self.peer is not None, timeout / max(1, retries), pump):
                assert self.peer is not None
                return self.peer
        c = self._dec.counters
        where = self.describe()
        if c[pm.C_VERSION]:
            raise ProtocolMismatch(
                f"the UGV board on {where} sends frames of another protocol major version: "
                "reflash it with `agc flash` so both sides run the same protocol")
        if c[pm.C_CRC] and not c[pm.C_OK]:
            raise ProtocolMismatch(
                f"every frame from {where} fails its check (another message set, or a wrong "
                "baud rate): check --baud, or reflash the board with `agc flash`")
        if self.bytes_rx == 0:
            raise LinkError(
                f"no answer from the UGV board on {where} within {timeout:g} s: is it powered, "
                "is the firmware running (`agc flash`), is the baud rate right?")
        raise LinkError(f"the UGV board on {where} did not answer HELLO within {timeout:g} s "
                        f"(received {self.bytes_rx} bytes of other frames): reset the board")

    def configure(self, k: float, l: float, vmax: float, accel: float = 0.0,
                  timeout: float = 0.1, telem_hz: float = 10.0, *, wait: float = 2.0,
                  pump: Pump | None = None) -> dict[str, float]:
        """Send CONFIG and wait for its ACK; return the configuration the board applied
        (SI, keyed by SI field name: k, l, vmax, accel, timeout, telem_hz).  A refused or out-of-range CONFIG is a LinkError."""
        self.last_ack = None
        self.send_config(k, l, vmax, accel, timeout, telem_hz)
        ok = self._wait(lambda: self.last_ack is not None
                        and self.last_ack.values[0] == pm.CONFIG, wait, pump)
        if not ok or self.last_ack is None:
            raise LinkError(f"the UGV board on {self.describe()} did not acknowledge CONFIG "
                            f"within {wait:g} s: reset the board and retry")
        ack = self.last_ack
        result, bad = ack.values[1], ack.values[2]
        if result != pm.ACK_OK:
            sent = to_si(pm.CONFIG, self._last_config)
            names = [n for n, _ in _FIELDS[pm.CONFIG]]
            what = (f"{names[bad]} = {sent[names[bad]]:g}" if 0 <= bad < len(names)
                    else "a field")
            if result == pm.ACK_RANGE:
                raise LinkError(f"the UGV board rejected CONFIG: {what} is out of the board's "
                                "range; check the gains and limits (scenario or config)")
            raise LinkError("the UGV board refused CONFIG (emergency stop latched or protocol "
                            "mismatch): release the stop or reflash the board with `agc flash`")
        return {k_: v for k_, v in list(ack.fields.items())[3:]}

    def close(self) -> None:
        """Close the port (idempotent)."""
        if not self.closed:
            self.closed = True
            self._close()

    def __enter__(self) -> "UgvLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialUgvLink(UgvLink):
    """The UGV link over ``serial.serial_for_url(url, baudrate=baud)``.

    ``url``: ``/dev/ttyUSB0``, ``COM3``, ``loop://``, ``socket://host:port``,
    ``spy:///dev/ttyUSB0?file=traffic.txt`` (a hex dump of the traffic), or a pty path.  ``baud``: the radio's UART rate
    (the paper's ZigBee modules: 9600).
    """

    name = "serial"

    def __init__(self, url: str, baud: int = 9600):
        super().__init__()
        import serial

        self.url = url
        self.baud = baud
        try:
            self._ser = serial.serial_for_url(url, baudrate=baud, timeout=0,
                                              write_timeout=2.0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkError(
                f"cannot open the UGV link {url!r}: {exc}. Give the board's serial port "
                "(e.g. /dev/ttyUSB0 or /dev/ttyACM0; see `ls /dev/tty*`), socket://HOST:PORT, "
                "or loop:// to try without a board") from None

    def describe(self) -> str:
        return self.url

    def _write(self, data: bytes) -> None:
        import serial

        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"writing to the UGV link {self.url!r} failed: {exc}; "
                            "is the board still connected?") from None

    def _read(self) -> bytes:
        import serial

        try:
            # One ioctl when nothing came (most control ticks), instead of select + read.
            n = self._ser.in_waiting
            return self._ser.read(max(n, 4096)) if n else b""
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"reading the UGV link {self.url!r} failed: {exc}; "
                            "is the board still connected?") from None

    def _close(self) -> None:
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing a dead port must not mask the real error
            pass


def open_ugv_link(url: str, baud: int = 9600) -> UgvLink:
    """Open a UGV link by URL (see ``SerialUgvLink``)."""
    return SerialUgvLink(url, baud)
