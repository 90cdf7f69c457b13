"""Importing the firmware's flat modules on CPython: the right files, or one clear error."""

import subprocess
import sys
import textwrap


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
