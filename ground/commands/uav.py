"""``agc uav status CONN`` and ``agc uav monitor CONN``: look at a MAVLink vehicle.

CONN is a pymavlink connection string (``udpin:0.0.0.0:14550``, ``udpout:HOST:PORT``,
``tcp:127.0.0.1:5760``, ``/dev/ttyACM0,57600``).  Both commands only read: they ask for
the streams (MAV_CMD_SET_MESSAGE_INTERVAL) and AUTOPILOT_VERSION, never change a mode
or arm.  Angles are shown in degrees in ``ground.core.frames`` conventions (ENU, yaw
counter-clockwise from east), positions in m (ENU, from the EKF origin).
"""

from __future__ import annotations

import json
import math
import re
import sys
import time

import click

_CONN_RE = re.compile(r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):[^:\s]+:\d{1,5}$|^[^:\s]+(,\d+)?$")


class MavlinkConnection(click.ParamType):
    """A pymavlink connection string, checked for its form before anything is opened."""

    name = "CONN"

    def __init__(self, listen_only: bool = False):
        self.listen_only = listen_only

    def convert(self, value, param, ctx):
        v = str(value).strip()
        if self.listen_only and not re.match(r"^(udpin|tcpin):[^:\s]+:\d{1,5}$", v):
            self.fail(f"{v!r} is not a listening endpoint: give udpin:HOST:PORT or "
                      "tcpin:HOST:PORT (e.g. udpin:127.0.0.1:14560)", param, ctx)
        if not _CONN_RE.match(v):
            self.fail(f"{v!r} is not a pymavlink connection string: use e.g. "
                      "udpin:0.0.0.0:14550, udpout:127.0.0.1:14560, tcp:127.0.0.1:5760 or "
                      "/dev/ttyACM0,57600", param, ctx)
        return v


def _version(v) -> str:
    if v is None:
        return "n/a"
    sw = v.flight_sw_version
    return f"{(sw >> 24) & 0xFF}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF}"


def status_of(link) -> dict:
    """The vehicle's state as one dict (the fields ``agc uav status`` prints)."""
    from ground.links.mavlink import mav_name, mavlink

    ekf = link.ekf_flags
    att = link.latest_attitude
    pos = link.latest_position
    alt = link.fresh_altitude()
    return {
        "connection": link.connection, "system_id": link.target_system,
        "autopilot": link.autopilot, "version": _version(link.version),
        "vehicle_type": mav_name("MAV_TYPE", link.vehicle_type), "mode": link.mode,
        "armed": link.armed,
        "gps_fix": mav_name("GPS_FIX_TYPE", link.gps_fix) if link.gps_fix is not None else None,
        "ekf_position_ok": bool(ekf & mavlink.EKF_POS_HORIZ_ABS) if ekf is not None else None,
        "ekf_flags": ekf,
        "battery_pct": link.battery_pct, "battery_v": link.battery_v,
        "attitude_deg": [round(math.degrees(a), 2) for a in (att.roll, att.pitch, att.yaw)]
        if att else None,
        "position_m": [round(c, 3) for c in (pos.x, pos.y, pos.z)] if pos else None,
        "altitude_source": link.altitude_source,
        "altitude_m": round(alt.z, 3) if alt is not None else None,
        "ground_pressure_hpa": round(link.ground_pressure_hpa, 2)
        if link.ground_pressure_hpa is not None else None,
        "stream_hz": {k: round(m.hz, 1) for k, m in sorted(link.rates.items())
                      if m.count >= 3 and k not in ("COMMAND_ACK", "PARAM_VALUE", "STATUSTEXT")},
        "clock_source": link.clock_source,
        "timesync_rtt_ms": round(link.time.timesync.rtt_min_s * 1e3, 2)
        if link.time.timesync.ready else None,
        "timesync_answered": f"{link.time.answered}/{link.time.sent}",
        "other_systems": sorted(link.others),
        "statustext": link.latest_statustext(),
    }


def _clock_row(st: dict) -> str:
    """How the vehicle's time_boot_ms is mapped onto this station's clock."""
    if st["clock_source"] == "timesync":
        return (f"TIMESYNC ({st['timesync_answered']} answered, best round trip "
                f"{st['timesync_rtt_ms']:g} ms)")
    return (f"{st['clock_source']} (TIMESYNC unanswered: {st['timesync_answered']}; a delay "
            "every message shares is not seen)")


def _altitude_row(st: dict) -> str:
    """Where the link's altitude comes from (``ground.links.mavlink``, "Altitude")."""
    src = st["altitude_source"]
    if src == "none":
        return ("none: no LOCAL_POSITION_NED (no EKF origin), no downward DISTANCE_SENSOR "
                "in range, no SCALED_PRESSURE -- the link could not take off")
    what = {"LOCAL_POSITION_NED": "the EKF's height above its origin",
            "DISTANCE_SENSOR": "downward rangefinder, tilt-corrected",
            "SCALED_PRESSURE": f"barometer above {st['ground_pressure_hpa']} hPa, the ground "
                               "pressure before arming"}[src]
    return f"{st['altitude_m']:.2f} m from {src} ({what})"


def _open(conn: str, timeout: float, system_id: int | None):
    from ground.links.mavlink import MavlinkUavLink, mavlink

    link = MavlinkUavLink(conn, heartbeat_timeout_s=timeout, target_system=system_id)
    try:
        link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    except Exception:  # noqa: BLE001 - an old autopilot without it: the version stays n/a
        pass
    return link


def _gather(link, seconds: float) -> None:
    t_end = link.clock.now() + seconds
    while link.clock.now() < t_end:
        link.poll(link.clock.pump())


@click.group()
def uav() -> None:
    """Look at a MAVLink vehicle (ArduPilot or PX4) without flying it."""


_timeout = click.option("--timeout", type=click.FloatRange(min=0.1), default=5.0, show_default=True,
                        help="Seconds to wait for the vehicle's HEARTBEAT.")
_sysid = click.option("--system-id", "system_id", type=click.IntRange(1, 255), default=None,
                      help="The vehicle's MAVLink system id when several talk (default: the first).")


@uav.command()
@click.argument("conn", type=MavlinkConnection())
@_timeout
@_sysid
@click.option("--listen", "listen_s", type=click.FloatRange(min=0.5), default=2.0,
              show_default=True, help="Seconds of streams to measure their rates over.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object as the last line.")
def status(conn: str, timeout: float, system_id: int | None, listen_s: float, as_json: bool) -> None:
    """Autopilot, version, mode, armed, GPS fix, EKF, battery and stream rates of CONN."""
    link = _open(conn, timeout, system_id)
    try:
        _gather(link, listen_s)
        st = status_of(link)
    finally:
        link.close()
    bat = (f"{st['battery_pct']:.0f} %" if st["battery_pct"] is not None else "n/a") + \
        (f" ({st['battery_v']:.2f} V)" if st["battery_v"] is not None else "")
    rows = [("vehicle", f"system {st['system_id']} on {conn}: {st['autopilot']} "
                        f"{st['version']}, {st['vehicle_type']}"),
            ("mode", f"{st['mode']}, {'ARMED' if st['armed'] else 'disarmed'}"),
            ("GPS fix", st["gps_fix"] or "n/a"),
            ("EKF position", {True: "ok", False: "NOT ok", None: "n/a"}[st["ekf_position_ok"]]),
            ("battery", bat),
            ("altitude", _altitude_row(st)),
            ("clock", _clock_row(st)),
            ("streams", ", ".join(f"{k} {v:g} Hz" for k, v in st["stream_hz"].items()) or "none")]
    if st["other_systems"]:
        rows.append(("also talking", ", ".join(map(str, st["other_systems"]))))
    if st["statustext"]:
        rows.append(("last text", st["statustext"]))
    for k, v in rows:
        click.echo(f"{k:<14}{v}")
    if as_json:
        click.echo(json.dumps(st))


@uav.command()
@click.argument("conn", type=MavlinkConnection())
@_timeout
@_sysid
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@click.option("--hz", type=click.FloatRange(min=0.5, max=20.0), default=5.0, show_default=True,
              help="Lines per second.")
def monitor(conn: str, timeout: float, system_id: int | None, duration: float | None,
            hz: float) -> None:
    """A live line of attitude (deg, ENU), position (m, ENU), mode and link rates."""
    link = _open(conn, timeout, system_id)
    tty = sys.stdout.isatty()
    t0 = time.monotonic()
    try:
        while duration is None or time.monotonic() - t0 < duration:
            _gather(link, 1.0 / hz)
            att, pos = link.latest_attitude, link.latest_position
            a = "att n/a" if att is None else \
                "roll {:6.1f} pitch {:6.1f} yaw {:6.1f}".format(*(math.degrees(v) for v in (att.roll, att.pitch, att.yaw)))
            alt = link.fresh_altitude()
            p = "pos n/a" if pos is None else f"x {pos.x:7.2f} y {pos.y:7.2f} z {pos.z:6.2f}"
            if pos is None and alt is not None:
                p += f" alt {alt.z:6.2f} ({alt.source})"
            r = link.rates
            hz_att = r["ATTITUDE"].hz if "ATTITUDE" in r else 0.0
            hz_pos = r["LOCAL_POSITION_NED"].hz if "LOCAL_POSITION_NED" in r else 0.0
            line = (f"{time.monotonic() - t0:6.1f} s  {link.mode:<12} "
                    f"{'ARMED' if link.armed else 'disarmed':<8} {a}  {p}  "
                    f"ATT {hz_att:4.0f} Hz POS {hz_pos:4.0f} Hz  "
                    f"hb {link.health(link.clock.now()).heartbeat_age_s:4.1f} s ago")
            click.echo(("\r" + line) if tty else line, nl=not tty)
    except KeyboardInterrupt:
        pass
    finally:
        if tty:
            click.echo("")
        link.close()
