"""A simulated ArduCopter / PX4 on a real loopback socket, in lockstep with its link."""

from __future__ import annotations

import threading

import pytest
from click.testing import CliRunner

from ground.links.mavlink import MavlinkUavLink
from ground.sim.mavlink_vehicle import MavlinkVehicle, VehicleClock
from ground.sim.quad import Quadcopter


class Pair:
    """A vehicle (``.vehicle``, recording what it receives), its clock and a link."""

    def __init__(self, autopilot: str = "ardupilot", transport: str = "udp", *,
                 link: bool = True, vehicle_options=None, **link_options):
        self.quad = Quadcopter()
        listen = "udpin:127.0.0.1:0" if transport == "udp" else "tcpin:127.0.0.1:0"
        self.vehicle = MavlinkVehicle(self.quad, listen, autopilot, record=True,
                                      **(vehicle_options or {}))
        self.truth: list[tuple[float, tuple[float, float, float]]] = []
        self.clock = VehicleClock(self.vehicle, on_step=self._truth)
        self.link = None
        if link:
            self.open(**link_options)

    def _truth(self, t: float) -> None:
        self.truth.append((t, self.quad.attitude))

    def open(self, **link_options) -> MavlinkUavLink:
        self.link = MavlinkUavLink(self.vehicle.gcs_address, clock=self.clock, **link_options)
        self.clock.link = self.link
        return self.link

    def run(self, seconds: float, command=None) -> None:
        """Step ``seconds``; ``command(t)`` runs every 20 ms (the session's rate)."""
        end = self.clock.t + seconds
        k = 0
        while self.clock.t < end - 1e-9:
            if command is not None and k % 2 == 0:
                self.link.poll(self.clock.t)
                command(self.clock.t)
            self.clock.pump()
            k += 1

    def received(self, kind: str):
        """(sim time, message) of every ``kind`` the vehicle took in."""
        return [(t, m) for _, t, m in self.vehicle.received if m.get_type() == kind]

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
        self.vehicle.close()


@pytest.fixture
def pair_factory():
    made = []

    def make(*args, **kw) -> Pair:
        p = Pair(*args, **kw)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


def uav_status(listen_s: float = 1.5, autopilot: str = "ardupilot", **vehicle_options):
    """``agc uav status --json`` (CliRunner result) against a simulated vehicle serving
    in real time on loopback UDP."""
    from ground.cli import cli

    v = MavlinkVehicle(Quadcopter(), "udpin:127.0.0.1:0", autopilot, **vehicle_options)
    stop = threading.Event()
    th = threading.Thread(target=v.run_realtime, kwargs={"stop": stop}, daemon=True)
    th.start()
    try:
        return CliRunner().invoke(cli, ["uav", "status", v.gcs_address, "--listen",
                                        f"{listen_s:g}", "--json"])
    finally:
        stop.set()
        th.join(5)
        v.close()
