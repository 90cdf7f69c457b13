"""Importing the firmware's flat modules on CPython: the right files, or one clear error;
which files go to a board; finding the tools installed with agc."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ground.commands.flash import stage
from ground.errors import AgcError
from ground.infra.firmware_files import board_files, tool_command


def test_firmware_modules_come_from_the_firmware_folder():
    from ground.infra.firmware_files import firmware_dir, load_firmware_module

    law = load_firmware_module("law")
    assert law.__file__.startswith(str(firmware_dir()))
    assert law.wheel_speeds(1150, 0) == (100, 100)  # K = 0.1: u = 0.1 * (1.15 - 0.15) m/s


def test_a_same_named_module_elsewhere_is_a_clear_error(tmp_path):
    # A package of the environment called `config` must not be run as the firmware's
    # config.py (its ranges decide what a CONFIG frame may set).
    (tmp_path / "config.py").write_text("RANGES = {}\n")
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        import config  # the impostor, imported first by something else
        from ground.errors import AgcError
        from ground.infra.firmware_files import load_firmware_module
        try:
            load_firmware_module("law")
        except AgcError as exc:
            print("ERROR", exc)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("ERROR the module 'config' loaded from") and "shadows the firmware's config.py" in out


def test_no_host_only_file_is_copied_to_a_board():
    # unixhw.py is the unix board's pty UART and recording fakes: a real board has machine
    paths = [dest for _, dest in board_files()]
    assert "unixhw.py" not in paths and "unix_main.py" not in paths
    assert "app.py" in paths and "keystore.py" in paths and "protocol/sign.py" in paths


def test_mpy_cross_is_found_without_the_venv_on_path(monkeypatch, tmp_path):
    # `.venv/bin/agc flash --mpy` run without activating the venv: PATH lacks its bin dir
    monkeypatch.setenv("PATH", str(tmp_path))
    exe = tool_command("mpy-cross", "mpy_cross")
    assert exe is not None and Path(exe).is_file()
    written = stage(tmp_path / "stage", "armv6m", {})
    assert "app.mpy" in written and (tmp_path / "stage" / "app.mpy").stat().st_size > 0


def test_mpy_cross_falls_back_to_the_module_then_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python3"))  # no bin folder tools
    exe = tool_command("mpy-cross", "mpy_cross")
    assert exe is not None and "mpy_cross" in exe
    monkeypatch.setitem(sys.modules, "mpy_cross", None)  # the package is not installed either
    assert tool_command("mpy-cross", "mpy_cross") is None
    with pytest.raises(AgcError, match="pip install mpy-cross"):
        stage(tmp_path / "stage", "armv6m", {})
