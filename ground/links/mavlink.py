"""``MavlinkUavLink``: the UAV link over MAVLink (pymavlink), for ArduPilot and PX4.

Opened from any pymavlink connection string: ``udpin:0.0.0.0:14550`` (listen, as a
GCS does for SITL or a telemetry radio bridge), ``udpout:127.0.0.1:14560``,
``tcp:127.0.0.1:5760`` (SITL's first serial port), ``/dev/ttyACM0,57600`` or
``/dev/serial/by-id/...,57600`` (a serial port, ``,BAUD`` optional).

What it does, and the autopilot documentation each rule comes from:

* **Heartbeats.**  A GCS HEARTBEAT (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID) at 1 Hz on
  its own thread, from system id 255 (configurable) -- both autopilots watch it for
  their GCS failsafe.  The vehicle is the first system whose HEARTBEAT is not a GCS's
  (or the one with ``target_system`` when several talk); none within
  ``heartbeat_timeout_s`` is one ``LinkError`` naming the connection string.
  ``HEARTBEAT.autopilot`` tells MAV_AUTOPILOT_ARDUPILOTMEGA (3) from MAV_AUTOPILOT_PX4
  (12); ``custom_mode`` is the flight mode.  ArduCopter's GCS failsafe
  (FS_GCS_ENABLE, 0 = off by default; Copter::failsafe_gcs_check) counts only
  HEARTBEAT, RC override and MANUAL_CONTROL from MAV_GCS_SYSID (GCS_Common.cpp
  sysid_mygcs_seen), not our targets: a stalled control loop with this thread alive
  meets GUID_TIMEOUT only (level, altitude held, and without GPS a slow drift).
  Measured on SITL without GPS (tools/sitl_check.py --failsafes): FS_GCS_ENABLE 1
  gave LAND 5.2 s after our last HEARTBEAT ("Mode change to RTL failed: requires
  position"), and BATT_FS_LOW_ACT 1 gave LAND BATT_LOW_TIMER after the voltage fell
  under BATT_LOW_VOLT; both landed and disarmed.
* **Modes.**  ArduCopter numbers its modes in ``custom_mode`` (ArduCopter/mode.h,
  also pymavlink's ``mode_mapping_acm``): STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5,
  RTL 6, LAND 9, BRAKE 17, GUIDED_NOGPS 20.  PX4 packs a main and a sub mode into it
  (px4_custom_mode.h: ``custom_mode = main << 16 | sub << 24``): MANUAL 1, ALTCTL 2,
  POSCTL 3, AUTO 4 (sub TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6), OFFBOARD 6.
  Both are set with MAV_CMD_DO_SET_MODE (param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
  param2 = the custom mode or PX4's main mode, param3 = PX4's sub mode), and the
  change is confirmed by the next HEARTBEAT.
* **Streams.**  MAV_CMD_SET_MESSAGE_INTERVAL (param1 = message id, param2 = interval in
  us) for ATTITUDE at 50 Hz, LOCAL_POSITION_NED at 25 Hz, GLOBAL_POSITION_INT,
  SYS_STATUS, GPS_RAW_INT, HOME_POSITION and EKF_STATUS_REPORT (ArduPilot) or
  ESTIMATOR_STATUS (PX4); ATTITUDE must then arrive within ``stream_check_s`` or
  the link does not open.  LOCAL_POSITION_NED is not required to open: ArduPilot
  sends it only once its EKF has an origin (GCS_Common.cpp send_local_position()
  returns without sending otherwise -- at boot before the GPS fix, and never
  without a GPS or an origin); see "Altitude" for what stands in for it.
* **Altitude** (what the climb loop and the hold close on), the first FRESH one of
  ``altitude_sources`` (default ``ALTITUDE_SOURCES``; ``altitude_source`` says which
  is in use, ``agc uav status`` prints it):

  1. LOCAL_POSITION_NED ``-z``: the EKF's height above its origin; sent only with
     an origin (above).
  2. DISTANCE_SENSOR from a downward rangefinder (orientation
     MAV_SENSOR_ROTATION_PITCH_270, as RNGFND1_ORIENT 25 sends it): GCS_Common.cpp
     send_distance_sensor() sends ``distance()`` in cm with the sensor's min / max
     whether or not the reading is in range (measured on SITL: 0 cm with
     min_distance 20 on the ground), so a reading outside [min, max] or with
     signal_quality 1 ("invalid") is dropped; the rest is tilt-corrected with the
     latest ATTITUDE (``rangefinder_height``).  It measures to whatever is below:
     over the UGV it reads the height above the robot, which is why it is no
     higher in the order.
  3. SCALED_PRESSURE ``press_abs`` (hPa; GCS_Common.cpp send_scaled_pressure_instance
     sends AP_Baro::get_pressure() of the primary baro with or without an origin),
     as the hypsometric height (``baro_height``) above ``ground_pressure_hpa``: the
     mean pressure of the last second before arming, frozen when the arm command
     goes out (or when a HEARTBEAT first says armed) and let go at disarm -- the
     same reference ArduCopter takes: AP_Arming_Copter::arm() calls
     ahrs.resetHeightDatum() without a home, and NavEKF3_core::resetHeightDatum
     calls baro().update_calibration().  It drifts with the weather (about 1 hPa,
     8 m, in hours) and the baro's own drift; the link opened on a vehicle already
     flying has no reference, so no baro altitude.

  Not used: VFR_HUD.alt (GCS_MAVLINK::vfr_hud_alt() is
  global_position_current_loc.alt, which AP_AHRS::get_location never fills
  without an origin: 0 on SITL), GLOBAL_POSITION_INT.relative_alt (without a home
  AP_AHRS::get_relative_position_D_home falls back to the baro's own altitude --
  the same number as 3, under a meaning that changes once a home is set) and AHRS2
  (the DCM backup's position, lat/lng 0 without GPS).  Each source's samples are
  stamped with the vehicle's ``time_boot_ms`` mapped as below (AP_HAL::millis() at
  sending for SCALED_PRESSURE and DISTANCE_SENSOR); one older than ``STALE_S`` is
  never used, and with none fresh the climb command is 0 (thrust 0.5: ArduCopter
  holds its own altitude estimate).  The session's pinhole altitude from the
  markers' spacing is not a source here: it is the height above the UGV's marker
  plane, it exists only while both markers are detected (an altitude lost with the
  UGV, just when the hold matters most), and it arrives at the video rate with a
  latency the session estimates; the session already uses it where the link
  reports no altitude (``Session.frame_pose``).
* **Time.**  Each sample's ``time_boot_ms`` is mapped onto the session clock by
  ``ground.links.mavlink_time.LinkClock``: MAVLink TIMESYNC round trips (ArduPilot's
  GCS_MAVLINK::handle_timesync and PX4's MavlinkTimesync answer them; only the fastest
  leg each way is kept, offset and drift fitted) or, when the vehicle never answers,
  the lower envelope of arrival - boot time (``clock_source`` says which), so
  ``attitude_at(t)`` is the attitude of the instant ``t``.
* **Gimbal.**  GIMBAL_DEVICE_ATTITUDE_STATUS (id 285, asked at 50 Hz, not required:
  a vehicle without a mount sends none) is the camera's attitude for de-rotation
  (``gimbal_attitude_at``): the quaternion's roll and pitch are earth-frame when
  GIMBAL_DEVICE_FLAGS_ROLL_LOCK / PITCH_LOCK are set, as ArduPilot always sets them
  (AP_Mount_Backend::get_gimbal_device_flags); its yaw is body-frame unless
  GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME (or YAW_LOCK without _IN_VEHICLE_FRAME) says
  otherwise.  ArduPilot stamps it with ``AP_HAL::millis()`` when sent.  The deprecated
  MOUNT_ORIENTATION (degrees, earth frame) of older ArduPilot is read as well.
* **Commands.**  Every COMMAND_LONG waits ``command_timeout_s`` for its COMMAND_ACK and
  is sent again (``confirmation`` counting up, as the MAVLink command protocol says)
  up to ``command_retries`` times; MAV_RESULT_IN_PROGRESS keeps waiting.  A refusal
  is one ``CommandRefused`` with the result's name and the vehicle's STATUSTEXTs
  about it (ArduCopter sends its "Arm: ..." / "PreArm: ..." reasons that way, just
  AFTER the ACK: the link waits up to 0.3 s for them, see ``_refusal_text``).  While it waits
  the link keeps streaming the last target, so no wait ever opens a gap.
* **ArduCopter** (``output="attitude"``, ``gps_denied=True``, the paper's setting):
  GUIDED_NOGPS, arm, then SET_ATTITUDE_TARGET streamed at the control rate:
  body rates ignored (type_mask bits 0-2), attitude and thrust used (bits 6, 7 clear:
  GCS_Mavlink.cpp drops the message otherwise), the quaternion of (roll, pitch, yaw)
  from MAV_FRAME_LOCAL_NED to MAV_FRAME_BODY_FRD.  ``thrust`` is a climb rate unless
  GUID_OPTIONS bit 3 (SetAttitudeTarget_ThrustAsThrust) is set: 0.5 holds the
  altitude, (thrust - 0.5) * 2 * WPNAV_SPEED_UP climbs, (0.5 - thrust) * 2 *
  WPNAV_SPEED_DN descends (GCS_MAVLINK_Copter::handle_message_set_attitude_target);
  the link reads GUID_OPTIONS, WPNAV_SPEED_UP and WPNAV_SPEED_DN with
  PARAM_REQUEST_READ and turns its altitude error into that climb rate
  (``climb_rate_for``: ArduPilot's sqrt_controller, braking at half of
  WPNAV_ACCEL_Z, also read).  Without a
  new target for GUID_TIMEOUT (default 3 s, "Guided mode timeout after which vehicle
  will stop or return to level", ArduCopter/Parameters.cpp) the vehicle levels out;
  the stream never pauses that long (the bench measures the largest gap).
  With a position (``gps_denied=False`` or ``output="velocity"``): wait until
  EKF_STATUS_REPORT has EKF_POS_HORIZ_ABS, GUIDED, arm, MAV_CMD_NAV_TAKEOFF (param7 =
  altitude) and no target until it is up -- a target would end the take-off
  (mode_guided.cpp switches its sub-mode on every new target).
* **PX4**: OFFBOARD is entered only after the setpoint stream has run for more than a
  second ("PX4 enables offboard control only after receiving the signal for more
  than a second", PX4 user guide, Offboard mode), then arm.  SET_ATTITUDE_TARGET's
  thrust is PX4's normalised collective thrust, so the altitude loop runs here, as
  PX4's own PositionControl cascade: the climb law (``climb_rate_for`` with PX4's
  MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX and MPC_Z_VEL_MAX_UP / _DN, read from the
  vehicle, ``_read_tuning``), a velocity loop around MPC_THR_HOVER (also read),
  divided by cos(roll) cos(pitch).  The stream must not stop for COM_OF_LOSS_T, or
  PX4 leaves OFFBOARD for COM_OBL_RC_ACT's action -- which this link reports as "left
  the commanded mode".
* **Velocity output** (``output="velocity"``): SET_POSITION_TARGET_LOCAL_NED in
  MAV_FRAME_LOCAL_NED with position, acceleration and yaw rate ignored (type_mask
  bits 0-2, 6-8, 11 = 0x9C7), velocity north/east from the session and the vertical
  velocity from the altitude error (altitude held), yaw used.
* **Frames.**  MAVLink is NED world, FRD body, yaw 0 = north clockwise; the session
  (``ground.core.frames``) is ENU, FLU, yaw 0 = east counter-clockwise.  The
  functions below are the only place that converts: roll is the same, pitch changes
  sign, yaw_enu = pi/2 - yaw_ned, (x, y, z)_enu = (y, x, -z)_ned.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from ground.core.frames import wrap_angle
from ground.errors import LinkError
from ground.links.mavlink_time import LinkClock
from ground.links.uav import (ACTIONS, AttitudeSample, AttitudeTarget, HeightSample,
                              PositionSample, UavHealth, UavLink, VelocityTarget)

# pymavlink speaks MAVLink 1 unless MAVLINK20 is set before it loads its dialect; both
# autopilots default to MAVLink 2 (and PX4 needs it for message ids above 255).
os.environ.setdefault("MAVLINK20", "1")
try:  # agc speaks the ardupilotmega dialect (a superset of common)
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as mavlink
except ImportError as _exc:  # pragma: no cover - pymavlink is a dependency
    raise LinkError(f"pymavlink is not installed ({_exc}): pip install pymavlink") from _exc

ARDUPILOT, PX4 = "ardupilot", "px4"
AUTOPILOTS = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: ARDUPILOT, mavlink.MAV_AUTOPILOT_PX4: PX4}
OUTPUTS = ("attitude", "velocity")

# ArduCopter's custom_mode numbers (ArduCopter/mode.h; pymavlink's mode_mapping_acm).
ARDUCOPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
                    "RTL": 6, "LAND": 9, "BRAKE": 17, "GUIDED_NOGPS": 20}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode of a main and a sub mode (px4_custom_mode.h union layout)."""
    return (main << 16) | (sub << 24)


PX4_MODES = {"MANUAL": px4_custom_mode(1), "ALTCTL": px4_custom_mode(2),
             "POSCTL": px4_custom_mode(3), "AUTO.TAKEOFF": px4_custom_mode(4, 2),
             "AUTO.LOITER": px4_custom_mode(4, 3), "AUTO.MISSION": px4_custom_mode(4, 4),
             "AUTO.RTL": px4_custom_mode(4, 5), "AUTO.LAND": px4_custom_mode(4, 6),
             "OFFBOARD": px4_custom_mode(6), "STABILIZED": px4_custom_mode(7)}
MODES = {ARDUPILOT: ARDUCOPTER_MODES, PX4: PX4_MODES}
# The autopilot's own hold / land / return modes (``UavLink.action``).
ACTION_MODES = {ARDUPILOT: {"hold": "LOITER", "hold_nogps": "ALT_HOLD", "land": "LAND",
                            "rtl": "RTL"},
                PX4: {"hold": "AUTO.LOITER", "hold_nogps": "AUTO.LOITER", "land": "AUTO.LAND",
                      "rtl": "AUTO.RTL"}}

# SET_ATTITUDE_TARGET: body roll, pitch, yaw rates ignored; attitude and thrust used.
ATTITUDE_TYPE_MASK = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                      | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                      | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
# SET_POSITION_TARGET_LOCAL_NED: velocity and yaw used; position, acceleration, yaw rate ignored.
VELOCITY_TYPE_MASK = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)

# The streams asked for (message id -> Hz); the first two must arrive.
STREAMS_COMMON = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
                  mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 25.0,
                  mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
                  mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
                  mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
                  mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
                  mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 50.0,
                  # The altitude without an EKF origin (``ALTITUDE_SOURCES``).
                  mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 20.0,
                  mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: 20.0}
STREAMS = {ARDUPILOT: {**STREAMS_COMMON, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0},
           PX4: {**STREAMS_COMMON, mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 2.0}}
REQUIRED_STREAMS = ("ATTITUDE",)
# Asked for, but a vehicle without the hardware sends none: no mount, no rangefinder.
OPTIONAL_STREAMS = ("GIMBAL_DEVICE_ATTITUDE_STATUS", "DISTANCE_SENSOR")

# PX4's vertical-motion parameters and their defaults (PX4-Autopilot
# src/modules/mc_pos_control/: multicopter_altitude_mode_params.yaml MPC_ACC_UP_MAX 4,
# MPC_ACC_DOWN_MAX 3 m/s^2; multicopter_position_control_limits_params.yaml
# MPC_Z_VEL_MAX_UP 3, MPC_Z_VEL_MAX_DN 1.5 m/s; multicopter_position_control_params.yaml
# MPC_THR_HOVER 0.5): what the link assumes until the vehicle answers
# PARAM_REQUEST_READ, and what the simulated PX4 answers (``MavlinkUavLink._read_tuning``).
PX4_VERTICAL_DEFAULTS = {"MPC_ACC_UP_MAX": 4.0, "MPC_ACC_DOWN_MAX": 3.0,
                         "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
                         "MPC_THR_HOVER": 0.5}

# Where the altitude the link climbs to and holds comes from, in order of preference
# (``MavlinkUavLink(altitude_sources=...)``); module docstring, "Altitude".
ALTITUDE_SOURCES = ("LOCAL_POSITION_NED", "DISTANCE_SENSOR", "SCALED_PRESSURE")


def mav_name(enum: str, value: int) -> str:
    """The MAVLink name of an enum value (``MAV_RESULT``, ``MAV_CMD``...), or the number."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {value}"


def mode_name(autopilot: str, custom_mode: int) -> str:
    """The name of an autopilot's ``custom_mode`` ("GUIDED_NOGPS", "OFFBOARD"...)."""
    if autopilot == PX4:
        for name, v in PX4_MODES.items():
            if v == custom_mode:
                return name
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return f"PX4 mode {main}.{sub}"
    return mavutil.mode_mapping_acm.get(custom_mode, f"mode {custom_mode}")


# ------------------------------------------------------------------ frames (the only copy)

def ned_to_enu_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink (NED/FRD, yaw 0 = north, clockwise) Euler angles to ``ground.core.frames``
    (ENU/FLU, yaw 0 = east, counter-clockwise); rad.  Its own inverse."""
    return roll, -pitch, wrap_angle(0.5 * math.pi - yaw)


enu_to_ned_euler = ned_to_enu_euler


def ned_to_enu(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A NED vector (north, east, down) as ENU (east, north, up); its own inverse."""
    return y, x, -z


enu_to_ned = ned_to_enu


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX Euler angles (rad): q = q_z(yaw) q_y(pitch) q_x(roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quaternion_to_euler(q) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw; rad) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        raise ValueError("a zero quaternion has no attitude")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


# ------------------------------------------------------------------ altitude (pure)

def pressure_altitude(press_hpa: float) -> float:
    """Geopotential altitude (m) of a static pressure (hPa) in the 1976 standard
    atmosphere's troposphere: 44330.77 (1 - (p / 1013.25) ** 0.190263).  What
    ArduPilot's AP_Baro::get_altitude_difference computes (as the difference of two
    get_altitude_from_pressure(), AP_Baro_atmosphere.cpp) whenever
    AP_BARO_1976_STANDARD_ATMOSPHERE_ENABLED (SITL, and boards with a double EKF);
    boards without it use the same law with the ground temperature
    (get_altitude_difference_simple).  A day 15 K off the standard scales a height
    by 5 %."""
    return 44330.77 * (1.0 - (float(press_hpa) / 1013.25) ** 0.190263)


def baro_height(press_hpa: float, ground_hpa: float) -> float:
    """Height (m, up) of ``press_hpa`` above the point where ``ground_hpa`` was read."""
    return pressure_altitude(press_hpa) - pressure_altitude(ground_hpa)


def rangefinder_height(distance_m: float, roll: float, pitch: float) -> float:
    """Height (m) of a downward rangefinder's reading on a tilted airframe, over flat
    ground: the beam is along body down, so the vertical is d cos(roll) cos(pitch)."""
    return float(distance_m) * math.cos(roll) * math.cos(pitch)


def climb_rate_for(error: float, gain: float, accel: float, up: float, down: float,
                   accel_down: float | None = None) -> float:
    """Climb rate (m/s, up) for an altitude error (m, up): ArduPilot's own
    sqrt_controller (libraries/AP_Math/control.cpp): linear (``gain`` 1/s) within
    accel / gain**2 of the target, beyond it sqrt(2 accel (|e| - linear / 2)), the
    speed from which ``accel`` (m/s^2) stops at the target; then within -down..up.
    ``accel`` shapes a climb (error > 0) and ``accel_down`` (``accel`` when None) a
    descent, as PX4 picks MPC_ACC_UP_MAX or MPC_ACC_DOWN_MAX by the sign of the
    vertical velocity target (ManualVelocitySmoothingZ::updateTrajConstraints,
    FlightTaskAutoLineSmoothVel); ArduCopter has one WPNAV_ACCEL_Z for both.
    A purely linear law asks ArduCopter to brake harder than WPNAV_ACCEL_Z lets it
    (mode_guided.cpp angle_control_run hands the climb rate to
    set_pos_target_U_from_climb_rate_cm, shaped with get_accel_U_cmss()).  Measured
    on SITL (tools/sitl_check.py --gps-denied), a 5 m take-off in GUIDED_NOGPS peaked
    at 6.35 m with the linear law, 5.41 m with ``accel`` = WPNAV_ACCEL_Z and 5.02 m
    (95 % in 6.7 s) with half of it, the link's ``CLIMB_ACCEL_FACTOR``."""
    if error < 0.0 and accel_down is not None:
        accel = accel_down
    if accel > 0.0 and gain > 0.0:
        lin = accel / (gain * gain)
        if error > lin:
            v = math.sqrt(2.0 * accel * (error - 0.5 * lin))
        elif error < -lin:
            v = -math.sqrt(2.0 * accel * (-error - 0.5 * lin))
        else:
            v = gain * error
    else:
        v = gain * error
    return max(-down, min(up, v))


@dataclass(frozen=True)
class AltitudeReading:
    """The UAV's height (m above the take-off ground, up) and climb rate (m/s, up) at
    session time ``t`` (s), and the message it came from (``ALTITUDE_SOURCES``)."""

    t: float
    z: float
    vz: float
    source: str


# The fields of the state messages the link keeps, which must be finite to be used.
_STATE_FIELDS = {
    "ATTITUDE": ("roll", "pitch", "yaw"),
    "ATTITUDE_QUATERNION": ("q1", "q2", "q3", "q4"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
}


def _sane(msg: Any, kind: str) -> bool:
    vals = [getattr(msg, f) for f in _STATE_FIELDS[kind]]
    if not all(math.isfinite(v) for v in vals):
        return False
    if kind == "ATTITUDE_QUATERNION":
        return sum(v * v for v in vals) > 1e-6
    return True


# ------------------------------------------------------------------ errors, clock

class CommandRefused(LinkError):
    """The autopilot answered a command with something else than MAV_RESULT_ACCEPTED."""

    def __init__(self, message: str, result: int, command: int, text: str = ""):
        super().__init__(message)
        self.result = result
        self.command = command
        self.text = text    # the vehicle's STATUSTEXTs about it ("" when none came)


class _WallClock:
    """Session time for a link used alone (``agc uav status``): monotonic seconds;
    ``pump()`` waits up to 2 ms for the link's socket to have data."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self.fd: Any = None

    def now(self) -> float:
        return time.monotonic() - self._t0

    def pump(self) -> float:
        try:
            if self.fd is None:
                raise ValueError
            select.select([self.fd], [], [], 0.002)
        except (OSError, ValueError, TypeError):
            time.sleep(0.002)
        return self.now()


@dataclass
class _RateMeter:
    """Arrival rate of one message type on the session clock (EMA of the interval)."""

    last: float = math.nan
    interval: float = math.nan
    count: int = 0

    def hit(self, t: float) -> None:
        if math.isfinite(self.last) and t > self.last:
            dt = t - self.last
            self.interval = dt if not math.isfinite(self.interval) else \
                0.9 * self.interval + 0.1 * dt
        self.last = t
        self.count += 1

    @property
    def hz(self) -> float:
        return 1.0 / self.interval if math.isfinite(self.interval) and self.interval > 0 else 0.0


# ------------------------------------------------------------------ the link

class MavlinkUavLink(UavLink):
    """A MAVLink vehicle behind the ``UavLink`` interface; see the module docstring.

    ``connection``: a pymavlink connection string.  ``clock``: the session clock
    (``now()``, ``pump()`` -- the simulator's lockstep clock, or wall time when None).
    ``output``: "attitude" (SET_ATTITUDE_TARGET) or "velocity"
    (SET_POSITION_TARGET_LOCAL_NED).  ``gps_denied``: ArduCopter in GUIDED_NOGPS (the
    paper: the UAV is servoed by vision alone) instead of GUIDED with a position.
    ``altitude_gain`` (1/s): climb rate per metre of altitude error.
    """

    def __init__(self, connection: str, *, clock: Any = None, system_id: int = 255,
                 component_id: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
                 target_system: int | None = None, heartbeat_timeout_s: float = 5.0,
                 output: str = "attitude", gps_denied: bool = True,
                 command_timeout_s: float = 0.5, command_retries: int = 3,
                 stream_check_s: float = 3.0, stream_hz: float = 50.0,
                 altitude_gain: float = 1.0, history_s: float = 2.0,
                 heartbeat_period_s: float = 1.0, request_streams: bool = True,
                 timesync: bool = True,
                 altitude_sources: tuple[str, ...] | list[str] = ALTITUDE_SOURCES):
        super().__init__(history_s)
        if output not in OUTPUTS:
            raise LinkError(f"unknown UAV output {output!r}: use one of {', '.join(OUTPUTS)}")
        if not 1 <= int(system_id) <= 255:
            raise LinkError(f"the GCS system id must be 1..255, got {system_id}")
        self.connection = connection
        self.system_id = int(system_id)     # ours, as a GCS: what MAV_GCS_SYSID must name
        self.clock = clock if clock is not None else _WallClock()
        self.output = output
        self.gps_denied = bool(gps_denied)
        self.command_timeout_s = float(command_timeout_s)
        self.command_retries = max(1, int(command_retries))
        self.stream_period = 1.0 / float(stream_hz)
        self.altitude_gain = float(altitude_gain)
        bad = [x for x in altitude_sources if x not in ALTITUDE_SOURCES]
        if bad or not altitude_sources:
            raise LinkError(f"unknown altitude source {', '.join(bad) or '(none given)'}: use "
                            f"some of {', '.join(ALTITUDE_SOURCES)}, in order of preference")
        self.altitude_sources = tuple(altitude_sources)
        self._altitudes: dict[str, AltitudeReading] = {}
        self.ground_pressure_hpa: float | None = None
        self.pressure_hpa: float | None = None
        self._ground_window: list[tuple[float, float]] = []   # (t, hPa) while disarmed
        self._ground_frozen = False
        self.rangefinder_rejected = 0
        self.target_system = target_system
        self.target_component = mavlink.MAV_COMP_ID_AUTOPILOT1
        self.autopilot: str | None = None
        self.vehicle_type = 0
        self.base_mode = 0
        self.custom_mode = -1
        self.system_status = 0
        self.armed = False
        self.others: set[int] = set()
        self.rejected: dict[str, int] = {}  # samples dropped as not finite, by message
        self.time = LinkClock(enabled=timesync)
        self.rates: dict[str, _RateMeter] = {}
        self.statustexts: list[tuple[float, int, str]] = []
        self.acks: dict[int, Any] = {}
        self.params: dict[str, float] = {}
        self.ekf_flags: int | None = None
        self.gps_fix: int | None = None
        self.battery_pct: float | None = None
        self.battery_v: float | None = None
        self.home: Any = None
        self.global_pos: Any = None
        self.version: Any = None
        self._hb_t = -math.inf
        self._lock = threading.Lock()
        self._commanded_mode: int | None = None
        self._released = False
        self._takeoff_z: float | None = None
        self._last_sent: tuple[str, Any] | None = None
        self._last_sent_t = -math.inf
        self._z_int = 0.0
        self._z_int_t: float | None = None
        self.climb_up = 2.5       # WPNAV_SPEED_UP default, m/s (read from the vehicle)
        self.climb_down = 1.5     # WPNAV_SPEED_DN default, m/s
        self.climb_accel = 1.0    # WPNAV_ACCEL_Z default, m/s^2 (read from the vehicle)
        self.climb_accel_down = 1.0   # the same on ArduPilot; MPC_ACC_DOWN_MAX on PX4
        self.thrust_is_thrust = False
        self.hover_thrust = 0.5   # MPC_THR_HOVER default (read from the vehicle)
        self.tx: list[Any] | None = None  # a list here collects every message sent
        try:
            self.conn = mavutil.mavlink_connection(connection, source_system=int(system_id),
                                                   source_component=int(component_id),
                                                   dialect="ardupilotmega", autoreconnect=False)
        except Exception as exc:  # noqa: BLE001 - serial, socket and parse errors alike
            raise LinkError(f"cannot open the MAVLink connection {connection!r}: {exc}; "
                            "give a pymavlink connection string such as udpin:0.0.0.0:14550, "
                            "tcp:127.0.0.1:5760 or /dev/ttyACM0,57600") from exc
        if isinstance(self.clock, _WallClock):
            self.clock.fd = getattr(self.conn, "fd", None)
        self._stop = threading.Event()
        self._send_heartbeat()
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, args=(heartbeat_period_s,),
                                           name="agc-mavlink-heartbeat", daemon=True)
        self._hb_thread.start()
        try:
            self._wait_vehicle(heartbeat_timeout_s)
            if request_streams:
                self._setup_streams(stream_check_s)
        except BaseException:
            self.close()
            raise

    # -- sending ----------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        with self._lock:
            self.conn.mav.send(msg)
            if self.tx is not None:
                self.tx.append(msg)

    @property
    def tx_packets(self) -> int:
        """MAVLink packets sent so far (the simulator waits until its vehicle has them)."""
        with self._lock:
            return self.conn.mav.total_packets_sent

    @property
    def rx_packets(self) -> int:
        return self.conn.mav.total_packets_received

    def _send_heartbeat(self) -> None:
        self._send(self.conn.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  mavlink.MAV_STATE_ACTIVE))

    def _heartbeat_loop(self, period: float) -> None:
        while not self._stop.wait(period):
            try:
                self._send_heartbeat()
            except Exception:  # noqa: BLE001 - a closed socket ends the thread
                return

    def _now(self) -> float:
        return self.clock.now()

    def _pump(self, pump: Callable[[], float] | None) -> float:
        now = (pump or self.clock.pump)()
        self._read(now)
        self._keepalive(now)
        self._timesync_tick(now)
        return now

    # -- receiving --------------------------------------------------------------------
    def poll(self, now: float) -> int:
        n = self._read(now)
        self._timesync_tick(now)
        return n

    # -- time ---------------------------------------------------------------------------
    @property
    def clockmap(self) -> Any:
        """The clock map placing the vehicle's samples now (``clock_source`` says which)."""
        return self.time.active

    @property
    def clock_source(self) -> str:
        """"timesync", "arrival-time fit" or "none yet" (``ground.links.mavlink_time``)."""
        return self.time.source

    def _timesync_tick(self, now: float) -> None:
        if self.target_system is not None:
            self.time.tick(now, lambda ts1: self._send(self.conn.mav.timesync_encode(0, ts1)))

    def _timesync(self, msg: Any, now: float) -> None:
        if msg.tc1 == 0:
            # The vehicle asks (ArduPilot's send_timesync): answer as a peer would.
            self._send(self.conn.mav.timesync_encode(int(round(now * 1e9)), msg.ts1))
        else:
            self.time.answer(msg.tc1, msg.ts1, now)

    def receive_until(self, packets: int, now: float, timeout_s: float = 1.0) -> None:
        """Read until ``packets`` packets have arrived in total (wall ``timeout_s``):
        the lockstep simulator's way of making delivery deterministic."""
        deadline = time.monotonic() + timeout_s
        self._read(now)
        while self.conn.mav.total_packets_received < packets and time.monotonic() < deadline:
            fd = getattr(self.conn, "fd", None)
            if fd is not None:
                try:
                    select.select([fd], [], [], 0.002)
                except (OSError, ValueError):
                    time.sleep(0.0005)
            self._read(now)

    def _read(self, now: float) -> int:
        n = 0
        while True:
            try:
                msg = self.conn.recv_msg()
            except Exception as exc:  # noqa: BLE001
                raise LinkError(f"the MAVLink connection {self.connection!r} failed: {exc}") from exc
            if msg is None:
                return n
            n += self._handle(msg, now)

    def _handle(self, msg: Any, now: float) -> int:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return 0
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return 0
            if self.target_system is None:
                self.target_system = src
                self.target_component = msg.get_srcComponent()
            if src != self.target_system:
                self.others.add(src)
                return 0
            self.autopilot = AUTOPILOTS.get(msg.autopilot, f"autopilot {msg.autopilot}")
            self.vehicle_type = msg.type
            self.base_mode = msg.base_mode
            self.custom_mode = msg.custom_mode
            self.system_status = msg.system_status
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed and not self.armed:
                self._ground_frozen = True    # armed by us or by someone else
            elif self.armed and not armed:
                self._release_ground_pressure()
            self.armed = armed
            self._hb_t = now
            self._rate(kind, now)
            return 0
        if self.target_system is None or src != self.target_system:
            return 0
        if kind in _STATE_FIELDS and not _sane(msg, kind):
            # A vehicle can put NaN, infinities or a zero quaternion on the wire (a
            # sensor fault, a bad bridge): the session de-rotates and commands with these
            # values, so such a sample is dropped and counted, never kept.
            self.rejected[kind] = self.rejected.get(kind, 0) + 1
            self.counters["rejected"] = self.counters.get("rejected", 0) + 1
            return 0
        self._rate(kind, now)
        if kind == "ATTITUDE":
            t = self._stamp(msg.time_boot_ms, now)
            r, p, y = ned_to_enu_euler(msg.roll, msg.pitch, msg.yaw)
            self._push_attitude(AttitudeSample(t, r, p, y))
            return 1
        if kind == "ATTITUDE_QUATERNION":
            t = self._stamp(msg.time_boot_ms, now)
            r, p, y = ned_to_enu_euler(*quaternion_to_euler((msg.q1, msg.q2, msg.q3, msg.q4)))
            self._push_attitude(AttitudeSample(t, r, p, y))
            return 1
        if kind in ("GIMBAL_DEVICE_ATTITUDE_STATUS", "MOUNT_ORIENTATION"):
            return self._gimbal(kind, msg, now)
        if kind == "LOCAL_POSITION_NED":
            t = self._stamp(msg.time_boot_ms, now)
            x, y, z = ned_to_enu(msg.x, msg.y, msg.z)
            vx, vy, vz = ned_to_enu(msg.vx, msg.vy, msg.vz)
            self._push_position(PositionSample(t, x, y, z, vx, vy, vz), height=False)
            self._altitude_in(AltitudeReading(t, z, vz, kind))
            return 1
        if kind == "SCALED_PRESSURE":
            return self._pressure(msg, now)
        if kind == "DISTANCE_SENSOR":
            return self._rangefinder(msg, now)
        if kind == "TIMESYNC":
            self._timesync(msg, now)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg
        elif kind == "STATUSTEXT":
            self.statustexts.append((now, msg.severity, msg.text))
            del self.statustexts[:-20]
        elif kind == "SYS_STATUS":
            if msg.battery_remaining >= 0:
                self.battery_pct = float(msg.battery_remaining)
            if msg.voltage_battery != 0xFFFF:
                self.battery_v = msg.voltage_battery * 1e-3
        elif kind == "BATTERY_STATUS":
            if msg.battery_remaining >= 0:
                self.battery_pct = float(msg.battery_remaining)
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = msg.flags
        elif kind == "ESTIMATOR_STATUS":
            self.ekf_flags = msg.flags
        elif kind == "GPS_RAW_INT":
            self.gps_fix = msg.fix_type
        elif kind == "GLOBAL_POSITION_INT":
            self.global_pos = msg
        elif kind == "HOME_POSITION":
            self.home = msg
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = float(msg.param_value)
        elif kind == "AUTOPILOT_VERSION":
            self.version = msg
        return 0

    # -- altitude -----------------------------------------------------------------------
    GROUND_WINDOW_S = 1.0     # the ground pressure is the mean over this long before arming
    BARO_VZ_TAU_S = 0.3       # the baro climb rate's low-pass (s)

    def _pressure(self, msg: Any, now: float) -> int:
        """SCALED_PRESSURE: the ground reference while disarmed, a height once armed."""
        p = float(msg.press_abs)
        if not (math.isfinite(p) and 100.0 < p < 1200.0):
            self.rejected["SCALED_PRESSURE"] = self.rejected.get("SCALED_PRESSURE", 0) + 1
            return 0
        t = self._stamp(msg.time_boot_ms, now)
        self.pressure_hpa = p
        if not self._ground_frozen:
            w = self._ground_window
            w.append((t, p))
            while w and w[0][0] < t - self.GROUND_WINDOW_S:
                w.pop(0)
            self.ground_pressure_hpa = sum(v for _t, v in w) / len(w)
        if self.ground_pressure_hpa is None:
            return 0
        z = baro_height(p, self.ground_pressure_hpa)
        prev = self._altitudes.get("SCALED_PRESSURE")
        vz = 0.0
        if prev is not None and t > prev.t and t - prev.t < 1.0:
            # A first-order low-pass of the difference quotient (noise +-5 cm at 20 Hz
            # would otherwise be +-1 m/s).
            a = (t - prev.t) / (self.BARO_VZ_TAU_S + (t - prev.t))
            vz = prev.vz + a * ((z - prev.z) / (t - prev.t) - prev.vz)
        self._altitude_in(AltitudeReading(t, z, vz, "SCALED_PRESSURE"))
        return 1

    def _release_ground_pressure(self) -> None:
        """Disarmed: the next flight takes a new ground pressure (as ArduCopter does)."""
        self._ground_frozen = False
        self._ground_window.clear()

    def _rangefinder(self, msg: Any, now: float) -> int:
        """DISTANCE_SENSOR: a downward reading in range, tilt-corrected (module docstring)."""
        if msg.orientation != mavlink.MAV_SENSOR_ROTATION_PITCH_270:
            return 0
        d_cm = int(msg.current_distance)
        if not msg.min_distance <= d_cm <= msg.max_distance or msg.signal_quality == 1:
            self.rangefinder_rejected += 1
            return 0
        att = self.latest_attitude
        roll, pitch = (att.roll, att.pitch) if att is not None else (0.0, 0.0)
        t = self._stamp(msg.time_boot_ms, now)
        z = rangefinder_height(d_cm * 0.01, roll, pitch)
        prev = self._altitudes.get("DISTANCE_SENSOR")
        vz = (z - prev.z) / (t - prev.t) if prev is not None and 0.0 < t - prev.t < 0.5 else 0.0
        self._altitude_in(AltitudeReading(t, z, vz, "DISTANCE_SENSOR"))
        return 1

    def _altitude_in(self, r: AltitudeReading) -> None:
        """Keep a reading; it is also the link's height (``height_at``) when its source
        is the one in use (``fresh_altitude``), so the session's height never mixes two
        sources sample by sample -- it switches when the one in use goes stale."""
        self._altitudes[r.source] = r
        if self.fresh_altitude() is r:
            self._push_height(HeightSample(r.t, r.z, r.vz, r.source))

    def altitude_reading(self, source: str) -> AltitudeReading | None:
        """The latest reading of one source (fresh or not)."""
        return self._altitudes.get(source)

    def fresh_altitude(self) -> AltitudeReading | None:
        """The first of ``altitude_sources`` with a reading no older than ``STALE_S``
        (None when every one is stale or absent): an altitude loop closed on a stale
        altitude would climb or sink without end."""
        now = self._now()
        for src in self.altitude_sources:
            r = self._altitudes.get(src)
            if r is not None and now - r.t <= self.STALE_S:
                return r
        return None

    @property
    def altitude_source(self) -> str:
        """The message the altitude comes from now, or "none"."""
        r = self.fresh_altitude()
        return r.source if r is not None else "none"

    @property
    def latest_altitude(self) -> AltitudeReading | None:
        """The newest reading of any source (fresh or not)."""
        rs = [r for r in self._altitudes.values() if r.source in self.altitude_sources]
        return max(rs, key=lambda r: r.t) if rs else None

    def _gimbal(self, kind: str, msg: Any, now: float) -> int:
        """A gimbal report -> ``_push_gimbal`` (ENU/FLU, earth-frame roll and pitch)."""
        att = self.latest_attitude
        body_yaw = att.yaw if att is not None else 0.0
        if kind == "MOUNT_ORIENTATION":
            vals = (msg.roll, msg.pitch, msg.yaw)
            if not all(math.isfinite(v) for v in vals):
                self.rejected[kind] = self.rejected.get(kind, 0) + 1
                return 0
            r, p, y = (math.radians(v) for v in vals)   # degrees, earth frame
            roll, pitch, yaw = ned_to_enu_euler(r, p, y)
        else:
            q = [float(c) for c in msg.q]
            if not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 1e-6:
                self.rejected[kind] = self.rejected.get(kind, 0) + 1
                return 0
            r, p, y = quaternion_to_euler(q)
            f = msg.flags
            earth_yaw = bool(f & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME) or (
                bool(f & mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK)
                and not f & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
            roll, pitch, yaw = ned_to_enu_euler(r, p, y)
            if not earth_yaw:
                yaw = wrap_angle(body_yaw - y)   # body-frame yaw: clockwise from the nose
        self._push_gimbal(AttitudeSample(self._stamp(msg.time_boot_ms, now), roll, pitch, yaw))
        return 1

    def _rate(self, kind: str, now: float) -> None:
        meter = self.rates.get(kind)
        if meter is None:
            meter = self.rates[kind] = _RateMeter()
        meter.hit(now)

    def _stamp(self, time_boot_ms: int, now: float) -> float:
        return self.time.stamp(time_boot_ms * 1e-3, now)

    # -- opening ----------------------------------------------------------------------
    def _wait_vehicle(self, timeout_s: float) -> None:
        t0 = now = self._now()
        self._read(now)
        while self.autopilot is None:
            now = self._pump(None)
            if now - t0 > timeout_s:
                who = f" with system id {self.target_system}" if self.target_system else ""
                raise LinkError(f"no HEARTBEAT from a vehicle{who} on {self.connection} within "
                                f"{timeout_s:g} s: check the connection string, the port and "
                                "baud rate, and that the autopilot is powered and speaks MAVLink "
                                "on that port")

    def _setup_streams(self, check_s: float) -> None:
        for msg_id, hz in STREAMS.get(self.autopilot, STREAMS_COMMON).items():
            try:
                self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
            except CommandRefused:
                if mavlink.mavlink_map[msg_id].msgname in REQUIRED_STREAMS:
                    raise
        t0 = now = self._now()
        while True:
            missing = [k for k in REQUIRED_STREAMS if self.rates.get(k, _RateMeter()).count < 3]
            if not missing:
                return
            if now - t0 > check_s:
                raise LinkError(f"the vehicle on {self.connection} does not send "
                                f"{', '.join(missing)} although asked with "
                                "MAV_CMD_SET_MESSAGE_INTERVAL: check its stream settings "
                                "(ArduPilot SRn_* parameters, PX4 MAV_n_MODE)")
            now = self._pump(None)

    # -- commands -----------------------------------------------------------------------
    def latest_statustext(self, since: float = -math.inf) -> str:
        for t, _sev, text in reversed(self.statustexts):
            if t >= since:
                return text
        return ""

    #: How long a refusal waits for its STATUSTEXT after the COMMAND_ACK (s), and how
    #: long after the first text for more of them.
    REFUSAL_TEXT_WAIT_S = 0.3
    REFUSAL_TEXT_MORE_S = 0.05

    def _refusal_text(self, t_sent: float, pump: Callable[[], float] | None) -> str:
        """The STATUSTEXTs saying why a command was refused, joined with "; ".

        ArduPilot sends the reasons AFTER the COMMAND_ACK: GCS::send_textv
        (libraries/GCS_MAVLink/GCS_Common.cpp) only queues a text, which
        service_statustext() sends from the next update_send(), while
        handle_command_long() sends the ACK at once, so a refused arm's "Arm: ..."
        texts follow its ACK (tools/sitl_check.py measures the order on SITL).
        So the link keeps reading (and streaming) up to ``REFUSAL_TEXT_WAIT_S`` for
        the first text, then ``REFUSAL_TEXT_MORE_S`` for the ones sent with it."""
        t0 = now = self._now()
        first = None
        while True:
            texts = [x for t, _sev, x in self.statustexts if t >= t_sent]
            if texts and first is None:
                first = now
            if (first is not None and now - first >= self.REFUSAL_TEXT_MORE_S) or \
                    now - t0 >= self.REFUSAL_TEXT_WAIT_S:
                break
            now = self._pump(pump)
        texts = [x for t, _sev, x in self.statustexts if t >= t_sent]
        return "; ".join(dict.fromkeys(texts[-3:]))

    def command(self, cmd: int, *params: float, pump: Callable[[], float] | None = None,
                timeout_s: float | None = None, retries: int | None = None) -> int:
        """COMMAND_LONG ``cmd`` with up to 7 params; returns MAV_RESULT_ACCEPTED or raises.

        Raises ``CommandRefused`` (the result's name and the latest STATUSTEXT) or
        ``LinkError`` when no COMMAND_ACK came after every retry.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        timeout = self.command_timeout_s if timeout_s is None else timeout_s
        tries = self.command_retries if retries is None else retries
        t_sent = self._now()
        for attempt in range(tries):
            self.acks.pop(cmd, None)
            self._send(self.conn.mav.command_long_encode(self.target_system, self.target_component,
                                                         cmd, attempt, *p))
            t0 = now = self._now()
            while now - t0 <= timeout:
                now = self._pump(pump)
                ack = self.acks.pop(cmd, None)
                if ack is None:
                    continue
                if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    t0 = now
                    continue
                if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                    return ack.result
                text = self._refusal_text(t_sent, pump)
                raise CommandRefused(
                    f"the vehicle refused {mav_name('MAV_CMD', cmd)}: "
                    f"{mav_name('MAV_RESULT', ack.result)}"
                    + (f" ({text})" if text else " (it sent no STATUSTEXT saying why)"),
                    ack.result, cmd, text)
        raise LinkError(f"no COMMAND_ACK for {mav_name('MAV_CMD', cmd)} from the vehicle on "
                        f"{self.connection} after {tries} tries of {timeout:g} s")

    def read_param(self, name: str, pump: Callable[[], float] | None = None,
                   timeout_s: float = 0.5, retries: int = 3) -> float | None:
        """A parameter's value (PARAM_REQUEST_READ -> PARAM_VALUE), None if unanswered."""
        self.params.pop(name, None)
        for _ in range(retries):
            self._send(self.conn.mav.param_request_read_encode(
                self.target_system, self.target_component, name.encode(), -1))
            t0 = now = self._now()
            while now - t0 <= timeout_s:
                now = self._pump(pump)
                if name in self.params:
                    return self.params[name]
        return None

    def mode_number(self, name: str) -> int:
        modes = MODES.get(self.autopilot or "", {})
        if name not in modes:
            raise LinkError(f"{self.autopilot} has no mode {name!r} here: use one of "
                            f"{', '.join(modes)}")
        return modes[name]

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot or "", self.custom_mode) if self.custom_mode >= 0 else "?"

    def set_mode(self, name: str, pump: Callable[[], float] | None = None,
                 confirm_s: float = 2.0) -> None:
        """Change the flight mode by name; confirmed by the vehicle's HEARTBEAT."""
        custom = self.mode_number(name)
        if self.autopilot == PX4:
            main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
            params = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        else:
            params = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)
        try:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, *params, pump=pump)
        except CommandRefused as exc:
            raise CommandRefused(f"the vehicle refused the mode {name}: "
                                 f"{mav_name('MAV_RESULT', exc.result)}"
                                 + (f" ({exc.text})" if exc.text else ""),
                                 exc.result, exc.command, exc.text) from None
        t0 = now = self._now()
        while self.custom_mode != custom:
            now = self._pump(pump)
            if now - t0 > confirm_s:
                raise LinkError(f"the vehicle accepted the mode {name} but its HEARTBEAT still "
                                f"says {self.mode} after {confirm_s:g} s")
        self._commanded_mode = custom

    def arm(self, pump: Callable[[], float] | None = None) -> None:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1); refusals carry the "Arm: ..." text.

        The ground pressure (the baro altitude's zero) is frozen as the command goes
        out, before the motors spin up, and let go again if the arming is refused."""
        self._ground_frozen = True
        try:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, pump=pump)
        except BaseException:
            if not self.armed:
                self._release_ground_pressure()
            raise
        t0 = now = self._now()
        while not self.armed:
            now = self._pump(pump)
            if now - t0 > 2.0:
                raise LinkError("the vehicle accepted the arm command but does not report "
                                "itself armed")

    # -- flight -------------------------------------------------------------------------
    def _read_tuning(self, pump) -> None:
        """The vehicle's own limits for the climb law (``climb_rate_for``), read with
        PARAM_REQUEST_READ; an unanswered or non-positive one keeps its default.

        ArduCopter: WPNAV_SPEED_UP / _DN (cm/s) scale the climb-rate thrust and bound
        the climb, WPNAV_ACCEL_Z (cm/s/s) shapes it both ways, GUID_OPTIONS bit 3 says
        the thrust is real thrust.  PX4 (``PX4_VERTICAL_DEFAULTS`` has the files):
        MPC_Z_VEL_MAX_UP / _DN (m/s) are "absolute maximum for all climb rate
        controlled modes" -- PositionControl::_positionControl constrains the vertical
        velocity target to them, in OFFBOARD too; MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX
        (m/s^2) are the accelerations PX4's own trajectory generators plan a climb and
        a descent with (ManualVelocitySmoothingZ, FlightTaskAutoLineSmoothVel pick one
        by the sign of the velocity target).  In OFFBOARD no flight task shapes our
        setpoints (MulticopterPositionControl takes trajectory_setpoint as sent), so
        the link plans with them itself: the same law as for ArduCopter, braking at
        ``CLIMB_ACCEL_FACTOR`` of them.  MPC_THR_HOVER (norm) is the thrust the
        ground-side vertical loop centres on; with MPC_USE_HTE 1 PX4 flies on its own
        hover-thrust estimate, which MAVLink does not report, so the loop's integrator
        takes up the difference."""
        def positive(name: str) -> float | None:
            v = self.read_param(name, pump)
            return v if v is not None and math.isfinite(v) and v > 0.0 else None

        if self.autopilot == ARDUPILOT:
            opts = self.read_param("GUID_OPTIONS", pump)
            self.thrust_is_thrust = bool(int(opts or 0) & 8)  # bit 3: SetAttitudeTarget_ThrustAsThrust
            up = positive("WPNAV_SPEED_UP")
            dn = positive("WPNAV_SPEED_DN")
            acc = positive("WPNAV_ACCEL_Z")
            if acc:
                self.climb_accel = self.climb_accel_down = acc * 0.01   # cm/s/s
            if up:
                self.climb_up = up * 0.01   # cm/s
            if dn:
                self.climb_down = dn * 0.01
        else:
            self.thrust_is_thrust = True    # PX4 takes a normalised collective thrust
            got = {k: positive(k) for k in PX4_VERTICAL_DEFAULTS}
            v = {k: got[k] or d for k, d in PX4_VERTICAL_DEFAULTS.items()}
            self.climb_accel, self.climb_accel_down = v["MPC_ACC_UP_MAX"], v["MPC_ACC_DOWN_MAX"]
            self.climb_up, self.climb_down = v["MPC_Z_VEL_MAX_UP"], v["MPC_Z_VEL_MAX_DN"]
            hover = v["MPC_THR_HOVER"]
            if 0.05 < hover < 0.95:
                self.hover_thrust = hover

    def start_flight(self, t: float, altitude: float, pump: Any = None) -> None:
        """Modes, arming and take-off for this autopilot (module docstring)."""
        if self.autopilot not in (ARDUPILOT, PX4):
            raise LinkError(f"the vehicle on {self.connection} runs {self.autopilot}: agc flies "
                            "ArduPilot (Copter) and PX4 only")
        self._released = False
        self._read_tuning(pump)
        t0 = now = self._now()
        while self.fresh_altitude() is None:
            # The altitude loop needs one of ``altitude_sources``: without any the
            # link could not climb to ``altitude`` or hold it.
            now = self._pump(pump)
            if now - t0 > self.POSITION_WAIT_S:
                raise LinkError(self._no_altitude_text())
        alt = self.fresh_altitude()
        z0 = alt.z if alt is not None else 0.0
        yaw = self.latest_attitude.yaw if self.latest_attitude else 0.0
        if self.autopilot == PX4:
            # The setpoint stream first: PX4 enters OFFBOARD only after > 1 s of it.
            self._last_sent = ("hold", (yaw, z0))
            t0 = now = self._now()
            while now - t0 < 1.3:
                now = self._pump(pump)
            self.set_mode("OFFBOARD", pump)
            self.arm(pump)
            return
        if self.output == "attitude" and self.gps_denied:
            self._last_sent = ("hold", (yaw, z0))
            self.set_mode("GUIDED_NOGPS", pump)
            self.arm(pump)
            return
        t0 = now = self._now()
        while self.ekf_flags is None or not self.ekf_flags & mavlink.EKF_POS_HORIZ_ABS:
            now = self._pump(pump)
            if now - t0 > 30.0:
                raise LinkError("the vehicle's EKF reports no horizontal position after 30 s: "
                                "GUIDED needs one (GPS, optical flow); fly GPS-denied with the "
                                "attitude output instead")
        self.set_mode("GUIDED", pump)
        self.arm(pump)
        self._last_sent = None
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     float(altitude), pump=pump)
        self._takeoff_z = 0.9 * float(altitude)

    def _no_altitude_text(self) -> str:
        why = {"LOCAL_POSITION_NED": "no LOCAL_POSITION_NED (ArduPilot sends it only once its "
                                     "EKF has an origin: a GPS fix, or SET_GPS_GLOBAL_ORIGIN)",
               "DISTANCE_SENSOR": "no downward DISTANCE_SENSOR in range (RNGFND1_ORIENT 25)",
               "SCALED_PRESSURE": "no SCALED_PRESSURE" + (
                   "" if self.pressure_hpa is None else
                   " reference (the link opened on a vehicle already armed: land, disarm "
                   "and start again so it reads the ground pressure)")}
        return (f"the vehicle on {self.connection} reports no altitude the link could climb "
                f"to or hold, after {self.POSITION_WAIT_S:g} s: "
                + "; ".join(why[s] for s in self.altitude_sources)
                + "; agc uav status shows the altitude source")

    def action(self, name: str, t: float, pump: Any = None) -> None:
        if name not in ACTIONS:
            raise LinkError(f"unknown UAV action {name!r}: use one of {', '.join(ACTIONS)}")
        key = "hold_nogps" if name == "hold" and self.gps_denied and self.output == "attitude" \
            else name
        self._released = True
        self._last_sent = None
        self.set_mode(ACTION_MODES[self.autopilot or ARDUPILOT][key], pump)

    def release(self) -> None:
        """Stop sending targets (a pilot took over): the vehicle is theirs."""
        self._released = True
        self._last_sent = None

    def health(self, now: float) -> UavHealth:
        in_mode = self._commanded_mode is None or self.custom_mode == self._commanded_mode
        return UavHealth(heartbeat_age_s=now - self._hb_t, in_commanded_mode=in_mode,
                         mode=self.mode, armed=self.armed, battery_pct=self.battery_pct,
                         text=self.latest_statustext())

    # -- targets ------------------------------------------------------------------------
    def _boot_ms(self) -> int:
        return int(self._now() * 1000.0) & 0xFFFFFFFF

    STALE_S = 0.5
    #: The share of WPNAV_ACCEL_Z (PX4: MPC_ACC_UP_MAX / _DOWN_MAX) the climb law plans
    #: to brake with (the vehicle's own jerk limit and lag need the rest;
    #: ``climb_rate_for`` has the SITL figures, measured on ArduCopter only).
    CLIMB_ACCEL_FACTOR = 0.5
    #: The ground-side vertical velocity loop's gains when the link sends real thrust:
    #: PX4's own MPC_Z_VEL_P_ACC / MPC_Z_VEL_I_ACC defaults (multicopter_position_
    #: control_gain_params.yaml), and the acceleration it may ask for either way (m/s^2).
    VZ_GAIN = 4.0
    VZ_INT_GAIN = 2.0   # PX4's MPC_Z_VEL_I_ACC default (m/s^2 per m of velocity integral)
    ACCEL_LIMIT = 4.0
    POSITION_WAIT_S = 5.0

    def _altitude_climb(self, z_d: float, pos: AltitudeReading | None = None) -> float:
        """Climb rate (m/s, up) toward z_d from the reported altitude (``pos``, else the
        fresh one), within the vehicle's limits (0, hold, without a fresh altitude):
        the one climb law of both autopilots and both outputs."""
        pos = self.fresh_altitude() if pos is None else pos
        if pos is None:
            return 0.0
        f = self.CLIMB_ACCEL_FACTOR
        return climb_rate_for(z_d - pos.z, self.altitude_gain, self.climb_accel * f,
                              self.climb_up, self.climb_down, self.climb_accel_down * f)

    def _thrust(self, roll: float, pitch: float, z_d: float) -> float:
        """SET_ATTITUDE_TARGET.thrust for altitude z_d (m): climb-rate semantics for
        ArduCopter by default, or a normalised thrust (PX4) from a ground-side cascade
        shaped as PX4's PositionControl (PositionControl.cpp _positionControl,
        _velocityControl, _accelerationControl): the climb law's velocity target,
        ``VZ_GAIN`` and ``VZ_INT_GAIN`` on the velocity error (the integral held while
        the acceleration saturates, as _velocityControl's anti-windup does), thrust =
        MPC_THR_HOVER (1 + a / g) / (cos roll cos pitch)."""
        if not self.thrust_is_thrust:
            climb = self._altitude_climb(z_d)
            if climb >= 0.0:
                return 0.5 + 0.5 * climb / self.climb_up
            return 0.5 + 0.5 * climb / self.climb_down
        pos = self.fresh_altitude()
        now = self._now()
        if pos is None:
            # No fresh altitude: hover thrust when flying, nothing on the ground.
            last = self.latest_altitude
            return self.hover_thrust if self.armed and last is not None and last.z > 0.05 \
                else 0.0
        vz_d = self._altitude_climb(z_d, pos)
        ev = vz_d - pos.vz
        # The target's own rate of change as the vehicle moves (the climb law's slope
        # times the climb rate): the feed-forward PX4 gets from its trajectory.
        h = 0.01
        slope = (self._altitude_climb(z_d + h, pos) - self._altitude_climb(z_d - h, pos)) / (2 * h)
        a_raw = self.VZ_GAIN * ev + self._z_int - slope * pos.vz
        az = max(-self.ACCEL_LIMIT, min(self.ACCEL_LIMIT, a_raw))
        if self._z_int_t is not None and self.armed and pos.z > 0.05 and \
                not (a_raw != az and ev * a_raw > 0.0):
            # PX4's anti-windup: no integration while saturated in the error's direction
            # (else a long climb at the acceleration limit winds it up and overshoots).
            dt = min(0.1, max(0.0, now - self._z_int_t))
            self._z_int = max(-3.0, min(3.0, self._z_int + self.VZ_INT_GAIN * ev * dt))
        self._z_int_t = now
        tilt = max(0.5, math.cos(roll) * math.cos(pitch))
        return max(0.0, min(1.0, self.hover_thrust * (1.0 + az / 9.81) / tilt))

    def _suppressed(self) -> bool:
        if self._released:
            return True
        if self._takeoff_z is not None:
            pos = self.fresh_altitude()
            if pos is None or pos.z < self._takeoff_z:
                return True  # a target now would end ArduCopter's NAV_TAKEOFF
            self._takeoff_z = None
        return False

    def _emit_attitude(self, roll: float, pitch: float, yaw: float, z: float) -> None:
        r, p, y = enu_to_ned_euler(roll, pitch, yaw)
        self._send(self.conn.mav.set_attitude_target_encode(
            self._boot_ms(), self.target_system, self.target_component, ATTITUDE_TYPE_MASK,
            euler_to_quaternion(r, p, y), 0.0, 0.0, 0.0, self._thrust(roll, pitch, z)))

    def _emit_velocity(self, vx: float, vy: float, yaw: float, z: float) -> None:
        vn, ve, _ = enu_to_ned(vx, vy, 0.0)
        vd = -self._altitude_climb(z)
        _, _, yaw_ned = enu_to_ned_euler(0.0, 0.0, yaw)
        self._send(self.conn.mav.set_position_target_local_ned_encode(
            self._boot_ms(), self.target_system, self.target_component,
            mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_TYPE_MASK, 0.0, 0.0, 0.0, vn, ve, vd,
            0.0, 0.0, 0.0, yaw_ned, 0.0))

    def _emit(self, kind: str, args: Any) -> None:
        if kind == "hold":  # level at the given altitude, zero velocity
            yaw, z = args
            if self.output == "velocity":
                self._emit_velocity(0.0, 0.0, yaw, z)
            else:
                self._emit_attitude(0.0, 0.0, yaw, z)
        elif kind == "attitude":
            self._emit_attitude(*args)
        else:
            self._emit_velocity(*args)
        self._last_sent = (kind, args)
        self._last_sent_t = self._now()

    def _keepalive(self, now: float) -> None:
        """Repeat the last target while a command waits: no gap reaches GUID_TIMEOUT or
        COM_OF_LOSS_T."""
        if self._last_sent is not None and not self._suppressed() and \
                now - self._last_sent_t >= self.stream_period - 1e-9:
            self._emit(*self._last_sent)

    def _send_target(self, target: AttitudeTarget) -> None:
        if self._suppressed():
            return
        if self.output == "velocity":
            # The session's attitude law on a velocity vehicle: hold level, zero velocity.
            self._emit("velocity", (0.0, 0.0, target.yaw, target.z))
            return
        self._emit("attitude", (target.roll, target.pitch, target.yaw, target.z))

    def _send_velocity(self, target: VelocityTarget) -> None:
        if self._suppressed():
            return
        self._emit("velocity", (target.vx, target.vy, target.yaw, target.z))

    def close(self) -> None:
        self._stop.set()
        t = getattr(self, "_hb_thread", None)
        if t is not None and t.is_alive() and t is not threading.current_thread():
            t.join(timeout=2.0)
        conn = getattr(self, "conn", None)
        if conn is not None:
            with self._lock:
                try:
                    conn.close()
                except Exception:  # noqa: BLE001
                    pass
