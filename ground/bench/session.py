"""``agc bench session``: the real session's own figures, measured on ``agc run``'s code.

``FIGURES`` is a list of small functions, each ``f(work_dir) -> dict`` of figures;
``bench_session`` runs them in order on one machine load and prints them, the last line
one JSON object.  Nothing here asserts a timing.

* ``session_loop_figures``: ``ground.mission.run.RealRun`` (what ``agc run`` runs) on a
  1280x720 video file rendered by the simulator (the still UGV seen from 3 m, played at
  its 30 fps on the capture thread), the real firmware in real time on the unix board
  behind a pty, ``--uav none``, a CSV route, the record on.  From the outside of the
  loop (wrappers around the video's ``read``, the link's ``send_setpoint`` and the
  clock's ``wait_until``):

  - ``frame_to_wire_ms_p50`` / ``_p99``: from the tick taking a new frame to its
    SETPOINT written to the port (tracker + pose + DES + record + encode + write);
    target <= 3 / <= 8.  Baseline in the same run: the colour tracker alone on the
    same frames, ``tracker_ms_p50`` / ``_p99``, and the ratio;
  - ``loop_jitter_ms_p99``: how late each 50 Hz tick starts against its schedule
    (t0 + k / 50) while the video runs; target <= 2.  Baseline: a bare 50 Hz loop of
    the same clock with nothing else running, ``bare_loop_jitter_ms_p99``, and the ratio.

* ``stream_figures``: a real H.264 stream from Debian's ``ffmpeg`` over UDP loopback
  (``ground.vision.teststream``, 1280x720 at 30 fps, libx264 ultrafast/zerolatency,
  MPEG-TS), opened by ``ground.vision.source.VideoSource`` as ``agc run`` opens a URL:
  ``stream_delay_ms_p50`` / ``_p99`` = frame handed to the caller minus frame handed to
  the encoder (encode + UDP + demux + buffering + decode), with the low-latency FFmpeg
  options; baseline ``stream_delay_default_ms_*`` with FFmpeg's defaults, and the ratio.

* ``record_kill_figures`` (``ground.bench.record_kill``): a session-like record writer
  killed with SIGKILL at three moments, its file read back by the plain ``mcap``
  library in another process: ``record_recovered_fraction_after_kill`` = the worst
  share of the messages written up to 1 s before the kill that came back (target
  >= 0.99); baseline ``record_recovered_fraction_of_all`` (of everything written).

* ``wheel_install_figures`` (``ground.bench.install``): the wheel built from this
  checkout, installed into a fresh venv outside it; ``wheel_install_sim_ok`` = `agc sim
  short` run from there reached both waypoints (target true).

``--only NAME`` (repeatable) runs some of them: ``session_loop``, ``stream``,
``record_kill``, ``wheel_install``.
"""

from __future__ import annotations

import json
import math
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import click
import numpy as np

from ground.bench.install import wheel_install_figures
from ground.bench.record_kill import record_kill_figures

CAM_AT = (-6.0, -7.0)
UGV = (-6.3, -7.2, 0.4)
SIZE = (1280, 720)
FPS = 30.0


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(xs), q)) if xs else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b and b > 0 else None


def render_scene(work: Path, seconds: float) -> tuple[Path, Path, list[Any]]:
    """A 1280x720 mp4 of the still UGV seen from 3 m, its camera file; and the frames."""
    import cv2

    from ground.core.camera import save_camera
    from ground.sim.render import Renderer
    from ground.sim.scenario import load_scenario

    sc = load_scenario("short")
    sc.camera.width, sc.camera.height = SIZE
    sc.camera.fx = sc.camera.fy = 640.0
    cam = sc.camera_model()
    renderer = Renderer(sc, cam, seed=0)
    video = work / "uav.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), FPS, SIZE)
    rng = np.random.default_rng(0)
    frames = []
    for i in range(int(seconds * FPS)):
        img = renderer.render((CAM_AT[0], CAM_AT[1], 3.0), (0.0, 0.0, 0.0), UGV, rng=rng)
        w.write(img)
        if i < 60:
            frames.append(img)
    w.release()
    save_camera(cam, work / "camera.toml")
    return video, work / "camera.toml", frames


def _tracker_baseline(frames: list[Any]) -> list[float]:
    from ground.vision import make_tracker

    tr = make_tracker("color")
    out = []
    for img in frames * 3:
        t0 = time.perf_counter()
        tr.update(img)
        out.append((time.perf_counter() - t0) * 1e3)
    return out[10:]


def _bare_loop_jitter(seconds: float) -> list[float]:
    from ground.mission.session import WallClock

    clock = WallClock()
    dt = 1.0 / 50.0
    t0 = clock.now()
    out = []
    for k in range(1, int(seconds * 50)):
        clock.wait_until(t0 + k * dt)
        out.append((clock.now() - (t0 + k * dt)) * 1e3)
    return out


def session_loop_figures(work: Path, seconds: float = 8.0) -> dict[str, Any]:
    """frame_to_wire_ms_* and loop_jitter_ms_p99 on agc run's code (module docstring)."""
    from ground.infra.sil import FirmwareProcess
    from ground.mission.run import RealRun
    from ground.mission.waypoints import load_route

    video, camera, frames = render_scene(work, seconds)
    (work / "route.csv").write_text("x,y\n0.7,1.2\n", encoding="utf-8")
    route = load_route(work / "route.csv")
    wire: list[float] = []
    late: list[float] = []
    state: dict[str, Any] = {"taken": None}
    with FirmwareProcess(lockstep=False) as fw, \
            RealRun(str(video), fw.port, "none", route=route, camera_path=str(camera),
                    echo=lambda s: None) as rr:
        read, send, wait = rr.video.read, rr.ugv.send_setpoint, rr.clock.wait_until

        def timed_read(now: float):
            f = read(now)
            if f is not None:
                state["taken"] = time.perf_counter()
            return f

        def timed_send(*a: Any, **k: Any):
            out = send(*a, **k)
            if state["taken"] is not None:
                wire.append((time.perf_counter() - state["taken"]) * 1e3)
                state["taken"] = None
            return out

        def timed_wait(t: float) -> None:
            state["taken"] = None  # a frame taken in a tick that sent no SETPOINT pairs with none
            wait(t)
            late.append((rr.clock.now() - t) * 1e3)

        rr.video.read, rr.ugv.send_setpoint, rr.clock.wait_until = timed_read, timed_send, timed_wait
        done = rr.run(work / "out")
    tracker = _tracker_baseline(frames)
    bare = _bare_loop_jitter(3.0)
    late = late[5:]  # the first ticks run while the session settles in
    f2w50, f2w99 = _pct(wire, 50), _pct(wire, 99)
    tr50, tr99 = _pct(tracker, 50), _pct(tracker, 99)
    j99, b99 = _pct(late, 99), _pct(bare, 99)
    return {
        "frame_to_wire_ms_p50": f2w50, "frame_to_wire_ms_p99": f2w99,
        "frame_to_wire_samples": len(wire),
        "tracker_ms_p50": tr50, "tracker_ms_p99": tr99,
        "frame_to_wire_over_tracker_p50": _ratio(f2w50, tr50),
        "loop_jitter_ms_p50": _pct(late, 50), "loop_jitter_ms_p99": j99,
        "loop_jitter_ms_max": max(late) if late else None, "loop_ticks": len(late),
        "bare_loop_jitter_ms_p99": b99, "loop_jitter_over_bare_p99": _ratio(j99, b99),
        "session_stop_reason": done.result.reason, "video_size": f"{SIZE[0]}x{SIZE[1]}",
    }


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def stream_delays(seconds: float, options: str | None) -> list[float]:
    """Delays (ms) of a stamped UDP H.264 stream read by ``VideoSource`` with FFmpeg
    ``options`` (None: agc's low-latency default; "" FFmpeg's own defaults)."""
    import os

    from ground.vision.source import VideoSource
    from ground.vision.teststream import StampedUdpStream, read_index

    saved = os.environ.get("OPENCV_FFMPEG_CAPTURE_OPTIONS")
    out: list[float] = []
    with StampedUdpStream(_free_udp_port(), *SIZE, fps=FPS) as st:
        if options is not None:
            os.environ["OPENCV_FFMPEG_CAPTURE_OPTIONS"] = options
        try:
            src = VideoSource(st.url)
        finally:
            if saved is None:
                os.environ.pop("OPENCV_FFMPEG_CAPTURE_OPTIONS", None)
            else:
                os.environ["OPENCV_FFMPEG_CAPTURE_OPTIONS"] = saved
        try:
            t_end = time.monotonic() + seconds
            for _, _, img in src.frames():
                now = time.monotonic()
                sent = st.sent_at.get(read_index(img))
                if sent is not None:
                    out.append((now - sent) * 1e3)
                if now >= t_end:
                    break
        finally:
            src.close()
    return out[15:]  # the first frames come out of the decoder's start-up


def stream_figures(work: Path, seconds: float = 4.0) -> dict[str, Any]:
    """stream_delay_ms_* with the low-latency options and FFmpeg's defaults."""
    low = stream_delays(seconds, None)
    default = stream_delays(seconds, "")
    p50, p99 = _pct(low, 50), _pct(low, 99)
    d50, d99 = _pct(default, 50), _pct(default, 99)
    return {"stream_delay_ms_p50": p50, "stream_delay_ms_p99": p99, "stream_frames": len(low),
            "stream_delay_default_ms_p50": d50, "stream_delay_default_ms_p99": d99,
            "stream_delay_over_default_p50": _ratio(p50, d50)}


FIGURES: list[Callable[..., dict[str, Any]]] = [session_loop_figures, stream_figures,
                                                record_kill_figures, wheel_install_figures]


def _short(fn: Callable[..., Any]) -> str:
    return fn.__name__.removesuffix("_figures")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.3f}"
    return "n/a" if v is None else str(v)


@click.command()
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep the runs' files here (default: a temporary folder).")
@click.option("--seconds", type=click.FloatRange(min=2.0), default=8.0, show_default=True,
              help="Length (s) of the rendered video the session loop runs on.")
@click.option("--stream-seconds", type=click.FloatRange(min=1.0), default=4.0, show_default=True,
              help="Seconds of the UDP stream timed, per FFmpeg option set.")
@click.option("--only", multiple=True, type=click.Choice([_short(f) for f in FIGURES]),
              help="Run only these figures (repeatable; default: all).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_session(out: Path | None, seconds: float, stream_seconds: float,
                  only: tuple[str, ...], as_json: bool) -> None:
    """agc run's loop at 1280x720 (frame to wire, 50 Hz jitter) and the stream delay."""
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="agc-bench-session-")
        out = Path(tmp.name)
    figures: dict[str, Any] = {}
    try:
        lengths = {session_loop_figures: seconds, stream_figures: stream_seconds}
        for fn in FIGURES:
            if only and _short(fn) not in only:
                continue
            work = out / fn.__name__
            work.mkdir(parents=True, exist_ok=True)
            got = fn(work, lengths[fn]) if fn in lengths else fn(work)
            for k, v in got.items():
                click.echo(f"{k:<36} {_fmt(v)}")
            figures.update(got)
    finally:
        if tmp is not None:
            tmp.cleanup()
    if as_json:
        click.echo(json.dumps(figures, sort_keys=True))
