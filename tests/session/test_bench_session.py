"""``agc bench session --json``: runs agc run's loop and the UDP stream, prints figures."""

from __future__ import annotations

import json
import math
import shutil

import pytest
from click.testing import CliRunner

from ground.cli import cli

pytestmark = pytest.mark.skipif(shutil.which("micropython") is None or shutil.which("ffmpeg") is None,
                                reason="needs the micropython and ffmpeg commands")


def test_bench_session_prints_its_figures_as_one_json_line():
    res = CliRunner().invoke(cli, ["bench", "session", "--json", "--seconds", "3",
                                   "--stream-seconds", "1.5", "--only", "session_loop",
                                   "--only", "stream"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    fig = json.loads(res.output.strip().splitlines()[-1])
    for key in ("frame_to_wire_ms_p50", "frame_to_wire_ms_p99", "loop_jitter_ms_p99",
                "stream_delay_ms_p50", "stream_delay_ms_p99", "tracker_ms_p50",
                "bare_loop_jitter_ms_p99", "stream_delay_default_ms_p50"):
        assert isinstance(fig[key], float) and math.isfinite(fig[key]) and fig[key] >= 0, key
    assert fig["frame_to_wire_ms_p50"] <= fig["frame_to_wire_ms_p99"]
    assert fig["frame_to_wire_samples"] >= 20  # the session tracked and drove
    assert fig["session_stop_reason"] == "the video ended" and fig["video_size"] == "1280x720"
    assert fig["stream_frames"] >= 10


def test_bench_session_record_kill_figure():
    # wheel_install is the same code as tests/test_install.py; not run twice.
    res = CliRunner().invoke(cli, ["bench", "session", "--json", "--only", "record_kill"],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    fig = json.loads(res.output.strip().splitlines()[-1])
    assert set(fig) >= {"record_recovered_fraction_after_kill", "record_recovered_fraction_of_all"}
    assert 0.0 <= fig["record_recovered_fraction_of_all"] <= fig["record_recovered_fraction_after_kill"] <= 1.0
    assert fig["record_messages_written_before_margin"] > 500  # three real runs of the writer
    assert "frame_to_wire_ms_p50" not in fig  # --only
