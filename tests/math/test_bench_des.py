"""``agc bench des`` runs with tiny counts and prints its figures and the JSON keys
(no thresholds: timings on a shared machine are not assertions)."""

import json

from click.testing import CliRunner

from ground.cli import cli


def test_bench_des_runs_and_prints_the_keys():
    res = CliRunner().invoke(cli, ["bench", "des", "--json", "--duration", "5", "--passes", "1",
                                   "--kf-updates", "40"])
    assert res.exit_code == 0, res.output
    lines = res.output.strip().splitlines()
    out = json.loads(lines[-1])
    for key in ("des_us", "kf_us", "des_speedup", "des_rmse_1step", "kf_rmse_1step",
                "des_rmse_100ms", "kf_rmse_100ms"):
        assert key in out and out[key] > 0
    assert "DES gamma" in res.output and "KF q" in res.output
    assert len(out["des_rmse_1step_per_channel"]) == 4


def test_bench_des_without_json_prints_no_json():
    res = CliRunner().invoke(cli, ["bench", "des", "--duration", "5", "--passes", "1",
                                   "--kf-updates", "20"])
    assert res.exit_code == 0, res.output
    assert not res.output.strip().splitlines()[-1].startswith("{")
