"""An in-process UGV board for runs where the firmware is not the subject.

``LawBoard`` is a CPython peer of the UGV link: it decodes the ground's frames with
the protocol codec, drives its wheels with the firmware's own fixed-point law
(``firmware/ugv/law.py``: ``Law`` and the curvature-keeping ``Slew``, imported, not
copied), answers HELLO and CONFIG, applies STOP (now / latching e-stop / release),
stops the wheels when SETPOINTs stop coming for the link timeout (failsafe), and
sends TELEMETRY at its configured rate -- the externally visible behaviour the
protocol contract gives the firmware.  The simulator's dynamics-only mode uses it
behind ``InProcessUgvLink`` (fast, deterministic, no MicroPython process); the real
firmware in the real interpreter is ``ground.sil.FirmwareProcess``.

``step(t)`` advances the board's clock to ``t`` seconds and returns the wheel
commands like ``FirmwareProcess.step`` (``WheelOutput``, speeds in mm/s).

``LawBoard(major=..., fingerprint=..., refusing=...)`` pretends to be a board of
another protocol, for the handshake tests.
"""

from __future__ import annotations

from dataclasses import dataclass

from ground.firmware_files import load_firmware_module
from ground.links.ugv import UgvLink
from protocol import messages as pm
from protocol.codec import Decoder, Encoder


@dataclass(frozen=True)
class WheelOutput:
    """Wheel commands (mm/s, positive forward) and the board state (``ST_*``)."""

    left_mm_s: int
    right_mm_s: int
    left_duty: float
    right_duty: float
    state: int


class LawBoard:
    """The firmware's externally visible behaviour on CPython (see the module docstring).

    ``config``: overrides of the firmware's defaults in its own keys and wire units
    (``firmware/ugv/config.py``: k_e4, l_mm, vmax_mm_s, accel_mm_s2, timeout_ms,
    telem_hz, track_mm; other keys are accepted and ignored).  CONFIG frames are
    range-checked with the firmware's own ``RANGES``.
    """

    def __init__(self, config: dict | None = None, *,
                 major: int = pm.PROTOCOL_MAJOR, fingerprint: int = pm.FINGERPRINT,
                 refusing: bool = False):
        law_mod = load_firmware_module("law")
        cfg_mod = load_firmware_module("config")
        cfg = dict(cfg_mod.DEFAULTS)
        cfg.update(config or {})
        self._wire_keys = tuple(f[0] for f in pm.MESSAGES[pm.CONFIG][1])
        self._ranges = tuple(cfg_mod.RANGES[k] for k in self._wire_keys)
        self.cfg = [int(cfg[k]) for k in self._wire_keys]
        self.track_mm = int(cfg["track_mm"])
        self.law = law_mod.Law(self.cfg[0], self.cfg[1], self.track_mm, self.cfg[2])
        self.slew = law_mod.Slew()
        self.enc = Encoder()
        self.dec = Decoder()
        self.major, self.fingerprint, self.refusing = major, fingerprint, refusing
        self.out = bytearray()
        self.t_ms = 0
        self.last_rx_ms = -10**9
        self.last_tel_ms = -10**9
        self.state = pm.ST_IDLE
        self.estop = False
        self.wp_id = 0
        self.flags = 0
        self.target = (0, 0)
        self.saturated = False
        self.configured = False
        self.timed_out = False

    # -- the serial side ----------------------------------------------------------------
    def feed(self, data: bytes) -> None:
        """Bytes from the ground (as if they arrived on the UART)."""
        pos = 0
        while pos < len(data):
            pos += self.dec.feed(memoryview(data)[pos:pos + 128]) or len(data)
            self._drain()

    def read(self) -> bytes:
        """Bytes the board has sent since the last call."""
        out, self.out = bytes(self.out), bytearray()
        return out

    def _send(self, mid: int, values) -> None:
        n = self.enc.encode(mid, values)
        self.out += self.enc.buf[:n]

    def _drain(self) -> None:
        dec = self.dec
        while True:
            mid = dec.poll()
            if mid < 0:
                return
            v = dec.values
            if mid == pm.HELLO:
                status = (pm.HS_REFUSING if self.refusing else 0) | \
                         (pm.HS_ESTOP if self.estop else 0) | \
                         (pm.HS_CONFIGURED if self.configured else 0)
                self._send(pm.HELLO, (self.major, pm.PROTOCOL_MINOR, self.fingerprint,
                                      0, 1, 0, pm.ROLE_UNIX, status))
            elif mid == pm.CONFIG:
                self._config(list(v[:6]))
            elif mid == pm.STOP:
                mode = v[0]
                if mode == pm.STOP_ESTOP:
                    self.estop = True
                elif mode == pm.STOP_RELEASE:
                    self.estop = False
                self.target = (0, 0)
                self.state = pm.ST_ESTOP if self.estop else pm.ST_IDLE
                self._send(pm.ACK, [pm.STOP, pm.ACK_OK, pm.ACK_NO_FIELD] + self.cfg)
            elif mid == pm.SETPOINT:
                if self.estop or self.refusing:
                    continue
                self.law.compute(v[0], v[1])
                self.target = (self.law.left, self.law.right)
                vm = self.cfg[2]
                self.saturated = max(abs(self.law.left), abs(self.law.right)) >= vm
                self.wp_id, self.flags = v[2], v[3]
                self.last_rx_ms = self.t_ms
                self.state = pm.ST_DRIVING

    def _config(self, vals: list[int]) -> None:
        for i, (lo, hi) in enumerate(self._ranges):
            if not lo <= vals[i] <= hi:
                self._send(pm.ACK, [pm.CONFIG, pm.ACK_RANGE, i] + self.cfg)
                return
        self.cfg = vals
        self.law.configure(vals[0], vals[1], self.track_mm, vals[2])
        self.configured = True
        self._send(pm.ACK, [pm.CONFIG, pm.ACK_OK, pm.ACK_NO_FIELD] + self.cfg)

    # -- the clock ------------------------------------------------------------------------
    def step(self, t_s: float) -> WheelOutput:
        """Advance the board's clock to ``t_s`` seconds; return its wheel commands."""
        t_ms = int(round(t_s * 1000.0))
        dt_ms = max(0, t_ms - self.t_ms)
        self.t_ms = t_ms
        if self.state == pm.ST_DRIVING and t_ms - self.last_rx_ms > self.cfg[4]:
            self.state = pm.ST_FAILSAFE
            self.target = (0, 0)
            self.timed_out = True
        step = self.cfg[3] * dt_ms // 1000 if self.cfg[3] > 0 else 0
        if self.cfg[3] > 0 and step == 0 and dt_ms > 0:
            step = 1
        self.slew.update(self.target[0], self.target[1], step)
        hz = self.cfg[5]
        if hz > 0 and t_ms - self.last_tel_ms >= 1000 // hz:
            self.last_tel_ms = t_ms
            flags = (pm.TF_SATURATED if self.saturated and self.state == pm.ST_DRIVING else 0) \
                | (pm.TF_TIMEOUT if self.timed_out else 0) \
                | (pm.TF_REFUSING if self.refusing else 0)
            self.timed_out = False
            c = self.dec.counters
            self._send(pm.TELEMETRY, (self.state, flags, self.wp_id, self.slew.left,
                                      self.slew.right, c[pm.C_OK], c[pm.C_CRC],
                                      c[pm.C_VERSION], c[pm.C_UNKNOWN], c[pm.C_SEQ_GAP],
                                      50, t_ms))
        vm = self.cfg[2] or 1
        return WheelOutput(self.slew.left, self.slew.right, self.slew.left / vm,
                           self.slew.right / vm, self.state)

    def close(self) -> None:
        pass


class InProcessUgvLink(UgvLink):
    """A ``UgvLink`` whose peer is an in-process board (``LawBoard``): real frames,
    no port."""

    name = "inprocess"

    def __init__(self, board: LawBoard):
        super().__init__()
        self.board = board

    def describe(self) -> str:
        return "the in-process board"

    def _write(self, data: bytes) -> None:
        self.board.feed(data)

    def _read(self) -> bytes:
        return self.board.read()
