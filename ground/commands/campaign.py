"""``agc campaign SPEC.toml`` and ``agc sweep SCENARIO --set KEY=V1,V2``: many simulated
sessions on a local process pool or a Dask cluster, one table of outcomes.

Thin commands over ``ground.sim.campaign`` (the spec format, the engines, the judge of
wrong motion); see its docstring for the campaign file.
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import click

SPEC_HELP = """Run every fault of SPEC.toml (default: the built-in campaign, every fault the
simulator can inject) and a reference run for every seed, in simulation
with the real firmware in MicroPython for the radio faults, and print the table of
outcomes: wrong motions (must be 0), time from the fault to the wheels stopped, whether
the session recovered or stopped cleanly, whether its record is complete.

\b
Example SPEC.toml:
    scenario = "short"
    seeds = [0, 1]
    [[fault]]
    kind = "dropout"      # dropout corrupt duplicate delay reorder occlusion freeze kill
    at_s = 12.0
    duration_s = 1.0      # inf = for good
    [[fault]]
    kind = "corrupt"
    rate = 1e-3           # per byte
    at_s = 8.0
    duration_s = inf
"""


def _out_dir(out: Path | None, what: str) -> Path:
    if out is not None:
        return out
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path.cwd() / "agc-runs" / f"{what}-{stamp}"


def _engine_options(f):
    f = click.option("--dask", "dask_address", metavar="ADDRESS", default=None,
                     help="Run on an existing Dask cluster (tcp://SCHEDULER:8786); "
                          "'local' starts a LocalCluster of --workers workers.")(f)
    f = click.option("--workers", type=click.IntRange(1, 256), default=2, show_default=True,
                     help="Local worker processes (or LocalCluster workers with --dask local).")(f)
    f = click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
                     help="Folder for the records and results.json/csv "
                          "(default agc-runs/<kind>-<time>).")(f)
    f = click.option("--json", "as_json", is_flag=True,
                     help="End with the summary as one JSON line.")(f)
    return f


def _run(tasks, workers, dask_address, quiet=False):
    from ground.sim.campaign import run_tasks

    def progress(row):
        if not quiet:
            click.echo(f"  done: {row['name']} (seed {row['seed']}) in {row['wall_s']:.1f} s", err=True)

    engine = "dask" if dask_address else "process"
    return run_tasks(tasks, engine=engine, workers=workers, dask=dask_address, progress=progress)


@click.command(help=SPEC_HELP)
@click.argument("spec", type=click.Path(dir_okay=False, path_type=Path), required=False)
@click.option("--only", "only", multiple=True, metavar="TEXT",
              help="Run only the runs whose name contains TEXT (case-insensitive; "
                   "repeatable), e.g. --only UAV --only GPS --only 'via MAVLink'.")
@_engine_options
def campaign(spec: Path | None, only: tuple[str, ...], out: Path | None, workers: int,
             dask_address: str | None, as_json: bool) -> None:
    import time

    from ground.sim.campaign import (DEFAULT_CAMPAIGN, format_table, load_campaign, select_tasks,
                                     summarize, write_results)

    spec = spec or DEFAULT_CAMPAIGN
    cs = load_campaign(spec)
    tasks = select_tasks(cs.tasks(), only)   # a bad --only fails before any folder is made
    out = _out_dir(out, "campaign")
    tasks = select_tasks(cs.tasks(out), only)
    click.echo(f"campaign {spec}: {len(tasks)} runs of {cs.scenario} "
               f"({'Dask ' + dask_address if dask_address else f'{workers} local workers'})", err=True)
    wall0 = time.perf_counter()
    rows = _run(tasks, workers, dask_address)
    wall = time.perf_counter() - wall0
    summary = summarize(rows)
    summary["wall_s"] = round(wall, 1)
    summary["runs_per_hour"] = round(3600.0 * len(rows) / wall, 1) if wall > 0 else None
    summary["engine"] = f"dask {dask_address}" if dask_address else f"process x{workers}"
    path = write_results(rows, summary, out)
    click.echo(format_table(rows))
    click.echo("")
    click.echo(f"wrong motions          {summary['wrong_motion_events']}")
    worst = summary["fault_to_stop_ms_max"]
    click.echo(f"fault -> wheels at 0   {'n/a' if worst is None else f'{worst:.0f} ms'} (worst, runs moving at the fault)")
    click.echo(f"outcomes               {summary['recovered']} recovered, {summary['stopped_cleanly']} "
               f"stopped cleanly, {summary['stopped_by_failsafe']} stopped by the board's failsafe, "
               f"{summary['not_stopped']} not stopped")
    click.echo(f"records complete       {summary['records_complete']}/{summary['runs']}")
    click.echo(f"throughput             {summary['runs_per_hour']} runs/hour ({summary['engine']}, "
               f"{summary['wall_s']} s)")
    click.echo(f"results                {path}")
    if as_json:
        click.echo(json.dumps(summary))


@click.command(help="Run a scenario over a grid of settings (the product of every --set) "
                    "and seeds; print each point's figures of merit.")
@click.argument("scenario")
@click.option("--set", "assignments", multiple=True, metavar="KEY=V1[,V2...]",
              help="A scenario key (dotted, as in the scenario file) and the values to try, "
                   "e.g. --set gains.K=0.05,0.1,0.2; repeat for a grid.")
@click.option("--seeds", type=click.IntRange(1, 1000), default=1, show_default=True,
              help="Seeds per grid point (0..N-1).")
@click.option("--mode", type=click.Choice(["dynamics", "sil"]), default="dynamics", show_default=True,
              help="dynamics: the firmware's own code in-process (fast); sil: the real firmware in MicroPython.")
@click.option("--duration", type=click.FloatRange(min=1.0), default=None,
              help="Cap each run at this many simulated seconds.")
@_engine_options
def sweep(scenario: str, assignments: tuple[str, ...], seeds: int, mode: str,
          duration: float | None, out: Path | None, workers: int, dask_address: str | None,
          as_json: bool) -> None:
    from ground.sim.campaign import parse_assignment, sweep_tasks, write_results

    grid = [parse_assignment(a) for a in assignments]
    out = _out_dir(out, "sweep")
    tasks = sweep_tasks(scenario, grid, range(seeds), mode=mode, duration_s=duration, out_dir=out)
    click.echo(f"sweep {scenario}: {len(tasks)} runs", err=True)
    rows = _run(tasks, workers, dask_address)
    write_results(rows, {"runs": len(rows)}, out)
    for r in rows:
        rms = r.get("image_offset_rms_m")
        click.echo(f"{r['name']:<40} seed {r['seed']}  waypoints {r['waypoints_reached']}/"
                   f"{r['waypoints_total']}  offset RMS {'n/a' if rms is None else f'{rms:.3f} m'}  "
                   f"{r['reason']}")
    if as_json:
        click.echo(json.dumps({"runs": rows}))
