"""tools/mpytest.py: the MicroPython runner reports failures, not only successes."""

import subprocess
import sys
from pathlib import Path

RUNNER = Path(__file__).resolve().parents[2] / "tools" / "mpytest.py"


def run(*files):
    proc = subprocess.run([sys.executable, str(RUNNER), *map(str, files)],
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout.strip().splitlines()


def test_runner_counts_passes_failures_and_heap_locks(tmp_path):
    mod = tmp_path / "test_sample.py"
    mod.write_text(
        "import micropython\n"
        "from protocol.codec import Encoder\n"
        "def test_ok():\n    assert Encoder().encode(2, [1, 2, 3, 0]) == 12\n"
        "def test_bad():\n    assert 1 == 2, 'one is not two'\n"
        "def test_allocates_while_locked():\n"
        "    micropython.heap_lock()\n"
        "    try:\n        x = [1, 2, 3]\n"
        "    finally:\n        micropython.heap_unlock()\n"
        "def test_leaves_heap_locked():\n    micropython.heap_lock()\n"
        "def helper():\n    raise RuntimeError('not a test')\n")
    broken = tmp_path / "test_broken.py"
    broken.write_text("import no_such_module_here\n")
    rc, lines = run(mod, broken)
    assert rc == 1
    assert lines[-1] == "1 passed, 4 failed"
    text = "\n".join(lines)
    assert "test_sample.py::test_bad: AssertionError: one is not two" in text
    assert "test_allocates_while_locked: MemoryError" in text
    assert "test_leaves_heap_locked: RuntimeError: test left the heap locked" in text
    assert "test_broken.py::<import>: ImportError" in text


def test_runner_exit_zero_when_all_pass(tmp_path):
    mod = tmp_path / "test_fine.py"
    mod.write_text("def test_a():\n    pass\n")
    rc, lines = run(mod)
    assert (rc, lines[-1]) == (0, "1 passed, 0 failed")


def test_runner_reports_skips_apart_and_with_their_reason(tmp_path):
    mod = tmp_path / "test_skips.py"
    mod.write_text("from mpyskip import skip\n"
                   "def test_a():\n    pass\n"
                   "def test_b():\n    skip('this port has no such thing')\n")
    proc = subprocess.run([sys.executable, str(RUNNER), "-v", str(mod)], capture_output=True, text=True, timeout=120)
    lines = proc.stdout.strip().splitlines()
    assert (proc.returncode, lines[-1]) == (0, "1 passed, 0 failed, 1 skipped"), lines
    assert [ln for ln in lines if ln.startswith("SKIP ")][0].endswith("test_skips.py::test_b: this port has no such thing")


def test_a_module_runs_in_a_scratch_directory_not_the_checkout(tmp_path):
    mod = tmp_path / "test_writes.py"
    mod.write_text("import os\n"
                   "def test_write_here():\n"
                   "    f = open('left-behind.txt', 'w')\n    f.write('x')\n    f.close()\n"
                   "    assert 'left-behind.txt' in os.listdir('.')\n")
    rc, lines = run(mod)
    assert (rc, lines[-1]) == (0, "1 passed, 0 failed")
    assert not (tmp_path / "left-behind.txt").exists()
    assert not (RUNNER.parents[1] / "left-behind.txt").exists()


def test_mpy_mode_runs_the_compiled_modules(tmp_path):
    mod = tmp_path / "test_compiled.py"
    mod.write_text("def test_from_mpy():\n    assert __file__.endswith('.mpy'), __file__\n")
    proc = subprocess.run([sys.executable, str(RUNNER), "--mpy", str(mod)], capture_output=True, text=True,
                          timeout=300)
    assert proc.stdout.strip().splitlines()[-1] == "1 passed, 0 failed", proc.stdout + proc.stderr
