"""``agc bench hmi``: the web HMI's latencies and video rate, in a real browser.

Runs the simulator in real time (the real firmware in the unix MicroPython port, the
rendered UAV camera at 1280x720 / 30 fps, the session's 50 Hz loop), serves the HMI
on 127.0.0.1 and drives two Chromium viewers (Playwright, /usr/bin/chromium):

``click_to_setpoint_ms_p50``
    a click on the video (the browser event's own time stamp, ``performance.timeOrigin
    + event.timeStamp``) -> the first SETPOINT frame to the new waypoint written to the
    UGV's serial port (wall clock at the write), the UGV waiting with an empty route;
    median over ``--samples`` clicks (each deleted again by a right-click).
``estop_to_wheels_stopped_ms_p50``
    a click on the E-STOP button while the UGV drives -> the first firmware step whose
    wheel outputs are both 0 (the unix board's outputs, wall clock when the ground
    received them); median over ``--samples`` stops (released in between).
``hmi_video_fps``
    frames decoded and drawn per second by the slower of two viewers at once, over
    ``--seconds`` s (the camera's rate, ``video_source_fps``, is the ceiling), as each
    page counts them itself and reports to the server; the two viewers are plain
    headless Chromium processes with no DevTools client attached (``_Browsers`` says
    why), the latencies below are measured with Playwright while two viewers watch.
``loop_jitter_ms_p99``
    the control loop's timing as ``agc bench session`` defines it: how late each 50 Hz
    tick starts against its schedule (the real-time clock's wall origin + the tick's
    time), p99, measured while the two viewers watch; the same
    (``loop_jitter_ms_p99_baseline``) in a run of the same scenario without any HMI,
    in the same invocation; ``loop_jitter_ms_p99_delta`` is the difference.

What ``loop_jitter_ms_p99`` measures, exactly: the simulator paces its clock to the
wall clock from one origin fixed at its first wait (``SimClock._pace``) and the
session's loop never skips a tick, so a tick's lateness is *accumulated*: once the
simulation (session + UAV camera renderer + MicroPython board, ~1.3 cores) got less
CPU than real time needs, every later tick stays that late.  It is the run's real-time
deficit over the window, not a tick-to-tick scatter.  Each window starts once the loop
is within 50 ms of its schedule (at most 15 s of waiting), so a backlog from start-up
or the browsers' launch is not counted as the steady state's.  Beside it:

``loop_period_jitter_ms_p99``
    p99 of |tick start - previous tick start - 1/50 s|: the scatter of the period
    itself, which does not accumulate;
``realtime_factor``
    simulated seconds per wall second over the window (1.0: kept real time);
``cpu_s``
    CPU seconds over the window per component, from /proc: the loop's own thread
    (session), the renderer, the MicroPython board, the HMI's JPEG encoder and asyncio
    threads, OpenCV's worker threads, the Chromium processes and Playwright's driver;
    with ``load_average`` (1 min) -- where the time goes.

``--priority N`` (default 10, 0 = skip) runs the HMI part a second time with the
simulation under SCHED_FIFO N (its thread, the renderer and the MicroPython process it
starts inherit it; the HMI's threads run at N - 1, the browsers stay SCHED_OTHER), the
deployment option `agc run` has as ``--rt-priority`` (figures ``..._fifo``).

Both clocks (the browser's and Python's ``time.time``) are the same host's wall clock.
Targets (issue 10): click_to_setpoint_ms_p50 <= 100, estop_to_wheels_stopped_ms_p50
<= 100, hmi_video_fps >= 25 with loop_jitter_ms_p99_delta <= 1.  Nothing here is
asserted: timings depend on the machine's load.
"""

from __future__ import annotations

import json
import math
import statistics
import threading
import time
from typing import Any

import click

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def bench_scenario(width: int, height: int):
    """The short scenario with the UAV already hovering over the UGV and the camera at width x height
    (the same 90-degree horizontal field of view as the paper's 640x480 lens)."""
    from ground.sim.scenario import load_scenario

    sc = load_scenario("short")
    sc.uav.start_z = sc.uav.hover_altitude
    # Over the UGV from the start: a 16:9 frame sees less ground ahead than 4:3.
    sc.uav.start = (sc.ugv.start[0] + 0.3, sc.ugv.start[1])
    sc.limits.takeoff_s = 0.5
    sc.gains.K = 0.5
    f = sc.camera.fx * width / sc.camera.width
    sc.camera.width, sc.camera.height = width, height
    sc.camera.fx = sc.camera.fy = f
    sc.camera.cx = sc.camera.cy = -1.0
    return sc


def _p(values: list[float], q: float) -> float | None:
    if not values:
        return None
    v = sorted(values)
    return float(v[min(len(v) - 1, int(math.ceil(q * len(v))) - 1)])


def jitter_ms(late_s: list[float]) -> float | None:
    """p99 of the ticks' lateness (s) against their schedule, in ms."""
    return _p([1e3 * x for x in late_s], 0.99)


def period_jitter_ms(late_s: list[float]) -> float | None:
    """p99 of how much each tick's period differs from the nominal one, in ms (the
    change of lateness from one tick to the next: it does not accumulate)."""
    return _p([1e3 * abs(b - a) for a, b in zip(late_s, late_s[1:])], 0.99)


def _ticks_per_s() -> float:
    import os

    return float(os.sysconf("SC_CLK_TCK"))


def _proc_cpu(path: str) -> float:
    """utime + stime (s) of /proc/PID/stat or /proc/PID/task/TID/stat."""
    with open(path) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _ticks_per_s()


def cpu_snapshot() -> dict[str, float]:
    """CPU seconds so far per component: this process's threads by role (Python
    threads by name, the rest are OpenCV's workers), and every descendant process by
    its command (micropython, chromium, the Playwright driver)."""
    import os

    out: dict[str, float] = {}

    def add(k: str, v: float) -> None:
        out[k] = out.get(k, 0.0) + v

    names = {t.native_id: t.name for t in threading.enumerate()}
    me = os.getpid()
    for tid in os.listdir(f"/proc/{me}/task"):
        try:
            cpu = _proc_cpu(f"/proc/{me}/task/{tid}/stat")
        except (OSError, ValueError, IndexError):
            continue
        name = names.get(int(tid), "")
        if name == "agc-loop":
            role = "loop (session thread)"
        elif name.startswith("agc-render"):
            role = "renderer"
        elif name == "agc-hmi-jpeg":
            role = "hmi jpeg encoder"
        elif name == "agc-hmi":
            role = "hmi asyncio"
        elif int(tid) == me:
            role = "bench main thread"
        elif name:
            role = "other python threads"
        else:
            role = "opencv/native threads"
        add(role, cpu)
    parent: dict[int, int] = {}
    comm: dict[int, str] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                text = f.read()
            comm[int(d)] = text[text.index("(") + 1:text.rindex(")")]
            parent[int(d)] = int(text.rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError):
            continue
    for pid in comm:
        q, seen = pid, 0
        while q in parent and q != me and seen < 64:
            q, seen = parent[q], seen + 1
        if q != me or pid == me:
            continue
        c = comm[pid]
        role = ("micropython board" if "micropython" in c else
                "chromium" if "chrom" in c else "playwright driver" if c == "node" else
                f"other: {c}")
        try:
            add(role, _proc_cpu(f"/proc/{pid}/stat"))
        except (OSError, ValueError, IndexError):
            continue
    return out


def cpu_delta(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    return {k: round(b.get(k, 0.0) - a.get(k, 0.0), 2) for k in sorted(set(a) | set(b))
            if round(b.get(k, 0.0) - a.get(k, 0.0), 2) > 0}


def _load1() -> float:
    import os

    return round(os.getloadavg()[0], 2)


class _Probe:
    """Taps on a simulated run: tick starts, SETPOINT writes, board wheel outputs."""

    def __init__(self) -> None:
        self.ticks: list[float] = []                      # lateness (s) of each tick
        self.setpoints: list[tuple[float, int]] = []      # (wall s, wp_id)
        self.wheels: list[tuple[float, int, int]] = []    # (wall s, left, right mm/s)
        self.session: Any = None
        self.rig: Any = None
        self.ready = threading.Event()

    def attach(self, rig: Any, session: Any) -> None:
        from protocol import messages as pm

        self.rig, self.session = rig, session
        tick = session.tick

        clock = rig.clock

        def timed_tick(t: float) -> bool:
            # SimClock paces sim time t to the wall clock from _wall0 (set at the
            # first wait): a tick is due at _wall0 + t.
            if clock._wall0 is not None:
                self.ticks.append(time.monotonic() - (clock._wall0 + t))
            return tick(t)

        session.tick = timed_tick
        from protocol.codec import Decoder

        link = rig.ugv_link
        write = link._write
        dec = Decoder()

        def timed_write(data: bytes) -> None:
            write(data)
            t = time.time()
            dec.feed(data)
            while (mid := dec.poll()) >= 0:
                if mid == pm.SETPOINT:
                    self.setpoints.append((t, dec.values[2]))

        link._write = timed_write
        board = rig.board
        step = board.step

        def timed_step(t: float) -> Any:
            out = step(t)
            self.wheels.append((time.time(), out.left_mm_s, out.right_mm_s))
            return out

        board.step = timed_step
        self.ready.set()


def _run_sim(sc: Any, probe: _Probe, result: dict, attach_more=None, priority: int = 0,
             **over: Any) -> None:
    from ground.infra.realtime import RealTimePriority
    from ground.sim.rig import run_simulation

    def attach(rig, session):
        probe.attach(rig, session)
        if attach_more is not None:
            attach_more(rig, session)

    try:
        with RealTimePriority(priority) as rt:
            result["policy"] = rt.policy
            result["run"] = run_simulation(sc, None, mode="sil", realtime=True, record=False,
                                           attach=attach, **over)
    except BaseException as exc:  # noqa: BLE001 - reported by the main thread
        result["error"] = exc
    finally:
        probe.ready.set()


def _wait(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise click.ClickException(f"bench hmi: timed out waiting for {what}")
        time.sleep(0.02)


def _caught_up(probe: _Probe, timeout_s: float = 15.0) -> None:
    """Wait until the loop is within 50 ms of its schedule (start-up -- a browser's
    launch -- may have put it behind), or ``timeout_s`` if it cannot catch up: a window
    then shows the steady state, not the recovery."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not (probe.ticks and probe.ticks[-1] < 0.05):
        time.sleep(0.1)


def _window(probe: _Probe, seconds: float) -> dict[str, Any]:
    """Loop timing and CPU over ``seconds`` of a running simulation."""
    n0, t0, st0 = len(probe.ticks), time.monotonic(), probe.rig.world.t
    cpu0 = cpu_snapshot()
    time.sleep(seconds)
    cpu1 = cpu_snapshot()
    dt = time.monotonic() - t0
    ticks = probe.ticks[n0:]
    return {"ticks": ticks, "dt": dt, "rtf": (probe.rig.world.t - st0) / dt,
            "cpu": cpu_delta(cpu0, cpu1), "load": _load1()}


def _figures(win: dict[str, Any], suffix: str) -> dict[str, Any]:
    return {f"loop_jitter_ms_p99{suffix}": round(jitter_ms(win["ticks"]), 3),
            f"loop_period_jitter_ms_p99{suffix}": round(period_jitter_ms(win["ticks"]), 3),
            f"realtime_factor{suffix}": round(win["rtf"], 3),
            f"cpu_s{suffix}": win["cpu"], f"load_average{suffix}": win["load"]}


class _Browsers:
    """``n`` operators' browsers on ``url``: plain headless Chromium processes, each with
    its own profile, and no DevTools client attached -- as an operator's browser is.

    Why not Playwright for the video rate: a page under Playwright has CDP's Network
    domain enabled, and Chromium then copies every WebSocket frame's payload to the
    driver (``Network.webSocketFrameReceived``); with two 1280x720 viewers that cost
    Chromium 12.3 CPU s and the driver 1.1 s per 10 s, against 9.9 s for the same page
    left alone (this machine, quiet) -- CPU the control loop shares on a 2-core
    machine, paid by the instrument and not by the HMI.  Each page reports its own
    received/drawn counts to the server every second (``HmiServer.viewer_stats``)."""

    def __init__(self, url: str, n: int = 2):
        import subprocess
        import tempfile

        self.procs: list[Any] = []
        self.dirs: list[Any] = []
        for _ in range(n):
            d = tempfile.TemporaryDirectory(prefix="agc-bench-chromium-")
            self.dirs.append(d)
            self.procs.append(subprocess.Popen(
                [CHROMIUM, *CHROMIUM_ARGS, f"--user-data-dir={d.name}", "--window-size=1700,1000",
                 url], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, start_new_session=True))

    def close_one(self) -> None:
        if self.procs:
            self._stop(self.procs.pop())

    @staticmethod
    def _stop(proc: Any) -> None:
        import os
        import signal
        import subprocess

        try:
            os.killpg(proc.pid, signal.SIGTERM)   # the wrapper script and its children
            proc.wait(10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(10)

    def close(self) -> None:
        while self.procs:
            self.close_one()
        for d in self.dirs:
            d.cleanup()


def _reports(server: Any, after: float, n: int, timeout_s: float = 10.0) -> dict[str, tuple[int, float]]:
    """Each viewer's first ``stats`` report received after monotonic ``after``:
    {client: (frames drawn, report time)}, for ``n`` viewers."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = {v["client"]: (v["shown"], v["t"]) for v in server.viewer_stats()
               if v["t"] is not None and v["t"] > after}
        if len(got) >= n:
            return got
        if time.monotonic() > deadline:
            raise click.ClickException(f"bench hmi: {n} viewers' reports did not come "
                                       f"(got {len(got)})")
        time.sleep(0.05)


def _with_viewers(p: Any, w: int, h: int, seconds: float, priority: int, out: dict[str, Any],
                  suffix: str, latencies=None) -> None:
    """The simulation with the HMI and two operators' browsers (``_Browsers``): video
    rate, loop timing and CPU over ``seconds``; then, when ``latencies`` is given, one
    browser makes way for a Playwright page that takes control and runs
    ``latencies(page, probe, server)`` (two viewers still watch).  Under ``priority``,
    the HMI's threads run one below the loop, as ``agc run --rt-priority`` does."""
    from ground.hmi.bridge import HmiBridge
    from ground.hmi.server import HmiServer
    from ground.mission.operator import OperatorCommand

    server = HmiServer("127.0.0.1", 0)
    url = server.start()
    bridge = HmiBridge(server)
    probe = _Probe()
    res: dict = {}

    def hook(rig, session):
        bridge.ugv_view = rig.render_ugv_view
        bridge.attach(session)

    th = threading.Thread(target=_run_sim, args=(bench_scenario(w, h), probe, res),
                          kwargs=dict(waypoints=[], open_route=True, duration_s=3600.0,
                                      attach_more=hook, priority=priority),
                          name="agc-loop", daemon=True)
    th.start()
    browsers = browser = None
    try:
        probe.ready.wait(60)
        if "error" in res:
            raise res["error"]
        hmi_policy = "SCHED_OTHER"
        if priority >= 2 and res.get("policy", "").startswith("SCHED_FIFO"):
            err = server.set_realtime(priority - 1)
            hmi_policy = err or f"SCHED_FIFO {priority - 1}"
        browsers = _Browsers(url, 2)
        _wait(lambda: "error" in res or (probe.session is not None and probe.session.phase == "track"
                                         and len(server.viewer_stats()) >= 2
                                         and all(v["shown"] > 5 for v in server.viewer_stats())),
              60, "two viewers drawing the tracked UGV")
        _caught_up(probe)
        r0 = _reports(server, time.monotonic(), 2)
        frames0, t0 = probe.session.frames, time.monotonic()
        win = _window(probe, seconds)
        dt = time.monotonic() - t0
        r1 = _reports(server, time.monotonic(), 2)
        fps = [(r1[c][0] - r0[c][0]) / (r1[c][1] - r0[c][1]) for c in r0 if c in r1]
        src_fps = (probe.session.frames - frames0) / dt
        out.update({f"hmi_video_fps{suffix}": round(min(fps), 1),
                    f"hmi_video_fps_viewers{suffix}": [round(f, 1) for f in fps],
                    f"video_source_fps{suffix}": round(src_fps, 1),
                    f"loop_policy{suffix}": res.get("policy"),
                    f"hmi_threads_policy{suffix}": hmi_policy, **_figures(win, suffix)})
        click.echo(f"video {w}x{h} ({res.get('policy')}; HMI threads {hmi_policy}): two viewers "
                   f"drew {fps[0]:.1f} and {fps[1]:.1f} fps (the camera gave {src_fps:.1f} fps); "
                   f"loop lateness p99 {jitter_ms(win['ticks']):.2f} ms, period jitter p99 "
                   f"{period_jitter_ms(win['ticks']):.2f} ms, real-time factor {win['rtf']:.3f}, "
                   f"load {win['load']}")
        click.echo(f"  CPU s over {win['dt']:.1f} s: " +
                   ", ".join(f"{k} {v:.2f}" for k, v in win["cpu"].items()))
        if latencies is not None:
            browsers.close_one()
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            a = browser.new_context(viewport={"width": 1700, "height": 1000}).new_page()
            a.goto(url)
            a.wait_for_function("window.agcState && window.agcState.phase === 'track' && "
                                "agcStats.shown > 5", timeout=60000)
            a.click("#take")
            a.wait_for_function("document.getElementById('control').textContent === "
                                "'you have control'", timeout=30000)
            latencies(a, probe, server)
        out[f"hmi_encode_ms_mean{suffix}"] = round(1e3 * server.encode_s / max(1, server.frames_encoded), 2)
        out[f"hmi_frames_dropped_before_encoding{suffix}"] = server.frames_dropped
    finally:
        if browser is not None:
            browser.close()
        if browsers is not None:
            browsers.close()
        if probe.session is not None:
            probe.session.post(OperatorCommand("stop"))
        th.join(30)
        server.close()
    if "error" in res:
        raise res["error"]


@click.command()
@click.option("--samples", type=click.IntRange(min=1), default=10, show_default=True,
              help="Clicks and E-STOPs timed.")
@click.option("--seconds", type=click.FloatRange(min=1.0), default=10.0, show_default=True,
              help="Seconds of video counted at the two viewers (and of loop timing).")
@click.option("--size", type=click.Choice(["1280x720", "640x480"]), default="1280x720",
              show_default=True, help="The UAV camera's resolution.")
@click.option("--priority", type=click.IntRange(0, 99), default=10, show_default=True,
              help="Also run the viewers' part with the simulation under SCHED_FIFO at this "
                   "priority (figures *_fifo); 0 = skip that run.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_hmi(samples: int, seconds: float, size: str, priority: int, as_json: bool) -> None:
    """Click and E-STOP latencies, video rate at two viewers, loop jitter with and without."""
    from pathlib import Path

    from ground.mission.operator import OperatorCommand

    if not Path(CHROMIUM).exists():
        raise click.ClickException(f"{CHROMIUM} is missing: apt-get install -y chromium")
    from playwright.sync_api import sync_playwright

    w, h = (int(v) for v in size.split("x"))
    out: dict[str, Any] = {"size": size}

    # 1. The baseline: the same run, no HMI at all.
    base = _Probe()
    res: dict = {}
    th = threading.Thread(target=_run_sim, args=(bench_scenario(w, h), base, res),
                          kwargs=dict(waypoints=[], open_route=True, duration_s=3600.0),
                          name="agc-loop", daemon=True)
    th.start()
    base.ready.wait(60)
    _wait(lambda: "error" in res or (base.session is not None and base.session.phase == "track"),
          60, "the baseline run to track")
    _caught_up(base)
    win = _window(base, seconds)
    base.session.post(OperatorCommand("stop"))
    th.join(30)
    if "error" in res:
        raise res["error"]
    out.update(_figures(win, "_baseline"))
    jit_base = jitter_ms(win["ticks"])
    click.echo(f"baseline (no HMI): {len(win['ticks'])} ticks, loop lateness p99 {jit_base:.2f} ms, "
               f"period jitter p99 {period_jitter_ms(win['ticks']):.2f} ms, real-time factor "
               f"{win['rtf']:.3f}, load {win['load']}")
    click.echo(f"  CPU s over {win['dt']:.1f} s: " +
               ", ".join(f"{k} {v:.2f}" for k, v in win["cpu"].items()))

    def latencies(a: Any, probe: _Probe, server: Any) -> None:
        box = a.locator("#uav").bounding_box()

        def page_xy(u: float, v: float) -> tuple[float, float]:
            return box["x"] + u * box["width"] / w, box["y"] + v * box["height"] / h

        def sent(op: str) -> float:
            return a.evaluate(f"agcStats.sent.filter(s => s.op === '{op}').slice(-1)[0].t_ms") / 1e3

        def route_len() -> int:
            # Read from the session (a list's length is safe to read across
            # threads): the page's view of it lags by its own state rate.
            return len(probe.session.route)

        # The first click asks for confirmation: confirm once, then delete it.
        a.mouse.click(*page_xy(w / 2, h / 2 - h / 5))
        a.click("#confirm-yes")
        _wait(lambda: route_len() == 1, 20, "the first waypoint")

        def delete_all() -> None:
            while route_len() > 0:
                probe.session.post(OperatorCommand("delete", index=0))
                _wait(lambda: route_len() == 0, 20, "the route emptied")

        delete_all()
        time.sleep(0.5)

        # Click -> first SETPOINT to the new waypoint.
        c2s = []
        for i in range(samples):
            ang = 2 * math.pi * i / samples
            u, v = w / 2 + 0.15 * w * math.cos(ang), h / 2 + 0.15 * h * math.sin(ang)
            k = len(probe.setpoints)
            a.mouse.click(*page_xy(u, v))
            _wait(lambda: len(probe.setpoints) > k, 20, "a SETPOINT after the click")
            t_click = sent("add")
            wp = probe.session.wp_id
            t_sp = next(t for t, wid in probe.setpoints[k:] if wid == wp)
            c2s.append((t_sp - t_click) * 1e3)
            delete_all()     # not timed: straight to the session
            time.sleep(0.3)
        out["click_to_setpoint_ms_p50"] = round(statistics.median(c2s), 1)
        out["click_to_setpoint_ms_samples"] = [round(x, 1) for x in c2s]
        click.echo(f"click -> first SETPOINT to it: median {statistics.median(c2s):.1f} ms "
                   f"(min {min(c2s):.1f}, max {max(c2s):.1f}, {len(c2s)} clicks)")

        # E-STOP button -> the firmware's wheels at 0.
        e2w = []
        for i in range(samples):
            ang = 2 * math.pi * i / samples
            a.mouse.click(*page_xy(w / 2 + 0.35 * w * math.cos(ang), h / 2 + 0.35 * h * math.sin(ang)))
            _wait(lambda: route_len() == 1, 20, "a waypoint to drive to")
            _wait(lambda: probe.wheels and (abs(probe.wheels[-1][1]) > 50 or abs(probe.wheels[-1][2]) > 50),
                  20, "the wheels turning")
            time.sleep(0.2)
            k = len(probe.wheels)
            a.click("#estop")
            _wait(lambda: any(l_ == 0 and r_ == 0 for _, l_, r_ in probe.wheels[k:]), 20,
                  "the wheels stopped")
            t_click = sent("estop")
            t_stop = next(t for t, l_, r_ in probe.wheels[k:] if l_ == 0 and r_ == 0)
            e2w.append((t_stop - t_click) * 1e3)
            a.click("#release")
            _wait(lambda: probe.session.hold == "paused", 20, "released")
            delete_all()
            a.click("#buttons button[data-op=resume]")
            _wait(lambda: probe.session.hold is None, 20, "resumed")
        out["estop_to_wheels_stopped_ms_p50"] = round(statistics.median(e2w), 1)
        out["estop_to_wheels_stopped_ms_samples"] = [round(x, 1) for x in e2w]
        click.echo(f"E-STOP button -> firmware wheels at 0: median {statistics.median(e2w):.1f} ms "
                   f"(min {min(e2w):.1f}, max {max(e2w):.1f}, {len(e2w)} stops)")

    # 2. The same with the HMI and two viewers (SCHED_OTHER, as before), with the
    # latencies; 3. the viewers again with the simulation under SCHED_FIFO.
    with sync_playwright() as p:
        _with_viewers(p, w, h, seconds, 0, out, "", latencies)
    out["loop_jitter_ms_p99_delta"] = round(out["loop_jitter_ms_p99"] - jit_base, 3)
    # Playwright's driver (and its Chromium) is gone before this part: it is the
    # instrument for the clicks, not a viewer; left running (idle) through this part,
    # the real-time loop's lateness p99 was 6.65 ms in one quiet run, against 0.19 and
    # 1.12 ms in two runs without it (why an idle driver costs that is not known).
    if priority > 0:
        _with_viewers(None, w, h, seconds, priority, out, "_fifo")
        out["loop_jitter_ms_p99_delta_fifo"] = round(out["loop_jitter_ms_p99_fifo"] - jit_base, 3)
    out["loop_jitter_ms_p99_baseline"] = round(jit_base, 3)
    if as_json:
        click.echo(json.dumps(out))
