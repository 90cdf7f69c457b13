"""Dynamics-only closed loop and the simulator's benchmark figures.

``run_dynamics(scenario, seed, ...)`` flies a scenario with perfect knowledge: the
UGV is driven by the firmware's own fixed-point law (``firmware/ugv/law.py``, loaded
with ``ground.infra.firmware_files.load_firmware_module``) on the true d and alpha at
50 Hz (the SETPOINT rate), waypoint by waypoint; the UAV is held over the UGV by the
paper's PD servo law (``ground.core.servo.servo_law``) on the true UGV position in the
level frame.  No rendering, no vision, no link: it measures and checks the dynamics.

``dynamics_realtime_factor(seconds)`` and ``render_ms(width, height, frames)`` are
the figures ``agc bench sim`` reports as ``realtime_factor_dynamics`` and
``render_ms_640x480``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ground.infra.firmware_files import load_firmware_module
from ground.core.frames import world_to_level_xy
from ground.core.pose import alpha_d
from ground.core.servo import ServoGains, servo_law
from ground.sim.scenario import Scenario, load_scenario
from ground.sim.world import World

SETPOINT_PERIOD_S = 0.02        # the ground sends SETPOINT at 50 Hz


def load_law_module():
    """The firmware's ``law`` module (fixed-point kinematic law), imported on CPython."""
    return load_firmware_module("law")


def setpoint_wire(d_m: float, alpha_rad: float) -> tuple[int, int]:
    """(d_mm, alpha_e4) as the protocol carries them (saturating, never wrapping)."""
    d_mm = int(round(d_m * 1000.0))
    d_mm = 0 if d_mm < 0 else (65535 if d_mm > 65535 else d_mm)
    a = int(round(alpha_rad * 1e4))
    a = -31416 if a < -31416 else (31416 if a > 31416 else a)
    return d_mm, a


@dataclass
class DynamicsRun:
    """Result of ``run_dynamics``: the waypoints reached (index, time), the final
    world, and traces sampled every ``trace_period`` s (empty if not asked for)."""

    world: World
    reached: list[tuple[int, float]] = field(default_factory=list)
    waypoints_total: int = 0
    sim_time: float = 0.0
    wall_time: float = 0.0
    trace: dict[str, list[float]] = field(default_factory=dict)

    @property
    def all_reached(self) -> bool:
        return len(self.reached) == self.waypoints_total


def run_dynamics(scenario: Scenario | str = "paper", seed: int = 0, *,
                 seconds: float | None = None, waypoints: list | None = None,
                 trace_period: float | None = None, stop_when_done: bool = True,
                 uav_follows: bool = True) -> DynamicsRun:
    """Fly the scenario on true states (see the module docstring).

    ``seconds`` caps the simulated time (default the scenario's ``duration_s``);
    ``waypoints`` replaces the scenario's route; ``trace_period`` (s) records
    t, UGV x/y/yaw, UAV x/y/z/roll/pitch, d, alpha and the waypoint index.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    world = World(sc, seed)
    law_mod = load_law_module()
    g = sc.gains
    fw = sc.derived_firmware_config()   # the same wire units the board is started with
    law = law_mod.Law(fw["k_e4"], fw["l_mm"], fw["track_mm"], fw["vmax_mm_s"])
    gains = ServoGains(k1=g.K1, k2=g.K2, max_tilt=math.radians(g.max_tilt_deg))
    route = [(float(w[0]), float(w[1])) for w in (waypoints if waypoints is not None else sc.route.waypoints)]
    reach = sc.route.reach_distance
    dt = sc.limits.step_s
    t_end = sc.limits.duration_s if seconds is None else seconds
    takeoff = sc.limits.takeoff_s
    z_hover = sc.uav.hover_altitude
    ugv, uav = world.ugv, world.uav
    uav.command(0.0, 0.0, sc.uav.yaw, z_hover)

    run = DynamicsRun(world, waypoints_total=len(route))
    tr = {k: [] for k in ("t", "ugv_x", "ugv_y", "ugv_yaw", "uav_x", "uav_y", "uav_z",
                          "roll", "pitch", "d", "alpha", "wp")} if trace_period else {}
    next_trace = 0.0
    next_setpoint = 0.0
    wp_i = 0
    d = alpha = 0.0
    n_steps = int(round(t_end / dt))
    t0 = time.perf_counter()
    for _ in range(n_steps):
        t = world.t
        # ---- UGV: the firmware's law on the true d, alpha at the SETPOINT rate
        if t >= next_setpoint - 1e-9:
            next_setpoint += SETPOINT_PERIOD_S
            if wp_i < len(route):
                rc, rh = ugv.markers()
                alpha, d = alpha_d(rc, rh, route[wp_i])
                if t >= takeoff and d < reach:
                    run.reached.append((wp_i, t))
                    wp_i += 1
                    if wp_i < len(route):
                        alpha, d = alpha_d(rc, rh, route[wp_i])
                if t >= takeoff and wp_i < len(route):
                    law.compute(*setpoint_wire(d, alpha))
                    ugv.command(law.left * 1e-3, law.right * 1e-3)
                else:
                    ugv.stop()
            else:
                ugv.stop()
        # ---- UAV: PD servo on the true UGV offset from the nadir (level frame)
        if uav_follows and t >= takeoff:
            psi = uav.psi
            ex, ey = world_to_level_xy(ugv.x - uav.x, ugv.y - uav.y, psi)
            u = ugv.speed
            evx, evy = world_to_level_xy(u * math.cos(ugv.yaw) - uav.vx,
                                         u * math.sin(ugv.yaw) - uav.vy, psi)
            roll_d, pitch_d = servo_law((ex, ey), (evx, evy), gains)
            uav.command(roll_d, pitch_d, sc.uav.yaw, z_hover)
        if trace_period and t >= next_trace - 1e-9:
            next_trace += trace_period
            for k, v in (("t", t), ("ugv_x", ugv.x), ("ugv_y", ugv.y), ("ugv_yaw", ugv.yaw),
                         ("uav_x", uav.x), ("uav_y", uav.y), ("uav_z", uav.z),
                         ("roll", uav.phi), ("pitch", uav.theta), ("d", d), ("alpha", alpha),
                         ("wp", float(wp_i))):
                tr[k].append(v)
        world.step(dt)
        if stop_when_done and wp_i >= len(route) and route:
            break
    run.wall_time = time.perf_counter() - t0
    run.sim_time = world.t
    run.trace = tr
    return run


def dynamics_realtime_factor(seconds: float = 60.0, scenario: Scenario | str = "paper",
                             seed: int = 0) -> float:
    """Simulated seconds per wall-clock second of ``run_dynamics`` over ``seconds`` of
    the scenario (both robots' dynamics, the firmware law, the UAV position loop)."""
    run = run_dynamics(scenario, seed, seconds=seconds, stop_when_done=False)
    return run.sim_time / max(run.wall_time, 1e-9)


def render_ms(width: int = 640, height: int = 480, frames: int = 200,
              scenario: Scenario | str = "paper", seed: int = 0, noise: bool = True) -> float:
    """Wall-clock milliseconds per UAV-camera frame at ``width`` x ``height`` (the
    scenario's lens scaled to that size; its noise settings), median of the means of
    batches of 10 frames, over ``frames`` frames at varied attitudes near the UGV.
    Texture generation is not counted."""
    from ground.sim.render import Renderer
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    cam = sc.camera.model()
    if (width, height) != (cam.width, cam.height):
        cam = cam.scaled(width, height)
    r = Renderer(sc, cam, seed=seed, noise=noise)
    rng = np.random.default_rng(seed)
    ux, uy = sc.ugv.start
    z = sc.uav.hover_altitude
    poses = [((ux + rng.uniform(-1, 1), uy + rng.uniform(-1, 1), z + rng.uniform(-0.3, 0.3)),
              (rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.2)),
              (ux + rng.uniform(-0.3, 0.3), uy + rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)))
             for _ in range(max(1, frames))]
    r.render(*poses[0], rng=rng)  # warm-up (allocations, caches)
    # Median over batches of 10 frames: the machine is shared, and a batch that
    # another process pre-empted says nothing about the renderer.
    batches = []
    for i in range(0, len(poses), 10):
        chunk = poses[i:i + 10]
        t0 = time.perf_counter()
        for p in chunk:
            r.render(*p, rng=rng)
        batches.append((time.perf_counter() - t0) / len(chunk) * 1e3)
    return float(np.median(batches))


def figures(dynamics_seconds: float = 60.0, render_frames: int = 200,
            scenario: Scenario | str = "paper", seed: int = 0) -> dict[str, float]:
    """The simulator's own benchmark keys for ``agc bench sim``:
    ``realtime_factor_dynamics`` and ``render_ms_640x480``."""
    return {"realtime_factor_dynamics": dynamics_realtime_factor(dynamics_seconds, scenario, seed),
            "render_ms_640x480": render_ms(640, 480, render_frames, scenario, seed)}
