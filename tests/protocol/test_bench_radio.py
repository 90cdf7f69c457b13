"""``agc bench failsafe`` / ``agc bench signing`` run and end with one JSON line of their
figures (tiny counts here; the figures themselves are the benchmarks' business)."""

import json
import shutil

import pytest
from click.testing import CliRunner

from ground.cli import cli

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None, reason="the micropython command is not installed")


def _json(args):
    r = CliRunner().invoke(cli, ["bench", *args, "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.output.strip().splitlines()[-1])


def test_bench_failsafe_measures_from_the_wire_and_counts_noise_latches():
    res = _json(["failsafe", "--trials", "2", "--hours", "0.002", "--no-crc3"])
    for key in ("failsafe_ms_max", "estop_ms_max", "start_ms_max", "noise_latch_events",
                "wrong_motion_events", "noise_frames_accepted_not_sent"):
        assert key in res, key
    assert res["noise_slots"] == 360 and res["noise_latch_events"] == 0
    assert res["failsafe_ms_max"] > 0 and res["estop_ms_max"] >= 0


def test_bench_signing_reports_rejections_cost_and_link_budget():
    res = _json(["signing", "--attempts", "300", "--mpy-attempts", "100", "--ticks", "50"])
    assert res["forged_accepted"] == res["replayed_accepted"] == 0
    assert res["forged_counted"] == res["replayed_counted"] == 300
    assert res["mpy_forged_accepted"] == res["mpy_replayed_accepted"] == 0
    assert res["unsigned_tick_alloc_bytes"] == 0 and res["keyed_idle_tick_alloc_bytes"] == 0
    assert res["mpy_mac_engine"] == "viper" and res["signed_tick_alloc_bytes"] == 0
    assert res["mpy_verify_alloc_bytes"] == 0 < res["mpy_verify_alloc_bytes_hashlib"]
    assert res["mpy_sign_verify_us"] > 0 and res["mpy_sign_verify_us_hashlib"] > 0
    assert res["signed_healthy"] == 1
    assert res["uplink_load_signed_9600"] > 1 > res["uplink_load_signed_19200"]
