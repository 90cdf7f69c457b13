"""``agc flash`` for real, against the MicroPython unix port whose REPL sits on a pty.

The "board" is a ``micropython`` REPL process with its stdio on a pty's master, started
in a temporary folder (its filesystem); ``--port`` is the pty's slave, as a USB serial
port would be.  mpremote talks to it with ``resume`` (no soft reset on the unix port).
"""

import json
import os
import shutil
import subprocess
import tty

import pytest
from click.testing import CliRunner

from ground.cli import cli

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None or shutil.which("mpremote") is None,
                                reason="needs the micropython unix port and mpremote")


class UnixBoard:
    def __init__(self, fs):
        self.fs = fs
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.proc = subprocess.Popen(["micropython"], stdin=self.master, stdout=self.master,
                                     stderr=self.master, cwd=str(fs))

    def close(self):
        self.proc.kill()
        self.proc.wait()
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def board(tmp_path):
    fs = tmp_path / "board"
    fs.mkdir()
    b = UnixBoard(fs)
    yield b
    b.close()


def flash(*args):
    return CliRunner().invoke(cli, ["flash", *args])


def test_flash_copies_configures_and_reads_the_boards_hello(board, tmp_path):
    cfg = tmp_path / "ugv.json"
    cfg.write_text(json.dumps({"l_mm": 180, "invert_left": True}))
    r = flash("--port", board.port, "--board", "unix", "--config", str(cfg))
    assert r.exit_code == 0, r.output
    fs = board.fs
    for name in ("main.py", "app.py", "law.py", "boards/pico.py", "protocol/codec.py", "protocol/messages.py"):
        assert (fs / name).is_file(), name
    assert not (fs / "unix_main.py").exists() and not (fs / "protocol/host.py").exists()
    assert json.loads((fs / "config.json").read_text()) == {"l_mm": 180, "invert_left": True}
    lines = r.output.splitlines()
    board_line = next(x for x in lines if x.startswith("board: "))
    ground_line = next(x for x in lines if x.startswith("ground: "))
    assert "agc firmware 0.1.0" in board_line and "MicroPython 1." in board_line
    assert board_line.split("protocol ")[1].split(" (")[0] == ground_line.split("protocol ")[1].split(" (")[0]


def test_flash_mpy_compiles_and_replaces_the_sources(board):
    assert flash("--port", board.port, "--board", "unix").exit_code == 0
    assert (board.fs / "law.py").exists()
    r = flash("--port", board.port, "--board", "unix", "--mpy")
    assert r.exit_code == 0, r.output
    assert "compiled for x64" in r.output
    assert (board.fs / "law.mpy").is_file() and (board.fs / "protocol/codec.mpy").is_file()
    assert not (board.fs / "law.py").exists()  # a stale .py would shadow the .mpy
    assert (board.fs / "main.py").is_file()  # the boot entry stays a source file
    assert "board:  agc firmware" in r.output


def test_flash_through_a_pyserial_url(board, tmp_path):
    # spy:// is pyserial's logging wrapper around a real port: a URL, not a device path
    log = tmp_path / "spy.txt"
    r = flash("--port", f"spy://{board.port}?file={log}", "--board", "unix")
    assert r.exit_code == 0, r.output
    assert (board.fs / "app.py").is_file()
    assert " RX " in log.read_text()  # the board's answers really came through the URL


def test_missing_port_is_one_clear_error():
    r = CliRunner().invoke(cli, ["flash", "--port", "/dev/ttyNOPE0"], standalone_mode=False)
    from ground.errors import LinkError

    assert isinstance(r.exception, LinkError)
    assert "does not exist" in str(r.exception)


def test_a_port_without_micropython_is_one_clear_error(monkeypatch):
    import ground.commands.flash as fl
    from ground.errors import LinkError

    monkeypatch.setattr(fl, "PROBE_TIMEOUT_S", 3.0)
    m, s = os.openpty()  # a serial device that never answers
    try:
        tty.setraw(s)
        with pytest.raises(LinkError, match="no MicroPython REPL answered"):
            fl.run_flash(os.ttyname(s), None, False, None, echo=lambda *_: None)
    finally:
        os.close(m)
        os.close(s)


def test_micropython_too_old_is_one_clear_error(board, monkeypatch):
    import ground.commands.flash as fl
    from ground.errors import AgcError
    from ground.infra.firmware_files import load_firmware_module

    monkeypatch.setattr(load_firmware_module("version"), "MICROPYTHON_MIN", (99, 0, 0))
    with pytest.raises(AgcError, match="needs 99.0.0 or newer"):
        fl.run_flash(board.port, "unix", False, None, echo=lambda *_: None)
    assert not (board.fs / "app.py").exists()  # nothing copied


def test_wrong_board_kind_and_bad_config_are_refused_before_copying(board, tmp_path):
    import ground.commands.flash as fl
    from ground.errors import AgcError, ConfigError

    with pytest.raises(AgcError, match="pass --board unix"):
        fl.run_flash(board.port, "pico", False, None, echo=lambda *_: None)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"k_e4": 0}))
    with pytest.raises(ConfigError, match="k_e4 = 0 is out of range"):
        fl.run_flash(board.port, "unix", False, bad, echo=lambda *_: None)
    bad.write_bytes(b"\xff\xfe{")
    with pytest.raises(ConfigError, match="not UTF-8"):
        fl.run_flash(board.port, "unix", False, bad, echo=lambda *_: None)
    assert not (board.fs / "app.py").exists()


def test_flash_key_installs_the_link_key_and_the_board_says_it_has_one(board, tmp_path):
    key_file = tmp_path / "robot.key"
    r = CliRunner().invoke(cli, ["keygen", str(key_file)])
    assert r.exit_code == 0, r.output
    r = flash("--port", board.port, "--board", "unix", "--key", str(key_file))
    assert r.exit_code == 0, r.output
    assert (board.fs / "sign.key").read_text() == key_file.read_text()
    assert json.loads((board.fs / "config.json").read_text())["baud"] == 19200
    assert key_file.read_text().strip() not in r.output  # the key is named by its id only
    from ground.infra.keys import key_id, read_key

    assert key_id(read_key(key_file)) in r.output


def test_flash_with_a_bad_key_file_is_one_clear_error_before_copying(board, tmp_path):
    bad = tmp_path / "bad.key"
    bad.write_text("not a key\n")
    r = flash("--port", board.port, "--board", "unix", "--key", str(bad))
    from ground.errors import ConfigError

    assert isinstance(r.exception, ConfigError)
    assert "64 hex digits" in str(r.exception) and "agc keygen" in str(r.exception)
    assert not (board.fs / "app.py").exists()
