"""`agc bench sim` runs and ends with one JSON line holding every key (no thresholds)."""

from __future__ import annotations

import json

from click.testing import CliRunner

from ground.cli import cli

KEYS = {"realtime_factor_sil", "realtime_factor_dynamics", "render_ms_640x480",
        "in_view_fraction", "image_offset_rms_m", "image_offset_rms_m_uncompensated",
        "waypoints_reached", "waypoints_total", "tau_fit_error",
        "realtime_factor_sil_no_ground_frame", "ground_frame_slowdown",
        "ground_frames_registered", "ground_frames"}


def test_bench_sim_prints_its_keys_as_the_last_line(tmp_path):
    res = CliRunner().invoke(cli, ["bench", "sim", "--scenario", "short", "--frames", "20",
                                   "--json", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    last = json.loads(res.output.strip().splitlines()[-1])
    assert KEYS <= set(last)
    assert last["waypoints_total"] == 2 and last["realtime_factor_sil"] > 0
    # the ground frame was on in the timed run, registering some of the frames
    assert 0 < last["ground_frames_registered"] < last["ground_frames"]
    assert (tmp_path / "sil" / "record.mcap").is_file()
