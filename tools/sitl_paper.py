#!/usr/bin/env python3
"""Fly the paper's closed loop with the real ArduCopter flight code (SITL) as the UAV.

``agc sim --uav-link mavlink`` flies the project's own simulated MAVLink vehicle;
``tools/sitl_check.py`` checks single link behaviours against ArduPilot's SITL.  This
script runs the whole session against SITL, end to end: ``ground.mission.session.Session``
through ``ground.sim.rig.run_simulation`` -- the real UGV firmware in the unix
MicroPython port, the rendered UAV camera and the colour tracker, the session's 50 Hz
loop -- in real time (SITL runs at wall-clock speed), with ``MavlinkUavLink`` flying
SITL over TCP, and the UAV camera rendered from SITL's own airframe
(``ground.sim.sitl_uav.SitlUav``: SIM_STATE, the physics model's truth, on SITL's
second serial port).  The scenario is moved so that the UAV's take-off point is SITL's
home (``shifted_scenario``); SITL's start heading is set to the scenario's yaw
(SIM_OPOS_HDG), so the UGV starts where the scenario puts it relative to the UAV, in
the camera's view once the UAV is up.

It is NOT part of the CI suite (CI has no SITL binary).  Running (SITL is started and
stopped by the script, each pass in a folder of its own, as tools/sitl_check.py does)::

    unshare -n python tools/sitl_paper.py \\
        --arducopter ARDUPILOT/build/sitl/bin/arducopter \\
        --defaults ARDUPILOT/Tools/autotest/default_params/copter.parm \\
        [--scenario paper|short] [--gps on|off|both] [--out DIR] [--json FILE]

``unshare -n``: SITL listens on every address, so it only runs in a network namespace
with loopback alone (``tools/sitl_check.start_sitl`` refuses otherwise).

Passes: ``--gps on`` (default): GUIDED, arm, NAV_TAKEOFF to the hover altitude, then
the paper's attitude law as SET_ATTITUDE_TARGET in GUIDED (climb-rate thrust).
``--gps off``: SITL without a GPS driver (``sitl_check.GPS_DENIED_PARAMS``: GPS1_TYPE
0 and SITL's rangefinder, as ``tools/sitl_check.py --gps-denied`` runs it) in
GUIDED_NOGPS, the link's altitude from the barometer.  After each SITL pass the same
session runs against the project's simulated ArduCopter (``--no-reference`` skips it),
same moved scenario, seed and link settings, as fast as the machine goes.

Figures, each measured outside the session's own counters where it can be:

* from the record (``ground.infra.record.record_metrics``) against the rig's truth,
  i.e. SITL's SIM_STATE pose and the simulated UGV: fraction of frames with the UGV in
  view, settled image offset RMS, waypoints reached, the true UGV axle-point distance
  to each waypoint when it was declared reached;
* on the wire: a TCP relay between the link and SITL (``WireTap``) stamps every
  MAVLink packet the link sends as it passes: SET_ATTITUDE_TARGET rate and gaps
  after take-off, from the first target to the end of the session;
* SITL against our simulated vehicle: take-off time (phase events), the EKF's
  position error (the link's /uav/pose against SIM_STATE truth), the attitude
  response (the session's roll/pitch command against SIM_STATE roll/pitch: lag of the
  best cross-correlation and gain), the yaw it settled to.

Prints a table and, last, one JSON line with every figure.

Measured here (ArduCopter 4.7.0-dev SITL, default copter.parm, 2 shared cores), what
SITL does differently from the project's simulated ArduCopter:

* it is ready to arm 42 s after boot with GPS (23 s without): the pre-arm checks and
  the EKF origin; our vehicle at once.  NAV_TAKEOFF to 3 m: 6.0-6.5 s to the session's
  95 % (ours 2.5 s).
* its attitude follows SET_ATTITUDE_TARGET through its input shaping
  (AC_AttitudeControl::input_quaternion -> input_shaping_angle, ATC_INPUT_TC 0.15 s
  "Medium", with the angle-acceleration limits): over the servo law's commands a
  gain of 0.5-0.7 at a 0.12 s lag, against 0.95 at 0.12 s for ours (the quadcopter's
  inner loop at 15 rad/s).
* its clock (time_boot_ms) runs unevenly against the wall clock when the machine is
  loaded (+2000..+5800 ppm for 10 s after the rig starts, as SITL catches up), and the
  link's clock map then placed ATTITUDE samples up to 97 ms before they arrived on
  loopback: the de-rotation then uses the attitude of 40-85 ms later, the UAV's own
  tilt leaks into the UGV's measured offset, and the servo law oscillates at ~4 Hz
  (settled offset 0.5 m, or the UGV lost).  With the map right (its timeline within
  +-15 ms of SIM_STATE) the paper run completes.
* yaw holds within 1-4 deg of the target (ours 0.1 deg); EKF position within 2-6 cm of
  SIM_STATE.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import select
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import sitl_check  # noqa: E402  (tools/: start_sitl, the SITL process)
from ground.sim.sitl_uav import SitlUav, shifted_scenario  # noqa: E402

try:
    from pymavlink import mavutil  # noqa: E402
except ImportError:  # pragma: no cover
    sys.exit("pymavlink is needed: pip install -e . in the repository")

SITL_CONN = "tcp:127.0.0.1:5760"    # SERIAL0: the link (through the relay)
TRUTH_CONN = "tcp:127.0.0.1:5762"   # SERIAL1: SIM_STATE
PREARM_OK = 0x10000000              # MAV_SYS_STATUS_PREARM_CHECK


class WireTap:
    """A TCP relay on 127.0.0.1 (``port``) to SITL's ``upstream`` port: every MAVLink
    packet from the client (the link) is parsed as it passes and kept as
    (time.monotonic(), message), so rates and gaps are measured on the wire."""

    def __init__(self, upstream: tuple[str, int]):
        self.upstream = upstream
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.sent: list[tuple[float, object]] = []
        self._mav = mavutil.mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sitl-wiretap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                cli, _ = self.srv.accept()
            except socket.timeout:
                continue
            up = socket.create_connection(self.upstream)
            for s in (cli, up):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._pump(cli, up)
            cli.close()
            up.close()

    def _pump(self, cli: socket.socket, up: socket.socket) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([cli, up], [], [], 0.2)
            for s in r:
                try:
                    data = s.recv(65536)
                except OSError:   # SITL stopped, or the link closed: the run is over
                    return
                if not data:
                    return
                if s is cli:
                    now = time.monotonic()
                    up.sendall(data)
                    for m in self._mav.parse_buffer(data) or []:
                        self.sent.append((now, m))
                else:
                    cli.sendall(data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.srv.close()


#: COMPASS_DEC (rad) that COMPASS_AUTODEC sets on SITL at its default home (CMAC) once
#: its GPS has a position -- read off SITL with GPS on (PARAM_VALUE 0.2233572).  Without
#: GPS nothing sets it: the yaw is then magnetic, 12.8 deg off there (the pre-flight
#: check's "UAV heading" warning), unless set by hand as an operator would.
SITL_CMAC_DECLINATION_RAD = 0.2233572


def defaults_file(defaults: str, workdir: Path, yaw_deg: float, gps: bool,
                  compass_dec: float | None = None) -> str:
    """SITL's defaults plus the start heading (SIM_OPOS_HDG: NED, clockwise from north,
    for the scenario's ENU yaw) and, without GPS, sitl_check's GPS-denied parameters
    and ``compass_dec`` (COMPASS_DEC, rad; None leaves it unset)."""
    extra = {"SIM_OPOS_HDG": (90.0 - yaw_deg) % 360.0}
    if not gps:
        extra.update(sitl_check.GPS_DENIED_PARAMS)
        if compass_dec is not None:
            extra["COMPASS_DEC"] = compass_dec
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / "defaults.parm"
    out.write_text(Path(defaults).read_text() + "\n# tools/sitl_paper.py\n"
                   + "".join(f"{k} {v}\n" for k, v in extra.items()))
    return str(out)


def wait_ready(gps: bool, timeout_s: float = 150.0) -> float:
    """Connect to SERIAL0 (SITL boots on its first connection) and wait until ArduCopter
    would arm: SYS_STATUS says the pre-arm checks pass (AP_Arming sets
    MAV_SYS_STATUS_PREARM_CHECK) and, with GPS, the EKF has an absolute position.
    Returns the seconds it took."""
    t0 = time.monotonic()
    c = mavutil.mavlink_connection(SITL_CONN, source_system=253, source_component=190,
                                   autoreconnect=False)
    try:
        hb = c.wait_heartbeat(timeout=60)
        if hb is None:
            raise SystemExit("SITL sent no HEARTBEAT on 5760 within 60 s")
        sysid, comp = hb.get_srcSystem(), hb.get_srcComponent()
        for mid in (mavutil.mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                    mavutil.mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT):
            c.mav.command_long_send(sysid, comp, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                    0, mid, 5e5, 0, 0, 0, 0, 0)
        prearm = ekf = False
        while time.monotonic() - t0 < timeout_s:
            m = c.recv_match(type=["SYS_STATUS", "EKF_STATUS_REPORT"], blocking=True,
                             timeout=1.0)
            if m is None:
                continue
            if m.get_type() == "SYS_STATUS":
                prearm = bool(m.onboard_control_sensors_health & PREARM_OK)
            else:
                ekf = bool(m.flags & mavutil.mavlink.EKF_POS_HORIZ_ABS)
            if prearm and (ekf or not gps):
                return time.monotonic() - t0
        raise SystemExit(f"SITL not ready to arm after {timeout_s:g} s (pre-arm {prearm}, "
                         f"EKF position {ekf})")
    finally:
        c.close()


# ------------------------------------------------------------------ figures

def wire_figures(tap: WireTap, t_end: float) -> dict:
    """SET_ATTITUDE_TARGET (and velocity targets) as SITL received them: from the first
    one to the session's end."""
    att = [t for t, m in tap.sent if m.get_type() == "SET_ATTITUDE_TARGET" and t <= t_end]
    vel = [t for t, m in tap.sent if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
           and t <= t_end]
    out = {"attitude_targets": len(att), "velocity_targets": len(vel)}
    if len(att) >= 2:
        gaps = [b - a for a, b in zip(att, att[1:])]
        span = att[-1] - att[0]
        out.update(attitude_target_hz=(len(att) - 1) / span if span > 0 else None,
                   attitude_target_span_s=span,
                   attitude_target_gap_ms_max=max(gaps) * 1e3,
                   attitude_target_gaps_over_100ms=sum(g > 0.1 for g in gaps),
                   attitude_target_gap_ms_p99=sorted(gaps)[int(0.99 * (len(gaps) - 1))] * 1e3)
    thrusts = [m.thrust for t, m in tap.sent if m.get_type() == "SET_ATTITUDE_TARGET"]
    if thrusts:
        out.update(thrust_min=min(thrusts), thrust_max=max(thrusts))
    return out


def xcorr_lag(ts: list[float], cmd: list[float], tt: list[float], truth: list[float],
              max_lag_s: float = 0.6, step_s: float = 0.01) -> tuple[float | None, float | None]:
    """The delay (s) by which ``truth`` best follows ``cmd`` (both resampled on a
    ``step_s`` grid by linear interpolation) and the least-squares gain truth / cmd at
    that delay; (None, None) when the command hardly moved."""
    import numpy as np

    if len(ts) < 20 or len(tt) < 20:
        return None, None
    t0, t1 = max(ts[0], tt[0]) + max_lag_s, min(ts[-1], tt[-1]) - max_lag_s
    if t1 - t0 < 5.0:
        return None, None
    grid = np.arange(t0, t1, step_s)
    c = np.interp(grid, ts, cmd)
    c = c - c.mean()
    if float(np.std(c)) < math.radians(0.2):
        return None, None
    best = (-math.inf, None, None)
    for lag in np.arange(0.0, max_lag_s, step_s):
        y = np.interp(grid + lag, tt, truth)
        y = y - y.mean()
        r = float(np.dot(c, y) / (np.linalg.norm(c) * np.linalg.norm(y) + 1e-12))
        if r > best[0]:
            best = (r, float(lag), float(np.dot(c, y) / np.dot(c, c)))
    return best[1], best[2]


def record_figures(path: Path) -> dict:
    """Attitude response, take-off, EKF position error and yaw from the record."""
    from ground.infra.record import read_record

    d = read_record(path)
    out: dict = {}
    phases = d.messages("/session/phase")
    t_of = {m["phase"]: t for t, m in reversed(phases)}
    if "takeoff" in t_of and "acquire" in t_of:
        out["takeoff_s"] = t_of["acquire"] - t_of["takeoff"]
    out["phases"] = [(round(t, 2), m["phase"], m.get("reason", "")) for t, m in phases]
    truth = d.messages("/sim/truth")
    cmds = [(t, m) for t, m in d.messages("/uav/command") if m.get("mode") == "servo"]
    if cmds and truth:
        tt = [t for t, _m in truth]
        for k, name in ((0, "roll"), (1, "pitch")):
            lag, gain = xcorr_lag([t for t, _ in cmds], [m[name] for _, m in cmds], tt,
                                  [m["uav_att"][k] for _t, m in truth])
            out[f"{name}_response_lag_s"] = lag
            out[f"{name}_response_gain"] = gain
        yaw_cmd = cmds[-1][1]["yaw"]
        yaw_true = [m["uav_att"][2] for t, m in truth if t >= cmds[0][0]]
        errs = [math.degrees(math.remainder(y - yaw_cmd, 2 * math.pi)) for y in yaw_true]
        out["yaw_error_deg_max"] = max(abs(e) for e in errs) if errs else None
        out["yaw_error_deg_rms"] = math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else None
        z_true = [m["uav"][2] for t, m in truth if t >= cmds[0][0]]
        out["altitude_true_m_min"] = min(z_true)
        out["altitude_true_m_max"] = max(z_true)
    # The link's reported position (the EKF's) against SIM_STATE.
    rep = [(t, m["pose"]["position"]) for t, m in d.messages("/uav/pose")]
    if rep and truth:
        import numpy as np

        tt = np.array([t for t, _m in truth])
        tx = np.array([m["uav"][0] for _t, m in truth])
        ty = np.array([m["uav"][1] for _t, m in truth])
        tz = np.array([m["uav"][2] for _t, m in truth])
        e_h, e_z = [], []
        for t, p in rep:
            if tt[0] <= t <= tt[-1]:
                e_h.append(math.hypot(p["x"] - np.interp(t, tt, tx), p["y"] - np.interp(t, tt, ty)))
                e_z.append(p["z"] - float(np.interp(t, tt, tz)))
        if e_h:
            out["ekf_horizontal_error_m_rms"] = math.sqrt(sum(e * e for e in e_h) / len(e_h))
            out["ekf_horizontal_error_m_max"] = max(e_h)
            out["ekf_height_error_m_rms"] = math.sqrt(sum(e * e for e in e_z) / len(e_z))
    # The attitude the session de-rotated each frame with (the link's, at the frame's
    # capture time) against SIM_STATE's at that capture time: its error and the time
    # shift that best explains it (> 0: the link's attitude timeline runs late).
    tt = [t for t, _m in truth]
    rows = []
    for _t, m in d.messages("/session/estimate"):
        i = bisect.bisect_left(tt, m["t_capture"] - 1e-6)
        if i < len(tt) and abs(tt[i] - m["t_capture"]) < 0.02:
            rows.append((m["t_capture"], m["roll"], m["pitch"], truth[i][1]["uav_att"][0],
                         truth[i][1]["uav_att"][1]))
    if len(rows) > 50:
        import numpy as np

        r = np.array(rows)
        out["derotation_attitude_error_deg_rms"] = float(np.degrees(np.sqrt(
            np.mean((r[:, 1] - r[:, 3]) ** 2 + (r[:, 2] - r[:, 4]) ** 2))))
        shifts = np.arange(-0.15, 0.15, 0.005)
        resid = [float(np.mean((r[:, 1] - np.interp(r[:, 0] + s, r[:, 0], r[:, 3])) ** 2
                               + (r[:, 2] - np.interp(r[:, 0] + s, r[:, 0], r[:, 4])) ** 2))
                 for s in shifts]
        out["attitude_timeline_shift_ms"] = float(-shifts[int(np.argmin(resid))] * 1e3)
    logs = [m.get("message", "") for _t, m in d.messages("/log")]
    out["last_log"] = logs[-3:]
    return out


class ClockProbe:
    """Hooked into the link (``run_simulation(attach=...)``): for every ATTITUDE, the
    session time it was taken in at, the wall time (time.monotonic) and its
    time_boot_ms; and for every session tick how far the world lagged the wall clock.
    At the end: where the link's clock map placed each sample against its arrival."""

    def __init__(self) -> None:
        self.att: list[tuple[float, float, int]] = []
        self.lag: list[float] = []
        self.timesync: list[tuple[float, float, int, int]] = []
        self.link = self.clock = None

    def save(self, path: Path) -> None:
        """The raw samples, for a look at the clock map offline."""
        path.write_text(json.dumps({"attitude": self.att[::5], "timesync": self.timesync}))

    def attach(self, rig, session) -> None:
        link, clock = rig.uav_link, rig.clock
        self.link, self.clock = link, clock
        handle = link._handle

        def probe(msg, now):
            if msg.get_type() == "TIMESYNC" and msg.tc1 != 0:
                # (session s at the answer, wall s, our ts1 ns, the vehicle's tc1 ns)
                self.timesync.append((now, time.monotonic(), msg.ts1, msg.tc1))
            if msg.get_type() == "ATTITUDE":
                cm = link.clockmap
                mapped = cm.to_session(msg.time_boot_ms * 1e-3) if cm.ready else math.nan
                self.att.append((now, time.monotonic(), msg.time_boot_ms, mapped))
                w = clock.wall_time(now)
                if w is not None:
                    self.lag.append(time.monotonic() - w)
            return handle(msg, now)
        link._handle = probe

    def figures(self) -> dict:
        out: dict = {}
        cm = self.link.clockmap if self.link is not None else None
        if cm is None or not cm.ready or len(self.att) < 100:
            return out
        late = sorted(now - mapped for now, _w, _ms, mapped in self.att
                      if math.isfinite(mapped) and now > 5.0)
        out["clock_source"] = self.link.clock_source
        # Per 10 s of the run: where the map placed the samples as they came (arrival -
        # mapped, p50, ms) and SITL's boot clock rate against the wall clock.
        win = []
        t_end = self.att[-1][0]
        for w0 in range(0, int(t_end), 10):
            seg = [a for a in self.att if w0 <= a[0] < w0 + 10 and math.isfinite(a[3])]
            if len(seg) < 50:
                continue
            d = sorted(now - m for now, _w, _ms, m in seg)
            rate = (seg[-1][2] - seg[0][2]) * 1e-3 / (seg[-1][1] - seg[0][1])
            win.append((w0, round(d[len(d) // 2] * 1e3, 1), round(d[0] * 1e3, 1),
                        round((rate - 1.0) * 1e6)))
        out["clock_windows"] = win   # (t0 s, arrival - mapped p50 ms, min ms, boot rate ppm)
        out["arrival_minus_mapped_ms_p50"] = late[len(late) // 2] * 1e3
        out["arrival_minus_mapped_ms_min"] = late[0] * 1e3
        lag = sorted(self.lag)
        if lag:
            out["read_behind_wall_ms_p50"] = lag[len(lag) // 2] * 1e3
            out["read_behind_wall_ms_p99"] = lag[int(0.99 * (len(lag) - 1))] * 1e3
        return out


# ------------------------------------------------------------------ one pass

def run_figures(record: Path, t0: float, t_end: float) -> dict:
    """The record's figures of one session (``record_metrics`` and ``record_figures``):
    also of a session that stopped on an error (the session closes its record
    whatever happens)."""
    from ground.infra.record import read_record, record_metrics

    m = record_metrics(read_record(record))
    fig = {k: m.get(k) for k in (
        "waypoints_reached", "waypoints_total", "in_view_fraction", "detected_fraction",
        "image_offset_rms_m", "image_offset_rms_after_acquire_m", "waypoint_errors_m",
        "waypoint_error_m", "duration_s")}
    fig["wall_s"] = t_end - t0
    fig.update(record_figures(record))
    fig["record"] = str(record)
    return fig


def session_run(fig: dict, work: Path, run_it) -> None:
    """Run one session; its figures from the record, the error as a row if it raised."""
    (work / "record.mcap").unlink(missing_ok=True)   # never the figures of an older run
    t0 = time.monotonic()
    try:
        run = run_it()
        fig["reason"] = run.result.reason
    except Exception as exc:  # noqa: BLE001 - a crash is a row, then its figures
        import traceback

        traceback.print_exc()
        fig["error"] = f"{type(exc).__name__}: {exc}"
    t_end = time.monotonic()
    if (work / "record.mcap").exists():
        fig.update(run_figures(work / "record.mcap", t0, t_end))
    fig["t_end"] = t_end


def fly(a, gps: bool, tab: "sitl_check.Table") -> dict:
    """One session against SITL (GPS on: GUIDED; off: GUIDED_NOGPS)."""
    from ground.sim.rig import run_simulation

    label = "SITL, GPS on, GUIDED" if gps else "SITL, GPS off, GUIDED_NOGPS"
    work = Path(a.out) / ("sitl-gps" if gps else "sitl-nogps")
    work.mkdir(parents=True, exist_ok=True)
    sc = scenario(a)
    dec = None if a.compass_dec == "none" else float(a.compass_dec)
    proc = sitl_check.start_sitl(a.arducopter, defaults_file(a.defaults, work / "sitl",
                                                             sc.uav.yaw_deg, gps, dec),
                                 work / "sitl")
    fig: dict = {"pass": label, "scenario": sc.name,
                 "compass_dec_rad": None if gps else dec}
    tap = truth = None
    try:
        time.sleep(1.0)
        fig["ready_s"] = wait_ready(gps)
        print(f"[{label}] SITL ready to arm after {fig['ready_s']:.0f} s", flush=True)
        tap = WireTap(("127.0.0.1", 5760))
        truth = SitlUav(TRUTH_CONN)
        probe = ClockProbe()
        session_run(fig, work, lambda: run_simulation(
            sc, work, seed=a.seed, mode="sil", realtime=True, sensing=False,
            rig_options=dict(uav_link="mavlink", uav_connection=f"tcp:127.0.0.1:{tap.port}",
                             uav_pose=truth, realtime=True,
                             link_options=dict(gps_denied=not gps, heartbeat_timeout_s=30.0,
                                               stream_check_s=10.0)),
            attach=probe.attach, **durations(a)))
        t_end = fig.pop("t_end")
        fig["truth_samples"] = truth.samples
        fig["truth_hz"] = truth.samples / fig["wall_s"] if "wall_s" in fig else None
        fig["truth_arrival_gap_ms_max"] = truth.arrival_gap_max_s * 1e3
        fig["truth_stale_ms_max"] = truth.stale_s_max * 1e3
        fig.update(wire_figures(tap, t_end))
        fig.update(probe.figures())
        probe.save(work / "clock_samples.json")
    except Exception as exc:  # noqa: BLE001 - a crash is a row, then the table
        import traceback

        traceback.print_exc()
        fig["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        if truth is not None:
            truth.close()
        if tap is not None:
            tap.close()
        proc.terminate()
        try:
            proc.wait(5)
        except Exception:  # noqa: BLE001
            proc.kill()
    add_rows(tab, label, fig)
    return fig


def fly_reference(a, gps: bool, tab: "sitl_check.Table") -> dict:
    """The same session against the project's simulated ArduCopter
    (``ground.sim.mavlink_vehicle``, ``agc sim --uav-link mavlink``) on the same moved
    scenario, seed and link settings, without the sensing model (SITL's errors are its
    own), as fast as the machine goes: what SITL does differently shows beside it."""
    from ground.sim.rig import run_simulation

    label = "simulated ArduCopter, GPS " + ("on, GUIDED" if gps else "off, GUIDED_NOGPS")
    work = Path(a.out) / ("sim-gps" if gps else "sim-nogps")
    work.mkdir(parents=True, exist_ok=True)
    sc = scenario(a)
    fig: dict = {"pass": label, "scenario": sc.name}
    probe = ClockProbe()
    session_run(fig, work, lambda: run_simulation(
        sc, work, seed=a.seed, mode="sil", realtime=False, sensing=False,
        rig_options=dict(uav_link="mavlink", transport="tcp", vehicle_options=dict(gps=gps),
                         link_options=dict(gps_denied=not gps)),
        attach=probe.attach, **durations(a)))
    fig.pop("t_end")
    fig.update(probe.figures())
    add_rows(tab, label, fig)
    return fig


def scenario(a):
    """The scenario moved so the UAV takes off at the origin (SITL's home)."""
    from ground.sim.scenario import load_scenario

    sc0 = load_scenario(a.scenario)
    return shifted_scenario(sc0, -sc0.uav.start[0], -sc0.uav.start[1])


def durations(a) -> dict:
    return {"duration_s": a.duration} if a.duration else {}


def f(v, fmt="{:.3f}") -> str:
    return "n/a" if v is None else fmt.format(v)


def add_rows(tab, label: str, g: dict) -> None:
    p = f"[{label}] "
    if "error" in g:
        tab.add(p + "session", False, g["error"], "runs to its end")
    n, tot = g.get("waypoints_reached"), g.get("waypoints_total")
    tab.add(p + "waypoints reached", n is not None and n == tot, f"{n}/{tot}; session "
            f"{f(g.get('duration_s'), '{:.1f}')} s ({f(g.get('wall_s'), '{:.0f}')} s wall)",
            "all of them")
    tab.add(p + "UGV in view (truth, frames after acquisition)",
            g.get("in_view_fraction") is not None and g["in_view_fraction"] >= 0.999,
            f"{f(g.get('in_view_fraction'), '{:.4f}')} (detected "
            f"{f(g.get('detected_fraction'), '{:.4f}')})", "1.0")
    rms = g.get("image_offset_rms_m")
    tab.add(p + "settled image offset RMS (truth)", rms is not None and rms <= 0.05,
            f"{f(rms)} m (after acquisition {f(g.get('image_offset_rms_after_acquire_m'))} m)",
            "<= 0.05 m (issue 8's target under MAVLink)")
    errs = g.get("waypoint_errors_m") or []
    tab.add(p + "true UGV distance to each waypoint when reached", None,
            ", ".join(f"{e:.3f}" for e in errs) + " m" if errs else "none reached",
            "reported (reach_distance 0.25 m)")
    hz = g.get("attitude_target_hz")
    gap = g.get("attitude_target_gap_ms_max")
    if "attitude_targets" not in g:
        tab.skip(p + "SET_ATTITUDE_TARGET on the wire", "no relay on this pass")
    else:
        tab.add(p + "SET_ATTITUDE_TARGET on the wire", hz is not None and hz >= 49.0
                and gap is not None and gap <= 100.0,
                f"{g.get('attitude_targets')} over {f(g.get('attitude_target_span_s'), '{:.1f}')} s: "
                f"{f(hz, '{:.2f}')} Hz, gap max {f(gap, '{:.1f}')} ms, p99 "
                f"{f(g.get('attitude_target_gap_ms_p99'), '{:.1f}')} ms, "
                f"{g.get('attitude_target_gaps_over_100ms')} gaps > 100 ms; thrust "
                f"{f(g.get('thrust_min'))}..{f(g.get('thrust_max'))}", ">= 50 Hz, gap <= 100 ms")
    ready = (f"; SITL ready to arm {f(g.get('ready_s'), '{:.0f}')} s after boot"
             if "ready_s" in g else "")
    tab.add(p + "take-off (phase takeoff -> acquire)", None,
            f"{f(g.get('takeoff_s'), '{:.1f}')} s{ready}", "reported")
    tab.add(p + "attitude response (truth vs command)", None,
            f"roll lag {f(g.get('roll_response_lag_s'), '{:.2f}')} s gain "
            f"{f(g.get('roll_response_gain'), '{:.2f}')}; pitch lag "
            f"{f(g.get('pitch_response_lag_s'), '{:.2f}')} s gain "
            f"{f(g.get('pitch_response_gain'), '{:.2f}')}; yaw error rms "
            f"{f(g.get('yaw_error_deg_rms'), '{:.2f}')} max {f(g.get('yaw_error_deg_max'), '{:.2f}')} deg;"
            f" true height {f(g.get('altitude_true_m_min'), '{:.2f}')}.."
            f"{f(g.get('altitude_true_m_max'), '{:.2f}')} m", "reported")
    tab.add(p + "de-rotation attitude vs truth at capture", None,
            f"error rms {f(g.get('derotation_attitude_error_deg_rms'), '{:.2f}')} deg; the "
            f"link's timeline shifted {f(g.get('attitude_timeline_shift_ms'), '{:+.0f}')} ms "
            "(> 0 late)", "reported")
    tab.add(p + "link clock map (ATTITUDE)", None,
            f"{g.get('clock_source')}: arrival - mapped time p50 "
            f"{f(g.get('arrival_minus_mapped_ms_p50'), '{:.1f}')} ms, min "
            f"{f(g.get('arrival_minus_mapped_ms_min'), '{:.1f}')} ms; read behind the wall "
            f"clock p50 {f(g.get('read_behind_wall_ms_p50'), '{:.1f}')} ms, p99 "
            f"{f(g.get('read_behind_wall_ms_p99'), '{:.1f}')} ms; per 10 s (t0, p50 ms, min ms, "
            f"SITL boot clock ppm vs wall): {g.get('clock_windows')}", "reported")
    tab.add(p + "reported position vs truth", None,
            f"horizontal rms {f(g.get('ekf_horizontal_error_m_rms'))} max "
            f"{f(g.get('ekf_horizontal_error_m_max'))} m, height rms "
            f"{f(g.get('ekf_height_error_m_rms'))} m", "reported")
    if "truth_samples" not in g:
        return
    tab.add(p + "SIM_STATE truth stream", None,
            f"{g.get('truth_samples')} samples, {f(g.get('truth_hz'), '{:.1f}')} Hz, arrival gap max "
            f"{f(g.get('truth_arrival_gap_ms_max'), '{:.0f}')} ms; world ahead of it by at most "
            f"{f(g.get('truth_stale_ms_max'), '{:.0f}')} ms", "reported")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arducopter", required=True, help="the SITL binary (build/sitl/bin/arducopter)")
    ap.add_argument("--defaults", required=True,
                    help="SITL default parameters (Tools/autotest/default_params/copter.parm)")
    ap.add_argument("--scenario", default="paper", help="scenario name or .toml (default paper)")
    ap.add_argument("--gps", choices=("on", "off", "both"), default="on",
                    help="on: GUIDED with GPS; off: GUIDED_NOGPS without a GPS; both")
    ap.add_argument("--duration", type=float, default=None,
                    help="cap of each session (s, wall = simulated); default the scenario's")
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the same session against the project's simulated ArduCopter")
    ap.add_argument("--seed", type=int, default=0, help="the rig's seed (UGV, image noise)")
    ap.add_argument("--compass-dec", default=str(SITL_CMAC_DECLINATION_RAD),
                    help="COMPASS_DEC (rad) for the GPS-off pass, as an operator sets it "
                         "(default: what SITL's COMPASS_AUTODEC sets at its home with GPS); "
                         "'none': leave it 0, the yaw magnetic")
    ap.add_argument("--out", default=None, help="folder for the records and SITL's files")
    ap.add_argument("--json", dest="json_path", default=None, help="write the figures as JSON")
    a = ap.parse_args(argv)
    a.out = a.out or tempfile.mkdtemp(prefix="agc-sitl-paper-")
    passes = {"on": [True], "off": [False], "both": [True, False]}[a.gps]
    if False in passes and not hasattr(sitl_check, "GPS_DENIED_PARAMS"):
        ap.error("--gps off needs the GPS-denied link (tools/sitl_check.py GPS_DENIED_PARAMS)")
    tab = sitl_check.Table()
    t0 = time.monotonic()
    figs = []
    for gps in passes:
        figs.append(fly(a, gps, tab))
        if not a.no_reference:
            figs.append(fly_reference(a, gps, tab))
    tab.print()
    print(f"{time.monotonic() - t0:.0f} s; load average {os.getloadavg()}; records under {a.out}")
    out = {"scenario": a.scenario, "passes": figs, "load_avg": os.getloadavg()}
    if a.json_path:
        Path(a.json_path).write_text(json.dumps(out, indent=1, default=str))
    print(json.dumps(out, default=str))
    return 1 if any(r["verdict"] == "FAIL" for r in tab.rows) else 0


if __name__ == "__main__":
    sys.exit(main())
