"""The session through MAVLink in closed loop: the UAV-side failsafes (each with its
documented outcome, measured at the UGV's wheels and on the vehicle) and both servo
outputs, against the simulated vehicle on a loopback socket."""

from __future__ import annotations

import math

import pytest

from ground.errors import AgcError
from ground.mission.session import PAUSED, TRACK, Session
from ground.sim.rig import SimRig
from ground.sim.scenario import load_scenario


def fly(event=None, *, autopilot="ardupilot", duration=30.0, vehicle_options=None,
        waypoints=None, uav_output="attitude", **over):
    """Fly the ``short`` scenario in the dynamics mode through MAVLink; ``event(rig, s)``
    runs once, 2 s into tracking.  Returns (session, per-tick log, error or None)."""
    sc = load_scenario("short")
    sc.limits.duration_s = duration
    if waypoints is not None:
        sc.route.waypoints = waypoints
    log = []
    state = {"fired": None}
    # Truth-fed: these tests are about the link, the modes and the failsafes; the
    # sensing errors (on by default through MAVLink) have their own tests.
    rig = SimRig(sc, mode="dynamics", uav_link="mavlink", autopilot=autopilot,
                 uav_output=uav_output, vehicle_options=vehicle_options or {}, sensing=False)

    def on_tick(s, t):
        ugv = rig.world.ugv
        log.append({"t": t, "phase": s.phase, "wheels": (ugv.cmd_left, ugv.cmd_right),
                    "targets": len(rig.vehicle.target_wall), "mode": rig.vehicle.mode,
                    "z": rig.world.uav.z, "stops": s.ugv.tx_counts.get("STOP", 0)})
        if event is not None and state["fired"] is None and s.phase == TRACK and \
                t - s.t_phase > 2.0:
            state["fired"] = t
            event(rig, s)

    error = None
    vehicle = rig.vehicle
    with rig:
        cfg = rig.session_config(**over)
        s = Session(cfg, rig.video, None, rig.ugv_link, rig.uav_link, rig.clock,
                    on_tick=on_tick, meta=rig.meta())
        try:
            s.run()
        except AgcError as exc:
            error = exc
        rig.clock.wait_until(rig.t + 0.3)   # the robots go on after the session: look at them
    log.append({"t": s.t, "phase": s.phase, "wheels": (rig.world.ugv.cmd_left,
                                                       rig.world.ugv.cmd_right),
                "targets": len(vehicle.target_wall), "mode": vehicle.mode,
                "z": rig.world.uav.z})
    return s, log, state["fired"], error


def wheels_stopped_after(log, t0):
    return all(r["wheels"] == (0.0, 0.0) for r in log if r["t"] >= t0)


def test_heartbeat_silence_pauses_and_stops_the_ugv_then_resumes():
    def mute_for_3s(rig, s):
        rig.vehicle.muted = True        # the radio goes quiet: nothing from the vehicle
        unmute_at = rig.t + 3.0
        wait_until = rig.clock.wait_until

        def wait_and_unmute(t):
            wait_until(t)
            if rig.t >= unmute_at:
                rig.vehicle.muted = False
        rig.clock.wait_until = wait_and_unmute

    # (Without telemetry nothing can brake the UAV: it coasts level, so whether the UGV
    # is still in view after the pause is physics; the lost-UGV failsafe covers that.)
    s, log, t_ev, err = fly(mute_for_3s, duration=14.0)
    paused = [r for r in log if r["phase"] == PAUSED]
    assert paused, "the session never paused"
    # The last heartbeat came up to 1 s (1 Hz) before the silence; 2 s after it: paused.
    assert 1.0 <= paused[0]["t"] - t_ev <= 2.1
    assert wheels_stopped_after(paused, paused[0]["t"] + 0.1)
    after = [r for r in log if r["t"] > paused[-1]["t"]]
    assert after and after[0]["phase"] in ("acquire", "track")  # resumed when heard again
    assert 3.0 <= paused[-1]["t"] - t_ev <= 4.1   # the first heartbeat after the silence
    # Held with a STOP every 0.8 x the link timeout, not one per tick (each is ACKed).
    held_s = paused[-1]["t"] - paused[0]["t"]
    every = 0.8 * s.cfg.link_timeout
    assert paused[-1]["stops"] - paused[0]["stops"] <= held_s / every + 2
    assert err is None


def test_ugv_lost_holds_level_then_lands():
    def lose(rig, s):
        rig.world.ugv.x += 40.0          # gone from the picture at once

    s, log, t_ev, err = fly(lose, lost_action="land", lost_abort_s=2.0, duration=40.0)
    assert err is None and "out of view" in s.stop_reason and "land" in s.stop_reason
    # Lost = no detection for the DES's lost_after: from then on STOP, every tick.
    assert wheels_stopped_after(log, t_ev + s.cfg.des.lost_after + 0.1)
    # While lost: no tilt demanded beyond the brake; then the autopilot's LAND.
    assert log[-1]["mode"] == "LAND"
    assert s.t - t_ev == pytest.approx(s.cfg.des.lost_after + s.cfg.lost_abort_s, abs=0.3)
    assert log[-1]["z"] < log[-2]["z"]                 # descending


def test_pilot_takeover_stops_commanding_and_stops_the_ugv():
    def takeover(rig, s):
        rig.vehicle.set_pilot_mode("LOITER")

    s, log, t_ev, err = fly(takeover)
    assert err is None and "left the commanded mode" in s.stop_reason
    assert "LOITER" in s.stop_reason
    # The mode change reaches the ground with the next HEARTBEAT (1 Hz).
    assert s.t - t_ev <= 1.05
    assert wheels_stopped_after(log, s.t + 0.1)
    # Not one more setpoint on the wire once the session saw the mode change.
    # (the last tick's target was still in flight when that tick was logged).
    assert log[-1]["targets"] <= log[-2]["targets"] + 1


@pytest.mark.parametrize("autopilot, mode", [("ardupilot", "RTL"), ("px4", "AUTO.RTL")])
def test_low_battery_warns_then_acts(autopilot, mode):
    s, log, _, err = fly(None, autopilot=autopilot, battery_action="rtl",
                         vehicle_options={"battery_pct": 33.0, "battery_drain_pct_s": 1.0},
                         duration=40.0)
    assert err is None and "battery" in s.stop_reason and "rtl" in s.stop_reason
    assert log[-1]["mode"] == mode
    assert s._battery_warned


@pytest.mark.parametrize("autopilot", ["ardupilot"])   # PX4's velocity path: the contract test
def test_velocity_output_flies_the_route_and_holds_at_the_end(autopilot):
    s, log, _, err = fly(None, autopilot=autopilot, uav_output="velocity", duration=60.0)
    assert err is None and s.stop_reason == "route complete"
    assert s.reached == 2
    # At the end of the route the autopilot holds the UAV over the stopped UGV.
    assert log[-1]["mode"] == ("LOITER" if autopilot == "ardupilot" else "AUTO.LOITER")
    assert abs(log[-1]["z"] - 3.0) < 0.3
