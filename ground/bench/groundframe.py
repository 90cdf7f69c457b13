"""``agc bench groundframe``: the visual ground frame's figures (issue 10), in one run.

1. ``anchor_drift_m``: the paper's field and camera (640x480, 3 m); after the ground
   frame is set up, points are clicked at several pixels of one frame, then the UAV
   travels 2 m and yaws 30 deg in 3 s, swaying by a few degrees, with no GPS (only
   its yaw is reported, as ATTITUDE does without any position source), over a UGV
   that drives through the view.  At the end each clicked point, carried in the
   ground frame and placed in the last frame's level frame, is compared with where
   the truth puts that ground point; the worst over the clicks and over
   ``--anchor-runs`` paths (directions and seeds) is reported.  The baseline measured
   alongside: a point held in the image (``anchor_drift_m_image_fixed``).  Without a
   reported velocity every frame is registered; ``anchor_drift_m_rate_limited`` is the
   same paths with the UAV's velocity reported too, registered at the session's
   default ``register_hz`` (``GroundFrame.due``) and carried between by the report
   (``GroundFrame.propagate``), as the session does -- the last frame, where the error
   is taken, may be a carried one; ``anchor_frames_registered_rate_limited`` of
   ``anchor_frames_rate_limited`` were registered.
2. ``clicked_waypoint_error_m``: the paper scenario end to end (``sil``: rendered
   video, tracker, the real firmware in MicroPython), with the UAV's reported
   position carrying a GPS-like error (``--gps-sigma`` m, Gauss-Markov with a 30 s
   correlation time, seeded; the rig's minimal model).  As soon as the session tracks
   the UGV, the operator clicks a ground point 1.4 m from the UGV on a frame (the
   click's pixel is where the truth of that frame's capture shows the point), the
   session turns it into the waypoint and the UGV drives there.  When the session declares it reached, the true distance from the
   point the law steers onto the waypoint (L ahead of the axle point R_c, see
   ``firmware/ugv/law.py``) to the clicked ground point is ``clicked_waypoint_error_m``;
   the axle point's own distance (which the law holds at about L by design) is
   ``clicked_waypoint_axle_distance_m``.  The same run with the waypoint anchored by
   the UAV's reported position (``ground_frame=False``) is the baseline
   (``clicked_waypoint_error_m_gps_anchored``).  ``anchor_error_m``: where the session
   holds the clicked point at the end, mapped to the world by the truth, against it.
3. ``registration_ms_720p``: the median wall time of ``GroundFrame.update`` (feature
   extraction, matching, RANSAC, filter, keyframes) per 1280x720 frame (a 90 deg
   lens, the same path), at the default work width of 640 px; measured in the same
   run: ORB on the full-resolution frame (``registration_ms_720p_full_res``, the
   baseline) and at a 480 px work width.  Each also as the process's CPU time per
   frame (``*_cpu_ms_*``, all OpenCV threads), which a loaded machine inflates less
   than wall time.  Machines are shared: the load average is printed with the timings,
   and nothing here asserts them.

Targets (issue 10): anchor_drift_m <= 0.05, clicked_waypoint_error_m <= 0.10,
registration_ms_720p <= 10.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import click
import numpy as np

from ground.core.camera import CameraModel
from ground.core.frames import world_to_level_xy
from ground.core.groundframe import VISION, GroundFrame, GroundFrameParams, Report

Z = 3.0
CLICKS_PX = ((120.0, 100.0), (520.0, 90.0), (320.0, 240.0), (100.0, 400.0), (560.0, 380.0))


def _path(start: tuple[float, float], heading: float, i: int, n: int, travel: float = 2.0,
          yaw_total: float = math.radians(30)) -> tuple[tuple, tuple]:
    """UAV position and attitude at step i of n along the benchmark path."""
    f = i / n
    # smooth start and stop (a real UAV accelerates), with sway in roll and pitch
    s = 0.5 - 0.5 * math.cos(math.pi * f)
    pos = (start[0] + travel * s * math.cos(heading), start[1] + travel * s * math.sin(heading), Z)
    att = (0.06 * math.sin(0.31 * i), -0.05 * math.cos(0.23 * i), yaw_total * s)
    return pos, att


def _path_velocity(heading: float, i: int, n: int, fps: float = 30.0,
                   travel: float = 2.0) -> tuple[float, float]:
    """The UAV's velocity (m/s, ENU) at step i of n of ``_path`` (frames at ``fps``)."""
    ds_dt = 0.5 * math.pi * math.sin(math.pi * i / n) * fps / n
    return travel * ds_dt * math.cos(heading), travel * ds_dt * math.sin(heading)


def anchor_drift(scenario: Any, seed: int, heading: float, frames: int = 90,
                 camera: CameraModel | None = None,
                 rate_limited: bool = False) -> dict[str, float]:
    """One anchor-drift path (see the module docstring): worst and mean error (m).
    ``rate_limited``: the velocity is reported too and only the frames ``due`` are
    registered, the others propagated."""
    from ground.sim.render import Renderer

    r = Renderer(scenario, camera=camera, seed=seed)
    cam = r.cam
    start = tuple(scenario.ugv.start)
    start = (start[0] + 1.0, start[1] + 0.6)
    gf = GroundFrame(cam)

    def ugv(i: int) -> tuple[float, float, float]:
        # the UGV drives across the view while the UAV moves (masked out)
        return (start[0] - 0.5 + 0.3 * i / 30.0, start[1] - 0.4, 0.4)

    def frame(i: int, pos, att) -> Any:
        rc, rh = _marker_px(cam, scenario, pos, att, ugv(i))
        t = i / 30.0
        if rate_limited:
            vx, vy = _path_velocity(heading, max(i, 0), frames)
            report = Report(vx=vx, vy=vy, yaw=att[2])
            if not gf.due(t, report):
                return gf.propagate(t, Z, report)
        else:
            report = Report(yaw=att[2])
        return gf.update(t, r.render(pos, att, ugv(i)), Z, att[0], att[1],
                         report, (rc, rh) if rc and rh else None)

    pos0, att0 = _path(start, heading, 0, frames)
    for k in (-2, -1, 0):
        pose0 = frame(k, pos0, att0)
    if pose0.source != VISION:
        raise click.ClickException(f"the ground frame did not set up: {pose0.reason}")
    clicks = []
    for u, v in CLICKS_PX:
        p_l = cam.pixel_to_level(u, v, Z, att0[0], att0[1])
        g = pose0.to_ground(p_l)
        wx, wy = _level_to_world(p_l, pos0, att0[2])
        clicks.append((g, (wx, wy), (u, v)))
    for i in range(1, frames + 1):
        pos, att = _path(start, heading, i, frames)
        pose = frame(i, pos, att)
    errs, fixed = [], []
    for g, (wx, wy), (u, v) in clicks:
        est = pose.to_level(g)
        true = world_to_level_xy(wx - pos[0], wy - pos[1], att[2])
        errs.append(math.hypot(est[0] - true[0], est[1] - true[1]))
        held = cam.pixel_to_level(u, v, Z, att[0], att[1])    # the pixel kept in the image
        fixed.append(math.hypot(held[0] - true[0], held[1] - true[1]))
    return {"worst": max(errs), "mean": statistics.fmean(errs), "image_fixed": max(fixed),
            "vision_frames": gf.counts[VISION], "frames": sum(gf.counts.values()),
            "registered": gf.registered, "keyframes": len(gf.keyframes)}


def _level_to_world(p_l, pos, yaw) -> tuple[float, float]:
    from ground.core.frames import level_to_world_xy
    ex, ey = level_to_world_xy(p_l[0], p_l[1], yaw)
    return pos[0] + ex, pos[1] + ey


def _marker_px(cam, sc, pos, att, ugv):
    out = []
    for k in (0.0, 1.0):
        x = ugv[0] + k * sc.ugv.marker_spacing * math.cos(ugv[2])
        y = ugv[1] + k * sc.ugv.marker_spacing * math.sin(ugv[2])
        lx, ly = world_to_level_xy(x - pos[0], y - pos[1], att[2])
        try:
            out.append(cam.level_to_pixel(lx, ly, pos[2], att[0], att[1]))
        except ValueError:
            out.append(None)
    return out


def registration_ms(scenario: Any, seed: int, frames: int, params: GroundFrameParams,
                    camera: CameraModel) -> tuple[float, float, int]:
    """Median wall time and median CPU time of the process (ms) of ``GroundFrame.update``
    on ``frames`` frames of the path, and how many of them registered."""
    from ground.sim.render import Renderer

    r = Renderer(scenario, camera=camera, seed=seed)
    start = tuple(scenario.ugv.start)
    imgs = []
    for i in range(-1, frames):
        pos, att = _path(start, 0.3, max(i, 0), frames)
        imgs.append((i / 30.0, r.render(pos, att, None), att))
    gf = GroundFrame(camera, params)
    times, cpu = [], []
    for k, (t, img, att) in enumerate(imgs):
        t0, c0 = time.perf_counter(), time.process_time()
        gf.update(t, img, Z, att[0], att[1], Report(yaw=att[2]))
        if k >= 2:                 # past the set-up
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return statistics.median(times) * 1e3, statistics.median(cpu) * 1e3, gf.counts[VISION]


def clicked_waypoint(scenario: Any, out: Path, seed: int, gps_sigma: float,
                     ground_frame: bool, click_offset: tuple[float, float] = (1.4, 0.2),
                     duration_s: float = 60.0) -> dict[str, Any]:
    """The scenario with one clicked waypoint (see the module docstring): the route
    starts with a placeholder at the UGV's start, which the operator's click moves to
    the ground point ``click_offset`` (m, ENU) from the UGV's start as soon as the
    session tracks the UGV (a drag of the first waypoint: a file waypoint would carry
    the GPS error of the instant the ground frame was set up)."""
    from ground.core.clicks import pixel_to_ground
    from ground.errors import AgcError
    from ground.mission.operator import OperatorCommand
    from ground.sim.rig import run_simulation
    from ground.sim.scenario import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    x0, y0 = sc.ugv.start
    target = (x0 + click_offset[0], y0 + click_offset[1])
    state: dict[str, Any] = {"target": target}

    def attach(rig, session) -> None:
        state["rig"], state["session"] = rig, session
        session.route[:] = [(x0, y0)]

    def on_tick(session, t: float) -> None:
        if "clicked" in state or session.phase != "track":
            return
        rig = state["rig"]
        gp = session.ground_pose
        if ground_frame and (gp is None or gp.source != VISION):
            return                  # the operator clicks once the video is steady
        t_cap = gp.t if gp is not None else rig.frame_truth[-1][0]
        truth = next((f for f in rig.frame_truth if abs(f[0] - t_cap) < 1e-6), None)
        if truth is None:
            return
        _, pos, att = truth
        lx, ly = world_to_level_xy(target[0] - pos[0], target[1] - pos[1], att[2])
        u, v = session.cfg.camera.level_to_pixel(lx, ly, pos[2], att[0], att[1])
        # What the HMI does with a click: the pixel to the ground with that frame's pose
        # (Session.frame_pose), then a "move" of the waypoint to it, applied next tick.
        x, y = pixel_to_ground(session.cfg.camera, session.frame_pose(t_cap), u, v)
        session.post(OperatorCommand("move", x, y, index=0,
                                     source={"frame_t": t_cap, "u": u, "v": v}))
        state["clicked"] = (x, y)
        state["pixel"] = (u, v)

    try:
        run = run_simulation(sc, out, seed=seed, mode="sil",
                             rig_options={"gps_sigma_m": gps_sigma},
                             attach=attach, on_tick=on_tick, ground_frame=ground_frame,
                             duration_s=duration_s)
        reason = run.result.reason
        reached = run.result.waypoints_reached
    except AgcError as exc:
        reason, reached = f"aborted: {exc}", None
    rig = state["rig"]
    res: dict[str, Any] = {"reason": reason, "reached": reached}
    if "clicked" not in state:
        return res
    tx, ty = state["target"]
    ux, uy, uyaw = rig.world.ugv.pose
    L = sc.gains.L
    cx, cy = ux + L * math.cos(uyaw), uy + L * math.sin(uyaw)
    res["control_point_m"] = math.hypot(cx - tx, cy - ty)
    res["axle_m"] = math.hypot(ux - tx, uy - ty)
    res["reached_clicked"] = reached == 1
    # Where the session holds the clicked waypoint at the end: its ground point placed
    # in the last frame's level frame by the session's pose, mapped to the world by
    # that frame's truth.
    session = state["session"]
    gp = session.ground_pose
    truth = next((f for f in rig.frame_truth if gp is not None and abs(f[0] - gp.t) < 1e-6),
                 None)
    res["anchor_error_m"] = None
    if truth is not None:
        _, pos, att = truth
        wx, wy = _level_to_world(gp.to_level(state["clicked"]), pos, att[2])
        res["anchor_error_m"] = math.hypot(wx - tx, wy - ty)
    res["gps_error_m"] = (math.hypot(*rig.gps_error.error) if rig.gps_error is not None
                          else 0.0)
    if session.ground is not None:
        res["ground_counts"] = dict(session.ground.counts)
    return res


@click.command()
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario whose field, camera and robots are used.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the runs.")
@click.option("--anchor-runs", type=click.IntRange(min=1), default=4, show_default=True,
              help="Anchor-drift paths (each another direction and seed).")
@click.option("--frames", type=click.IntRange(min=10), default=60, show_default=True,
              help="720p frames timed for registration_ms_720p (per variant).")
@click.option("--gps-sigma", type=click.FloatRange(min=0.0), default=1.5, show_default=True,
              help="1-sigma GPS error (m) of the clicked-waypoint run.")
@click.option("--skip-session", is_flag=True,
              help="Leave out the end-to-end clicked-waypoint runs (the slow part).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def bench_groundframe(scenario: str, seed: int, anchor_runs: int, frames: int, gps_sigma: float,
                      skip_session: bool, as_json: bool) -> None:
    """Anchor drift without GPS, clicked-waypoint error with GPS noise, registration time."""
    from ground.sim.scenario import load_scenario

    sc = load_scenario(scenario)
    result: dict[str, Any] = {"scenario": scenario}

    worst, means, fixed = [], [], []
    for k in range(anchor_runs):
        a = anchor_drift(sc, seed + k, heading=0.4 + k * 2.0 * math.pi / anchor_runs)
        worst.append(a["worst"])
        means.append(a["mean"])
        fixed.append(a["image_fixed"])
        click.echo(f"anchor   path {k + 1}: 2 m and 30 deg, no GPS: worst clicked point "
                   f"{a['worst'] * 1000:.1f} mm, mean {a['mean'] * 1000:.1f} mm "
                   f"({a['vision_frames']}/{a['frames']} frames registered, "
                   f"{a['keyframes']} keyframes); held in the image: {a['image_fixed']:.2f} m")
    result.update(anchor_drift_m=round(max(worst), 4),
                  anchor_drift_m_mean=round(statistics.fmean(means), 4),
                  anchor_drift_m_image_fixed=round(max(fixed), 3),
                  anchor_clicks=len(CLICKS_PX) * anchor_runs)
    rl_worst, rl_reg, rl_frames = [], 0, 0
    hz = GroundFrameParams().register_hz
    for k in range(anchor_runs):
        a = anchor_drift(sc, seed + k, heading=0.4 + k * 2.0 * math.pi / anchor_runs,
                         rate_limited=True)
        rl_worst.append(a["worst"])
        rl_reg += a["registered"]
        rl_frames += a["frames"]
        click.echo(f"anchor   path {k + 1}, velocity reported, registered at {hz:g} Hz: worst "
                   f"clicked point {a['worst'] * 1000:.1f} mm ({a['registered']}/{a['frames']} "
                   f"frames registered)")
    result.update(anchor_drift_m_rate_limited=round(max(rl_worst), 4),
                  anchor_frames_registered_rate_limited=rl_reg,
                  anchor_frames_rate_limited=rl_frames)

    cam720 = CameraModel(640.0, 640.0, 639.5, 359.5, 1280, 720, calibrated=True)
    load = os.getloadavg()[0]
    variants = {"registration_ms_720p": GroundFrameParams(),
                "registration_ms_720p_full_res": GroundFrameParams(work_width=1280),
                "registration_ms_720p_work480": GroundFrameParams(work_width=480)}
    for key, params in variants.items():
        ms, cpu_ms, ok = registration_ms(sc, seed, frames, params, cam720)
        result[key] = round(ms, 2)
        result[key.replace("ms", "cpu_ms", 1)] = round(cpu_ms, 2)
        result[key.replace("ms", "frames_registered", 1)] = ok
        click.echo(f"register 1280x720, work width {params.work_width} px: {ms:.2f} ms wall, "
                   f"{cpu_ms:.2f} ms CPU per frame (medians of {frames}; {ok} registered)")
    result["registration_speedup_vs_full_res"] = round(
        result["registration_ms_720p_full_res"] / result["registration_ms_720p"], 2)
    result["load_average_1min"] = round(load, 2)
    click.echo(f"         (load average {load:.1f} on {os.cpu_count()} cores when timed)")

    if not skip_session:
        with tempfile.TemporaryDirectory(prefix="agc-bench-gf-") as tmp:
            for gf_on, suffix in ((True, ""), (False, "_gps_anchored")):
                r = clicked_waypoint(scenario, Path(tmp) / f"gf{int(gf_on)}", seed, gps_sigma,
                                     gf_on)
                what = "ground frame" if gf_on else "GPS-anchored (baseline)"
                if "control_point_m" not in r:
                    click.echo(f"clicked  {what}: no click made ({r['reason']})")
                    result["clicked_waypoint_error_m" + suffix] = None
                    continue
                click.echo(f"clicked  {what}, GPS sigma {gps_sigma:g} m: {r['reason']}; "
                           f"control point {r['control_point_m']:.3f} m from the clicked ground "
                           f"point, axle point {r['axle_m']:.3f} m")
                result["clicked_waypoint_error_m" + suffix] = round(r["control_point_m"], 4)
                result["clicked_waypoint_axle_distance_m" + suffix] = round(r["axle_m"], 4)
                result["clicked_waypoint_reached" + suffix] = r["reached_clicked"]
                if r.get("anchor_error_m") is not None:
                    result["clicked_anchor_error_m" + suffix] = round(r["anchor_error_m"], 4)
                if r.get("ground_counts"):
                    result["ground_frame_counts"] = r["ground_counts"]
                    click.echo(f"         ground frame poses by source: {r['ground_counts']}")
        result["gps_sigma_m"] = gps_sigma
    if as_json:
        click.echo(json.dumps(result))
