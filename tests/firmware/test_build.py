"""CI checks of the firmware as the boards see it: mpy-cross for armv6m and xtensawin, pyright
against the MicroPython rp2 stubs."""

import json
import shutil
import subprocess
import sys

import pytest

from ground.infra.firmware_files import firmware_dir, firmware_files, repo_root

BUILD = repo_root() / "build" / "firmware-ci"


def firmware_sources():
    return [p for p in firmware_files()]


@pytest.mark.parametrize("arch", ["armv6m", "xtensawin"])
def test_every_firmware_file_compiles_with_mpy_cross(arch, tmp_path):
    exe = shutil.which("mpy-cross")
    if exe is None:
        pytest.skip("mpy-cross is not installed (pip install mpy-cross)")
    files = firmware_sources()
    assert len(files) > 10
    for src in files:
        out = tmp_path / (src.stem + ".mpy")
        r = subprocess.run([exe, f"-march={arch}", "-o", str(out), str(src)], capture_output=True, text=True)
        assert r.returncode == 0, f"{src}: {r.stderr}"
        assert out.stat().st_size > 0


def test_firmware_type_checks_against_the_rp2_stubs():
    exe = shutil.which("pyright")
    if exe is None:
        pytest.skip("pyright is not installed (pip install pyright)")
    stubs = BUILD / "stubs-rp2"
    if not (stubs / "machine").exists() and not (stubs / "machine.pyi").exists():
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--target", str(stubs),
                            "micropython-rp2-stubs"], capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"micropython-rp2-stubs could not be installed: {r.stderr.strip()[-300:]}")
    cfg_dir = BUILD / "pyright"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    fw = firmware_dir()
    rel = lambda p: str(p.relative_to(BUILD.parent.parent).as_posix())  # noqa: E731
    (cfg_dir / "pyrightconfig.json").write_text(json.dumps({
        "include": ["../../../" + rel(fw)],
        "stubPath": "../stubs-rp2",
        "typeshedPath": "../stubs-rp2",
        "extraPaths": ["../../../" + rel(fw), "../../.."],
        "reportMissingModuleSource": "none",
    }))
    r = subprocess.run([exe, "--outputjson", "-p", str(cfg_dir / "pyrightconfig.json")],
                       capture_output=True, text=True)
    report = json.loads(r.stdout)
    errors = [d for d in report["generalDiagnostics"] if d["severity"] == "error"]
    assert report["summary"]["filesAnalyzed"] >= 10
    assert not errors, "\n".join(f"{d['file']}:{d['range']['start']['line'] + 1}: {d['message']}" for d in errors)
