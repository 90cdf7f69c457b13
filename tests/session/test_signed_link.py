"""A signed UGV link end to end: ``agc sim --key`` with the real firmware in MicroPython,
and the ground's handshake refusing a signed/unsigned mismatch with one clear error."""

import shutil
import time

import pytest
import serial
from click.testing import CliRunner

from ground.cli import cli
from ground.errors import LinkError
from ground.infra.keys import key_id, read_key
from ground.infra.record import read_record
from ground.infra.sil import FirmwareProcess
from ground.links.ugv import SerialUgvLink
from protocol import messages as pm
from protocol.host import decode
from protocol.sign import EPOCH_2015

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None, reason="the micropython command is not installed")


def test_agc_sim_signed_with_the_real_firmware_drives_and_records_no_key(tmp_path):
    key_file = tmp_path / "robot.key"
    assert CliRunner().invoke(cli, ["keygen", str(key_file)]).exit_code == 0
    key = read_key(key_file)
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["sim", "short", "--quiet", "--out", str(out), "--key", str(key_file),
                                   "--duration", "6"])
    assert res.exit_code == 0, res.output
    raw = (out / "record.mcap").read_bytes()
    assert key not in raw and key.hex().encode() not in raw and key.hex().upper().encode() not in raw
    data = read_record(out / "record.mcap")
    assert data.meta["ugv_link_key_id"] == key_id(key)
    tx = [bytes.fromhex(m["hex"]) for _, m in data.messages("/ugv/wire") if m["dir"] == "tx"]
    assert len(tx) >= 100 and all(f[2] & pm.SIGNED for f in tx)  # every frame sent was signed
    rx = b"".join(bytes.fromhex(m["hex"]) for _, m in data.messages("/ugv/wire") if m["dir"] == "rx")
    tel = [m for m in decode(rx) if getattr(m, "name", "") == "TELEMETRY"]
    assert tel and tel[-1].fields["rx_badsig"] == tel[-1].fields["rx_replay"] == 0
    assert tel[-1].fields["rx_unsigned"] == 0 and tel[-1].fields["rx_ok"] >= 100
    # the firmware obeyed the signed SETPOINTs: it drove, its wheels turned
    assert any(m.fields["state"] == pm.ST_DRIVING and m.fields["left"] > 0 for m in tel)


def _handshake(fw, key):
    link = SerialUgvLink(fw.port, 19200)
    if key is not None:
        link.use_key(key)
    t = [0.0]

    def pump():
        t[0] += 0.01
        fw.step(t[0])
        return t[0]

    try:
        return link, link.handshake(timeout=1.0, pump=pump), t
    except BaseException:
        link.close()
        raise


def test_the_handshake_refuses_a_signing_mismatch_in_either_direction():
    key = bytes(range(32))
    with FirmwareProcess(key=key) as fw:
        with pytest.raises(LinkError, match="give its key file with --key"):
            _handshake(fw, None)
    with FirmwareProcess() as fw:
        with pytest.raises(LinkError, match="agc flash --key"):
            _handshake(fw, key)
    with FirmwareProcess(key=key) as fw:
        before = time.time() - EPOCH_2015
        link, peer, _ = _handshake(fw, key)
        after = time.time() - EPOCH_2015
        link.close()
        # the board accepted our signed HELLO: its floor is our clock when the HELLO was
        # signed (between before and after), rounded up to a second
        assert peer.keyed and before <= peer.sign_floor_s <= after + 2


def test_a_forged_setpoint_on_the_pty_does_not_move_the_real_firmware():
    key = bytes(range(32))
    with FirmwareProcess(key=key) as fw:
        link, _, t = _handshake(fw, key)
        port = serial.serial_for_url(fw.port, timeout=0)

        def step(n=1):
            outs = []
            for _ in range(n):
                deadline = time.monotonic() + 2.0
                while fw.input_waiting() and time.monotonic() < deadline:
                    time.sleep(0)  # let the pty hand over what was written
                t[0] += 0.01
                outs.append(fw.step(t[0]))
            return outs

        ok = link.send_setpoint(1.5, 0.0, 1)
        assert step()[-1].state == pm.ST_DRIVING
        link.send_stop(pm.STOP_NOW)
        step()
        forged = bytearray(link.send_setpoint(1.5, 0.0, 1))
        link.send_stop(pm.STOP_NOW)
        assert step()[-1].left_mm_s == 0
        port.write(ok)  # a replay of the authentic SETPOINT
        forged[-4] ^= 0x10  # a tag byte; then a right CRC, as a forger would make it
        from protocol.codec import _crc
        c = _crc(forged, 1, len(forged) - 2, pm.CRC_EXTRA[pm.SETPOINT])
        forged[-2], forged[-1] = c & 0xFF, c >> 8
        port.write(bytes(forged))
        outs = step(10)
        link.send_hello()  # ask for TELEMETRY's counters: they come at 10 Hz anyway
        step(10)
        link.poll()
        port.close()
        link.close()
    assert all(o.left_mm_s == o.right_mm_s == 0 for o in outs)
    assert link.board_rejections()["forged"] == 1 and link.board_rejections()["replayed"] == 1
