"""``agc bench sim``: the paper scenario end to end, timed and scored.

Runs, in one process and on one machine load:

1. the scenario with everything in the loop (``sil``: rendered 640x480 video at
   30 fps, marker tracking, the real firmware in the real MicroPython interpreter,
   the session record) -> ``realtime_factor_sil`` and the tracking figures
   (``in_view_fraction`` after take-off, ``image_offset_rms_m`` after settling,
   ``waypoints_reached`` / ``waypoints_total``, ``tau_fit_error``: the worst relative
   error of the e_X time constant against 1/K over the waypoints);
2. the same with tilt compensation switched off -- the baseline the compensation is
   measured against (``image_offset_rms_m_uncompensated``; that run usually loses
   the UGV and aborts, which is the point);
3. the session in the dynamics-only mode (firmware in process, projected markers, record
   on) -> ``realtime_factor_session_dynamics``;
4. the simulator's own figures (``ground.sim.bench``): ``realtime_factor_dynamics``
   (both robots, the firmware's law and the UAV position loop, no rendering, vision,
   firmware process or session) and ``render_ms_640x480``.

Targets (issue 5): realtime_factor_sil >= 10, realtime_factor_dynamics >= 200,
render_ms_640x480 <= 2, in_view_fraction == 1, waypoints_reached == waypoints_total,
image_offset_rms_m <= 0.10 and below the uncompensated figure, tau_fit_error <= 0.15.
Timings depend on the machine's load; nothing here asserts them.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import click


@click.command()
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario to run (a built-in name or a .toml file).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the runs.")
@click.option("--frames", type=click.IntRange(min=1), default=200, show_default=True,
              help="Frames timed for render_ms_640x480.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep the runs' records and figures here (default: a temporary folder).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_sim(scenario: str, seed: int, frames: int, out: Path | None, as_json: bool) -> None:
    """Real-time factors, render time and the paper's tracking figures, in one run."""
    from ground.commands.sim import _fmt as f
    from ground.errors import AgcError
    from ground.sim.rig import run_simulation
    from ground.infra.record import read_record, record_metrics

    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="agc-bench-sim-")
        out = Path(tmp.name)
    try:
        sil = run_simulation(scenario, out / "sil", seed=seed, mode="sil")
        m = sil.metrics
        click.echo(f"sil      {scenario}: {sil.sim_s:.1f} sim s in {sil.wall_s:.1f} s wall "
                   f"= {sil.realtime_factor:.1f}x real time (rendering {sil.render_s:.1f} s on "
                   f"its worker thread, overlapped; firmware round trips "
                   f"{sil.firmware_s:.1f} s; the rest of the main thread "
                   f"{sil.wall_s - sil.firmware_s:.1f} s)")
        try:
            unc_run = run_simulation(scenario, out / "uncompensated", seed=seed, mode="sil",
                                     compensate=False)
            unc_reason = unc_run.result.reason
        except AgcError as exc:
            unc_reason = f"aborted: {exc}"
        unc = record_metrics(read_record(out / "uncompensated" / "record.mcap"))
        dyn = run_simulation(scenario, out / "dynamics", seed=seed, mode="dynamics")
        click.echo(f"session  {scenario}, dynamics-only mode (firmware in process, projected "
                   f"markers, record on): {dyn.sim_s:.1f} sim s in {dyn.wall_s:.2f} s wall "
                   f"= {dyn.realtime_factor:.0f}x real time")
        from ground.sim import bench as world_bench

        rtf_dyn = world_bench.dynamics_realtime_factor(60.0, scenario, seed)
        click.echo(f"dynamics {scenario}: both robots, the firmware law and the UAV position "
                   f"loop (ground.sim.bench): {rtf_dyn:.0f}x real time")
        render_ms = world_bench.render_ms(640, 480, frames, scenario, seed)
        click.echo(f"render   640x480: {render_ms:.2f} ms per frame (ground.sim.bench, "
                   f"{frames} frames)")

        click.echo(f"waypoints reached {m['waypoints_reached']}/{m['waypoints_total']}; "
                   f"UGV in view {f(m['in_view_fraction'], '.4f')} of frames after take-off")
        click.echo(f"image offset RMS (after settling): compensated "
                   f"{f(m['image_offset_rms_m'], '.4f')} m, uncompensated "
                   f"{f(unc['image_offset_rms_m'], '.4f')} m ({unc_reason}); "
                   f"in view without compensation {f(unc['in_view_fraction'], '.3f')}")
        taus = ", ".join(f"{t:.2f}" for t in m.get("tau_fit_s", []))
        click.echo(f"e_X time constants {taus} s against 1/K; worst error "
                   f"{f(m['tau_fit_error'], '.3f')}")
        result = {
            "scenario": scenario,
            "realtime_factor_sil": round(sil.realtime_factor, 2),
            "realtime_factor_dynamics": round(rtf_dyn, 1),
            "realtime_factor_session_dynamics": round(dyn.realtime_factor, 1),
            "render_ms_640x480": round(render_ms, 3),
            "in_view_fraction": m["in_view_fraction"],
            "image_offset_rms_m": m["image_offset_rms_m"],
            "image_offset_rms_m_uncompensated": unc["image_offset_rms_m"],
            "in_view_fraction_uncompensated": unc["in_view_fraction"],
            "waypoints_reached": m["waypoints_reached"],
            "waypoints_total": m["waypoints_total"],
            "tau_fit_error": m["tau_fit_error"],
            "sil_wall_s": round(sil.wall_s, 2), "sil_sim_s": round(sil.sim_s, 2),
            "sil_render_s": round(sil.render_s, 2), "sil_firmware_s": round(sil.firmware_s, 2),
            "dynamics_waypoints_reached": dyn.metrics.get("waypoints_reached"),
        }
        if as_json:
            click.echo(json.dumps(result))
    finally:
        if tmp is not None:
            tmp.cleanup()
