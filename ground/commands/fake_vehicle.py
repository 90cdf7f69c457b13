"""``agc fake-vehicle``: the simulator's quadcopter as a MAVLink vehicle, in real time.

A simulated ArduCopter or PX4 (``ground.sim.mavlink_vehicle``) listens on a
pymavlink endpoint, so ``agc uav status``, a ground station or any MAVLink tool can
be tried without a drone.  It speaks only what agc's link uses (see that module).
"""

from __future__ import annotations

import click

from ground.commands.uav import MavlinkConnection


@click.command("fake-vehicle")
@click.option("--autopilot", type=click.Choice(["ardupilot", "px4"]), default="ardupilot",
              show_default=True, help="Which autopilot's MAVLink behaviour to simulate.")
@click.option("--listen", type=MavlinkConnection(listen_only=True),
              default="udpin:127.0.0.1:14560", show_default=True,
              help="Where to listen (udpin:HOST:PORT or tcpin:HOST:PORT); a GCS connects "
                   "with udpout:HOST:PORT or tcp:HOST:PORT.")
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario whose quadcopter (parameters, start) is simulated.")
@click.option("--system-id", "system_id", type=click.IntRange(1, 254), default=1,
              show_default=True, help="The vehicle's MAVLink system id.")
@click.option("--no-gps", "no_gps", is_flag=True,
              help="No position estimate (no LOCAL_POSITION_NED): GUIDED/LOITER/RTL are refused, "
                   "GUIDED_NOGPS works on the barometer.")
@click.option("--rangefinder", "rangefinder_m", type=click.FloatRange(min=0.2, min_open=True),
              default=None, metavar="M",
              help="A downward rangefinder of this range (m), sent as DISTANCE_SENSOR (min 0.2 m).")
@click.option("--prearm-failure", "prearm", default=None, metavar="TEXT",
              help="Refuse to arm with this reason (sent as an \"Arm: TEXT\" STATUSTEXT), to try the error path.")
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
def fake_vehicle(autopilot: str, listen: str, scenario: str, system_id: int, no_gps: bool,
                 rangefinder_m: float | None, prearm: str | None, duration: float | None) -> None:
    """Serve a simulated ArduCopter or PX4 on a MAVLink endpoint, in real time."""
    from ground.sim.mavlink_vehicle import MavlinkVehicle
    from ground.sim.quad import Quadcopter
    from ground.sim.scenario import load_scenario

    quad = Quadcopter.from_scenario(load_scenario(scenario))
    veh = MavlinkVehicle(quad, listen, autopilot, system_id=system_id, gps=not no_gps,
                         prearm_failure=prearm, rangefinder_max_m=rangefinder_m)
    click.echo(f"simulated {autopilot} (system {system_id}) listening on "
               f"{listen.rsplit(':', 1)[0]}:{veh.port}; connect with {veh.gcs_address}",
               err=True)
    try:
        veh.run_realtime(duration_s=duration)
    except KeyboardInterrupt:
        pass
    finally:
        veh.close()
