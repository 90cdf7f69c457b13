"""``agc bench campaign``: how fast a fault campaign runs, on 1 and on 2 Dask workers.

Runs the same tasks (a slice of the default campaign: the radio faults with the real
firmware in MicroPython, the others with the in-process board, ``--mode``) three
times, in one process and on one machine load:

1. a Dask ``LocalCluster`` of 1 worker (one process, one thread) -- the baseline;
2. a ``LocalCluster`` of 2 workers;
3. the local process pool of 2 workers (``agc campaign``'s default engine).

Reports ``campaign_runs_per_hour_1_worker``, ``campaign_runs_per_hour_2_workers``, the
speed-up of 2 Dask workers over 1, the process pool's rate, and whether the three
tables are identical (``results_identical``: every column but wall time, paths and the
record's message count; see ``ground.sim.campaign.comparable``).  A sil run keeps
about 1.3 cores busy (the session, the MicroPython firmware, the render thread), so on
a 2-core machine two sil workers cannot double the rate; ``--mode dynamics`` measures
the engines with single-threaded runs.  Nothing here asserts a timing.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import click


@click.command()
@click.option("--runs", type=click.IntRange(2, 64), default=6, show_default=True,
              help="Tasks per engine (taken from the default campaign, seed 0 first).")
@click.option("--mode", type=click.Choice(["mixed", "dynamics"]), default="mixed", show_default=True,
              help="mixed: radio faults with the real firmware (sil), the rest in process; "
                   "dynamics: every task with the in-process board.")
@click.option("--duration", type=click.FloatRange(min=5.0), default=20.0, show_default=True,
              help="Simulated seconds per run.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_campaign(runs: int, mode: str, duration: float, as_json: bool) -> None:
    """Campaign throughput on 1 and 2 Dask workers and on the local process pool."""
    from ground.sim.campaign import DEFAULT_CAMPAIGN, comparable, load_campaign, run_tasks

    cs = load_campaign(DEFAULT_CAMPAIGN)
    cs.duration_s = duration
    cs.faults = [(n, f) for n, f in cs.faults if f.kind != "kill"]  # kills run in real time
    if mode == "dynamics":
        cs.mode = "dynamics"
    figures: dict = {"runs": runs, "mode": mode, "duration_s": duration}
    tables = {}
    with tempfile.TemporaryDirectory(prefix="agc-bench-campaign-") as tmp:
        for label, engine, workers in (("1_worker", "dask", 1), ("2_workers", "dask", 2),
                                       ("process_2", "process", 2)):
            tasks = cs.tasks(Path(tmp) / label)[:runs]
            if mode == "dynamics":
                for t in tasks:
                    t["mode"] = "dynamics"
            t0 = time.perf_counter()
            rows = run_tasks(tasks, engine=engine, workers=workers, dask="local")
            wall = time.perf_counter() - t0
            tables[label] = comparable(rows)
            key = ("campaign_runs_per_hour_" + label) if engine == "dask" else "process_pool_runs_per_hour_2"
            figures[key] = round(3600.0 * len(rows) / wall, 1)
            figures[f"wall_s_{label}"] = round(wall, 1)
            click.echo(f"{label:<10} {len(rows)} runs in {wall:6.1f} s = {figures[key]:7.1f} runs/hour",
                       err=True)
    figures["dask_speedup_2_over_1"] = round(figures["campaign_runs_per_hour_2_workers"]
                                             / figures["campaign_runs_per_hour_1_worker"], 3)
    figures["results_identical"] = tables["1_worker"] == tables["2_workers"] == tables["process_2"]
    figures["wrong_motion_events"] = sum(r["wrong_motion_events"] for r in tables["1_worker"])
    for k, v in figures.items():
        click.echo(f"{k:<40} {v}")
    if as_json:
        click.echo(json.dumps(figures))
