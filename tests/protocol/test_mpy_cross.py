"""The board-side protocol files precompile with mpy-cross and work from the .mpy files."""

import hmac
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BOARD_FILES = ("__init__.py", "compat.py", "messages.py", "codec.py", "sign.py", "hmac256.py")


@pytest.mark.parametrize("march", [None, "armv6m", "xtensawin"])  # unix, RP2040, ESP32
def test_board_files_precompile_and_run(tmp_path, march):
    exe = shutil.which("mpy-cross")
    mpy = shutil.which("micropython")
    assert exe and mpy, "mpy-cross and micropython come with `pip install -e .`"
    pkg = tmp_path / "protocol"
    pkg.mkdir()
    for name in BOARD_FILES:
        cmd = [exe, "-o", str(pkg / name.replace(".py", ".mpy")), str(ROOT / "protocol" / name)]
        if march or name == "hmac256.py":  # viper code needs a machine: x64 for the unix port
            cmd.insert(1, f"-march={march or 'x64'}")
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
    if march is not None:
        return  # bytecode only: the arch flag changes nothing the unix port could check
    script = (
        "import sys\nsys.path.insert(0, %r)\n"
        "from protocol.codec import Encoder, Decoder\nfrom protocol import messages as m\n"
        "e = Encoder(); n = e.encode(m.SETPOINT, [1500, 3000, 2, 0], 0)\n"
        "d = Decoder(); d.feed(e.buf, n)\n"
        "from protocol import sign, hmac256\n"
        "t = bytearray(6); sign.Auth(bytes(32)).tag(b'abc', 0, 3, t, 0)\n"
        "print(bytes(e.buf[:n]).hex(), d.poll(), sign.MAC_ENGINE, t.hex(), hmac256.__file__, m.__file__)\n"
    ) % str(tmp_path)
    out = subprocess.run([mpy, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    hexframe, mid, engine, tag, hmac_file, rest = out.stdout.split(" ", 5)
    assert hexframe == "a5e1020005dc05b80b026518"  # the SPEC vector
    assert mid == "2"
    assert engine == "viper" and hmac_file.endswith("hmac256.mpy")
    assert tag == hmac.new(bytes(32), b"abc", "sha256").hexdigest()[:12]
    assert out.stdout.strip().endswith("messages.mpy")
