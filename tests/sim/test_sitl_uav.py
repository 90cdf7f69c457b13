"""ground.sim.sitl_uav: SITL's SIM_STATE truth as the rig's UAV (tools/sitl_paper.py).

The pure pieces (SIM_STATE -> the rig's ENU, the scenario moved onto SITL's home, the
pose looked up between samples) and the reader against a stand-in SITL over a real
TCP loopback socket: the same bytes ArduPilot's SIM::sim_state_send puts on the wire.
The whole loop against the real SITL is tools/sitl_paper.py (no SITL binary in CI)."""

import math
import socket
import threading
import time

import numpy as np
import pymap3d
import pytest

from ground.errors import AgcError, LinkError
from ground.mission.waypoints import Geodetic
from ground.sim.scenario import load_scenario
from ground.sim.sitl_uav import SitlUav, interpolate_pose, shifted_scenario, sim_state_pose
from ground.sim.world import World

HOME = Geodetic(-35.363261, 149.165230, 584.09)   # SITL's default SIM_OPOS, at rest


def test_sim_state_pose_is_metres_east_north_up_from_home_and_enu_angles():
    lat, lon, _ = pymap3d.enu2geodetic(10.0, 5.0, 0.0, HOME.lat, HOME.lon, HOME.alt)
    # NED: roll 0.1 (right wing down), pitch 0.2 (nose up), yaw 90 deg (facing east)
    pos, att, vel = sim_state_pose(lat, lon, HOME.alt + 3.0, 0.1, 0.2, math.pi / 2,
                                   1.0, 2.0, -0.5, HOME, HOME.alt)
    assert pos == pytest.approx((10.0, 5.0, 3.0), abs=1e-3)
    # ENU/FLU: roll the same, pitch > 0 nose down, yaw 0 = east
    assert att == pytest.approx((0.1, -0.2, 0.0), abs=1e-12)
    assert vel == pytest.approx((2.0, 1.0, 0.5))
    # a degree-scale check that does not go through pymap3d: 1e-4 deg of latitude
    # is 11.1 m north (WGS-84 meridian radius ~6.36e6 m at 35 deg S)
    pos, att, _ = sim_state_pose(HOME.lat + 1e-4, HOME.lon, HOME.alt, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, HOME, HOME.alt)
    assert pos[0] == pytest.approx(0.0, abs=1e-3) and pos[1] == pytest.approx(11.09, abs=0.02)
    assert att[2] == pytest.approx(math.pi / 2)   # facing north: ENU yaw +90 deg


def test_shifted_scenario_is_the_same_world_moved():
    sc = load_scenario("paper")
    sh = shifted_scenario(sc, 6.0, 9.0)
    assert sh.uav.start == (0.0, 0.0) and sh.ugv.start == (-2.0, 1.0)
    assert sh.route.waypoints == [(2.0, 1.0), (2.0, 4.0), (-2.0, 4.0), (-2.0, 1.0)]
    assert sh.world.extent == (-8.0, -5.0, 8.0, 9.0)
    assert [o.center for o in sh.world.obstacles] == [
        (o.center[0] + 6.0, o.center[1] + 9.0) for o in sc.world.obstacles]
    assert sc.uav.start == (-6.0, -9.0)   # the original is left alone
    # the camera sees the same picture from the same place relative to the ground
    a, b = World(sc), World(sh)
    att = (0.05, -0.03, 0.4)
    img_a = a.renderer.render((-6.5, -8.5, 3.0), att, (-8.0, -8.0, 0.3), noise=False)
    img_b = b.renderer.render((-0.5, 0.5, 3.0), att, (-2.0, 1.0, 0.3), noise=False)
    assert np.array_equal(img_a, img_b)


def _pose(x, yaw):
    return ((x, 0.0, 3.0), (0.0, 0.0, yaw), (1.0, 0.0, 0.0))


def test_interpolate_pose_between_samples_extrapolates_briefly_then_holds():
    times = [0.0, 0.01, 0.02]
    poses = [_pose(0.0, 3.10), _pose(0.01, -3.12), _pose(0.02, -3.08)]
    (pos, att, _), stale = interpolate_pose(times, poses, 0.005)
    assert pos[0] == pytest.approx(0.005) and stale == 0.0
    # yaw across +-pi goes the short way (0.063 rad), not back through 0
    assert att[2] == pytest.approx(3.10 + 0.5 * (2 * math.pi - 6.22), abs=1e-9)
    (pos, _, _), stale = interpolate_pose(times, poses, 0.03)     # 10 ms past the newest
    assert pos[0] == pytest.approx(0.03) and stale == pytest.approx(0.01)
    (pos, _, _), stale = interpolate_pose(times, poses, 0.5)      # far past: at most 50 ms
    assert pos[0] == pytest.approx(0.07) and stale == pytest.approx(0.48)
    assert interpolate_pose(times, poses, -1.0)[0] == poses[0]
    # the attitude goes on at its rate over the last >= 5 ms: yaw +0.04 rad per 10 ms
    (_, att, _), _ = interpolate_pose(times, poses, 0.025)
    assert att[2] == pytest.approx(-3.08 + 0.02, abs=1e-9)
    # two samples read in one burst are stamped 1 us apart: no rate is taken from them
    # (it once threw the rendered UAV 4.5 m for a frame), nor a velocity from positions
    burst = [0.0, 0.01, 0.010001]
    bp = [_pose(0.0, 0.0), _pose(0.01, 0.1), ((0.0105, 0.0, 3.0), (0.0, 0.0, 0.1), (1.0, 0, 0))]
    (pos, att, _), stale = interpolate_pose(burst, bp, 0.03)
    assert pos[0] == pytest.approx(0.0105 + (0.03 - 0.010001)) and att[2] == pytest.approx(0.1 + 0.2, abs=1e-3)
    with pytest.raises(LinkError):
        interpolate_pose([], [], 0.0)


class FakeSitl:
    """A stand-in for SITL's second serial port: HEARTBEAT at 10 Hz, and once asked
    (MAV_CMD_SET_MESSAGE_INTERVAL, id 108) SIM_STATE at the asked rate, of an airframe
    flying east at ``speed`` m/s from HOME at 3 m, facing east; lat / lon as ArduPilot
    sends them (degE7 in the float fields too)."""

    def __init__(self, speed=1.0, send_sim_state=True):
        from pymavlink import mavutil

        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        self.port = s.getsockname()[1]
        s.close()
        self.conn = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{self.port}", source_system=1,
                                               source_component=1)
        self.speed, self.send_sim_state = speed, send_sim_state
        self.asked = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        from pymavlink import mavutil

        mav = mavutil.mavlink
        period = None
        t0 = time.monotonic()
        next_hb = next_ss = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            try:
                if now >= next_hb:
                    self.conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR,
                                                 mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)
                    next_hb = now + 0.1
                m = self.conn.recv_match(blocking=False)
                if m is not None and m.get_type() == "COMMAND_LONG" and \
                        m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                    self.asked.append((m.param1, m.param2))
                    if m.param1 == 108 and self.send_sim_state:
                        period = m.param2 * 1e-6
                        t0 = now
                if period and now >= next_ss:
                    e = self.speed * (now - t0)
                    lat, lon, _ = pymap3d.enu2geodetic(e, 0.0, 0.0, HOME.lat, HOME.lon, HOME.alt)
                    self.conn.mav.sim_state_send(
                        1, 0, 0, 0, 0.0, 0.0, math.pi / 2, 0, 0, -9.8, 0, 0, 0,
                        lat * 1e7, lon * 1e7, HOME.alt + 3.0, 0, 0, 0.0, self.speed, 0.0,
                        int(round(lat * 1e7)), int(round(lon * 1e7)))
                    next_ss = now + period
            except OSError:
                time.sleep(0.01)   # no client yet
            time.sleep(0.001)

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.conn.close()


def test_sitl_uav_reads_sim_state_over_tcp_and_follows_the_airframe():
    fake = FakeSitl(speed=1.0)
    try:
        uav = SitlUav(f"tcp:127.0.0.1:{fake.port}", rate_hz=100.0, timeout_s=10.0)
        try:
            assert (108, pytest.approx(1e4)) in fake.asked   # SIM_STATE at 100 Hz
            # home is where it was first seen; heights above the altitude there
            assert abs(uav.home.lat - HOME.lat) < 1e-6 and uav.ground_alt_m == pytest.approx(
                HOME.alt + 3.0)
            t0 = time.monotonic()
            x0 = uav.position[0]
            while time.monotonic() - t0 < 0.5:
                uav.step(0.01)      # unbound: the newest pose (extrapolated briefly)
                time.sleep(0.01)
            moved = uav.position[0] - x0
            assert moved == pytest.approx(time.monotonic() - t0, abs=0.15)   # 1 m/s east
            assert abs(uav.position[1]) < 0.01 and uav.position[2] == pytest.approx(0.0)
            assert uav.attitude == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)   # facing east
            assert uav.velocity == pytest.approx((1.0, 0.0, 0.0))
            assert uav.samples > 30
        finally:
            uav.close()
    finally:
        fake.close()


def test_sitl_uav_without_sim_state_is_one_clear_error():
    fake = FakeSitl(send_sim_state=False)
    try:
        with pytest.raises(LinkError, match="no SIM_STATE on tcp:127.0.0.1:.* only ArduPilot's SITL"):
            SitlUav(f"tcp:127.0.0.1:{fake.port}", timeout_s=1.5)
    finally:
        fake.close()


def test_rig_flies_a_vehicle_elsewhere_only_in_real_time():
    from ground.sim.rig import SimRig

    with pytest.raises(AgcError, match="wall clock: use uav_link='mavlink' and realtime"):
        SimRig(load_scenario("short"), mode="dynamics", uav_link="mavlink",
               uav_connection="tcp:127.0.0.1:9")
