"""An in-process UGV board for runs where the MicroPython interpreter is not the subject.

``InProcessBoard`` runs the firmware's own main loop -- ``firmware/ugv/app.py``'s
``App`` with its decoder, safety state machine, fixed-point law, slew limit, motor
drivers, CONFIG checks and TELEMETRY, imported, not copied -- on CPython, with a byte
queue for its UART and the unix board's recording fakes for its motor outputs.  The
simulator's dynamics-only mode uses it behind ``InProcessUgvLink`` (fast,
deterministic, no MicroPython process); the same firmware in the real interpreter over
a pty is ``ground.infra.sil.FirmwareProcess``, whose ``step``/``WheelOutput`` this mirrors.

``step(t)`` advances the board's clock to ``t`` seconds, running every firmware tick
due (ticks at 0, tick_ms, 2 tick_ms, ... as in the unix board's lockstep mode), and
returns the wheel commands.
"""

from __future__ import annotations

from ground.errors import ConfigError
from ground.infra.firmware_files import load_firmware_module
from ground.links.ugv import UgvLink
from ground.infra.sil import WheelOutput
from protocol import messages as pm


class _QueueUart:
    """A UART as the firmware sees it (``readinto`` -> n or None, ``write``), backed by
    two byte queues."""

    def __init__(self):
        self.rx = bytearray()
        self.tx = bytearray()

    def readinto(self, buf) -> int | None:
        n = min(len(buf), len(self.rx))
        if not n:
            return None
        buf[:n] = self.rx[:n]
        del self.rx[:n]
        return n

    def write(self, buf) -> int:
        self.tx += bytes(buf)
        return len(buf)


class InProcessBoard:
    """The firmware's ``App`` on CPython (see the module docstring).

    ``config``: overrides of the firmware's defaults in its own keys and wire units
    (``firmware/ugv/config.py``: k_e4, l_mm, vmax_mm_s, accel_mm_s2, timeout_ms,
    telem_hz, track_mm, ...); a bad one is a ``ConfigError``.
    """

    def __init__(self, config: dict | None = None, key: bytes | None = None):
        cfg_mod = load_firmware_module("config")
        app_mod = load_firmware_module("app")
        hw = load_firmware_module("hw")
        unixhw = load_firmware_module("unixhw")
        board = load_firmware_module("boards.unix")
        try:
            cfg = cfg_mod.merged(config or {})
        except ValueError as exc:
            raise ConfigError(f"firmware config: {exc}") from None
        self.config = cfg
        self.uart = _QueueUart()
        left, right = hw.motors(board, cfg, unixhw.SimPWM, unixhw.SimPin)
        auth = None
        self.persisted: list[int] = []  # the reserves the board would have written to sign.hw
        if key is not None:
            from protocol.sign import Auth

            auth = Auth(key)
        self.app = app_mod.App(cfg, board.ROLE, self.uart, left, right, auth=auth,
                               persist=self.persisted.append)
        self.app.send_hello()  # as runner.start does at boot
        self._tick_ms = int(cfg["tick_ms"])
        self._next_ms = 0

    def feed(self, data: bytes) -> None:
        """Bytes from the ground (as if they arrived on the UART)."""
        self.uart.rx += data

    def read(self) -> bytes:
        """Bytes the board has sent since the last call."""
        out = bytes(self.uart.tx)
        self.uart.tx.clear()
        return out

    def step(self, t_s: float) -> WheelOutput:
        """Advance the board's clock to ``t_s`` seconds; return its wheel commands."""
        t_ms = int(round(t_s * 1000.0))
        a = self.app
        while self._next_ms <= t_ms:
            a.tick(self._next_ms & 0x3FFFFFFF)
            self._next_ms += self._tick_ms
        return WheelOutput(a.left_mm_s, a.right_mm_s, a.left_duty / 10000.0,
                           a.right_duty / 10000.0, a.safety.state)

    def close(self) -> None:
        self.app.left.stop()
        self.app.right.stop()


class InProcessUgvLink(UgvLink):
    """A ``UgvLink`` whose peer is an in-process board (``InProcessBoard``): real
    frames, no port."""

    name = "inprocess"

    def __init__(self, board: InProcessBoard):
        super().__init__()
        self.board = board

    def describe(self) -> str:
        return "the in-process board"

    def _write(self, data: bytes) -> None:
        self.board.feed(data)

    def _read(self) -> bytes:
        return self.board.read()
