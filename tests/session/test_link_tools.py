"""``agc link ping`` and ``agc link monitor`` against the real firmware on the unix board,
running in real time behind a pty (``ground.infra.sil.FirmwareProcess(lockstep=False)``)."""

from __future__ import annotations

import re
import shutil
import threading
import time

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.links.monitor import FROM_UGV, TO_UGV, Monitor
from ground.links.ugv import SerialUgvLink
from protocol import host
from protocol import messages as pm

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None,
                                reason="the micropython command is not installed")


@pytest.fixture(scope="module")
def board():
    from ground.infra.sil import FirmwareProcess

    with FirmwareProcess(lockstep=False) as fw:
        yield fw


def test_ping_times_hello_round_trips(board):
    res = CliRunner().invoke(cli, ["link", "ping", board.port, "--count", "5", "--interval", "0.02"])
    assert res.exit_code == 0, res.output
    rtts = [float(x) for x in re.findall(r"HELLO \d: ([\d.]+) ms \(board unix, protocol 1\.\d+, "
                                          r"firmware \d+\.\d+\.\d+\)", res.output)]
    assert len(rtts) == 5 and all(0 < r < 1000 for r in rtts)
    m = re.search(r"5 sent, 5 answered, 0 % lost; round trip min ([\d.]+) / median ([\d.]+)",
                  res.output)
    assert m and float(m.group(1)) == pytest.approx(min(rtts), abs=0.01)


def test_ping_of_a_silent_port_says_so_and_fails():
    res = CliRunner().invoke(cli, ["link", "ping", "loop://", "--count", "2", "--interval", "0",
                                   "--timeout", "0.05"])
    # loop:// echoes our HELLO back: that is refused with what to do, as one error.
    assert res.exit_code != 0
    assert "echoes our own frames" in str(res.exception)


def test_monitor_in_the_middle_decodes_both_directions(board):
    with Monitor(board.port, relay="pty") as mon:
        stop = threading.Event()

        def pump():
            while not stop.is_set():
                if mon.step() == 0:
                    time.sleep(0.0005)

        th = threading.Thread(target=pump, daemon=True)
        th.start()
        try:
            ground = SerialUgvLink(mon.relay_port)  # the ground station, through the monitor
            peer = ground.handshake(timeout=3.0)
            applied = ground.configure(0.1, 0.15, 0.5, 0.0, 0.2, 10.0)
            n_sp = 25
            for _ in range(n_sp):
                ground.send_setpoint(1.0, 0.3, 2)
                time.sleep(0.02)
            bad = bytearray(host.encode("SETPOINT", d=1.0, alpha=0.3, wp_id=2))
            bad[-1] ^= 0xFF  # a corrupted CRC: rejected by both decoders
            ground._write(bytes(bad))
            ground.send_stop(pm.STOP_NOW)
            time.sleep(0.4)  # a few TELEMETRY more
            ground.poll()
            ground.close()
        finally:
            stop.set()
            th.join(timeout=2.0)
        lines = mon.report()
    assert peer.role == pm.ROLE_UNIX and applied["l"] == pytest.approx(0.15)
    up, down = mon.to_ugv, mon.from_ugv
    assert up.counts == {"HELLO": 1, "CONFIG": 1, "SETPOINT": n_sp, "STOP": 1}
    assert up.rejected["crc"] == 1
    assert down.counts["HELLO"] == 1 and down.counts["ACK"] >= 1 and down.counts["TELEMETRY"] >= 3
    assert down.rejected["crc"] == 0 and down.last_hello.role == pm.ROLE_UNIX
    # What the firmware made of the relayed frames: it drove, then STOP idled it.
    assert any(o.state == pm.ST_DRIVING for o in board.history)
    assert board.output.state == pm.ST_IDLE
    text = "\n".join(lines)
    assert f"{TO_UGV}: CONFIG 1" in text and "crc 1" in text and f"{FROM_UGV}: ACK" in text
    assert "last TELEMETRY: state IDLE" in text


def test_monitor_listening_reports_rates_and_the_last_telemetry(board):
    res = CliRunner().invoke(cli, ["link", "monitor", board.port, "--duration", "1.2",
                                   "--interval", "0.5"])
    assert res.exit_code == 0, res.output
    total = res.output.split("total")[-1]
    m = re.search(rf"{FROM_UGV}: TELEMETRY (\d+) \(([\d.]+)/s\)", total)
    assert m, res.output
    assert 8 <= int(m.group(1)) <= 16 and 6.0 <= float(m.group(2)) <= 13.0  # the board's 10 Hz
    assert "last TELEMETRY: state" in total
    assert res.output.count("last TELEMETRY") >= 3  # two periodic reports and the total
