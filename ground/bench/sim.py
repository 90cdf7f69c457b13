"""``agc bench sim``: the paper scenario end to end, timed and scored.

Runs, in one process and on one machine load:

1. the scenario with everything in the loop (``sil``: rendered 640x480 video at
   30 fps, marker tracking, the visual ground frame at the session's default
   registration rate, the real firmware in the real MicroPython interpreter, the
   session record) -> ``realtime_factor_sil`` and the tracking figures
   (``in_view_fraction`` after take-off, ``image_offset_rms_m`` after settling,
   ``waypoints_reached`` / ``waypoints_total``, ``tau_fit_error``: the worst relative
   error of the e_X time constant against 1/K over the waypoints);
   the same run without the ground frame, right after it, is its baseline
   (``realtime_factor_sil_no_ground_frame``; ``ground_frame_slowdown`` = that factor
   over ``realtime_factor_sil``, which the machine's load moves less than either), and
   with ``--every-frame`` the ground frame registering every frame (as before
   ``register_hz``, ``realtime_factor_sil_every_frame``); each run's process CPU
   time (all threads, the MicroPython child not counted) as ``*_cpu_s``, and how many
   frames the ground frame registered (``ground_frames_registered`` of
   ``ground_frames``);
2. the same with tilt compensation switched off -- the baseline the compensation is
   measured against (``image_offset_rms_m_uncompensated``; that run usually loses
   the UGV and aborts, which is the point);
3. the session in the dynamics-only mode (firmware in process, projected markers, record
   on) -> ``realtime_factor_session_dynamics``;
4. the simulator's own figures (``ground.sim.bench``): ``realtime_factor_dynamics``
   (both robots, the firmware's law and the UAV position loop, no rendering, vision,
   firmware process or session) and ``render_ms_640x480``.

Targets (issue 5): realtime_factor_sil >= 10 (with the ground frame on), realtime_factor_dynamics >= 200,
render_ms_640x480 <= 2, in_view_fraction == 1, waypoints_reached == waypoints_total,
image_offset_rms_m <= 0.10 and below the uncompensated figure, tau_fit_error <= 0.15.
Timings depend on the machine's load; nothing here asserts them.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import click


@click.command()
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario to run (a built-in name or a .toml file).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the runs.")
@click.option("--frames", type=click.IntRange(min=1), default=200, show_default=True,
              help="Frames timed for render_ms_640x480.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep the runs' records and figures here (default: a temporary folder).")
@click.option("--every-frame", is_flag=True,
              help="Also run the scenario with the ground frame registering every frame "
                   "(the cost before register_hz; about a minute more).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_sim(scenario: str, seed: int, frames: int, out: Path | None, every_frame: bool,
              as_json: bool) -> None:
    """Real-time factors, render time and the paper's tracking figures, in one run."""
    from ground.commands.sim import _fmt as f
    from ground.core.groundframe import GroundFrameParams
    from ground.errors import AgcError
    from ground.sim.rig import run_simulation
    from ground.infra.record import read_record, record_metrics

    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="agc-bench-sim-")
        out = Path(tmp.name)
    try:
        load0 = os.getloadavg()[0]
        sil, sil_cpu = _timed_sil(run_simulation, scenario, out / "sil", seed)
        m = sil.metrics
        _echo_sil("sil", scenario, sil, sil_cpu, "ground frame on")
        base, base_cpu = _timed_sil(run_simulation, scenario, out / "sil_no_ground_frame", seed,
                                    ground_frame=False)
        _echo_sil("sil", scenario, base, base_cpu, "ground frame off (baseline)")
        every = every_cpu = None
        if every_frame:
            every, every_cpu = _timed_sil(
                run_simulation, scenario, out / "sil_every_frame", seed,
                ground_frame_params=GroundFrameParams(register_hz=0.0),
                ground_frame_worker=False)
            _echo_sil("sil", scenario, every, every_cpu, "ground frame registering every frame")
        load1 = os.getloadavg()[0]
        summary = sil.result.summary
        slowdown = base.realtime_factor / sil.realtime_factor
        click.echo(f"ground frame: {summary.get('ground_frames_registered')} of "
                   f"{sum((summary.get('ground_frame') or {}).values())} frames registered; "
                   f"{slowdown:.2f}x the time of the run without it (load average "
                   f"{load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores)")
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
            "realtime_factor_sil_no_ground_frame": round(base.realtime_factor, 2),
            "realtime_factor_sil_every_frame": round(every.realtime_factor, 2)
            if every is not None else None,
            "ground_frame_slowdown": round(slowdown, 3),
            "ground_frame_slowdown_every_frame": round(base.realtime_factor
                                                       / every.realtime_factor, 3)
            if every is not None else None,
            "ground_frames_registered": summary.get("ground_frames_registered"),
            "ground_frames": sum((summary.get("ground_frame") or {}).values()),
            "sil_cpu_s": round(sil_cpu, 2),
            "sil_no_ground_frame_cpu_s": round(base_cpu, 2),
            "sil_every_frame_cpu_s": round(every_cpu, 2) if every_cpu is not None else None,
            "waypoints_reached_no_ground_frame": base.metrics.get("waypoints_reached"),
            "image_offset_rms_m_no_ground_frame": base.metrics.get("image_offset_rms_m"),
            "waypoints_reached_every_frame": every.metrics.get("waypoints_reached")
            if every is not None else None,
            "image_offset_rms_m_every_frame": every.metrics.get("image_offset_rms_m")
            if every is not None else None,
            "load_average_1min": [round(load0, 2), round(load1, 2)],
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


def _timed_sil(run_simulation: Any, scenario: str, out: Path, seed: int,
               **over: Any) -> tuple[Any, float]:
    """One ``sil`` run and the process CPU time it took (s, all threads)."""
    c0 = time.process_time()
    run = run_simulation(scenario, out, seed=seed, mode="sil", **over)
    return run, time.process_time() - c0


def _echo_sil(label: str, scenario: str, run: Any, cpu_s: float, what: str) -> None:
    click.echo(f"{label:<8} {scenario}, {what}: {run.sim_s:.1f} sim s in {run.wall_s:.1f} s "
               f"wall = {run.realtime_factor:.1f}x real time, {cpu_s:.1f} s CPU (rendering "
               f"{run.render_s:.1f} s on its worker thread, overlapped; firmware round trips "
               f"{run.firmware_s:.1f} s; the rest of the main thread "
               f"{run.wall_s - run.firmware_s:.1f} s)")
