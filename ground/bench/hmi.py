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
    ``--seconds`` s (the camera's rate, ``video_source_fps``, is the ceiling).
``loop_jitter_ms_p99``
    the control loop's timing as ``agc bench session`` defines it: how late each 50 Hz
    tick starts against its schedule (the real-time clock's wall origin + the tick's
    time), p99, measured while the two viewers watch; the same
    (``loop_jitter_ms_p99_baseline``) in a run of the same scenario without any HMI,
    in the same invocation; ``loop_jitter_ms_p99_delta`` is the difference.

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


def _run_sim(sc: Any, probe: _Probe, result: dict, attach_more=None, **over: Any) -> None:
    from ground.sim.rig import run_simulation

    def attach(rig, session):
        probe.attach(rig, session)
        if attach_more is not None:
            attach_more(rig, session)

    try:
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


@click.command()
@click.option("--samples", type=click.IntRange(min=1), default=10, show_default=True,
              help="Clicks and E-STOPs timed.")
@click.option("--seconds", type=click.FloatRange(min=1.0), default=10.0, show_default=True,
              help="Seconds of video counted at the two viewers (and of loop timing).")
@click.option("--size", type=click.Choice(["1280x720", "640x480"]), default="1280x720",
              show_default=True, help="The UAV camera's resolution.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_hmi(samples: int, seconds: float, size: str, as_json: bool) -> None:
    """Click and E-STOP latencies, video rate at two viewers, loop jitter with and without."""
    from pathlib import Path

    from ground.hmi.bridge import HmiBridge
    from ground.hmi.server import HmiServer
    from ground.mission.operator import OperatorCommand

    if not Path(CHROMIUM).exists():
        raise click.ClickException(f"{CHROMIUM} is missing: apt-get install -y chromium")
    from playwright.sync_api import sync_playwright

    w, h = (int(v) for v in size.split("x"))

    # 1. The baseline: the same run, no HMI at all.
    base = _Probe()
    res: dict = {}
    th = threading.Thread(target=_run_sim, args=(bench_scenario(w, h), base, res),
                          kwargs=dict(waypoints=[], open_route=True, duration_s=3600.0), daemon=True)
    th.start()
    base.ready.wait(60)
    _wait(lambda: "error" in res or (base.session is not None and base.session.phase == "track"),
          60, "the baseline run to track")
    n0 = len(base.ticks)
    time.sleep(seconds)
    base_ticks = base.ticks[n0:]
    base.session.post(OperatorCommand("stop"))
    th.join(30)
    if "error" in res:
        raise res["error"]
    jit_base = jitter_ms(base_ticks)
    click.echo(f"baseline (no HMI): {len(base_ticks)} ticks, loop jitter p99 "
               f"{jit_base:.2f} ms")

    # 2. The same with the HMI and two viewers.
    server = HmiServer("127.0.0.1", 0)
    url = server.start()
    bridge = HmiBridge(server)
    probe = _Probe()
    res = {}

    def hook(rig, session):
        bridge.ugv_view = rig.render_ugv_view
        bridge.attach(session)

    th = threading.Thread(target=_run_sim, args=(bench_scenario(w, h), probe, res),
                          kwargs=dict(waypoints=[], open_route=True, duration_s=3600.0,
                                      attach_more=hook), daemon=True)
    th.start()
    out: dict[str, Any] = {"size": size}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            pages = []
            for _ in range(2):
                ctx = browser.new_context(viewport={"width": 1700, "height": 1000})
                pg = ctx.new_page()
                pg.goto(url)
                pages.append(pg)
            a = pages[0]
            a.wait_for_function("window.agcState && window.agcState.phase === 'track' && "
                                "agcStats.shown > 5", timeout=60000)
            a.click("#take")
            a.wait_for_function("document.getElementById('control').textContent === "
                                "'you have control'", timeout=5000)

            # Video rate at both viewers, and the loop's timing meanwhile.
            shown0 = [pg.evaluate("agcStats.shown") for pg in pages]
            frames0, n0, t0 = probe.session.frames, len(probe.ticks), time.monotonic()
            time.sleep(seconds)
            dt = time.monotonic() - t0
            shown1 = [pg.evaluate("agcStats.shown") for pg in pages]
            fps = [(b - a_) / dt for a_, b in zip(shown0, shown1)]
            src_fps = (probe.session.frames - frames0) / dt
            jit = jitter_ms(probe.ticks[n0:])
            out.update(hmi_video_fps=round(min(fps), 1), hmi_video_fps_viewers=[round(f, 1) for f in fps],
                       video_source_fps=round(src_fps, 1), loop_jitter_ms_p99=round(jit, 3),
                       loop_jitter_ms_p99_baseline=round(jit_base, 3),
                       loop_jitter_ms_p99_delta=round(jit - jit_base, 3))
            click.echo(f"video {size}: two viewers drew {fps[0]:.1f} and {fps[1]:.1f} fps "
                       f"(the camera gave {src_fps:.1f} fps); loop jitter p99 {jit:.2f} ms "
                       f"(baseline {jit_base:.2f} ms)")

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
            out["hmi_encode_ms_mean"] = round(1e3 * server.encode_s / max(1, server.frames_encoded), 2)
            out["hmi_frames_dropped_before_encoding"] = server.frames_dropped
            browser.close()
    finally:
        if probe.session is not None:
            probe.session.post(OperatorCommand("stop"))
        th.join(30)
        server.close()
    if "error" in res:
        raise res["error"]
    if as_json:
        click.echo(json.dumps(out))
