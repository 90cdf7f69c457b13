"""``agc replay``: play a session record back, at real time or faster, with printed
progress, and optionally render the UAV video with its overlays for a report.

Thin over ``ground.mission.replay`` (the states generator, its pacing, the video).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import click

from ground.hmi.cli import hmi_option, start_hmi


def _progress_line(st, t_end: float) -> str:
    wp = st.waypoint
    sp = st.setpoint or {}
    d, alpha = sp.get("d"), sp.get("alpha")
    parts = [f"t {st.t:7.2f}/{t_end:.2f} s", f"{st.phase or '-':8s}",
             f"waypoint {wp['index'] + 1}/{st.waypoints_total}" if wp else "waypoint -",
             f"reached {st.waypoints_reached}"]
    if d is not None and alpha is not None:
        parts.append(f"d {d:5.2f} m  alpha {math.degrees(alpha):+6.1f} deg")
    if st.ugv_estimate is not None:
        parts.append(f"UGV ({st.ugv_estimate['x']:+.2f}, {st.ugv_estimate['y']:+.2f}) m")
    return "  ".join(parts)


@click.command()
@click.argument("record", type=click.Path(dir_okay=True, path_type=Path))
@click.option("--speed", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Play at this many times real time (default 1).")
@click.option("--fast", is_flag=True, help="As fast as possible (no pacing).")
@click.option("--video", "video", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Render the UAV camera frames with overlays (markers, heading, waypoints, "
                   "d and alpha) into this MP4 file.")
@click.option("--every", type=click.FloatRange(min=0.0, min_open=True), default=5.0,
              show_default=True, help="Print a progress line every this many session seconds.")
@hmi_option
def replay(record: Path, speed: float | None, fast: bool, video: Path | None, every: float,
           hmi: tuple[str, int] | None) -> None:
    """Play RECORD (a record.mcap, or the folder holding it) back in session time.

    With --hmi the record is served read-only in the operator's web HMI: the recorded
    camera frames as they come (the record keeps JPEGs at 2 Hz by default, so the
    video is 2 fps), the overlays from the recorded poses, the telemetry, and the route
    as recorded; play/pause and speed in the page; Ctrl-C stops serving."""
    from ground.errors import AgcError
    from ground.infra.record import read_record
    from ground.mission.replay import REPLAY_TOPICS, paced, render_video, states

    if fast and speed is not None:
        raise click.UsageError("give --speed or --fast, not both")
    if hmi is not None and (fast or video is not None):
        raise click.UsageError("--hmi plays the record in the browser at --speed; it cannot "
                               "be combined with --fast or --video")
    if video is not None and speed is not None:
        raise click.UsageError("--video renders as fast as it can; --speed paces the playback "
                               "without --video")
    if record.is_dir():
        record = record / "record.mcap"
    data = read_record(record, topics=REPLAY_TOPICS)
    span = data.time_span()
    if span is None:
        raise AgcError(f"{record} holds no messages: nothing to replay")
    n = sum(len(m) for m in data.topics.values())
    meta = data.meta
    click.echo(f"replaying {record}: scenario {meta.get('scenario', '?')}, "
               f"{span[1] - span[0]:.2f} s, {n} messages")
    if data.truncated:
        click.echo(f"TRUNCATED record (the run did not close it): recovered {data.recovered()}")
    pace = None if fast else (speed or 1.0)
    wall0 = time.monotonic()
    shown = {"t": -math.inf}
    last = None

    def show(st) -> None:
        if st.t - shown["t"] >= every:
            click.echo(_progress_line(st, span[1]))
            shown["t"] = st.t

    if hmi is not None:
        _serve(data, record, hmi, speed or 1.0, show)
        return
    if video is not None:
        # As fast as it can: the video's own timing is the record's (one frame per
        # recorded camera frame, at the recorded rate).
        info = render_video(data, video, on_frame=show)
        click.echo(f"video                  {video} ({info['frames']} frames, "
                   f"{info['width']}x{info['height']}, {info['fps']:.1f} fps)")
    else:
        for st in paced(states(data), pace):
            show(st)
            last = st
        if last is not None:
            click.echo(_progress_line(last, span[1]))
    wall = time.monotonic() - wall0
    summary = data.summary
    if data.truncated:
        click.echo(f"TRUNCATED: the record ends at t = {span[1]:.2f} s without its summary; "
                   "the run went on (or died) after that")
    else:
        click.echo(f"end of the run: {summary.get('reason', 'no summary recorded')}")
    click.echo(f"replayed {span[1] - span[0]:.2f} s in {wall:.2f} s "
               f"({(span[1] - span[0]) / wall if wall > 0 else math.inf:.1f}x real time)")


def _serve(data, record: Path, hmi: tuple[str, int], speed: float, show) -> None:
    """Serve ``data`` in the HMI until Ctrl-C (the last frame stays on the page after
    the record's end)."""
    from ground.hmi.replay import ReplayFeed
    from ground.hmi.server import HmiServer

    span = data.time_span()
    frames = len(data.messages("/uav/camera"))
    info = {"record": str(record), "start": span[0], "end": span[1], "frames": frames,
            "truncated": data.recovered() if data.truncated else None}
    server = HmiServer(*hmi, replay=info)
    start_hmi(hmi, server)
    feed = ReplayFeed(data, server, speed=speed)
    if frames == 0:
        click.echo("the record holds no camera frames (recorded without video): the HMI shows "
                   "telemetry and the route only")
    feed.start()
    try:
        while not feed.done.wait(0.2):
            if feed.last is not None:
                show(feed.last)
        click.echo("end of the record: still serving the last frame; Ctrl-C to stop")
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        click.echo("stopped")
    finally:
        feed.stop()
        server.close()
