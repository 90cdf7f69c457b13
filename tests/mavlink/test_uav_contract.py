"""One contract for every ``UavLink`` backend, in the manner of python-can's bus tests:
the in-process ``SimUavLink`` and ``MavlinkUavLink`` (against the simulated ArduCopter
and PX4 over loopback UDP) must behave the same to the session."""

from __future__ import annotations

import math

import pytest

from ground.errors import LinkError
from ground.links.uav import SimUavLink
from ground.sim.quad import Quadcopter

BACKENDS = ["sim", "mavlink-ardupilot", "mavlink-px4"]


class SimBackend:
    def __init__(self, output: str, gps: bool = True):
        self.quad = Quadcopter()
        self.link = SimUavLink(self.quad, gps=gps)
        self.t = 0.0
        self.link.sample(0.0)

    def pump(self) -> float:
        self.quad.step(0.01)
        self.t = round(self.t + 0.01, 9)
        self.link.sample(self.t)
        return self.t

    def close(self) -> None:
        pass


class MavBackend:
    def __init__(self, autopilot: str, output: str, pair_factory, **options):
        self.pair = pair_factory(autopilot, "udp", output=output, **options)
        self.quad, self.link = self.pair.quad, self.pair.link

    @property
    def t(self) -> float:
        return self.pair.clock.t

    def pump(self) -> float:
        return self.pair.clock.pump()

    def close(self) -> None:
        pass


@pytest.fixture(params=BACKENDS)
def backend(request, pair_factory):
    def make(output: str = "attitude"):
        if request.param == "sim":
            return SimBackend(output)
        return MavBackend(request.param.split("-")[1], output, pair_factory)
    return make


def fly(b, seconds, command):
    end = b.t + seconds
    k = 0
    while b.t < end - 1e-9:
        if k % 2 == 0:
            b.link.poll(b.t)
            command(b.t)
        b.pump()
        k += 1
    b.link.poll(b.t)


def take_off(b, z=3.0):
    b.link.start_flight(b.t, z, pump=b.pump)
    fly(b, 9.0, lambda t: b.link.send_attitude_target(t, 0.0, 0.0, 0.0, z))


def test_take_off_hold_signs_history_and_land(backend):
    b = backend()
    take_off(b)
    pos, att = b.link.latest_position, b.link.latest_attitude
    assert pos.z == pytest.approx(3.0, abs=0.25) and b.quad.z == pytest.approx(pos.z, abs=0.05)
    assert abs(att.roll) < 0.01 and abs(att.pitch) < 0.01
    h = b.link.health(b.t)
    assert h.heartbeat_age_s < 2.0 and h.in_commanded_mode and h.armed
    # Signs in ENU/FLU (ground.core.frames): positive pitch forward (+x), roll right (-y).
    fly(b, 1.5, lambda t: b.link.send_attitude_target(t, 0.0, 0.08, 0.0, 3.0))
    v = b.link.latest_position
    assert v.vx > 0.5 and abs(v.vy) < 0.1 * v.vx
    fly(b, 3.0, lambda t: b.link.send_attitude_target(t, 0.08, 0.0, 0.0, 3.0))
    assert b.link.latest_position.vy < -0.5
    assert b.link.latest_attitude.roll == pytest.approx(0.08, abs=0.01)
    assert b.link.attitude_at(b.t - 0.5).roll == pytest.approx(0.08, abs=0.01)
    with pytest.raises(ValueError, match="not finite"):
        b.link.send_attitude_target(b.t, math.nan, 0.0, 0.0, 3.0)
    # The autopilot's own land: targets are ignored from then on.
    b.link.action("land", b.t, pump=b.pump)
    fly(b, 9.0, lambda t: b.link.send_attitude_target(t, 0.2, 0.0, 0.0, 3.0))
    assert b.link.latest_position.z < 0.1
    with pytest.raises(LinkError, match="unknown UAV action"):
        b.link.action("dance", b.t, pump=b.pump)


def test_velocity_targets(backend):
    b = backend("velocity")
    b.link.start_flight(b.t, 3.0, pump=b.pump)
    fly(b, 8.0, lambda t: b.link.send_velocity_target(t, 0.0, 0.0, 0.0, 3.0))
    fly(b, 5.0, lambda t: b.link.send_velocity_target(t, 0.0, 1.0, 0.0, 3.0))
    pos = b.link.latest_position
    assert pos.vy == pytest.approx(1.0, abs=0.15) and abs(pos.vx) < 0.15   # north
    assert pos.z == pytest.approx(3.0, abs=0.3)


@pytest.mark.parametrize("kind", ["sim", "mavlink-ardupilot"])
def test_without_gps_a_backend_reports_height_but_no_position(kind, pair_factory):
    """No GPS (the in-process quadcopter with ``gps=False``; the simulated ArduCopter
    without one, flying GUIDED_NOGPS on its barometer): no horizontal position at all,
    ``position_fresh`` False, and a height that follows the airframe's."""
    b = SimBackend("attitude", gps=False) if kind == "sim" else \
        MavBackend("ardupilot", "attitude", pair_factory, vehicle_options={"gps": False})
    take_off(b)
    assert b.link.latest_position is None and not b.link.position_fresh(b.t)
    with pytest.raises(LinkError, match="not reported its position"):
        b.link.position_at(b.t)
    h = b.link.latest_height
    assert h.source != "position" and b.t - h.t < 0.5
    assert b.link.height_at(b.t) == pytest.approx(b.quad.z, abs=0.3)
    fly(b, 2.0, lambda t: b.link.send_attitude_target(t, 0.0, 0.0, 0.0, 2.0))
    assert b.link.height_at(b.t) == pytest.approx(b.quad.z, abs=0.3) and b.quad.z < 2.6
