"""``agc bench mavlink``: the MAVLink link's figures, measured on the vehicle's side.

Figures (each made by one small function below; ``FIGURES`` lists them, so a new one
is one more function and one more entry):

* ``attitude_target_hz`` and ``attitude_target_gap_ms_max`` -- the paper scenario
  flown by the session through ``MavlinkUavLink`` and the simulated ArduCopter over
  loopback UDP, paced to the wall clock for ``--duration`` seconds (60 by default):
  the rate of SET_ATTITUDE_TARGET *arrivals at the vehicle* (wall clock) after the
  take-off command, and the largest gap between two of them (ArduCopter levels out
  after GUID_TIMEOUT = 3 s, PX4 leaves OFFBOARD after COM_OF_LOSS_T).  Baseline in
  the same run: the session's control rate (50 Hz) -> ``attitude_target_hz_ratio``.
  Targets (issue 8): >= 50 Hz sustained, largest gap <= 100 ms.
* ``link_rtt_ms_p50`` (and ``_p90``, ``_max``): COMMAND_LONG -> COMMAND_ACK round trips
  of the link against the simulated vehicle serving in real time on loopback UDP
  (``--commands`` of them).  Baseline in the same run: a bare UDP ping-pong between two
  loopback sockets (``udp_rtt_ms_p50``) -> ``link_rtt_ratio_to_udp``.

* ``paper_in_view_fraction_mavlink``, ``paper_image_offset_rms_m_mavlink``,
  ``paper_waypoints_reached_mavlink``, ``paper_waypoint_error_m_mavlink``,
  ``latency_estimate_error_ms``, ``offset_ratio_estimated_vs_true_latency``: the paper
  scenario through MAVLink with the sensing errors of ``ground.sim.sensing`` (the
  session not told the video latency), beside the truth-fed in-process figures
  (``truth_*``) -- ``ground.bench.sensing``.  Targets (issue 8): 1.0, <= 0.05 m, all,
  reported, <= 10 ms, <= 1.2.
* ``paper_*_mavlink_nogps``: the same paper scenario through MAVLink with the sensing
  errors, the simulated ArduCopter without GPS (GUIDED_NOGPS, no LOCAL_POSITION_NED,
  the barometer's height): the session places the UAV and the route by its video
  (``ground.mission.session``, "Without GPS"); needs ``--mode sil`` (the video's pixels).

Timings depend on the machine's load; nothing here asserts them.  The last line of
``--json`` is one JSON object.
"""

from __future__ import annotations

import json
import socket
import statistics
import threading
import time
from typing import Any, Callable

import click


def _percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def attitude_target_stream(duration_s: float, scenario: str, seed: int) -> dict[str, Any]:
    """The session's SET_ATTITUDE_TARGET stream, as the vehicle receives it (wall clock)."""
    from ground.errors import AgcError
    from ground.sim.rig import SimRig
    from ground.mission.session import Session
    from ground.sim.scenario import load_scenario

    sc = load_scenario(scenario)
    rig = SimRig(sc, seed=seed, mode="dynamics", uav_link="mavlink", autopilot="ardupilot",
                 realtime=True)
    veh = rig.vehicle
    first_tick: list[float] = []

    def on_tick(_s, _t):
        if not first_tick:
            first_tick.append(time.monotonic())

    with rig:
        # + 2 s: the link's start-up (streams, arming) comes before the first tick.
        cfg = rig.session_config(duration_s=duration_s + 2.0, end_action=None)
        s = Session(cfg, rig.video, None, rig.ugv_link, rig.uav_link, rig.clock,
                    on_tick=on_tick, meta=rig.meta())
        try:
            s.run()
        except AgcError as exc:
            click.echo(f"stream   the session stopped early: {exc}", err=True)
        # The sustained stream: from the session's first tick to its end.
        t0 = first_tick[0] if first_tick else 0.0
        arrivals = [t for t in veh.target_wall if t >= t0]
        reason = s.stop_reason
        control_hz = cfg.control_hz
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else 0.0
    hz = (len(arrivals) - 1) / span if span > 0 else 0.0
    click.echo(f"stream   {len(arrivals)} SET_ATTITUDE_TARGET at the vehicle over {span:.1f} s "
               f"wall ({reason}): {hz:.2f} Hz, largest gap {1e3 * max(gaps):.1f} ms, "
               f"median gap {1e3 * statistics.median(gaps):.1f} ms")
    return {"attitude_target_hz": round(hz, 2),
            "attitude_target_gap_ms_max": round(1e3 * max(gaps), 1),
            "attitude_target_gap_ms_p99": round(1e3 * _percentile(gaps, 0.99), 1),
            "attitude_target_window_s": round(span, 1),
            "control_hz": control_hz,
            "attitude_target_hz_ratio": round(hz / control_hz, 3)}


def _udp_pingpong(n: int) -> list[float]:
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        stop = threading.Event()

        def echo() -> None:
            b.settimeout(0.2)
            while not stop.is_set():
                try:
                    data, addr = b.recvfrom(512)
                except socket.timeout:
                    continue
                b.sendto(data, addr)

        th = threading.Thread(target=echo, daemon=True)
        th.start()
        out = []
        payload = bytes(41)  # a COMMAND_LONG's size in MAVLink 2
        for _ in range(n):
            t0 = time.perf_counter()
            a.sendto(payload, b.getsockname())
            a.recvfrom(512)
            out.append(time.perf_counter() - t0)
        stop.set()
        th.join(1.0)
        return out
    finally:
        a.close()
        b.close()


def link_rtt(n: int) -> dict[str, Any]:
    """COMMAND_LONG -> COMMAND_ACK through the link, the vehicle serving in real time."""
    from ground.links.mavlink import MavlinkUavLink, mavlink
    from ground.sim.mavlink_vehicle import MavlinkVehicle
    from ground.sim.quad import Quadcopter

    veh = MavlinkVehicle(Quadcopter(), "udpin:127.0.0.1:0", "ardupilot")
    stop = threading.Event()
    th = threading.Thread(target=veh.run_realtime, kwargs={"stop": stop}, daemon=True)
    th.start()
    try:
        link = MavlinkUavLink(veh.gcs_address)
        try:
            rtts = []
            for _ in range(n):
                t0 = time.perf_counter()
                link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                             mavlink.MAVLINK_MSG_ID_HOME_POSITION, 2e6)
                rtts.append(time.perf_counter() - t0)
        finally:
            link.close()
    finally:
        stop.set()
        th.join(2.0)
        veh.close()
    udp = _udp_pingpong(n)
    p50, u50 = _percentile(rtts, 0.5), _percentile(udp, 0.5)
    click.echo(f"rtt      COMMAND_LONG -> COMMAND_ACK over loopback UDP, {n} commands: "
               f"p50 {1e3 * p50:.2f} ms, p90 {1e3 * _percentile(rtts, 0.9):.2f} ms, max "
               f"{1e3 * max(rtts):.2f} ms; bare UDP ping-pong p50 {1e3 * u50:.3f} ms")
    return {"link_rtt_ms_p50": round(1e3 * p50, 3),
            "link_rtt_ms_p90": round(1e3 * _percentile(rtts, 0.9), 3),
            "link_rtt_ms_max": round(1e3 * max(rtts), 3),
            "udp_rtt_ms_p50": round(1e3 * u50, 4),
            "link_rtt_ratio_to_udp": round(p50 / u50, 1) if u50 > 0 else None}


# name -> function(options) returning a dict of figures; run in this order.
def paper_with_sensing(scenario: str, seed: int, mode: str) -> dict[str, Any]:
    """The paper figures flown through MAVLink with the sensing errors (the session not
    told the video latency), the same told the latency, and the truth-fed in-process
    reference: ``ground.bench.sensing.sensing_figures`` with the MAVLink runner."""
    import tempfile
    from functools import partial
    from pathlib import Path

    from ground.bench.sensing import sensing_figures
    from ground.sim.rig import run_simulation

    with tempfile.TemporaryDirectory(prefix="agc-bench-mavlink-paper-") as tmp:
        out = sensing_figures(scenario, seed, Path(tmp), mode=mode, suffix="mavlink",
                              runner=partial(run_simulation, rig_options={"uav_link": "mavlink"}))
    # The names for the two latency figures.
    out["latency_estimate_error_ms"] = out["latency_estimate_error_ms_mavlink"]
    out["offset_ratio_estimated_vs_true_latency"] = \
        out["offset_ratio_estimated_vs_true_latency_mavlink"]
    return out


def paper_without_gps(scenario: str, seed: int, mode: str) -> dict[str, Any]:
    """The paper figures through MAVLink with the sensing errors and no GPS."""
    import tempfile

    from ground.errors import AgcError
    from ground.sim.rig import run_simulation

    keys = ("in_view_fraction", "image_offset_rms_m", "waypoints_reached", "waypoints_total",
            "waypoint_error_m", "latency_estimate_error_ms")
    if mode != "sil":
        return {"paper_nogps_note": "needs --mode sil: without GPS the UAV is placed by the "
                                    "video's pixels, which the dynamics mode does not draw"}
    with tempfile.TemporaryDirectory(prefix="agc-bench-mavlink-nogps-") as tmp:
        try:
            run = run_simulation(scenario, tmp, seed=seed, mode=mode,
                                 rig_options={"uav_link": "mavlink", "gps": False})
        except AgcError as exc:
            return {"paper_nogps_error": str(exc)}
    m = run.metrics
    out = {f"paper_{k}_mavlink_nogps": m.get(k) for k in keys}
    out["paper_waypoint_errors_m_mavlink_nogps"] = m.get("waypoint_errors_m")
    out["paper_reason_mavlink_nogps"] = run.result.reason
    return out


FIGURES: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "stream": lambda o: attitude_target_stream(o["duration"], o["scenario"], o["seed"]),
    "rtt": lambda o: link_rtt(o["commands"]),
    "paper": lambda o: paper_with_sensing(o["scenario"], o["seed"], o["mode"]),
    "nogps": lambda o: paper_without_gps(o["scenario"], o["seed"], o["mode"]),
}


@click.command()
@click.option("--duration", type=click.FloatRange(min=1.0), default=60.0, show_default=True,
              help="Wall seconds of the real-time session whose stream is measured.")
@click.option("--commands", type=click.IntRange(min=1), default=200, show_default=True,
              help="COMMAND_LONG round trips timed for link_rtt_ms_*.")
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario flown for the stream figures.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the run.")
@click.option("--only", type=click.Choice(sorted(FIGURES)), multiple=True,
              help="Measure only these groups of figures (repeatable; default: all).")
@click.option("--mode", type=click.Choice(["sil", "dynamics"]), default="sil", show_default=True,
              help="Simulation mode of the paper runs: sil (rendered video, marker "
                   "tracking, firmware in MicroPython) or dynamics (projected markers).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_mavlink(duration: float, commands: int, scenario: str, seed: int, only: tuple[str, ...],
                  mode: str, as_json: bool) -> None:
    """SET_ATTITUDE_TARGET rate and gaps at the vehicle; COMMAND_LONG round trips; the
    paper figures through MAVLink under the sensing errors."""
    opts = {"duration": duration, "commands": commands, "scenario": scenario, "seed": seed,
            "mode": mode}
    result: dict[str, Any] = {"scenario": scenario}
    for name, fn in FIGURES.items():
        if not only or name in only:
            result.update(fn(opts))
    if as_json:
        click.echo(json.dumps(result))
