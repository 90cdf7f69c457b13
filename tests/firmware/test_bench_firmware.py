"""``agc bench firmware`` runs with tiny counts and ends with one JSON object of the figures."""

import json
import shutil

import pytest
from click.testing import CliRunner

from ground.cli import cli


@pytest.mark.skipif(shutil.which("micropython") is None, reason="the micropython command is not installed")
def test_bench_firmware_prints_the_figures_as_json():
    r = CliRunner().invoke(cli, ["bench", "firmware", "--ticks", "50", "--law-step", "16000",
                                 "--sil-steps", "10", "--json"])
    assert r.exit_code == 0, r.output
    last = json.loads(r.output.strip().splitlines()[-1])
    for key in ("tick_us_median", "tick_us_max", "tick_alloc_bytes", "law_max_error_mm_s",
                "mpy_bytes_armv6m", "sil_step_us_median"):
        assert key in last
    assert last["ticks"] == 50 and last["healthy"] == 1
    assert "tick on micropython" in r.output
