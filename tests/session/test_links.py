"""The UGV and UAV links: one contract run against every UGV backend, handshake errors,
and the UAV link's attitude history (what frame-time de-rotation relies on)."""

from __future__ import annotations

import math
import os
import tty

import pytest

from ground.errors import LinkError, ProtocolMismatch
from ground.infra.firmware_files import load_firmware_module
from ground.links.board import InProcessBoard, InProcessUgvLink
from ground.links.uav import POSITION_STALE_S, AttitudeSample, PositionSample, UavLink
from ground.links.ugv import SerialUgvLink, to_si, to_wire
from protocol import messages as pm
from protocol.host import decode


class _Peer:
    """A UGV backend with a clock: ``pump()`` advances the board 10 ms."""

    def __init__(self, kind: str):
        self.kind = kind
        self.t = 0.0
        self.fw = None
        self.master = None
        if kind == "inprocess":
            self.board = InProcessBoard()
            self.link = InProcessUgvLink(self.board)
        elif kind == "pty-stub":
            # The in-process board behind a real serial port: the ground side is the
            # same SerialUgvLink a USB radio gets; the stub peer is served by pump().
            self.board = InProcessBoard()
            self.master, slave = os.openpty()
            tty.setraw(slave)
            self._slave = slave
            os.set_blocking(self.master, False)
            self.link = SerialUgvLink(os.ttyname(slave), 9600)
        else:
            from ground.infra.sil import FirmwareProcess

            self.fw = self.board = FirmwareProcess(lockstep=True)
            self.link = SerialUgvLink(self.fw.port, 9600)

    def pump(self) -> float:
        self.t = round(self.t + 0.01, 6)
        if self.master is not None:
            try:
                self.board.feed(os.read(self.master, 4096))
            except BlockingIOError:
                pass
        self.out = self.board.step(self.t)
        if self.master is not None:
            data = self.board.read()
            if data:
                os.write(self.master, data)
        return self.t

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / 0.01))):
            self.pump()

    def close(self) -> None:
        self.link.close()
        if self.fw is not None:
            self.fw.close()
        if self.master is not None:
            os.close(self.master)
            os.close(self._slave)


@pytest.fixture(params=["inprocess", "pty-stub", "sil"])
def peer(request):
    p = _Peer(request.param)
    yield p
    p.close()


def test_contract_handshake_config_setpoint_stop_timeout(peer):
    link = peer.link
    frames = []
    link.tap = lambda d, data: frames.append((d, data))
    # Generous wall-clock waits: this asserts what the board answers, not how fast a
    # loaded machine moves bytes through a pty (agc bench failsafe measures timing).
    info = link.handshake(timeout=10.0, pump=peer.pump)
    assert (info.major, info.fingerprint) == (pm.PROTOCOL_MAJOR, pm.FINGERPRINT)
    assert info.role != pm.ROLE_GROUND
    applied = link.configure(0.1, 0.15, 0.5, 0.0, 0.2, 10, wait=10.0, pump=peer.pump)
    assert applied["k"] == pytest.approx(0.1) and applied["l"] == pytest.approx(0.15)
    assert applied["timeout"] == pytest.approx(0.2)

    # A setpoint drives the wheels exactly as the firmware's law says, and TELEMETRY says so.
    law = load_firmware_module("law")
    d, alpha = 2.0, 0.4
    want = law.wheel_speeds(2000, 4000, 1000, 150, 200, 500)
    for _ in range(30):  # 0.3 s of 50 Hz setpoints
        link.send_setpoint(d, alpha, wp_id=3)
        peer.pump()
        peer.pump()
    assert (peer.out.left_mm_s, peer.out.right_mm_s) == want
    assert want[1] > want[0] > 0  # alpha > 0: the waypoint is to the left, turn left
    msgs = link.poll()
    tel = link.last_telemetry
    assert tel is not None and tel.fields["state"] == pm.ST_DRIVING and tel.fields["wp_id"] == 3
    assert tel.fields["left"] == pytest.approx(want[0] / 1000.0, abs=1e-3)

    # The wire frames we sent decode (protocol.host) to what we meant.
    tx = [data for direction, data in frames if direction == "tx"]
    sp = [m for m in decode(b"".join(tx)) if getattr(m, "name", "") == "SETPOINT"]
    assert sp and sp[-1].fields["d"] == pytest.approx(2.0) and sp[-1].fields["alpha"] == pytest.approx(0.4)

    # STOP stops the wheels; the link timeout stops them when setpoints stop coming.
    link.send_stop(pm.STOP_NOW)
    peer.run(0.05)
    assert (peer.out.left_mm_s, peer.out.right_mm_s) == (0, 0)
    for _ in range(10):
        link.send_setpoint(d, alpha, wp_id=4)
        peer.run(0.02)
    assert peer.out.state == pm.ST_DRIVING
    peer.run(0.3)  # > 0.2 s link timeout
    assert peer.out.state == pm.ST_FAILSAFE and (peer.out.left_mm_s, peer.out.right_mm_s) == (0, 0)
    c = link.counters
    assert c["tx_SETPOINT"] == 40 and c["rx_HELLO"] >= 1 and c["dec_crc"] == 0
    assert msgs  # telemetry arrived while driving


def test_config_out_of_range_is_one_clear_error():
    board = InProcessBoard()
    link = InProcessUgvLink(board)
    t = [0.0]

    def pump():
        t[0] += 0.01
        board.step(t[0])
        return t[0]

    link.handshake(pump=pump)
    with pytest.raises(LinkError, match="l = 5 is out of the board.s range"):
        link.configure(0.1, 5.0, 0.5, pump=pump)  # L = 5 m: beyond the firmware's 2 m


class _ForeignBoard:
    """A peer that answers HELLO as a board of another message set, major version, or
    one that refuses to drive would (decodable frames: what the handshake must judge)."""

    def __init__(self, major=pm.PROTOCOL_MAJOR, fingerprint=pm.FINGERPRINT, refusing=False):
        from protocol.codec import Decoder, Encoder

        self.hello = [major, pm.PROTOCOL_MINOR, fingerprint, 0, 1, 0, pm.ROLE_UNIX,
                      pm.HS_REFUSING if refusing else 0]
        self.dec, self.enc, self.out = Decoder(), Encoder(), bytearray()

    def feed(self, data: bytes) -> None:
        self.dec.feed(data)
        while (mid := self.dec.poll()) >= 0:
            if mid == pm.HELLO:
                self.out += self.enc.buf[:self.enc.encode(pm.HELLO, self.hello)]

    def read(self) -> bytes:
        out, self.out = bytes(self.out), bytearray()
        return out

    def step(self, t_s: float) -> None:
        return None


@pytest.mark.parametrize("kw, words", [
    ({"fingerprint": 12345}, "reflash the board with `agc flash`"),
    ({"major": 2}, "speaks protocol 2."),
    ({"refusing": True}, "refuses to drive"),
])
def test_board_of_another_protocol_is_a_mismatch(kw, words):
    board = _ForeignBoard(**kw)
    link = InProcessUgvLink(board)
    with pytest.raises(ProtocolMismatch, match="agc flash") as exc:
        link.handshake(pump=lambda: (board.step(0.0), 0.01)[1] + len(board.out) * 0)
    assert words in str(exc.value)


def test_frames_of_another_major_version_over_a_port_are_a_mismatch():
    master, slave = os.openpty()
    tty.setraw(slave)
    link = SerialUgvLink(os.ttyname(slave))
    try:
        # A board of protocol major 2 answers with frames whose version byte differs.
        from protocol.codec import Encoder

        from protocol.codec import _crc

        enc = Encoder()
        n = enc.encode(pm.HELLO, [2, 0, 1, 0, 0, 0, pm.ROLE_PICO, 0])
        frame = bytearray(enc.buf[:n])
        frame[1] = ((~2 & 0x0F) << 4) | 2
        # HELLO is frozen across majors (SPEC section 3): major 2 frames it with the same CRC_EXTRA
        c = _crc(frame, 1, n - 2, pm.HELLO_FROZEN_EXTRA)
        frame[n - 2], frame[n - 1] = c & 0xFF, c >> 8
        t = [0.0]

        def pump():
            t[0] += 0.05
            os.write(master, bytes(frame))
            return t[0]

        with pytest.raises(ProtocolMismatch, match="speaks protocol 2.0.*reflash"):
            link.handshake(timeout=0.5, pump=pump)
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_loopback_and_silent_and_missing_ports():
    with pytest.raises(LinkError, match="echoes our own frames"):
        SerialUgvLink("loop://").handshake(timeout=0.3)
    master, slave = os.openpty()
    try:
        with pytest.raises(LinkError, match="no answer from the UGV board"):
            SerialUgvLink(os.ttyname(slave)).handshake(timeout=0.2)
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(LinkError, match="cannot open the UGV link") as exc:
        SerialUgvLink("/dev/ttyDOESNOTEXIST0")
    assert "\n" not in str(exc.value) and "/dev/ttyUSB0" in str(exc.value)


def test_si_wire_conversion_follows_the_protocol_table():
    assert to_wire(pm.SETPOINT, d=1.2345, alpha=-0.5, wp_id=7) == [1234, -5000, 7, 0] or \
        to_wire(pm.SETPOINT, d=1.2345, alpha=-0.5, wp_id=7) == [1235, -5000, 7, 0]
    assert to_si(pm.CONFIG, [1000, 150, 500, 0, 100, 10]) == pytest.approx(
        {"k": 0.1, "l": 0.15, "vmax": 0.5, "accel": 0.0, "timeout": 0.1, "telem_hz": 10})
    with pytest.raises(ValueError, match="no field"):
        to_wire(pm.SETPOINT, speed=1.0)


class _FakeUav(UavLink):
    def poll(self, now):
        return 0

    def _send_target(self, target):
        self.sent = target


def test_attitude_at_interpolates_between_reports_and_through_the_yaw_wrap():
    uav = _FakeUav(history_s=1.0)
    with pytest.raises(LinkError, match="not reported its attitude"):
        uav.attitude_at(0.0)
    uav._push_attitude(AttitudeSample(1.00, 0.10, -0.20, math.pi - 0.05))
    uav._push_attitude(AttitudeSample(1.02, 0.20, -0.10, -math.pi + 0.05))
    a = uav.attitude_at(1.01)
    assert a.roll == pytest.approx(0.15) and a.pitch == pytest.approx(-0.15)
    assert abs(abs(a.yaw) - math.pi) < 1e-9  # through +-pi, not through 0
    assert uav.attitude_at(0.5).roll == pytest.approx(0.10)  # clamped before the first
    assert uav.attitude_at(9.0).roll == pytest.approx(0.20)  # and after the last
    uav._push_position(PositionSample(1.0, 1.0, 2.0, 3.0))
    uav._push_position(PositionSample(2.0, 3.0, 2.0, 3.0))
    assert uav.position_at(1.5).x == pytest.approx(2.0)
    for k in range(500):  # the history stays short
        uav._push_attitude(AttitudeSample(2.0 + k * 0.01, 0.0, 0.0, 0.0))
    assert len(uav._att.times) < 250
    uav.hover(7.0, 3.0)
    assert (uav.sent.roll, uav.sent.pitch, uav.sent.z) == (0.0, 0.0, 3.0)
    # The position's z is the height; a position older than POSITION_STALE_S is none.
    assert uav.height_at(1.5) == pytest.approx(3.0) and uav.latest_height.source == "position"
    assert uav.position_fresh(2.5) and not uav.position_fresh(2.0 + POSITION_STALE_S + 0.01)
    uav.hover(7.0)
    assert uav.sent.z == pytest.approx(3.0)                  # the latest height (z = 3)
    with pytest.raises(ValueError, match="not finite"):
        uav.send_attitude_target(0.0, math.nan, 0.0, 0.0, 3.0)
