"""``agc sim``: fly a scenario in the simulated world, end to end, and draw its figures.

The UGV's real firmware runs in the real MicroPython interpreter behind a serial
link (software in the loop), the UAV is the simulated quadcopter, the video is the
rendered UAV camera; the ground session is the same code that drives real robots.
Writes ``record.mcap`` (opens in Foxglove) and the PNG figures into ``--out``.
"""

from __future__ import annotations

import datetime
import math
from pathlib import Path

import click

from ground.hmi.cli import hmi_option, start_hmi


def _default_out() -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path.cwd() / "agc-runs" / stamp
    out, n = base, 1
    while out.exists():
        out = base.with_name(f"{stamp}-{n}")
        n += 1
    return out


def _fmt(v, fmt: str, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:{fmt}}{unit}"


def print_summary(metrics: dict, run=None, figures=(), record_path=None) -> None:
    """The run's figures of merit, one per line (stdout)."""
    m = metrics
    lines = []
    if m.get("truncated"):
        lines.append(f"TRUNCATED record       {m['truncated']}")
    lines += [
        f"waypoints reached      {m.get('waypoints_reached')}/{m.get('waypoints_total')}",
        f"duration               {_fmt(m.get('duration_s'), '.1f', ' s')}",
    ]
    if m.get("in_view_fraction") is not None:
        lines.append(f"UGV in view            {100 * m['in_view_fraction']:.1f} % of frames after take-off")
    if m.get("detected_fraction") is not None:
        lines.append(f"UGV detected           {100 * m['detected_fraction']:.1f} % of frames after take-off")
    where = ("from the image centre, on the ground" if m.get("offset_source", "truth") == "truth"
             else "measured: R_c from the nadir, level frame")
    w = m.get("settled_window") or {}
    if w.get("t_from") is not None:
        covers = (f"{w['frames']} of the {w['frames_tracked']} frames after acquisition: from "
                  f"t = {w['t_from']:.1f} s ({w['initial_settle_s']:g} s after tracking began), "
                  f"without the {w['settle_s']:g} s after each new waypoint")
    else:
        covers = "no settled frames: the UGV was never tracked"
    lines.append(f"UGV image offset RMS   {_fmt(m.get('image_offset_rms_m'), '.3f', ' m')} settled "
                 f"({where})")
    lines.append(f"                       over {covers}")
    if w.get("t_track") is not None:
        lines.append(f"UGV image offset RMS   {_fmt(m.get('image_offset_rms_after_acquire_m'), '.3f', ' m')}"
                     f" over all {w['frames_tracked']} frames after acquisition "
                     f"(t >= {w['t_track']:.1f} s)")
    if m.get("tau_fit_s"):
        taus = ", ".join(f"{t:.2f}" for t in m["tau_fit_s"])
        lines.append(f"e_X time constant      {taus} s (1/K = {1 / m['K']:.2f} s; worst error "
                     f"{100 * m['tau_fit_error']:.1f} %)" if m.get("K") else
                     f"e_X time constant      {taus} s")
    if run is not None:
        lines.append(f"wall time              {run.wall_s:.1f} s ({run.realtime_factor:.1f}x real time)")
    if record_path is not None:
        lines.append(f"record                 {record_path}")
    for f in figures:
        lines.append(f"figure                 {f}")
    for line in lines:
        click.echo(line)


def _list_scenarios(ctx: click.Context, _param, value: bool) -> None:
    """``--list``: each built-in scenario with its description, waypoints and limit."""
    if not value or ctx.resilient_parsing:
        return
    from ground.sim.scenario import builtin_scenarios, load_scenario
    for name in builtin_scenarios():
        sc = load_scenario(name)
        click.echo(f"{name:<12} {sc.description} ({len(sc.route.waypoints)} waypoints, "
                   f"at most {sc.limits.duration_s:g} s)")
    ctx.exit(0)


@click.command()
@click.argument("scenario", default="paper", required=False)
@click.option("--list", "list_", is_flag=True, expose_value=False, is_eager=True,
              callback=_list_scenarios, help="List the built-in scenarios and exit.")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for record.mcap and the PNG figures (default: a new folder "
                   "agc-runs/<timestamp>/ under the current directory).")
@click.option("--overwrite", is_flag=True,
              help="Replace a record.mcap already in --out (default: refuse, keep it).")
@click.option("--realtime", is_flag=True,
              help="Pace the simulation to the wall clock (default: as fast as possible).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of every random draw (noise, slip): same seed, same run.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--no-compensation", "no_comp", is_flag=True,
              help="Do not de-rotate detections by the UAV's roll and pitch (for comparison).")
@click.option("--mode", type=click.Choice(["sil", "dynamics"]), default="sil", show_default=True,
              help="sil: the real firmware in MicroPython, rendered video and marker tracking; "
                   "dynamics: the same firmware code run in process on CPython and projected "
                   "markers instead of rendered video (fast, no MicroPython).")
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Stop after this many simulated seconds (default: the scenario's limit; "
                   "with --hmi: none, the operator stops the run).")
@click.option("--uav-link", "uav_link", type=click.Choice(["sim", "mavlink"]), default="sim",
              show_default=True,
              help="sim: the quadcopter in process; mavlink: the same quadcopter behind a "
                   "simulated ArduCopter/PX4 on a loopback socket, flown through real "
                   "MAVLink bytes by the same link that flies a real drone.")
@click.option("--autopilot", type=click.Choice(["ardupilot", "px4"]), default="ardupilot",
              show_default=True, help="The simulated autopilot behind --uav-link mavlink.")
@click.option("--uav-output", "uav_output", type=click.Choice(["attitude", "velocity"]),
              default="attitude", show_default=True,
              help="attitude: the paper's servo law (roll, pitch targets); velocity: velocity "
                   "targets for the autopilot's own velocity loop.")
@click.option("--mavlink-transport", "transport", type=click.Choice(["udp", "tcp"]),
              default="udp", show_default=True,
              help="The loopback socket of --uav-link mavlink.")
@click.option("--no-gps", "no_gps", is_flag=True,
              help="The UAV has no GPS (the paper's setting): it reports attitude and height "
                   "only (with --uav-link mavlink, ArduCopter in GUIDED_NOGPS on its "
                   "barometer) and the session places it, and the route, by its video.")
@hmi_option
@click.option("--no-route", "no_route", is_flag=True,
              help="Start with an empty route: the UGV waits for the waypoints the operator "
                   "clicks in the HMI (needs --hmi).")
@click.option("--key", "key_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Link key file (from `agc keygen`): the simulated board gets it as its sign.key "
                   "and every UGV frame is signed (the record names the key by its id only).")
def sim(scenario: str, out: Path | None, overwrite: bool, realtime: bool, seed: int, quiet: bool, no_comp: bool,
        mode: str, duration: float | None, uav_link: str, autopilot: str, uav_output: str,
        transport: str, no_gps: bool, hmi: tuple[str, int] | None, no_route: bool,
        key_path: Path | None) -> None:
    """Run SCENARIO (a built-in name such as `paper` or `short`, or a .toml file) end to end.

    Prints a summary and writes the session record (MCAP) and the figures
    (trajectories, d and alpha, roll and pitch, tracking) into --out.

    With --hmi the run is paced to the wall clock and served to a browser: the
    operator watches the UAV's video, clicks waypoints (added to the scenario's
    route, or the only ones with --no-route) and stops the run (Stop, Land, RTL,
    E-STOP); without --duration the run lasts until then (or Ctrl-C).
    """
    from ground.sim.rig import run_simulation
    from ground.mission.plots import make_figures
    from ground.infra.record import existing_record_error, read_record, record_metrics
    from ground.errors import AgcError
    from ground.sim.scenario import load_scenario

    from ground.errors import AgcError

    if no_gps and uav_output == "velocity":
        raise AgcError("--no-gps needs --uav-output attitude: velocity targets need the "
                       "autopilot's own position estimate, which it has not without a GPS")
    if no_gps and uav_link == "mavlink" and autopilot != "ardupilot":
        raise AgcError("--no-gps with --uav-link mavlink flies ArduCopter's GUIDED_NOGPS; a "
                       "PX4 without GPS is not simulated: use --autopilot ardupilot")
    if no_route and hmi is None:
        raise AgcError("--no-route needs --hmi: without the HMI nobody can give the UGV a waypoint")
    if hmi is not None and mode != "sil":
        raise AgcError("--hmi needs --mode sil: the dynamics-only mode draws no video to show")
    import warnings

    from ground.sim.scenario import RouteFileWarning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RouteFileWarning)
        sc = load_scenario(scenario)
    for w in caught:
        if issubclass(w.category, RouteFileWarning):
            click.echo(f"agc: warning: {w.message}", err=True)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    key = None
    if key_path is not None:
        from ground.infra.keys import read_key

        key = read_key(key_path)
    out_dir = out if out is not None else _default_out()
    if not overwrite and (out_dir / "record.mcap").exists():
        # Before the progress bar and the firmware start: nothing of the old run is touched.
        raise existing_record_error(out_dir / "record.mcap", "pass --overwrite")
    limit = duration if duration is not None else sc.limits.duration_s
    session_over: dict = {}
    server = bridge = None
    attach = None
    if hmi is not None:
        from ground.hmi.bridge import HmiBridge

        realtime = True
        quiet = True
        session_over["open_route"] = True
        if no_route:
            session_over["waypoints"] = []
        if duration is None:
            duration = 24 * 3600.0
        server = start_hmi(hmi)
        bridge = HmiBridge(server)

        def attach(rig, session) -> None:
            bridge.ugv_view = rig.render_ugv_view
            bridge.attach(session)

        click.echo("HMI: the run is paced to the wall clock; stop it from the HMI or with Ctrl-C")
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=round(limit), unit="sim s", desc=f"agc sim {sc.name}",
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s "
                              "[{elapsed}<{remaining}] {postfix}", leave=False)
    state = {"shown": 0.0}

    def on_tick(session, t: float) -> None:
        if bar is not None and t - state["shown"] >= 0.5:
            bar.update(t - state["shown"])
            state["shown"] = t
            bar.set_postfix_str(f"waypoint {min(session.wp_index + 1, len(session.cfg.waypoints))}"
                                f"/{len(session.cfg.waypoints)}", refresh=False)

    interrupted = False
    failure: AgcError | None = None
    run = None
    try:
        run = run_simulation(sc, out_dir, seed=seed, mode=mode, realtime=realtime,
                             compensate=not no_comp, on_tick=on_tick, duration_s=duration,
                             rig_options=dict(uav_link=uav_link, autopilot=autopilot,
                                              transport=transport, uav_output=uav_output, key=key,
                                              gps=not no_gps),
                             attach=attach, overwrite=overwrite, **session_over)
    except KeyboardInterrupt:
        interrupted = True
    except AgcError as exc:
        # The session stopped both robots and closed the record: still show what happened.
        failure = exc
    finally:
        if bar is not None:
            bar.close()
        if server is not None:
            reason = run.result.reason if run is not None else (
                "interrupted" if interrupted else f"error: {failure}")
            bridge.finished(reason)
            server.close(linger_s=0.3)
    record_path = out_dir / "record.mcap"
    if not record_path.is_file():
        # Stopped before the record was opened: nothing to summarise.
        if interrupted:
            raise KeyboardInterrupt
        if failure is not None:
            raise failure
    data = read_record(record_path)
    metrics = run.metrics if run is not None else record_metrics(data)
    metrics = dict(metrics, K=sc.gains.K)
    figures = make_figures(data, out_dir)
    print_summary(metrics, run, figures, record_path)
    if interrupted:
        raise KeyboardInterrupt
    if failure is not None:
        raise failure
