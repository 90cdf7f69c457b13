"""The CPython side of the emulator tools (tools/mpyqemu.py, tools/rp2040check.py).

The emulated runs need a built MicroPython (outside CI); what they compare against is
checked here: the law grid covers 10^5 pairs and the ends of both ranges, the reference
digests come from the firmware's own law, the expected PWM counts follow the firmware's
motor mapping and ports/rp2/machine_pwm.c's duty-to-CC rounding, and a missing binary is
one line, not a traceback.
"""

import importlib.util
import subprocess
import sys

from ground.infra.firmware_files import repo_root

TOOLS = repo_root() / "tools"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_law_grid_has_1e5_pairs_and_the_range_ends():
    q = _load("mpyqemu")
    ds, alphas = q.grid(163, 241)
    assert len(ds) * len(alphas) >= 100000
    assert {0, 1, 65534, 65535} <= set(ds) and {-31416, -31415, 0, 31415, 31416} <= set(alphas)
    assert ds == sorted(set(ds)) and alphas == sorted(set(alphas))


def test_the_reference_digests_follow_the_firmware_law():
    q = _load("mpyqemu")
    import law

    rows = q.law_rows([(1000, 150, 200, 500)], [0, 1500], [-31416, 0, 3000])
    assert set(rows) == {(0, 0), (0, 1500)} and rows[(0, 0)] != rows[(0, 1500)]
    lw = law.Law(1000, 150, 200, 500)
    lw.compute(1500, 3000)
    assert (lw.left, lw.right) != (0, 0)  # the row digests outputs that move


def test_expected_pwm_counts_drive_forward_pins_and_leave_reverse_pins_low():
    r = _load("rp2040check")
    tops = {p: 6249 for p in ("left_a", "left_b", "right_a", "right_b")}  # 20 kHz at 125 MHz
    cc = r.expected_cc(1.5, 0.3, 400, tops)
    assert cc["left_b"] == 0 and cc["right_b"] == 0  # forward: the b inputs stay low (DRV8833)
    assert 0 < cc["left_a"] < cc["right_a"] <= 6250  # turning left (alpha > 0): right wheel faster
    held = r.expected_cc(0.15, 0.0, 50, tops)  # d = L ahead, straight: u = K (d - L) = 0
    assert max(held.values()) == 0
    back = r.expected_cc(0.0, 0.0, 50, tops)  # the waypoint behind the lead point: backs up
    assert back["left_a"] == back["right_a"] == 0 and back["left_b"] == back["right_b"] > 0


def test_missing_binaries_are_one_line_errors(tmp_path):
    for tool, args in (("mpyqemu.py", ["--board", "microbit", "--firmware", str(tmp_path / "no.elf")]),
                       ("rp2040check.py", ["--firmware", str(tmp_path / "no.bin"), "--bootrom", str(tmp_path)])):
        r = subprocess.run([sys.executable, str(TOOLS / tool), *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "no such file" in r.stderr and "Traceback" not in r.stderr
