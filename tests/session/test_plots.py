"""The figures and the summary drawn from a record: what a reader of the report sees.

One paper run in the fast dynamics mode feeds every test here (module fixture)."""

from __future__ import annotations

import math

import pytest
from click.testing import CliRunner

from ground.cli import cli, main
from ground.infra.record import read_record, record_metrics
from ground.mission import plots


@pytest.fixture(scope="module")
def paper_record(simulated_record):
    return simulated_record("paper", "dynamics")


@pytest.fixture(scope="module")
def paper_data(paper_record):
    return read_record(paper_record)


@pytest.fixture(scope="module")
def short_record(simulated_record):
    return simulated_record("short", "dynamics", 20.0)


def _agc(args):
    """Exit status of `agc ARGS` as the console script ends (main() returns on success)."""
    try:
        main(args)
    except SystemExit as exc:
        return exc.code or 0
    return 0


def _legend_handle(ax, label):
    leg = ax.get_legend()
    for handle, text in zip(leg.legend_handles, leg.get_texts()):
        if text.get_text() == label:
            return handle
    raise AssertionError(f"no legend entry {label!r}: {[t.get_text() for t in leg.get_texts()]}")


def test_the_true_ugv_track_is_drawn_over_the_estimate_and_the_estimate_has_a_visible_symbol(paper_data):
    fig = plots.draw_trajectories(paper_data)
    ax = fig.axes[0]
    est = next(l for l in ax.lines if l.get_gid() == "ugv_estimate")
    truth = next(l for l in ax.lines if l.get_gid() == "ugv_truth")
    assert est.get_zorder() < truth.get_zorder()
    handle = _legend_handle(ax, "UGV (from the video)")
    assert handle.get_markersize() >= 4 and (handle.get_alpha() or 1.0) >= 0.8


def test_no_tau_label_sits_under_a_legend(paper_data):
    fig = plots.draw_tracking(paper_data)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    labels = [t for t in fig.axes[0].texts if t.get_gid() == "tau_label"]
    assert len(labels) == 4  # one per waypoint of the paper's route
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    for text in labels:
        for leg in legends:
            assert not text.get_window_extent(r).overlaps(leg.get_window_extent(r)), text.get_text()


def test_d_of_t_draws_L_and_the_switching_distance(paper_data):
    data = paper_data
    ax = plots.draw_d_alpha(data).axes[0]
    levels = {l.get_label(): l.get_ydata()[0] for l in ax.lines if len(set(l.get_ydata())) == 1}
    switching = [y for label, y in levels.items() if label.startswith("switching distance")]
    assert switching == [pytest.approx(data.meta["reach_distance"])]
    assert any(label.startswith("L = ") for label in levels)


def test_the_summary_says_which_frames_the_offset_rms_covers(short_record, tmp_path):
    data = read_record(short_record)
    m = record_metrics(data)
    # The after-acquisition RMS, recomputed here from the truth frames themselves.
    t_track = next(t for t, p in data.messages("/session/phase") if p["phase"] == "track")
    offs = [x["offset_m"] for t, x in data.messages("/sim/truth") if t >= t_track]
    assert m["image_offset_rms_after_acquire_m"] == pytest.approx(
        math.sqrt(sum(o * o for o in offs) / len(offs)))
    # The first convergence is in it, not in the settled figure.
    assert m["image_offset_rms_after_acquire_m"] > 2 * m["image_offset_rms_m"]
    w = m["settled_window"]
    res = CliRunner().invoke(cli, ["plot", str(short_record), "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert (f"over {w['frames']} of the {len(offs)} frames after acquisition: from "
            f"t = {t_track + 10:.1f} s") in res.output
    assert f"over all {len(offs)} frames after acquisition (t >= {t_track:.1f} s)" in res.output
    assert "TRUNCATED" not in res.output


def test_plot_into_a_folder_that_cannot_be_made_is_one_clear_error(short_record, capsys):
    assert _agc(["plot", str(short_record), "--out", "/proc/x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write the figures into /proc/x" in err


def test_a_truncated_record_never_looks_like_a_complete_run(short_record, tmp_path):
    cut = tmp_path / "cut.mcap"
    raw = short_record.read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])  # as a killed writer leaves it: no footer
    data = read_record(cut)
    assert data.truncated and data.summary == {}
    span = data.time_span()
    assert 0 < span[1] < read_record(short_record).time_span()[1]
    fig = plots.draw_trajectories(data)
    assert fig._suptitle is not None and fig._suptitle.get_text().startswith("TRUNCATED record")
    res = CliRunner().invoke(cli, ["plot", str(cut), "--out", str(tmp_path / "figs")])
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith("TRUNCATED record")  # the summary's first line
    assert "is TRUNCATED" in res.stderr and f"to {span[1]:.2f} s" in res.stdout


def test_sim_over_an_existing_record_refuses_and_keeps_it(tmp_path, capsys):
    from ground.infra.record import Recorder

    out = tmp_path / "run"
    with Recorder(out / "record.mcap") as rec:
        rec.log(0.0, "an earlier run")
    before = (out / "record.mcap").read_bytes()
    args = ["sim", "short", "--mode", "dynamics", "--quiet", "--duration", "1", "--out", str(out)]
    assert _agc(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already holds a session record" in err and "--overwrite" in err
    assert (out / "record.mcap").read_bytes() == before
    assert _agc(args + ["--overwrite"]) == 0
    assert read_record(out / "record.mcap").meta["scenario"] == "short"
