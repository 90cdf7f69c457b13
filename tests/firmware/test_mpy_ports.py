"""tests/mpy on MicroPython as a 32-bit board runs it, from registry packages alone.

* The WebAssembly port (npm, pinned in tools/wasm; node): 32-bit with 31-bit small ints,
  no native emitter, the modules as bytecode ``.mpy``.  Every module passes; the only
  skips are the viper-engine tests, for the reason the port gives (no emitter).
* The unix port with the modules as ``.mpy`` in a 128 KB heap: the heap bound the
  WebAssembly port cannot give (it grows its heap on demand).  Its 64-bit objects and
  32-byte GC blocks are at least as large as a 32-bit board's, so what fits here fits a
  board's 128 KB.

tools/test.sh installs node and the npm package; without them (a developer's machine
that has not run it) the wasm tests skip, and fail under CI, where they must run.
"""

import os
import shutil
import subprocess
import sys

import pytest

from ground.infra.firmware_files import repo_root

RUNNER = repo_root() / "tools" / "mpytest.py"
WASM = repo_root() / "tools" / "wasm" / "node_modules" / "@micropython" / "micropython-webassembly-pyscript"
VIPER_ONLY = {"test_a_keyed_decoder_verifies_signed_frames_without_allocating",
              "test_the_board_uses_the_viper_engine_and_the_ground_hashlib",
              "test_viper_engine_equals_micropythons_hashlib_at_every_length"}


def _need_wasm():
    if shutil.which("node") is None or not (WASM / "micropython.mjs").is_file():
        why = "node and the npm WebAssembly port are not installed (run tools/test.sh, or npm ci --prefix tools/wasm)"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)


def _run(*args):
    r = subprocess.run([sys.executable, str(RUNNER), "-v", *map(str, args)], capture_output=True, text=True,
                       timeout=600)
    return r.returncode, r.stdout.strip().splitlines()


def test_every_mpy_module_passes_on_the_32bit_wasm_port():
    _need_wasm()
    rc, lines = _run("--port", "wasm", "--heapsize", "128K")
    text = "\n".join(lines)
    assert rc == 0, text
    npass, nfail, nskip = (int(w) for w in lines[-1].replace(",", "").split()[::2])
    assert nfail == 0 and npass >= 45, lines[-1]
    skipped = {ln.split("::", 1)[1].split(":", 1)[0] for ln in lines if ln.startswith("SKIP ")}
    assert skipped == VIPER_ONLY and nskip == len(VIPER_ONLY), text
    assert all("no native emitter" in ln for ln in lines if ln.startswith("SKIP ")), text
    for mod in ("firmware_safety", "firmware_signing", "firmware_tick", "protocol_codec", "protocol_vectors"):
        assert f"PASS tests/mpy/test_{mod}.py::" in text, mod


def test_the_wasm_lane_has_31_bit_small_ints_so_it_catches_a_big_int(tmp_path):
    """What the lane is for: 2**30 is a heap object on a 32-bit board, a small int on x64."""
    _need_wasm()
    mod = tmp_path / "test_bigint.py"
    mod.write_text("import micropython\n"
                   "A = 1 << 29  # a global, so the products below are computed at run time, not folded\n"
                   "def test_small():\n"
                   "    micropython.heap_lock()\n"
                   "    try:\n        x = A + (A - 1)\n    finally:\n        micropython.heap_unlock()\n"
                   "def test_past_31_bits():\n"
                   "    micropython.heap_lock()\n"
                   "    try:\n        x = A * 2\n    finally:\n        micropython.heap_unlock()\n")
    rc, lines = _run("--port", "wasm", mod)
    assert (rc, lines[-1]) == (1, "1 passed, 1 failed"), lines
    assert any("test_past_31_bits: MemoryError" in ln for ln in lines), lines
    if shutil.which("micropython"):
        rc, lines = _run(mod)  # the 64-bit unix port: both are small ints
        assert (rc, lines[-1]) == (0, "2 passed, 0 failed"), lines


@pytest.mark.skipif(shutil.which("micropython") is None, reason="the micropython command is not installed")
def test_every_mpy_module_fits_a_128k_heap_as_mpy_files():
    rc, lines = _run("--mpy", "--heapsize", "128K")
    assert rc == 0 and lines[-1].endswith(" 0 failed"), "\n".join(lines)
    assert int(lines[-1].split()[0]) >= 45
