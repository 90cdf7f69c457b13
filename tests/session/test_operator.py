"""Operator commands (Session.post) in closed loop, measured on the simulated robots.

The dynamics-only mode (the firmware's own main loop in process, projected markers)
keeps these fast; what is checked is where the UGV and the UAV go (the world's truth)
and what went on the wire, not the session's own bookkeeping.
"""

from __future__ import annotations

import math

import pytest

from ground.mission.operator import OperatorCommand, OperatorError
from ground.sim.rig import run_simulation
from protocol import messages as pm
from protocol.codec import Decoder

from .conftest import make_scenario


def fly(script, *, waypoints=None, duration=20.0, world_events=(), **over):
    """Run with ``script`` = [(t, OperatorCommand or callable(session) -> cmd)], posted
    from the tick callback (as another thread would: applied at the next tick).
    ``world_events``: [(t, callable(world))] done to the simulated world at t.
    Returns (run, samples, stops) with samples (t, ugv x, y, speed, uav x, y, z)."""
    sc = make_scenario("short", airborne=True, duration=duration)
    sc.gains.K = 0.5
    pending = sorted(script, key=lambda e: e[0])
    events = sorted(world_events, key=lambda e: e[0])
    samples, wire = [], []

    def attach(rig, session):
        w = rig.world

        def tap(direction, data):
            if direction == "tx":
                wire.append((session.t, data))

        session.ugv.tap = tap

        def on_tick(s, t):
            while events and t >= events[0][0]:
                events.pop(0)[1](w)
            while pending and t >= pending[0][0]:
                _, c = pending.pop(0)
                s.post(c(s) if callable(c) else c)
            samples.append((t, w.ugv.x, w.ugv.y, w.ugv.speed, w.uav.x, w.uav.y, w.uav.z))

        session.on_tick = on_tick

    if waypoints is not None:
        over["waypoints"] = waypoints
    run = run_simulation(sc, None, mode="dynamics", record=False, attach=attach,
                         open_route=True, **over)
    dec = Decoder()
    stops = []
    for t, data in wire:
        dec.feed(data)
        while (mid := dec.poll()) >= 0:
            if mid == pm.STOP:
                stops.append((t, dec.values[0]))
    return run, samples, stops


def at(samples, t):
    return min(samples, key=lambda s: abs(s[0] - t))


def test_an_empty_route_waits_then_drives_to_each_added_point_and_stops_on_command():
    p1, p2 = (-6.3, -8.6), (-5.6, -8.9)
    run, s, _ = fly([(3.0, OperatorCommand("add", *p1)), (11.0, OperatorCommand("add", *p2)),
                     (19.0, OperatorCommand("stop"))], waypoints=[], duration=30.0)
    assert run.result.reason == "stopped by the operator"
    assert 19.0 <= run.result.duration_s < 19.2
    # Waiting: no waypoint, no motion.
    assert math.dist(at(s, 0.6)[1:3], at(s, 2.9)[1:3]) < 0.01
    # Each added point reached (truth: the axle point within the reach tolerance),
    # and the UGV waits at the end of the route instead of the session ending.
    assert math.dist(at(s, 10.9)[1:3], p1) < 0.27
    assert math.dist(at(s, 18.9)[1:3], p2) < 0.27
    assert run.result.waypoints_reached == 2


def test_pause_holds_the_ugv_and_resume_drives_on():
    run, s, stops = fly([(2.0, OperatorCommand("pause")), (5.0, OperatorCommand("resume"))],
                        duration=7.0)
    assert abs(at(s, 1.9)[3]) > 0.02                    # driving the route
    assert max(abs(x[3]) for x in s if 2.4 < x[0] < 5.0) < 1e-3
    assert abs(at(s, 6.5)[3]) > 0.02
    # Held with STOP frames at most every 0.8 x the link timeout, not at 50 Hz.
    held = [t for t, mode in stops if 2.0 <= t < 5.0 and mode == pm.STOP_NOW]
    assert 3.0 / 0.08 - 3 <= len(held) <= 3.0 / 0.08 + 3


def test_estop_latches_until_released_and_then_waits_for_resume():
    run, s, stops = fly([(2.0, OperatorCommand("estop")), (3.0, OperatorCommand("resume")),
                         (4.0, OperatorCommand("release")), (5.0, OperatorCommand("resume"))],
                        duration=7.0)
    first = next(t for t, mode in stops if mode == pm.STOP_ESTOP)
    assert 2.0 <= first <= 2.03                           # the very next tick
    assert max(abs(x[3]) for x in s if 2.4 < x[0] < 5.0) < 1e-3   # resume refused while latched
    assert any(mode == pm.STOP_RELEASE for t, mode in stops if 4.0 <= t < 4.05)
    assert abs(at(s, 6.5)[3]) > 0.02
    # The UAV held its position meanwhile.
    assert math.dist(at(s, 2.5)[4:6], at(s, 3.9)[4:6]) < 0.1


def test_moving_and_deleting_the_current_waypoint_retargets_the_ugv():
    far, moved, nxt = (-7.0, -6.0), (-6.2, -8.5), (-7.0, -9.2)
    run, s, _ = fly([(1.0, OperatorCommand("move", *moved, index=0)),
                     (4.0, OperatorCommand("delete", index=0))],
                    waypoints=[far, nxt], duration=14.0)
    # Heading for the moved point, never for the old one ...
    assert math.dist(at(s, 1.0)[1:3], moved) - math.dist(at(s, 4.0)[1:3], moved) > 0.4
    assert min(math.dist(x[1:3], far) for x in s) > 1.8
    # ... and once it is deleted (still current), for the next one.
    assert math.dist(s[-1][1:3], nxt) < 0.27
    assert run.result.waypoints_reached == 1


def test_land_and_rtl_hand_the_uav_to_the_autopilot_and_bring_it_down():
    run, s, _ = fly([(1.0, OperatorCommand("land"))], duration=15.0)
    assert run.result.reason == "landed (operator)"
    assert s[-1][6] < 0.15
    assert math.dist(s[-1][4:6], at(s, 1.0)[4:6]) < 0.3    # down where it was
    run, s, _ = fly([(6.0, OperatorCommand("rtl"))], duration=40.0)
    home = s[0][4:6]
    assert math.dist(at(s, 5.9)[4:6], home) > 0.5          # it had followed the UGV away
    assert run.result.reason == "returned and landed (operator)"
    assert math.dist(s[-1][4:6], home) < 0.35


@pytest.mark.parametrize("kw,msg", [
    (dict(op="jump"), "unknown operator command"),
    (dict(op="add", x=1.0), "ground point"),
    (dict(op="add", x=math.nan, y=0.0), "ground point"),
    (dict(op="move", x=1.0, y=2.0), "index"),
    (dict(op="delete", index=-1), "index"),
])
def test_bad_commands_are_refused_when_made(kw, msg):
    with pytest.raises(OperatorError, match=msg):
        OperatorCommand(**kw)


def test_a_lost_ugv_is_held_with_stop_frames_not_one_per_tick():
    """Out of sight for 3 s: the wheels stop, and the board is kept stopped with a STOP
    every 0.8 x its link timeout (each STOP is ACKed on the narrow uplink), not at 50 Hz."""
    def vanish(w):
        w.ugv.x += 40.0

    run, s, stops = fly([], waypoints=[(3.0, 3.0)], duration=6.0, world_events=[(2.0, vanish)])
    assert abs(at(s, 1.9)[3]) > 0.02                       # driving before
    # Lost once the DES has had no detection for its lost_after (0.5 s): stopped then.
    assert max(abs(x[3]) for x in s if x[0] > 2.9) < 1e-3
    held = [t for t, mode in stops if 2.6 <= t < 5.6 and mode == pm.STOP_NOW]
    assert 3.0 / 0.08 - 3 <= len(held) <= 3.0 / 0.08 + 3
