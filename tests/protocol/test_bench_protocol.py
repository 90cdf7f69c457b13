"""`agc bench protocol` runs (tiny counts) and ends with the JSON figures the issue asks for."""

import json

from click.testing import CliRunner

from ground.cli import cli

KEYS = ("setpoint_frame_bytes", "telemetry_frame_bytes", "uplink_load_9600", "mpy_encode_us",
        "mpy_decode_us", "mpy_decode_alloc_bytes", "cpython_decode_us")


def test_bench_protocol_prints_figures_then_json():
    res = CliRunner().invoke(cli, ["bench", "protocol", "--iterations", "40", "--repeats", "1",
                                   "--json"])
    assert res.exit_code == 0, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) > 3 and "SETPOINT" in lines[0]
    data = json.loads(lines[-1])
    for key in KEYS:
        assert key in data, key
    # Sizes and load follow from the definitions (not timings): exact.
    assert data["setpoint_frame_bytes"] == 12
    assert data["uplink_load_9600"] == 50 * 12 * 10 / 9600
    assert data["mpy_heap_lock_ok"] is True
    assert data["mpy_decode_alloc_bytes"] == 0
