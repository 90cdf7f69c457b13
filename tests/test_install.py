"""agc installed as users install it: a wheel built from the sources, installed
(not editable) into a fresh venv outside the checkout, then `agc sim short` and
`agc flash` run from there with no checkout on any path (PATH: that venv's bin/ and
the system's only, as for a pipx user).  How the venv is made without re-downloading
the dependencies: ``ground.bench.install`` (also behind ``agc bench session``'s
``wheel_install_sim_ok``).
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import pytest

from ground.bench.install import build_and_install, sim_short

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None,
                                reason="needs the micropython unix port")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    return build_and_install(tmp_path_factory.mktemp("install"))


def test_the_wheel_carries_the_firmware_and_the_install_uses_it(installed):
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    for name in ("ground/_firmware/ugv/app.py", "ground/_firmware/ugv/unix_main.py",
                 "ground/_firmware/ugv/boards/pico.py", "protocol/codec.py", "protocol/SPEC.md"):
        assert name in names, name
    r = installed.run(str(installed.python), "-c",
             "import ground, protocol; from ground.infra.firmware_files import firmware_dir; "
             "print(ground.__file__); print(protocol.__file__); print(firmware_dir())")
    assert r.returncode == 0, r.stderr
    for line in r.stdout.split():
        assert Path(line).resolve().is_relative_to(installed.venv.resolve()), r.stdout


def test_agc_sim_short_runs_from_the_installed_wheel(installed):
    out = installed.cwd / "run"
    ok, r = sim_short(installed, out)
    assert r.returncode == 0, r.stdout + r.stderr
    assert ok and "waypoints reached      2/2" in r.stdout
    assert (out / "record.mcap").stat().st_size > 10_000


def test_agc_flash_runs_from_the_installed_wheel(installed, tmp_path):
    from tests.firmware.test_flash import UnixBoard

    fs = tmp_path / "board"
    fs.mkdir()
    board = UnixBoard(fs)
    try:
        r = installed.run(str(installed.agc), "flash", "--port", board.port, "--board", "unix",
                          timeout=120)
    finally:
        board.close()
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("main.py", "app.py", "law.py", "boards/pico.py", "protocol/codec.py"):
        assert (fs / name).is_file(), name
