"""ArduPilot's SITL as the rig's UAV: its simulated airframe's true pose, in the rig's ENU.

``SimRig(uav_pose=..., uav_connection=...)`` can fly a UAV that is simulated outside
this project -- ArduPilot's SITL build of ArduCopter, the real flight code flying its
own quadcopter model -- instead of ``ground.sim.quad.Quadcopter``: the session talks to
the real autopilot through ``MavlinkUavLink`` on ``uav_connection``, and the rig renders
the UAV camera and records ``/sim/truth`` from the pose given by ``uav_pose``.  This
module is that pose source for SITL.

**What SITL offers as truth.**  ``SIM_STATE`` (MAVLink message 108), sent by
``SIM::sim_state_send`` (libraries/SITL/SITL.cpp, ArduCopter 4.7) from the physics
model's own state (``SIM::state``, filled by ``Aircraft::fill_fdm``), not from the EKF:

* ``roll``, ``pitch``, ``yaw`` (rad; NED/FRD, yaw wrapped to -pi..pi, "the same
  conventions as DCM"), ``vn``, ``ve``, ``vd`` (m/s, NED);
* ``lat_int``, ``lon_int`` (degE7) -- ArduPilot also writes ``lat * 1e7`` into the
  float ``lat`` / ``lon`` fields whose unit the message set says is degrees (and a
  float32 holds that number to 32e-7 deg, 35 cm), so only the ``_int`` extension
  fields are read here: 1e-7 deg, 1.1 cm north and 0.9 cm east at SITL's default home,
  is the resolution of the rendered camera's position and of the recorded truth;
* ``alt`` (m above mean sea level): the airframe's reference point, 0.09 m above the
  ground height SIM_OPOS_ALT while it sits on the ground (measured: 584.09 m with the
  default 584 m), so heights are taken above the altitude it reports at rest.

It is streamed only when asked (MAV_CMD_SET_MESSAGE_INTERVAL with id 108; GCS_Common.cpp
maps it to MSG_SIM_STATE) and carries no timestamp, so each sample is stamped with its
arrival on the wall clock (``time.monotonic``) by a reader thread, a few ms after SITL
sent it on loopback.  SIMSTATE (164) has lat/lon too but no altitude; AHRS2/AHRS3 are
estimates, not truth.

**Frames.**  The rig's world is ENU (m, x east, y north, z up from the ground); SITL's
position is placed on the tangent plane at ``home`` (the airframe's position at rest,
before take-off) with the project's geodesy (``ground.mission.waypoints.to_local``,
pymap3d's WGS-84 ``geodetic2enu``), so the rig's origin is SITL's home -- which is also
where ArduCopter's EKF sets its origin (the GPS position at its first fix, the vehicle
standing there), so the link's LOCAL_POSITION_NED and the rig's truth share an origin.
A scenario made for another take-off point is moved onto it with ``shifted_scenario``
(every ground coordinate translated, nothing else changed).  Angles go through
``ground.links.mavlink.ned_to_enu_euler``, the one NED/ENU conversion.

**Time.**  The rig asks for the pose at its world time ``t``; in real time the world
instant ``t`` is the wall instant ``SimClock.wall_time(t)``.  ``step`` waits until the
wall clock has reached it (the rig would otherwise step up to a session tick ahead of
the wall clock, and render SITL's airframe of an earlier instant: measured, the link's
attitude then led the rendered one by 35 ms, and the de-rotation error that makes
drove the servo law into a 4 Hz oscillation), and the pose is interpolated between the
samples that arrived around it, extrapolated from the last two for the few ms the
newest is old (``stale_s_max`` says how far at worst).  So the camera shows SITL's
airframe as it was at the frame's world instant, also when the rig's loop falls
behind the wall clock for a moment.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import threading
import time
from collections import deque
from typing import Any

from ground.errors import LinkError
from ground.core.frames import wrap_angle

#: MAVLink message id of SIM_STATE (common.xml).
SIM_STATE_ID = 108


def sim_state_pose(lat_deg: float, lon_deg: float, alt_m: float, roll: float, pitch: float,
                   yaw: float, vn: float, ve: float, vd: float, home: Any,
                   ground_alt_m: float) -> tuple[tuple[float, float, float],
                                                 tuple[float, float, float],
                                                 tuple[float, float, float]]:
    """One SIM_STATE sample as the rig's UAV state.

    ``lat_deg``, ``lon_deg`` (degrees, WGS-84), ``alt_m`` (m AMSL); ``roll``, ``pitch``,
    ``yaw`` (rad, NED/FRD: yaw 0 = north, clockwise); ``vn``, ``ve``, ``vd`` (m/s, NED);
    ``home`` a ``ground.mission.waypoints.Geodetic`` (the ENU origin), ``ground_alt_m``
    the altitude (m AMSL) that is height 0.  Returns ``(position, attitude, velocity)``:
    (x east, y north, z up above the ground) m, (roll, pitch, yaw) rad in
    ``ground.core.frames`` (ENU/FLU: yaw 0 = east, counter-clockwise; pitch > 0 nose
    down), (vx east, vy north, vz up) m/s.
    """
    from ground.links.mavlink import ned_to_enu, ned_to_enu_euler
    from ground.mission.waypoints import Geodetic, to_local

    east, north = to_local(Geodetic(lat_deg, lon_deg, home.alt), home)
    att = ned_to_enu_euler(roll, pitch, yaw)
    return (east, north, alt_m - ground_alt_m), att, ned_to_enu(vn, ve, vd)


def shifted_scenario(sc: Any, dx: float, dy: float) -> Any:
    """``sc`` with every ground coordinate moved by (dx, dy) m (ENU): the world's extent
    and obstacles, the UGV's and the UAV's start and the route's waypoints.  Nothing
    else changes (the texture is drawn from its seed over the moved extent), so
    ``shifted_scenario(sc, -x0, -y0)`` is the same run with the UAV taking off from
    the origin (x0, y0 = ``sc.uav.start``): SITL's home."""
    def mv(p):
        return (float(p[0]) + dx, float(p[1]) + dy)

    w = sc.world
    x0, y0, x1, y1 = w.extent
    world = dataclasses.replace(
        w, extent=(x0 + dx, y0 + dy, x1 + dx, y1 + dy),
        obstacles=[dataclasses.replace(ob, center=mv(ob.center)) for ob in w.obstacles])
    return dataclasses.replace(
        sc, world=world, ugv=dataclasses.replace(sc.ugv, start=mv(sc.ugv.start)),
        uav=dataclasses.replace(sc.uav, start=mv(sc.uav.start)),
        route=dataclasses.replace(sc.route, waypoints=[mv(p) for p in sc.route.waypoints]))


def interpolate_pose(times: list[float], poses: list[tuple], t: float,
                     max_extrapolate_s: float = 0.05) -> tuple[tuple, float]:
    """The (position, attitude, velocity) at ``t`` from samples at increasing ``times``
    (linear; yaw along the shorter way round), and how far ``t`` is past the newest
    sample (s, 0 inside the span).  Before the first sample: the first one.

    Past the newest sample (it is a few ms old when it arrives) the pose is carried
    on for at most ``max_extrapolate_s``, then held: the position with the newest
    sample's own velocity (SIM_STATE's vn/ve/vd are exact floats, while its position
    is quantised to 1e-7 deg, 1.1 cm, so a difference of two positions 10 ms apart is
    a velocity noise of 1 m/s), the attitude with its rate between the newest sample
    and one at least ``MIN_RATE_SPAN_S`` older (samples that came in one read are
    stamped microseconds apart: their difference is no rate)."""
    if not times:
        raise LinkError("no SIM_STATE received yet")
    i = bisect.bisect_left(times, t)
    if i >= len(times):
        stale = t - times[-1]
        dt = min(stale, max_extrapolate_s)
        pos, att, vel = poses[-1]
        pos = tuple(pos[k] + vel[k] * dt for k in range(3))
        j = bisect.bisect_right(times, times[-1] - MIN_RATE_SPAN_S) - 1
        if j >= 0 and times[-1] - times[j] <= 0.1:
            span = times[-1] - times[j]
            ref = poses[j][1]
            att = (att[0] + (att[0] - ref[0]) / span * dt, att[1] + (att[1] - ref[1]) / span * dt,
                   wrap_angle(att[2] + wrap_angle(att[2] - ref[2]) / span * dt))
        return (pos, att, vel), stale
    if i == 0:
        return poses[0], 0.0
    t0, t1 = times[i - 1], times[i]
    f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
    a, b = poses[i - 1], poses[i]
    pos = tuple(a[0][k] + (b[0][k] - a[0][k]) * f for k in range(3))
    vel = tuple(a[2][k] + (b[2][k] - a[2][k]) * f for k in range(3))
    att = (a[1][0] + (b[1][0] - a[1][0]) * f, a[1][1] + (b[1][1] - a[1][1]) * f,
           wrap_angle(a[1][2] + wrap_angle(b[1][2] - a[1][2]) * f))
    return (pos, att, vel), 0.0


#: The shortest span an attitude rate is taken over when extrapolating (s).
MIN_RATE_SPAN_S = 0.005


class SitlUav:
    """SITL's airframe as ``World.uav``: ``position``, ``attitude``, ``velocity``,
    ``psi``, ``state()`` and ``step(dt)`` (which only moves the pose to the world's new
    time -- SITL flies it), read from SIM_STATE on its own MAVLink ``connection`` (SITL's
    second serial port, ``tcp:127.0.0.1:5762``, so the link keeps 5760 to itself).

    Opening waits (``timeout_s``, wall) for the vehicle's HEARTBEAT, asks SIM_STATE at
    ``rate_hz`` and takes ``home`` and the ground altitude from the first samples: the
    vehicle must be on the ground, disarmed.  ``bind_clock(clock)`` (the rig does it)
    maps world time to wall time; unbound, the pose is the newest sample."""

    def __init__(self, connection: str = "tcp:127.0.0.1:5762", *, rate_hz: float = 100.0,
                 timeout_s: float = 30.0, system_id: int = 254, history_s: float = 5.0):
        from pymavlink import mavutil

        from ground.mission.waypoints import Geodetic

        self.connection = connection
        try:
            self.conn = mavutil.mavlink_connection(connection, source_system=system_id,
                                                   source_component=190, autoreconnect=False,
                                                   dialect="ardupilotmega")
        except Exception as exc:  # noqa: BLE001
            raise LinkError(f"cannot open SITL's truth connection {connection!r}: {exc}") from exc
        self.history_s = float(history_s)
        self.times: deque[float] = deque()
        self.poses: deque[tuple] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.samples = 0
        self.arrival_gap_max_s = 0.0
        self.stale_s_max = 0.0
        self.t = 0.0
        self._wall_time = None
        self._pose: tuple | None = None
        try:
            hb = self.conn.wait_heartbeat(timeout=timeout_s)
            if hb is None:
                raise LinkError(f"no HEARTBEAT on {connection} within {timeout_s:g} s: is SITL "
                                "running, with its second serial port there?")
            self.target = (hb.get_srcSystem(), hb.get_srcComponent())
            first = self._ask(rate_hz, timeout_s)
            self.ground_alt_m = float(first.alt)
            self.home = Geodetic(first.lat_int * 1e-7, first.lon_int * 1e-7, self.ground_alt_m)
        except BaseException:
            self.conn.close()
            raise
        self._thread = threading.Thread(target=self._reader, name="agc-sitl-truth", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 2.0
        while self._pose is None and time.monotonic() < deadline:
            time.sleep(0.01)
            self._select(time.monotonic())
        if self._pose is None:
            self.close()
            raise LinkError(f"SIM_STATE stopped on {connection} after the first sample")

    def _ask(self, rate_hz: float, timeout_s: float) -> Any:
        from pymavlink import mavutil

        sysid, comp = self.target
        deadline = time.monotonic() + timeout_s
        next_ask = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_ask:
                self.conn.mav.command_long_send(
                    sysid, comp, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    SIM_STATE_ID, 1e6 / rate_hz, 0, 0, 0, 0, 0)
                next_ask = time.monotonic() + 1.0
            m = self.conn.recv_match(type="SIM_STATE", blocking=True, timeout=0.2)
            if m is not None and m.lat_int != 0:
                return m
        raise LinkError(f"no SIM_STATE on {self.connection} within {timeout_s:g} s: only "
                        "ArduPilot's SITL sends it (SIM_STATE, message 108)")

    def _reader(self) -> None:
        import select

        fd = getattr(self.conn, "fd", None)
        while not self._stop.is_set():
            try:
                if fd is not None:
                    select.select([fd], [], [], 0.05)
                m = self.conn.recv_match(type="SIM_STATE", blocking=fd is None, timeout=0.05)
            except Exception:  # noqa: BLE001 - closed under us: the run is over
                return
            while m is not None:
                now = time.monotonic()
                pose = sim_state_pose(m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt, m.roll,
                                      m.pitch, m.yaw, m.vn, m.ve, m.vd, self.home,
                                      self.ground_alt_m)
                with self._lock:
                    if self.times:
                        self.arrival_gap_max_s = max(self.arrival_gap_max_s,
                                                     now - self.times[-1])
                        if now <= self.times[-1]:
                            now = self.times[-1] + 1e-6
                    self.times.append(now)
                    self.poses.append(pose)
                    self.samples += 1
                    while self.times and self.times[0] < now - self.history_s:
                        self.times.popleft()
                        self.poses.popleft()
                try:
                    m = self.conn.recv_match(type="SIM_STATE", blocking=False)
                except Exception:  # noqa: BLE001
                    return

    # -- the quadcopter's read surface, as the rig uses it ------------------------------
    def bind_clock(self, clock: Any) -> None:
        """Look poses up at ``clock.wall_time(t)`` (``ground.sim.rig.SimClock``)."""
        self._wall_time = getattr(clock, "wall_time", None)

    def _select(self, wall: float) -> None:
        with self._lock:
            if not self.times:
                return
            pose, stale = interpolate_pose(list(self.times), list(self.poses), wall)
        self._pose = pose
        if self._wall_time is not None and self.t > 1.0:
            self.stale_s_max = max(self.stale_s_max, stale)

    def step(self, dt: float) -> None:
        """The world moved on by ``dt`` s: take SITL's pose of the new instant.

        In real time the rig steps its world ahead of the wall clock and sleeps at each
        session tick; SITL's airframe of world instant t exists only once the wall
        clock has reached it, so this waits for that instant (a step at most): the
        world, and with it the session clock the link stamps its MAVLink samples
        with, then stays within a few ms of the wall clock SITL flies on."""
        self.t += dt
        wall = self._wall_time(self.t) if self._wall_time is not None else None
        if wall is not None:
            ahead = wall - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
        self._select(wall if wall is not None else time.monotonic())

    @property
    def position(self) -> tuple[float, float, float]:
        return self._pose[0]

    @property
    def attitude(self) -> tuple[float, float, float]:
        return self._pose[1]

    @property
    def velocity(self) -> tuple[float, float, float]:
        return self._pose[2]

    @property
    def psi(self) -> float:
        return self._pose[1][2]

    @property
    def on_ground(self) -> bool:
        return self._pose[0][2] < 0.05

    def state(self) -> tuple[float, ...]:
        return tuple(self.position) + tuple(self.velocity) + tuple(self.attitude)

    def close(self) -> None:
        self._stop.set()
        t = getattr(self, "_thread", None)
        if t is not None and t.is_alive():
            t.join(timeout=1.0)
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001
            pass
