"""``agc run``: a real session -- a real video, the UGV's radio and (optionally) a UAV.

A thin command over ``ground.mission.run.RealRun``: it prints the pre-flight checklist,
refuses to start when an item fails (exit 2, the reasons on stderr), runs the session,
then prints the summary and draws the figures from the record (``record.mcap`` and
PNGs in ``--out``).  ``--check`` runs the checklist only.  Ctrl-C stops both robots
in order and keeps the record.
"""

from __future__ import annotations

from pathlib import Path

import click

from ground.commands.sim import _default_out, print_summary
from ground.hmi.cli import hmi_option, start_hmi
from ground.mission.waypoints import DEFAULT_MAX_RADIUS_M


def _status_line(every_s: float = 2.0):
    """An ``on_tick`` printing the session's state every ``every_s`` seconds: phase,
    waypoint, the last SETPOINT's d (m) and alpha (deg), frames with the UGV found."""
    import math

    last = {"t": -math.inf}

    def on_tick(session, t: float) -> None:
        if t - last["t"] < every_s:
            return
        last["t"] = t
        sp = session.last_setpoint
        what = f"d {sp[0]:.2f} m, alpha {math.degrees(sp[1]):+.1f} deg" if sp else "no setpoint yet"
        n = len(session.route)   # the operator may edit it (--hmi)
        click.echo(f"{t - session.t_start:7.1f} s  {session.phase:<8} waypoint "
                   f"{min(session.wp_index + 1, n)}/{n}  {what}  UGV found in "
                   f"{session.frames_detected}/{session.frames} frames")

    return on_tick


@click.command()
@click.option("--video", "video", required=True, metavar="SRC",
              help="The UAV's (or the fixed camera's) video: a camera index (0, 1, ...), a file, "
                   "or a stream URL (udp://..., rtsp://..., http://...; opened for low latency).")
@click.option("--ugv", "ugv", required=True, metavar="PORT",
              help="The UGV radio: any pyserial URL (/dev/ttyUSB0, socket://HOST:PORT, "
                   "spy:///dev/ttyUSB0, a pty path).")
@click.option("--uav", "uav", required=True, metavar="CONN",
              help="The UAV: a pymavlink connection string (udpin:0.0.0.0:14550, "
                   "tcp:127.0.0.1:5760, /dev/ttyACM0,57600), or `none` for a hand-held or "
                   "mast-mounted camera (the session drives the UGV only).")
@click.option("--waypoints", "waypoints_path", type=click.Path(dir_okay=False), default=None,
              help="The route (required unless --check): a CSV in metres east,north from the "
                   "UGV's start, a QGC WPL 110 file or a QGroundControl .plan.")
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False), default=None,
              help="Camera intrinsics TOML from `agc calibrate` (required by the pre-flight check).")
@click.option("--colors", "colors_path", type=click.Path(dir_okay=False), default=None,
              help="Marker colours TOML from `agc colors` (default: the built-in ranges).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="Session settings TOML: a scenario's session keys ([gains], [route], [uav], "
                   "[ugv], [video], [firmware], [limits]; see ground/mission/settings.py).")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for record.mcap and the figures (default: agc-runs/<timestamp>/).")
@click.option("--check", "check_only", is_flag=True,
              help="Run the pre-flight checklist only, then exit (0 when every item passed).")
@click.option("--quiet", is_flag=True, help="No status line during the session.")
@click.option("--key", "key_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Link key file (from `agc keygen`, installed on the board with `agc flash "
                   "--key`): every UGV frame is signed; the radio runs at 19200 Bd or faster.")
@click.option("--max-radius", "max_radius", type=click.FloatRange(min=0.0, min_open=True),
              default=DEFAULT_MAX_RADIUS_M, show_default=True,
              help="Refuse a route with a waypoint farther than this (m) from its origin (the "
                   "UGV's start for CSV, the file's home for QGC WPL / .plan).")
@hmi_option
@click.option("--rt-priority", type=click.IntRange(0, 99), default=0, show_default=True,
              help="Run the control loop under SCHED_FIFO at this priority (1..99; needs root, "
                   "CAP_SYS_NICE or `ulimit -r`), ahead of the HMI's threads and of a browser "
                   "on the same machine (from 2 up, the HMI's threads run one below it); 0 = "
                   "the ordinary scheduler.")
def run(video, ugv, uav, waypoints_path, camera_path, colors_path, config_path, out, check_only,
        quiet, key_path, max_radius, hmi, rt_priority):
    """Run a real session: track the UGV in SRC and drive it over PORT along the route.

    Prints a pre-flight checklist first (video, calibration, colours, UGV HELLO, UAV)
    and refuses to start on any failure.
    """
    from ground.infra.record import read_record, record_metrics
    from ground.mission.plots import make_figures
    from ground.mission.preflight import PreflightFailed
    from ground.mission.run import RealRun

    route = None
    if waypoints_path is not None:
        from ground.mission.waypoints import load_route

        route = load_route(waypoints_path, max_radius_m=max_radius)
        for warning in route.warnings:
            click.echo(f"agc: warning: {warning}", err=True)
    elif not check_only and hmi is None:
        raise click.UsageError("give the route with --waypoints FILE (CSV in metres from the "
                               "UGV's start, QGC WPL 110 or a QGroundControl .plan), or "
                               "--hmi to click the waypoints on the video")

    key = None
    if key_path is not None:
        from ground.infra.keys import read_key

        key = read_key(key_path)
    with RealRun(video, ugv, uav, route=route, camera_path=camera_path,
                 colors_path=colors_path, config_path=config_path, echo=click.echo,
                 key=key) as rr:
        if check_only:
            cl = rr.check(need_route=False)
            if not cl.ok:
                raise PreflightFailed("pre-flight check failed: "
                                      + "; ".join(c.name for c in cl.failures()))
            warned = cl.warnings()
            click.echo("pre-flight check passed" + (
                f" with {len(warned)} warning(s): " + "; ".join(c.name for c in warned)
                if warned else ""))
            return
        out_dir = out if out is not None else _default_out()
        interrupted = False
        failure = None
        server = bridge = None
        if hmi is not None:
            from ground.hmi.bridge import HmiBridge

            server = start_hmi(hmi)
            bridge = HmiBridge(server)
        from ground.infra.realtime import RealTimePriority

        try:
            # The loop's thread; the HMI's threads (started above) one priority below it,
            # so a browser cannot preempt them while they hold the interpreter lock the
            # loop needs (ground.infra.realtime).
            with RealTimePriority(rt_priority) as rt:
                if rt.error:
                    click.echo(f"agc: warning: {rt.error}; the loop runs SCHED_OTHER", err=True)
                elif rt_priority:
                    click.echo(f"control loop: {rt.policy}")
                    if server is not None and rt_priority >= 2:
                        err = server.set_realtime(rt_priority - 1)
                        if err:
                            click.echo(f"agc: warning: HMI threads: {err}", err=True)
                done = rr.run(out_dir, on_tick=None if quiet else _status_line(),
                              attach=bridge.attach if bridge else None,
                              open_route=hmi is not None)
        except KeyboardInterrupt:
            interrupted = True
        except PreflightFailed:
            raise
        except Exception as exc:  # noqa: BLE001 - the record is closed; summarise, then re-raise
            failure = exc
        finally:
            if server is not None:
                bridge.finished("interrupted" if interrupted else
                                (f"error: {failure}" if failure else "done"))
                server.close(linger_s=0.3)
    record_path = out_dir / "record.mcap"
    if record_path.is_file():
        data = read_record(record_path)
        figures = make_figures(data, out_dir)
        print_summary(record_metrics(data), None, figures, record_path)
    if interrupted:
        raise KeyboardInterrupt
    if failure is not None:
        raise failure
    click.echo(f"stopped: {done.result.reason}")
