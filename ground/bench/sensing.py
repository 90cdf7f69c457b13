"""``agc bench sensing``: the paper scenario under a real autopilot's sensing errors.

Three runs of one scenario and seed, on one machine load (``sensing_figures``):

1. the truth-fed reference: the UAV link reports the simulator's exact state and
   the video latency is known (the figures of ``agc bench sim``);
2. with the sensing errors of the scenario's ``[sensing]`` table
   (``ground.sim.sensing``: attitude noise and bias, late attitude, barometer, GPS,
   and a video latency drawn from its range that the session is NOT told): the
   session estimates the latency in flight (``ground.core.latency``) ->
   ``paper_in_view_fraction``, ``paper_image_offset_rms_m`` (settled, from the
   simulator's truth), ``paper_waypoints_reached``, ``paper_waypoint_error_m`` (true
   distance of the UGV's axle point to each waypoint when the session declared it
   reached, worst: GPS-placed waypoints expose the GPS error) and
   ``latency_estimate_error_ms`` (the session's final estimate against the drawn
   latency);
3. the same errors, but the session told the true latency -> the offset the
   estimate is compared with: ``offset_ratio_estimated_vs_true_latency``.

The keys carry a suffix naming the UAV path (``_inprocess`` here; ``agc bench
mavlink`` reports the same through MAVLink as ``_mavlink``).  Targets (issue 8):
in view 1.0, image offset <= 0.05 m, every waypoint reached, latency error <= 10 ms,
offset ratio <= 1.2.  Nothing here asserts them; the figures are printed as measured.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any, Callable

import click

Runner = Callable[..., Any]


def _metrics(run_dir: Path, runner: Runner, *args: Any, **kw: Any) -> tuple[dict, str]:
    """Run and score one simulation; an aborted session still has its record."""
    from ground.errors import AgcError
    from ground.infra.record import read_record, record_metrics

    try:
        reason = runner(*args, **kw).result.reason
    except AgcError as exc:
        reason = f"aborted: {exc}"
    return record_metrics(read_record(run_dir / "record.mcap")), reason


def sensing_figures(scenario: str, seed: int, out: Path, mode: str = "sil",
                    suffix: str = "inprocess", runner: Runner | None = None,
                    echo: Callable[[str], None] = click.echo) -> dict[str, Any]:
    """The three runs above; ``runner(scenario, out_dir, seed=, mode=, sensing=, **session
    overrides)`` runs one (default ``ground.sim.rig.run_simulation``; the MAVLink bench
    passes its own).  Returns the figures keyed ``<name>_<suffix>``."""
    from ground.commands.sim import _fmt as f
    from ground.sim.rig import run_simulation
    from ground.sim.scenario import load_scenario
    from ground.sim.sensing import UavSensing

    run = runner or run_simulation
    sc = load_scenario(scenario)
    truth_lat = UavSensing(sc.sensing, seed).video_latency_s  # the simulator's side
    ref, ref_reason = _metrics(out / "truth", run_simulation, sc, out / "truth", seed=seed,
                               mode=mode, sensing=False)
    err, err_reason = _metrics(out / "errors", run, sc, out / "errors", seed=seed, mode=mode,
                               sensing=True)
    told, told_reason = _metrics(out / "told", run, sc, out / "told", seed=seed, mode=mode,
                                 sensing=True, estimate_latency=False, video_delay_s=truth_lat)
    ratio = (err["image_offset_rms_m"] / told["image_offset_rms_m"]
             if err["image_offset_rms_m"] is not None and told["image_offset_rms_m"] else None)
    echo(f"truth-fed ({mode}, in process): {ref_reason}; waypoints {ref['waypoints_reached']}/"
         f"{ref['waypoints_total']}, in view {f(ref['in_view_fraction'], '.4f')}, image offset "
         f"RMS {f(ref['image_offset_rms_m'], '.4f')} m, waypoint error "
         f"{f(ref['waypoint_error_m'], '.3f')} m")
    echo(f"with errors ({suffix}, video latency {truth_lat * 1e3:.1f} ms not told): "
         f"{err_reason}; waypoints {err['waypoints_reached']}/{err['waypoints_total']}, in view "
         f"{f(err['in_view_fraction'], '.4f')}, image offset RMS "
         f"{f(err['image_offset_rms_m'], '.4f')} m, waypoint error "
         f"{f(err['waypoint_error_m'], '.3f')} m")
    echo(f"latency estimate {f(err['latency_estimate_s'] and err['latency_estimate_s'] * 1e3, '.1f')}"
         f" ms (trusted: {err['latency_trusted']}), error "
         f"{f(err['latency_estimate_error_ms'], '.2f')} ms against the video latency; the UAV "
         f"link places attitude {f(err['attitude_clock_error_ms'], '.1f')} ms late, against "
         f"that timeline the error is {f(err['latency_estimate_error_ms_link_timeline'], '.2f')} ms")
    echo(f"told the true latency: {told_reason}; image offset RMS "
         f"{f(told['image_offset_rms_m'], '.4f')} m; ratio estimated / true "
         f"{f(ratio, '.3f')}")
    s = f"_{suffix}"
    return {
        "scenario": scenario, "seed": seed, "mode": mode,
        "paper_in_view_fraction" + s: err["in_view_fraction"],
        "paper_image_offset_rms_m" + s: err["image_offset_rms_m"],
        "paper_waypoints_reached" + s: err["waypoints_reached"],
        "paper_waypoints_total" + s: err["waypoints_total"],
        "paper_waypoint_error_m" + s: err["waypoint_error_m"],
        "paper_reason" + s: err_reason,
        "latency_true_ms" + s: truth_lat * 1e3,
        "latency_estimate_ms" + s: (err["latency_estimate_s"] * 1e3
                                    if err["latency_estimate_s"] is not None else None),
        "latency_estimate_error_ms" + s: err["latency_estimate_error_ms"],
        "attitude_clock_error_ms" + s: err["attitude_clock_error_ms"],
        "latency_estimate_error_ms_link_timeline" + s: err["latency_estimate_error_ms_link_timeline"],
        "image_offset_rms_m_true_latency" + s: told["image_offset_rms_m"],
        "offset_ratio_estimated_vs_true_latency" + s: ratio,
        "truth_in_view_fraction": ref["in_view_fraction"],
        "truth_image_offset_rms_m": ref["image_offset_rms_m"],
        "truth_waypoints_reached": ref["waypoints_reached"],
        "truth_waypoint_error_m": ref["waypoint_error_m"],
    }


@click.command()
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario to run (a built-in name or a .toml file); its [sensing] table "
                   "sets the errors.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the runs (and of the drawn errors and video latency).")
@click.option("--mode", type=click.Choice(["sil", "dynamics"]), default="sil", show_default=True,
              help="sil: rendered video, marker tracking, the firmware in MicroPython; "
                   "dynamics: projected markers, firmware in process (fast).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep the runs' records here (default: a temporary folder).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_sensing(scenario: str, seed: int, mode: str, out: Path | None, as_json: bool) -> None:
    """The paper figures under a real autopilot's sensing errors, the truth-fed ones beside."""
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="agc-bench-sensing-")
        out = Path(tmp.name)
    try:
        result = sensing_figures(scenario, seed, out, mode=mode)
        if as_json:
            click.echo(json.dumps(result))
    finally:
        if tmp is not None:
            tmp.cleanup()
