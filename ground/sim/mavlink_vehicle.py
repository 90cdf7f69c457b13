"""The simulator's quadcopter behind a real MAVLink endpoint: ArduCopter or PX4, simulated.

``MavlinkVehicle(quad, listen, autopilot)`` opens a pymavlink endpoint (``udpin:`` or
``tcpin:`` on 127.0.0.1; port 0 picks a free one, ``gcs_address`` is what a GCS
connects to) and speaks the part of each autopilot's behaviour that
``ground.links.mavlink.MavlinkUavLink`` relies on, so the same link code flies this
vehicle and a real one:

* HEARTBEAT at 1 Hz: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA or _PX4,
  base_mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and SAFETY_ARMED, custom_mode in
  the autopilot's encoding (``ground.links.mavlink.ARDUCOPTER_MODES`` / ``PX4_MODES``).
  It answers only after it has heard the GCS (a ``udpin`` endpoint knows no peer
  before).
* Streams only as asked with MAV_CMD_SET_MESSAGE_INTERVAL (param2 = interval in us;
  -1 stops it), plus MAV_CMD_REQUEST_MESSAGE for one message.
* GPS-denied ArduPilot (``gps=False``: no GPS, so no EKF origin), as ArduCopter 4.7
  SITL with GPS1_TYPE 0 was measured to behave (tools/sitl_check.py --gps-denied):
  no LOCAL_POSITION_NED and no HOME_POSITION (GCS_Common.cpp send_local_position()
  needs an origin, send_home_position() a home); GLOBAL_POSITION_INT still streams,
  lat / lon / alt 0 and vx / vy 0 (the EKF in constant-position mode), vz the
  vertical velocity, relative_alt the barometer's height above its zero -- taken at
  arming, as AP_AHRS::get_relative_position_D_home falls back to
  AP::baro().get_altitude() without a home, and AP_Arming_Copter::arm() re-zeroes
  the baro through resetHeightDatum(); GPS_RAW_INT fix 0 with zero position;
  EKF_STATUS_REPORT flags 0xA7 (attitude, velocities, absolute vertical position,
  constant-position mode).
* SCALED_PRESSURE (either autopilot, any GPS): ``press_abs`` (hPa) of the
  barometer's altitude above sea level (``home_lla`` altitude + the reading's z:
  the same barometer as LOCAL_POSITION_NED's z, so the sensing model's drift and
  noise are in it) in the 1976 standard atmosphere (``pressure_at_altitude``, the
  inverse of ``ground.links.mavlink.pressure_altitude``: AP_Baro's SITL backend
  makes its pressure from the same table), ``temperature`` 0.01 degC of the baro
  die (``baro_temperature_c``).
* ``rangefinder_max_m`` (None: no rangefinder): DISTANCE_SENSOR as ArduPilot's
  send_distance_sensor() sends it for a downward sensor (orientation 25 =
  MAV_SENSOR_ROTATION_PITCH_270, min 20 cm, max ``rangefinder_max_m``): the true
  slant range to flat ground through the tilt, sent whether or not it is in range
  (SITL sends 0 cm on the ground, below its 20 cm minimum).
* COMMAND_LONG -> COMMAND_ACK for every command addressed to it (target system and
  component checked); PARAM_REQUEST_READ -> PARAM_VALUE for the names in ``params``:
  ArduCopter's GUID_TIMEOUT, GUID_OPTIONS, WPNAV_SPEED_UP / _DN, WPNAV_ACCEL_Z and its
  GCS failsafe's FS_GCS_ENABLE (0, off, as ArduCopter ships), FS_GCS_TIMEOUT 5,
  MAV_GCS_SYSID 255, COMPASS_DEC 0 (the simulated world has no declination);
  PX4's COM_OF_LOSS_T, its GCS-loss NAV_DLL_ACT (0, off),
  COM_DL_LOSS_T 10, COM_DLL_EXCEPT 0, and its vertical limits at PX4's defaults
  (``ground.links.mavlink.PX4_VERTICAL_DEFAULTS``; MPC_THR_HOVER is this airframe's
  hover thrust), each settable with ``params=``.  PX4 in OFFBOARD holds a velocity
  target's climb within MPC_Z_VEL_MAX_UP / _DN as its PositionControl does.
* Arming (MAV_CMD_COMPONENT_ARM_DISARM): refused with MAV_RESULT_FAILED and an
  "Arm: ..." STATUSTEXT when ``prearm_failure`` is set, or in GUIDED without a
  position ("Arm: Need Position Estimate") -- what ArduCopter 4.7 SITL answers
  (shared/sitl/README.md, measured: COMMAND_ACK 4 with "Arm: ..." texts); on PX4 with
  MAV_RESULT_DENIED and a "Preflight Fail: ..." STATUSTEXT.  The texts follow the
  autopilots' style; they are not copied from their sources.
* Mode changes (MAV_CMD_DO_SET_MODE): ArduCopter's GUIDED, LOITER, RTL, BRAKE need a
  position estimate (GPS), GUIDED_NOGPS, ALT_HOLD, STABILIZE, LAND do not; PX4's
  OFFBOARD is refused unless setpoints have streamed for more than 1 s at more than
  2 Hz (PX4 user guide, Offboard mode); refusals are MAV_RESULT_FAILED (ArduPilot) /
  MAV_RESULT_TEMPORARILY_REJECTED (PX4) with a STATUSTEXT.
* ArduCopter GUIDED / GUIDED_NOGPS: SET_ATTITUDE_TARGET with attitude and thrust used
  (type_mask bits 6, 7 clear, else ignored as GCS_Mavlink.cpp does), thrust as a
  climb rate (0.5 holds; WPNAV_SPEED_UP / _DN scale) unless GUID_OPTIONS bit 3; in
  GUIDED also SET_POSITION_TARGET_LOCAL_NED velocities and MAV_CMD_NAV_TAKEOFF
  (armed, param7 = altitude).  GUID_TIMEOUT (3 s) without a target: level (attitude
  control) or stop (velocity control), as its parameter description says.
* The GCS failsafe (``_gcs_failsafe_check``): ArduCopter's FS_GCS_ENABLE /
  FS_GCS_TIMEOUT on the HEARTBEATs of MAV_GCS_SYSID, PX4's NAV_DLL_ACT / COM_DL_LOSS_T /
  COM_DLL_EXCEPT; off by default, as both ship.
* PX4 OFFBOARD: SET_ATTITUDE_TARGET thrust is the normalised collective thrust;
  velocity targets run the vehicle's velocity loop; no setpoint for COM_OF_LOSS_T
  (1 s) -> the offboard-loss action (``offboard_loss_mode``, AUTO.LOITER: the
  "Hold" choice of COM_OBL_RC_ACT) with a STATUSTEXT.
* ``time_boot_ms`` is the simulated time since the vehicle "booted" ``boot_s`` before
  the simulation started, on a clock ``clock_drift`` fast (a crystal's tens of ppm),
  so the ground must really map it onto its own clock.
* TIMESYNC (``timesync``, on by default) answered as ArduPilot's
  ``GCS_MAVLINK::handle_timesync`` (GCS_Common.cpp) does: a message with ``tc1 == 0``
  is a request, answered with ``tc1`` = the vehicle's clock when it *received* it, in
  ns with us resolution (``micros64() * 1000``), and ``ts1`` echoed; ``tc1 != 0``
  (an answer to someone's request) is ignored.  PX4 answers alike
  (mavlink_timesync.cpp, ``hrt_absolute_time() * 1000``) and also fills TIMESYNC's
  MAVLink 2 extension fields target_system / target_component, which pymavlink's
  message set does not carry; see ``ground.links.mavlink_time``.
* ``gimbal`` (a ``ground.sim.sensing.Gimbal``, stepped by the rig): the camera's
  attitude in GIMBAL_DEVICE_ATTITUDE_STATUS (id 285), streamed as asked, as
  ArduPilot's ``AP_Mount_Backend::send_gimbal_device_attitude_status`` sends it:
  target system and component 0, ``time_boot_ms`` = the time it is sent
  (``AP_HAL::millis()``), flags GIMBAL_DEVICE_FLAGS_ROLL_LOCK | PITCH_LOCK ("roll
  angle is always earth-frame", "pitch angle is always earth-frame, yaw_angle is
  always body-frame": ``get_gimbal_device_flags``), the quaternion of (roll, pitch,
  body-frame yaw 0: the camera looks where the airframe does) in NED/FRD, angular
  velocities NaN (unknown).  (MOUNT_ORIENTATION, what older ArduPilot mounts sent,
  is deprecated there; the link reads it too.)
* ``link_delay_s``: a transport delay each way (a telemetry radio's latency): what
  the GCS sends is handled, and what the vehicle sends leaves, that much later.

The flight itself is ``ground.sim.autopilot.SimFlightController`` on the quadcopter,
the same outer loops as the in-process ``SimUavLink``.  Every measurement the vehicle
reports comes from ONE method, ``_measure(t)``, where a sensor-error model plugs in.

Lockstep use (``ground.sim.rig``): ``service(t)`` (take in what the GCS sent),
``update(dt)`` (timeouts and the flight controller), the world's step, ``emit(t)``
(the streams due).  ``run_realtime`` does the same against the wall clock for
``agc fake-vehicle``.
"""

from __future__ import annotations

import math
from collections import deque
import time
from dataclasses import dataclass
from typing import Any

from ground.errors import LinkError
from ground.links.mavlink import (ARDUCOPTER_MODES, ARDUPILOT, PX4, PX4_MODES,
                                  PX4_VERTICAL_DEFAULTS, enu_to_ned,
                                  enu_to_ned_euler, euler_to_quaternion, mavlink,
                                  mode_name, ned_to_enu, ned_to_enu_euler, quaternion_to_euler)
from ground.sim.autopilot import SimFlightController

try:
    from pymavlink import mavutil
except ImportError as _exc:  # pragma: no cover
    raise LinkError(f"pymavlink is not installed ({_exc})") from _exc

EARTH_R = 6_378_137.0
NEEDS_POSITION = {ARDUPILOT: {"GUIDED", "LOITER", "RTL", "BRAKE", "AUTO"},
                  PX4: {"AUTO.LOITER", "AUTO.RTL", "AUTO.MISSION", "POSCTL"}}


def pressure_at_altitude(alt_m: float) -> float:
    """Static pressure (hPa) at a geopotential altitude (m) in the 1976 standard
    atmosphere's troposphere; the inverse of ``ground.links.mavlink.pressure_altitude``."""
    return 1013.25 * (1.0 - float(alt_m) / 44330.77) ** (1.0 / 0.190263)


@dataclass
class Measurement:
    """What the vehicle's estimator reports at one instant (ENU/FLU, SI; lat/lon in deg)."""

    roll: float
    pitch: float
    yaw: float
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    lat: float
    lon: float
    alt_msl: float


class MavlinkVehicle:
    """A simulated ArduCopter / PX4 vehicle on a pymavlink endpoint (module docstring)."""

    def __init__(self, quad: Any, listen: str = "udpin:127.0.0.1:0", autopilot: str = ARDUPILOT,
                 *, system_id: int = 1, component_id: int = 1, boot_s: float = 37.25,
                 clock_drift: float = 20e-6, gps: bool = True, prearm_failure: str | None = None,
                 battery_pct: float = 100.0, battery_drain_pct_s: float = 0.02,
                 home_lla: tuple[float, float, float] = (43.5600, 1.4700, 150.0),
                 params: dict[str, float] | None = None,
                 offboard_loss_mode: str = "AUTO.LOITER", record: bool = False,
                 sensing: Any = None, timesync: bool = True, link_delay_s: float = 0.0,
                 gimbal: Any = None, rangefinder_max_m: float | None = None,
                 baro_temperature_c: float = 28.5):
        if autopilot not in (ARDUPILOT, PX4):
            raise LinkError(f"unknown autopilot {autopilot!r}: use ardupilot or px4")
        if not listen.startswith(("udpin:", "tcpin:")):
            raise LinkError(f"the simulated vehicle listens: give udpin:HOST:PORT or "
                            f"tcpin:HOST:PORT, not {listen!r}")
        self.quad = quad
        self.autopilot = autopilot
        # ground.sim.sensing.UavSensing (None: report the exact state): its readings
        # describe the instant attitude_latency_s before they are sent.
        self.sensing = sensing
        self._truth: deque[tuple[float, Measurement]] = deque()
        self._reading: tuple[float, Measurement] | None = None
        self.sysid, self.compid = int(system_id), int(component_id)
        self.boot_s = float(boot_s)
        self.drift = float(clock_drift)
        self.gps = bool(gps)
        self.rangefinder_max_m = None if rangefinder_max_m is None else float(rangefinder_max_m)
        self.baro_temperature_c = float(baro_temperature_c)
        self._baro_zero = 0.0     # the baro height ArduCopter calls 0 (at boot, then at arming)
        self.prearm_failure = prearm_failure
        self.battery_pct = float(battery_pct)
        self.battery_drain = float(battery_drain_pct_s)
        self.home_lla = home_lla
        self.offboard_loss_mode = offboard_loss_mode
        self.modes = ARDUCOPTER_MODES if autopilot == ARDUPILOT else PX4_MODES
        hover = quad.m * 9.81 / quad.max_thrust
        self.params = {"GUID_TIMEOUT": 3.0, "GUID_OPTIONS": 0.0, "WPNAV_SPEED_UP": 250.0,
                       "WPNAV_SPEED_DN": 150.0, "WPNAV_ACCEL_Z": 100.0,
                       "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0, "MAV_GCS_SYSID": 255.0,
                       "COMPASS_DEC": 0.0} \
            if autopilot == ARDUPILOT else \
            {**PX4_VERTICAL_DEFAULTS, "COM_OF_LOSS_T": 1.0, "MPC_THR_HOVER": round(hover, 3),
             "NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 10.0, "COM_DLL_EXCEPT": 0.0}
        self.params.update(params or {})
        self.fc = SimFlightController(quad)
        self.fc.armed = False
        self.mode = "STABILIZE" if autopilot == ARDUPILOT else "POSCTL"
        self.fc.set_mode("level")
        self.muted = False
        self.intervals: dict[int, float] = {}
        self._due: dict[int, float] = {}
        self._hb_due = 0.0
        self.heard_gcs = False
        self.t = 0.0
        self._target_t = -math.inf          # last accepted setpoint (vehicle time, s)
        self._target_kind = ""
        self._sp_first = math.inf            # start of the current unbroken setpoint stream
        self._sp_last = -math.inf
        self.received: list[tuple[float, float, Any]] = []   # (wall, sim, msg) when record
        self.record = record
        self.target_wall: list[float] = []   # wall arrival time of every setpoint
        self.gcs_heartbeats = 0
        self._gcs_hb_t: float | None = None   # the watched GCS's last HEARTBEAT (sim s)
        self.gcs_failsafe = False
        self._texts_new: list[Any] = []      # queued this step (``_text``)
        self._texts_due: list[Any] = []      # sent at the next ``emit``
        self.timesync = bool(timesync)
        self.gimbal = gimbal
        self.link_delay = max(0.0, float(link_delay_s))
        self._inbox: deque[tuple[float, Any]] = deque()    # (due, msg) held by link_delay_s
        self._outbox: deque[tuple[float, Any]] = deque()
        self.rt_t0: float | None = None   # run_realtime's monotonic start (tests)
        try:
            # udp_timeout: a GCS silent for 3 s is dropped from a udpin endpoint's
            # clients (else a closed one makes pymavlink stop sending to the others).
            self.conn = mavutil.mavlink_connection(listen, source_system=self.sysid,
                                                   source_component=self.compid,
                                                   dialect="ardupilotmega", udp_timeout=3)
        except Exception as exc:  # noqa: BLE001
            raise LinkError(f"the simulated vehicle cannot listen on {listen!r}: {exc}") from exc
        self.kind = "udp" if listen.startswith("udpin:") else "tcp"
        sock = self.conn.port if self.kind == "udp" else self.conn.listen
        host, port = sock.getsockname()[:2]
        self.port = int(port)
        self.gcs_address = f"{'udpout' if self.kind == 'udp' else 'tcp'}:{host}:{self.port}"

    # -- time and measurement -----------------------------------------------------------
    def boot_ms(self, t: float) -> int:
        """The vehicle's time_boot_ms at simulated time ``t`` (s)."""
        return int(round((t + self.boot_s) * (1.0 + self.drift) * 1000.0)) & 0xFFFFFFFF

    def boot_ns(self, t: float) -> int:
        """The same clock as TIMESYNC's tc1: ns with us resolution (micros64() * 1000)."""
        return int(round((t + self.boot_s) * (1.0 + self.drift) * 1e6)) * 1000

    def _measure(self, t: float) -> Measurement:
        """Everything the vehicle reports about its state at ``t``: the ONE place where
        measurement errors (noise, bias, barometer drift, GPS walk) belong.

        With ``sensing`` the reading is that of the true state kept from
        ``attitude_latency_s`` earlier (the message says so in its time_boot_ms, see
        ``_message``), with the model's errors; one reading per instant, so ATTITUDE
        and LOCAL_POSITION_NED sent together agree."""
        if self.sensing is None:
            return self._true_state()
        t_m, true = self._truth[0] if self._truth else (t, self._true_state())
        for tt, st in self._truth:
            if tt > t - self.sensing.attitude_latency_s + 1e-9:
                break
            t_m, true = tt, st
        if self._reading is not None and self._reading[0] == t_m:
            return self._reading[1]
        sn = self.sensing
        r, p, y = sn.attitude(t_m, true.roll, true.pitch, true.yaw)
        pos = sn.position(t_m, (true.x, true.y, true.z), (true.vx, true.vy, true.vz))
        lat0, lon0, alt0 = self.home_lla
        m = Measurement(r, p, y, pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz,
                        lat0 + math.degrees(pos.y / EARTH_R),
                        lon0 + math.degrees(pos.x / (EARTH_R * math.cos(math.radians(lat0)))),
                        alt0 + pos.z)
        self._reading = (t_m, m)
        return m

    def _measured_instant(self, t: float) -> float:
        """The instant a reading sent at ``t`` describes."""
        return t - self.sensing.attitude_latency_s if self.sensing is not None else t

    def _true_state(self) -> Measurement:
        q = self.quad
        lat0, lon0, alt0 = self.home_lla
        lat = lat0 + math.degrees(q.y / EARTH_R)
        lon = lon0 + math.degrees(q.x / (EARTH_R * math.cos(math.radians(lat0))))
        return Measurement(q.phi, q.theta, q.psi, q.x, q.y, q.z, q.vx, q.vy, q.vz,
                           lat, lon, alt0 + q.z)

    @property
    def tx_packets(self) -> int:
        return self.conn.mav.total_packets_sent

    @property
    def rx_packets(self) -> int:
        return self.conn.mav.total_packets_received

    # -- receiving ----------------------------------------------------------------------
    def receive_until(self, packets: int, t: float, timeout_s: float = 1.0) -> None:
        """Take in messages until ``packets`` have arrived in total (wall ``timeout_s``)."""
        import select

        deadline = time.monotonic() + timeout_s
        self.service(t)
        while self.conn.mav.total_packets_received < packets and time.monotonic() < deadline:
            fd = getattr(self.conn, "fd", None)
            try:
                select.select([fd], [], [], 0.002)
            except (OSError, ValueError, TypeError):
                time.sleep(0.0005)
            self.service(t)

    def service(self, t: float) -> None:
        """Handle everything the GCS sent (simulated time ``t``)."""
        self.t = t
        self._flush(t)
        while True:
            try:
                msg = self.conn.recv_msg()
            except Exception:  # noqa: BLE001 - a GCS that went away
                break
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            self.heard_gcs = True
            if self.record:
                self.received.append((time.monotonic(), t, msg))
            if self.link_delay > 0.0:
                self._inbox.append((self._delay_now(t) + self.link_delay, msg))
            else:
                self._handle(msg, t)
        while self._inbox and self._inbox[0][0] <= self._delay_now(t) + 1e-9:
            self._handle(self._inbox.popleft()[1], t)

    def _delay_now(self, t: float) -> float:
        """The clock ``link_delay_s`` runs on: simulated time in lockstep, the wall clock
        in real time (a loaded machine's catch-up steps must not shorten a radio's delay)."""
        return time.monotonic() if self.rt_t0 is not None else t

    def _flush(self, t: float) -> None:
        """Put on the wire what ``link_delay_s`` held until now."""
        while self._outbox and self._outbox[0][0] <= self._delay_now(t) + 1e-9:
            self.conn.mav.send(self._outbox.popleft()[1])

    def _for_me(self, msg: Any) -> bool:
        return msg.target_system in (0, self.sysid) and msg.target_component in (0, self.compid)

    def _handle(self, msg: Any, t: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.gcs_heartbeats += 1
            # ArduCopter watches the HEARTBEATs of MAV_GCS_SYSID only; PX4 any GCS's.
            if self.autopilot == PX4 or \
                    msg.get_srcSystem() == int(self.params.get("MAV_GCS_SYSID", 255)):
                self._gcs_hb_t = t
        elif kind == "TIMESYNC":
            if self.timesync and msg.tc1 == 0:
                self._send(self.conn.mav.timesync_encode(self.boot_ns(t), msg.ts1))
        elif kind == "COMMAND_LONG":
            if self._for_me(msg):
                self._command(msg, t)
        elif kind == "PARAM_REQUEST_READ":
            if self._for_me(msg):
                name = msg.param_id
                if name in self.params:
                    names = sorted(self.params)
                    self._send(self.conn.mav.param_value_encode(
                        name.encode(), float(self.params[name]), mavlink.MAV_PARAM_TYPE_REAL32,
                        len(names), names.index(name)))
        elif kind == "SET_ATTITUDE_TARGET":
            if self._for_me(msg):
                self._attitude_target(msg, t)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(msg):
                self._velocity_target(msg, t)

    def _setpoint_seen(self, t: float) -> None:
        """PX4's offboard "proof of life": any setpoint; the stream must beat 2 Hz."""
        self.target_wall.append(time.monotonic())
        if t - self._sp_last > 0.5:
            self._sp_first = t
        self._sp_last = t

    def _attitude_target(self, msg: Any, t: float) -> None:
        self._setpoint_seen(t)
        if msg.type_mask & (mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                            | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE):
            return  # ArduCopter ignores it without both attitude and thrust
        roll, pitch, yaw = ned_to_enu_euler(*quaternion_to_euler(msg.q))
        if self.sensing is not None:
            # The autopilot levels its own (biased) estimate.
            roll, pitch, yaw, _ = self.sensing.autopilot_target(t, roll, pitch, yaw, 0.0)
        if self.autopilot == ARDUPILOT:
            if self.mode not in ("GUIDED", "GUIDED_NOGPS"):
                return
            if int(self.params["GUID_OPTIONS"]) & 8:
                self.fc.attitude(roll, pitch, yaw, thrust=msg.thrust)
            else:
                th = min(1.0, max(0.0, msg.thrust))
                if th >= 0.5:
                    climb = (th - 0.5) * 2.0 * self.params["WPNAV_SPEED_UP"] * 0.01
                else:
                    climb = (th - 0.5) * 2.0 * self.params["WPNAV_SPEED_DN"] * 0.01
                self.fc.attitude(roll, pitch, yaw, climb=climb)
        else:
            if self.mode != "OFFBOARD":
                return
            self.fc.attitude(roll, pitch, yaw, thrust=msg.thrust)
        self._target_t, self._target_kind = t, "attitude"

    def _velocity_target(self, msg: Any, t: float) -> None:
        self._setpoint_seen(t)
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        if msg.type_mask & (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
                            | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                            | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE):
            return  # only velocity control is simulated
        if (self.autopilot == ARDUPILOT and self.mode != "GUIDED") or \
                (self.autopilot == PX4 and self.mode != "OFFBOARD"):
            return
        vx, vy, vz = ned_to_enu(msg.vx, msg.vy, msg.vz)
        if self.autopilot == PX4:
            # PositionControl::_positionControl constrains the vertical velocity target
            # to MPC_Z_VEL_MAX_UP / _DN, in OFFBOARD as in every climb-rate mode.
            vz = max(-self.params["MPC_Z_VEL_MAX_DN"], min(self.params["MPC_Z_VEL_MAX_UP"], vz))
        yaw = self.quad.psi
        if not msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
            _, _, yaw = ned_to_enu_euler(0.0, 0.0, msg.yaw)
        self.fc.velocity(vx, vy, yaw, vz=vz)
        self._target_t, self._target_kind = t, "velocity"

    # -- commands -------------------------------------------------------------------------
    def _ack(self, msg: Any, result: int) -> None:
        self._send(self.conn.mav.command_ack_encode(msg.command, result))

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL) -> None:
        """Queue a STATUSTEXT: it goes out at the next step's ``emit``, AFTER the
        COMMAND_ACK of the command that caused it -- as ArduPilot does: GCS::send_textv
        (libraries/GCS_MAVLink/GCS_Common.cpp) only queues the text, sent later by
        service_statustext() from update_send(), while handle_command_long() sends the
        ACK at once (tools/sitl_check.py measures the order on SITL)."""
        self._texts_new.append(self.conn.mav.statustext_encode(severity, text.encode()[:50]))

    def _refuse_ap(self) -> int:
        return mavlink.MAV_RESULT_FAILED if self.autopilot == ARDUPILOT else \
            mavlink.MAV_RESULT_TEMPORARILY_REJECTED

    def _command(self, msg: Any, t: float) -> None:
        c = msg.command
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = int(msg.param1), msg.param2
            if mid not in mavlink.mavlink_map:
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            if us < 0:
                self.intervals.pop(mid, None)
            elif us > 0:
                self.intervals[mid] = us * 1e-6
                self._due[mid] = t
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        elif c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(msg.param1)
            out = self._message(mid, t)
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED if out is not None
                      else mavlink.MAV_RESULT_DENIED)
            if out is not None:
                self._send(out)
        elif c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._arm(msg, msg.param1 >= 0.5, t)
        elif c == mavlink.MAV_CMD_DO_SET_MODE:
            self._set_mode_cmd(msg, t)
        elif c == mavlink.MAV_CMD_NAV_TAKEOFF and self.autopilot == ARDUPILOT:
            if self.mode != "GUIDED" or not self.fc.armed:
                self._text("Takeoff: must be armed and in GUIDED")
                self._ack(msg, mavlink.MAV_RESULT_FAILED)
                return
            self.fc.set_mode("hold")
            self.fc.z_target = float(msg.param7)
            self._target_t, self._target_kind = t, "takeoff"
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        elif c in (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            name = "LAND" if c == mavlink.MAV_CMD_NAV_LAND else "RTL"
            self._enter(name if self.autopilot == ARDUPILOT else f"AUTO.{name}")
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        else:
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)

    def _arm(self, msg: Any, arm: bool, t: float) -> None:
        if not arm:
            self.fc.armed = False
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            return
        reason = self.prearm_failure
        if reason is None and self.mode in NEEDS_POSITION[self.autopilot] and not self.gps:
            reason = "Need Position Estimate"
        if reason is not None:
            if self.autopilot == ARDUPILOT:
                self._text(f"Arm: {reason}")
                self._ack(msg, mavlink.MAV_RESULT_FAILED)
            else:
                self._text(f"Preflight Fail: {reason}")
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
            return
        self.fc.armed = True
        self.fc.z_target = max(0.0, self.quad.z)
        # AP_Arming_Copter::arm(): without a home, resetHeightDatum() re-zeroes the baro.
        self._baro_zero = self._measure(t).z if self.autopilot == ARDUPILOT and not self.gps \
            else self._baro_zero
        self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)

    def _set_mode_cmd(self, msg: Any, t: float) -> None:
        if self.autopilot == ARDUPILOT:
            custom = int(msg.param2)
        else:
            custom = (int(msg.param2) << 16) | (int(msg.param3) << 24)
        name = mode_name(self.autopilot, custom)
        if name not in self.modes:
            self._text(f"Unknown mode {name}")
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        if name in NEEDS_POSITION[self.autopilot] and not self.gps:
            self._text(f"Mode change to {name} failed: requires position")
            self._ack(msg, self._refuse_ap())
            return
        if name == "OFFBOARD" and not (t - self._sp_last <= 0.5 and t - self._sp_first > 1.0):
            self._text("Switching to Offboard rejected: no setpoint stream for 1 s")
            self._ack(msg, self._refuse_ap())
            return
        self._enter(name)
        self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)

    def _enter(self, name: str) -> None:
        self.mode = name
        if name in ("LAND", "AUTO.LAND"):
            self.fc.set_mode("land")
        elif name in ("RTL", "AUTO.RTL"):
            self.fc.set_mode("rtl")
        elif name in ("LOITER", "BRAKE", "AUTO.LOITER", "POSCTL"):
            self.fc.set_mode("hold")
        else:  # GUIDED*, OFFBOARD, ALT_HOLD, STABILIZE, ALTCTL: level at this altitude
            self.fc.set_mode("level")
            self.fc.z_target = max(0.0, self.quad.z)
        self._target_kind = ""

    # -- the vehicle's own loop -------------------------------------------------------------
    def update(self, dt: float) -> None:
        """Timeouts, battery, then the flight controller for the next ``dt`` seconds."""
        t = self.t
        self.battery_pct = max(0.0, self.battery_pct - self.battery_drain * dt * self.fc.armed)
        if self.autopilot == ARDUPILOT and self.mode in ("GUIDED", "GUIDED_NOGPS") and \
                self._target_kind in ("attitude", "velocity") and \
                t - self._target_t > self.params["GUID_TIMEOUT"]:
            # GUID_TIMEOUT: "stop or return to level" (ArduCopter/Parameters.cpp).
            if self._target_kind == "attitude":
                self.fc.set_mode("level")
                self.fc.z_target = self.quad.z
            else:
                self.fc.velocity(0.0, 0.0, self.quad.psi, vz=0.0)
            self._target_kind = ""
        if self.autopilot == PX4 and self.mode == "OFFBOARD" and \
                t - self._sp_last > self.params["COM_OF_LOSS_T"]:
            self._text(f"Failsafe: offboard lost, switching to {self.offboard_loss_mode}")
            self._enter(self.offboard_loss_mode)
        self._gcs_failsafe_check(t)
        self.fc.update(dt)

    def _gcs_failsafe_check(self, t: float) -> None:
        """The vehicle's own failsafe for a silent ground station, off by default as on
        both autopilots.  ArduCopter (Copter::failsafe_gcs_check, ArduCopter/events.cpp):
        inert until the watched GCS (MAV_GCS_SYSID) was heard, then FS_GCS_TIMEOUT
        without its HEARTBEAT -> FS_GCS_ENABLE's action (1, 3, 6 RTL; 4 SmartRTL, here
        RTL; 5 Land; 7 Brake), LAND when that mode needs a position it lacks (measured
        on SITL without GPS: "Mode change to RTL failed: requires position", then
        LAND), disarmed when on the ground.  PX4: COM_DL_LOSS_T without a GCS
        HEARTBEAT -> NAV_DLL_ACT's action (1 Hold, 2 Return, 3 Land, 5 / 6 stop the
        motors), not in Offboard when COM_DLL_EXCEPT has bit 2.  Cleared when the
        HEARTBEATs come back (the mode stays, as on both)."""
        p = self.params
        if self.autopilot == ARDUPILOT:
            act, timeout = int(p.get("FS_GCS_ENABLE", 0)), p.get("FS_GCS_TIMEOUT", 5.0)
            modes = {1: "RTL", 3: "RTL", 4: "RTL", 5: "LAND", 6: "RTL", 7: "BRAKE"}
        else:
            act, timeout = int(p.get("NAV_DLL_ACT", 0)), p.get("COM_DL_LOSS_T", 10.0)
            modes = {1: "AUTO.LOITER", 2: "AUTO.RTL", 3: "AUTO.LAND", 5: "", 6: ""}
            if self.mode == "OFFBOARD" and int(p.get("COM_DLL_EXCEPT", 0)) & 4:
                act = 0
        if act not in modes or self._gcs_hb_t is None or not self.fc.armed:
            return
        silent = t - self._gcs_hb_t > timeout
        if not silent or self.gcs_failsafe:
            self.gcs_failsafe = silent
            return
        self.gcs_failsafe = True
        mode = modes[act]
        if mode in NEEDS_POSITION[self.autopilot] and not self.gps:
            self._text(f"Mode change to {mode} failed: requires position")
            mode = "LAND" if self.autopilot == ARDUPILOT else "AUTO.LAND"
        self._text("GCS Failsafe" if self.autopilot == ARDUPILOT else
                   f"Failsafe: no connection to ground control station, {mode or 'disarming'}")
        if not mode or self.quad.z < 0.05:
            self.fc.armed = False     # PX4's Terminate / Disarm, or still on the ground
        else:
            self._enter(mode)

    def set_pilot_mode(self, name: str) -> None:
        """A pilot flips the mode switch (RC): the mode changes without any command."""
        if name not in self.modes:
            raise LinkError(f"{self.autopilot} has no mode {name!r}")
        self._enter(name)

    # -- sending ------------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        if self.muted:
            return
        if self.link_delay > 0.0:
            self._outbox.append((self._delay_now(self.t) + self.link_delay, msg))
        else:
            self.conn.mav.send(msg)

    def _heartbeat(self) -> Any:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.fc.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in ("GUIDED", "GUIDED_NOGPS", "OFFBOARD"):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        ap = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.autopilot == ARDUPILOT else \
            mavlink.MAV_AUTOPILOT_PX4
        state = mavlink.MAV_STATE_ACTIVE if self.fc.armed else mavlink.MAV_STATE_STANDBY
        return self.conn.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, ap, base,
                                              self.modes[self.mode], state)

    def _ekf_flags(self) -> int:
        f = mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_VERT_ABS \
            | mavlink.EKF_VELOCITY_HORIZ
        if self.gps:
            f |= (mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS
                  | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS)
        else:
            f |= mavlink.EKF_CONST_POS_MODE   # 0xA7, as SITL without a GPS reports
        return f

    def _message(self, mid: int, t: float) -> Any:
        """The message ``mid`` as the vehicle would send it now (None: not simulated)."""
        mav = self.conn.mav
        ms = self.boot_ms(t)
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            sw = (4 << 24) | (5 << 16) | (7 << 8) | 255 if self.autopilot == ARDUPILOT else \
                (1 << 24) | (14 << 16) | (0 << 8) | 255
            return mav.autopilot_version_encode(
                mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)
        if mid == mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            if self.gimbal is None:
                return None
            gr, gp = self.gimbal.report()
            nan = math.nan
            # ENU/FLU -> NED/FRD: roll as is, pitch changes sign; yaw 0 in the body frame.
            return mav.gimbal_device_attitude_status_encode(
                0, 0, ms, mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
                | mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK, euler_to_quaternion(gr, -gp, 0.0),
                nan, nan, nan, 0, nan, nan, 0)
        m = self._measure(t)
        if self.sensing is not None:
            ms = self.boot_ms(max(0.0, self._measured_instant(t)))
        if mid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            r, p, y = enu_to_ned_euler(m.roll, m.pitch, m.yaw)
            pr, qr, rr = self.quad.rates
            return mav.attitude_encode(ms, r, p, y, pr, -qr, -rr)
        if mid == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = euler_to_quaternion(*enu_to_ned_euler(m.roll, m.pitch, m.yaw))
            pr, qr, rr = self.quad.rates
            return mav.attitude_quaternion_encode(ms, *q, pr, -qr, -rr)
        if self.autopilot == ARDUPILOT and not self.gps and mid in (
                mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_HOME_POSITION):
            # ArduPilot without an EKF origin sends neither (GCS_Common.cpp:
            # send_local_position() needs get_relative_position_NED_origin_float,
            # send_home_position() needs home_is_set()).
            return None
        if mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            x, y, z = enu_to_ned(m.x, m.y, m.z)
            vx, vy, vz = enu_to_ned(m.vx, m.vy, m.vz)
            return mav.local_position_ned_encode(ms, x, y, z, vx, vy, vz)
        if mid == mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE:
            return mav.scaled_pressure_encode(
                ms, pressure_at_altitude(self.home_lla[2] + m.z), 0.0,
                int(round(self.baro_temperature_c * 100)), 0)
        if mid == mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR:
            if self.rangefinder_max_m is None:
                return None
            q = self.quad
            tilt = max(1e-3, math.cos(q.phi) * math.cos(q.theta))
            d_cm = int(round(min(655.35, max(0.0, q.z) / tilt) * 100))
            return mav.distance_sensor_encode(
                ms, 20, int(round(self.rangefinder_max_m * 100)), d_cm,
                mavlink.MAV_DISTANCE_SENSOR_UNKNOWN, 0, mavlink.MAV_SENSOR_ROTATION_PITCH_270,
                0, 0.0, 0.0, [0.0] * 4, 0)
        if mid == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and \
                self.autopilot == ARDUPILOT and not self.gps:
            _, _, yaw = enu_to_ned_euler(0.0, 0.0, m.yaw)
            hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
            return mav.global_position_int_encode(
                ms, 0, 0, 0, int(round((m.z - self._baro_zero) * 1000)), 0, 0,
                int(round(-m.vz * 100)), hdg)
        if mid == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            vn, ve, vd = enu_to_ned(m.vx, m.vy, m.vz)
            _, _, yaw = enu_to_ned_euler(0.0, 0.0, m.yaw)
            hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
            return mav.global_position_int_encode(
                ms, int(m.lat * 1e7), int(m.lon * 1e7), int(m.alt_msl * 1000), int(m.z * 1000),
                int(vn * 100), int(ve * 100), int(vd * 100), hdg)
        if mid == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            pct = int(round(self.battery_pct))
            volts = 12.8 + 4.0 * self.battery_pct / 100.0
            sensors = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            return mav.sys_status_encode(sensors, sensors, sensors, 200, int(volts * 1000), 1500,
                                         pct, 0, 0, 0, 0, 0, 0)
        if mid == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            if not self.gps:
                return mav.gps_raw_int_encode(0, mavlink.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, 65535,
                                              65535, 0, 0, 0)
            fix = mavlink.GPS_FIX_TYPE_3D_FIX
            return mav.gps_raw_int_encode(int((t + self.boot_s) * 1e6), fix, int(m.lat * 1e7),
                                          int(m.lon * 1e7), int(m.alt_msl * 1000), 80, 120, 0,
                                          0, 12 if self.gps else 0)
        if mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            lat0, lon0, alt0 = self.home_lla
            hx, hy = self.fc.home
            return mav.home_position_encode(int(lat0 * 1e7), int(lon0 * 1e7), int(alt0 * 1000),
                                            hy, hx, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        if mid == mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT and self.autopilot == ARDUPILOT:
            return mav.ekf_status_report_encode(self._ekf_flags(), 0.1, 0.1, 0.1, 0.1, 0.0)
        if mid == mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS and self.autopilot == PX4:
            return mav.estimator_status_encode(int((t + self.boot_s) * 1e6), self._ekf_flags(),
                                               0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.5, 0.5)
        return None

    def emit(self, t: float) -> None:
        """Send the heartbeat and every stream due at simulated time ``t``."""
        self.t = t
        self._flush(t)
        if self.sensing is not None:
            # The true states the late readings will describe (a second is plenty).
            self._truth.append((t, self._true_state()))
            while self._truth and self._truth[0][0] < t - 1.0:
                self._truth.popleft()
        if not self.heard_gcs and self.kind == "udp":
            return  # a udpin endpoint has nobody to send to yet
        for text in self._texts_due:
            self._send(text)
        self._texts_due, self._texts_new = self._texts_new, []
        if t >= self._hb_due - 1e-9:
            self._send(self._heartbeat())
            self._hb_due = self._hb_due + 1.0 if self._hb_due + 1.0 > t else t + 1.0
        for mid, period in list(self.intervals.items()):
            if t >= self._due.get(mid, t) - 1e-9:
                out = self._message(mid, t)
                if out is not None:
                    self._send(out)
                due = self._due.get(mid, t) + period
                self._due[mid] = due if due > t else t + period

    # -- lockstep with a link in the same process (``ground.sim.rig``, ``VehicleClock``) ----------
    def before_step(self, link: Any, t: float, dt: float) -> None:
        """Take in every packet ``link`` has sent by now, then run the vehicle's loop
        for the coming step of ``dt`` seconds."""
        if link is not None:
            self.receive_until(link.tx_packets, t)
            # Answers (COMMAND_ACK, TIMESYNC) reach the link at once, as the streams do
            # in after_step: the lockstep's links have no transport delay of their own.
            link.receive_until(self.tx_packets, t)
        else:
            self.service(t)
        self.update(dt)

    def after_step(self, link: Any, t: float) -> None:
        """Send what is due at ``t`` and let ``link`` take all of it in, stamped ``t``."""
        self.emit(t)
        if link is not None:
            link.receive_until(self.tx_packets, t)

    # -- alone, against the wall clock (``agc fake-vehicle``) ---------------------------------------
    def run_realtime(self, step_s: float = 0.005, duration_s: float | None = None,
                     stop: Any = None) -> None:
        """Serve a GCS in real time until ``duration_s`` or ``stop.is_set()``: steps of
        ``step_s``; between them it waits on its socket, so a command is answered as
        soon as it arrives (as an autopilot's MAVLink thread does)."""
        import select

        t0 = self.rt_t0 = time.monotonic()
        t = 0.0
        while (duration_s is None or t < duration_s) and not (stop is not None and stop.is_set()):
            self.service(t)
            self.update(step_s)
            self.quad.step(step_s)
            t += step_s
            self.emit(t)
            while True:
                lag = t0 + t - time.monotonic()
                if lag <= 0:
                    break
                fd = getattr(self.conn, "fd", None)
                try:
                    ready = select.select([fd], [], [], lag)[0] if fd is not None else []
                except (OSError, ValueError, TypeError):
                    time.sleep(lag)
                    break
                if ready:
                    self.service(t)

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001
            pass


class VehicleClock:
    """A lockstep session clock for a lone ``MavlinkVehicle`` (tests, benchmarks): each
    ``pump()`` is one step of ``step_s`` of the vehicle and its quadcopter; ``link`` is
    the ``MavlinkUavLink`` to keep in step once it exists.  ``on_step(t)`` runs after
    each step (truth recording)."""

    def __init__(self, vehicle: MavlinkVehicle, step_s: float = 0.01, on_step: Any = None):
        self.vehicle = vehicle
        self.dt = float(step_s)
        self.t = 0.0
        self.link: Any = None
        self.on_step = on_step

    def now(self) -> float:
        return self.t

    def pump(self) -> float:
        v = self.vehicle
        v.before_step(self.link, self.t, self.dt)
        v.quad.step(self.dt)
        self.t = round(self.t + self.dt, 9)
        v.after_step(self.link, self.t)
        if self.on_step is not None:
            self.on_step(self.t)
        return self.t

    def wait_until(self, t: float) -> None:
        while self.t + 0.5 * self.dt <= t:
            self.pump()
