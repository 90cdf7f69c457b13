"""`agc bench sensing` runs its three runs and ends with one JSON line holding every
key (no thresholds: the figures are measured, not asserted)."""

from __future__ import annotations

import json

from click.testing import CliRunner

from ground.cli import cli


def test_bench_sensing_prints_its_keys_as_the_last_line(tmp_path):
    res = CliRunner().invoke(cli, ["bench", "sensing", "--scenario", "short", "--mode",
                                   "dynamics", "--json", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    last = json.loads(res.output.strip().splitlines()[-1])
    for key in ("paper_in_view_fraction", "paper_image_offset_rms_m", "paper_waypoints_reached",
                "paper_waypoint_error_m", "latency_estimate_error_ms",
                "offset_ratio_estimated_vs_true_latency"):
        assert key + "_inprocess" in last
    assert last["truth_waypoints_reached"] == 2
    assert 100.0 <= last["latency_true_ms_inprocess"] <= 200.0
    assert last["latency_estimate_error_ms_inprocess"] is not None
    for run in ("truth", "errors", "told"):
        assert (tmp_path / run / "record.mcap").is_file()
