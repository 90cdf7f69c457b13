"""Helpers for the session tests: scenarios changed in code, runs in the fast mode."""

from __future__ import annotations

import pytest

from ground.sim.scenario import load_scenario


def make_scenario(base: str = "short", *, ugv_start=None, ugv_yaw_deg=None, uav_start=None, uav_yaw_deg=None,
                  airborne: bool = False, waypoints=None, duration: float | None = None):
    sc = load_scenario(base)
    if ugv_start is not None:
        sc.ugv.start = tuple(ugv_start)
    if ugv_yaw_deg is not None:
        sc.ugv.yaw_deg = ugv_yaw_deg
    if uav_start is not None:
        sc.uav.start = tuple(uav_start)
    if uav_yaw_deg is not None:
        sc.uav.yaw_deg = uav_yaw_deg
    if airborne:
        sc.uav.start_z = sc.uav.hover_altitude
    if waypoints is not None:
        sc.route.waypoints = [tuple(w) for w in waypoints]
    if duration is not None:
        sc.limits.duration_s = duration
    return sc


@pytest.fixture
def scenario_factory():
    return make_scenario


@pytest.fixture(scope="session")
def simulated_record(tmp_path_factory):
    """``simulated_record(scenario, mode, duration_s=None)``: the record.mcap of one
    simulated run in a fresh temporary folder."""
    from ground.sim.rig import run_simulation

    def make(scenario: str, mode: str, duration_s: float | None = None):
        out = tmp_path_factory.mktemp(f"{scenario}-{mode}")
        run_simulation(scenario, out, mode=mode, duration_s=duration_s)
        return out / "record.mcap"
    return make
