#!/usr/bin/env python3
"""Check ``ground.links.mavlink.MavlinkUavLink`` against the real ArduCopter flight code (SITL).

The CI suite tests the link against the project's own simulated vehicle
(``ground/sim/mavlink_vehicle.py``); this script flies ArduPilot's SITL build of
ArduCopter -- the real flight code flying a simulated quadcopter -- through the same
link and prints one table of checks, PASS / FAIL with the measured values.  It is NOT
part of the CI suite: CI has no SITL binary (ArduPilot's source is not in a package
registry).  Re-run it whenever the link or the simulated vehicle changes.

Getting SITL: build ArduCopter for the ``sitl`` board as ArduPilot's own
documentation says (BUILD.md in the ArduPilot repository, "Building for SITL"; the
binary is ``build/sitl/bin/arducopter``); the team's notes on doing that on these
machines are in shared/sitl/README.md.  Nothing of ArduPilot is kept in this
repository.

Running (the script starts SITL itself, in a folder of its own, with ArduPilot's
default SITL copter parameters, and stops it at the end)::

    unshare -n python tools/sitl_check.py \\
        --arducopter ARDUPILOT/build/sitl/bin/arducopter \\
        --defaults ARDUPILOT/Tools/autotest/default_params/copter.parm

``unshare -n`` gives SITL a network namespace with loopback only (it listens on all
addresses); the script brings ``lo`` up there and refuses to start SITL while any
other interface is present.  ``--conn`` (default ``tcp:127.0.0.1:5760``, SITL's
SERIAL0) is what the link connects to; ``--pilot-conn`` (default
``tcp:127.0.0.1:5762``, SERIAL1) is the second connection that plays the pilot
taking over.  With ``--no-start`` it checks a SITL already running (the heartbeat-loss
check then needs ``--sitl-pid``).  ``--json FILE`` writes the table as JSON too.

What is checked (each against the ArduPilot source named in the row's expectation):
``agc uav status`` / ``agc uav monitor`` / ``agc run --check`` on SITL; the streams
(MAV_CMD_SET_MESSAGE_INTERVAL acks and measured rates); the boot-time mapping;
arming refused before the EKF is ready, with the STATUSTEXT in our error; mode
changes GUIDED, GUIDED_NOGPS, LAND, RTL; NAV_TAKEOFF in GUIDED;
SET_POSITION_TARGET_LOCAL_NED velocities (our type_mask); SET_ATTITUDE_TARGET in
GUIDED_NOGPS: thrust as climb rate (0.5 holds, 0.6 / 0.4 climb / sink at
(t - 0.5) * 2 * WPNAV_SPEED_UP / _DN), roll / pitch / yaw signs read back from
ATTITUDE and from the velocity they cause, our altitude loop; GUID_TIMEOUT when the
stream stops (attitude and velocity); pilot take-over from a second connection;
vehicle heartbeat loss (SITL stopped with SIGSTOP); TIMESYNC; LAND to disarm.

``--gps-denied`` runs the GPS-denied pass instead (the paper's setting): SITL with
``GPS_DENIED_PARAMS`` added to the defaults (GPS1_TYPE 0: no GPS driver, so no EKF
origin; RNGFND1_TYPE 100: SITL's downward rangefinder).  Its rows: ``agc uav status``
names SCALED_PRESSURE as the altitude source; the streams without an origin (no
LOCAL_POSITION_NED / HOME_POSITION, what GLOBAL_POSITION_INT, VFR_HUD, AHRS2 and
DISTANCE_SENSOR then carry); GUIDED_NOGPS + arm; take-off and a 20 s hold on the
baro alone with the error of SITL's true height (SIM_STATE.alt above the ground) and
ArduCopter's own relative_alt beside ours; SCALED_PRESSURE stopped -> no climb; the
rangefinder taking over in the default source order, its hold error; LAND to disarm.

``--failsafes`` runs the vehicle-side failsafes the session relies on, in the same
GPS-denied setting, with ``FAILSAFE_PARAMS`` set over PARAM_SET (all off in the
default SITL parameters): our HEARTBEATs stop -> the GCS failsafe after
FS_GCS_TIMEOUT (RTL refused without a position, so LAND) -> disarmed; the battery
pulled under BATT_LOW_VOLT with SIM_BATT_VOLTAGE -> LAND after BATT_LOW_TIMER, seen by
the link as leaving the commanded mode -> disarmed.

PX4 is not checked: no PX4 SITL is available here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ground.links.mavlink import (ALTITUDE_SOURCES, CommandRefused, MavlinkUavLink,  # noqa: E402
                                  baro_height, mavlink)
from ground.errors import LinkError  # noqa: E402

try:
    from pymavlink import mavutil  # noqa: E402
except ImportError:  # pragma: no cover
    sys.exit("pymavlink is needed: pip install -e . in the repository")

DEG = math.pi / 180.0


# ------------------------------------------------------------------ the table

class Table:
    """The checks, in order: (name, verdict, measured, expected)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def add(self, name: str, ok: bool | None, measured: str, expected: str) -> bool:
        verdict = {True: "PASS", False: "FAIL", None: "INFO"}[ok]
        self.rows.append({"check": name, "verdict": verdict, "measured": measured,
                          "expected": expected})
        print(f"  {verdict:<5} {name}: {measured}", flush=True)
        return bool(ok)

    def skip(self, name: str, why: str) -> None:
        self.rows.append({"check": name, "verdict": "NOT CHECKED", "measured": why,
                          "expected": ""})
        print(f"  ----  {name}: not checked ({why})", flush=True)

    def print(self) -> None:
        w = max(len(r["check"]) for r in self.rows)
        print("\n" + "=" * 100)
        print(f"{'check':<{w}}  {'verdict':<11}  measured  [expected]")
        print("-" * 100)
        for r in self.rows:
            exp = f"  [{r['expected']}]" if r["expected"] else ""
            print(f"{r['check']:<{w}}  {r['verdict']:<11}  {r['measured']}{exp}")
        n = {v: sum(r["verdict"] == v for r in self.rows)
             for v in ("PASS", "FAIL", "INFO", "NOT CHECKED")}
        print("-" * 100)
        print(", ".join(f"{k} {v}" for k, v in n.items()))


# ------------------------------------------------------------------ the link, recorded

class RecordingLink(MavlinkUavLink):
    """The link, plus a log of every message it took in: (session time, msg)."""

    def __init__(self, *a, **kw):
        self.log: list[tuple[float, object]] = []
        self.att_stamps: list[tuple[float, float]] = []   # (arrival, mapped) per ATTITUDE
        super().__init__(*a, **kw)
        self.tx = []

    hb_sent_t = math.nan   # session time of the last GCS HEARTBEAT sent

    def _send_heartbeat(self):
        super()._send_heartbeat()
        self.hb_sent_t = self.clock.now()

    def _handle(self, msg, now):
        if msg.get_type() != "BAD_DATA":
            self.log.append((now, msg))
            del self.log[:-20000]
        out = super()._handle(msg, now)
        if msg.get_type() == "ATTITUDE" and self.latest_attitude is not None:
            # The session time the link gave this sample when it came (what
            # attitude_at looks up), beside its arrival.
            self.att_stamps.append((now, self.latest_attitude.t))
            del self.att_stamps[:-20000]
        return out

    def since(self, t0: float, kind: str) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.log if t >= t0 and m.get_type() == kind]


def run_for(link: RecordingLink, seconds: float, each=None, hz: float = 50.0) -> None:
    """Read the link for ``seconds``; call ``each(now)`` at ``hz`` (the control loop)."""
    now = link.clock.now()
    end = now + seconds
    nxt = now
    while now < end:
        now = link.clock.pump()
        link.poll(now)
        if each is not None and now >= nxt:
            each(now)
            nxt = max(nxt + 1.0 / hz, now - 0.5 / hz)


def raw_attitude(link: RecordingLink):
    """The latest ATTITUDE message as sent (NED/FRD, rad)."""
    for _t, m in reversed(link.log):
        if m.get_type() == "ATTITUDE":
            return m
    return None


def raw_local(link: RecordingLink):
    for _t, m in reversed(link.log):
        if m.get_type() == "LOCAL_POSITION_NED":
            return m
    return None


def send_raw_attitude(link: RecordingLink, roll_ned: float, pitch_ned: float, yaw_ned: float,
                      thrust: float) -> None:
    """A SET_ATTITUDE_TARGET written here, not by the link (to test ArduCopter's rules)."""
    from ground.links.mavlink import ATTITUDE_TYPE_MASK, euler_to_quaternion

    link._send(link.conn.mav.set_attitude_target_encode(
        int(link.clock.now() * 1000) & 0xFFFFFFFF, link.target_system, link.target_component,
        ATTITUDE_TYPE_MASK, euler_to_quaternion(roll_ned, pitch_ned, yaw_ned), 0, 0, 0, thrust))


def slope(samples: list[tuple[float, float]]) -> float:
    """Least-squares slope of (t, v) pairs."""
    n = len(samples)
    if n < 2:
        return math.nan
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    den = sum((t - mt) ** 2 for t, _ in samples)
    return sum((t - mt) * (v - mv) for t, v in samples) / den if den > 0 else math.nan


def alt_series(link: RecordingLink, t0: float) -> list[tuple[float, float]]:
    """(session time, altitude up in m) of LOCAL_POSITION_NED since t0."""
    return [(t, -m.z) for t, m in link.since(t0, "LOCAL_POSITION_NED")]


# ------------------------------------------------------------------ SITL process

def start_sitl(binary: str, defaults: str, workdir: Path) -> subprocess.Popen:
    # `ip -o link` (not /sys/class/net, which shows the host's until sysfs is remounted)
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    others = [ln.split(":")[1].strip() for ln in links.splitlines()
              if ln.count(":") >= 2 and ln.split(":")[1].strip() != "lo"]
    if others:
        sys.exit(f"refusing to start SITL with network interfaces {', '.join(others)} present "
                 "(it listens on every address): run this script under `unshare -n`")
    subprocess.run(["ip", "link", "set", "lo", "up"], check=False)
    workdir.mkdir(parents=True, exist_ok=True)
    log = open(workdir / "sitl.log", "wb")
    # --model + : ArduPilot's SITL quad; -w wipes the eeprom (default parameters);
    # --speedup 1: real time, so every timeout below is in wall seconds.
    return subprocess.Popen([binary, "--model", "+", "--speedup", "1", "-w", "-I0",
                             "--defaults", defaults], cwd=workdir, stdout=log,
                            stderr=subprocess.STDOUT)


def agc(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    exe = shutil.which("agc") or ""
    cmd = [exe, *args] if exe else [sys.executable, "-m", "ground.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------ the checks

def check_cli(tab: Table, conn: str) -> None:
    t0 = time.monotonic()
    r = agc("uav", "status", conn, "--timeout", "30", "--listen", "3", "--json")
    took = time.monotonic() - t0
    try:
        st = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        tab.add("agc uav status", False, f"exit {r.returncode}: {(r.stderr or r.stdout)[-300:]!r}",
                "exit 0, one JSON line")
        return
    ok = (r.returncode == 0 and st["autopilot"] == "ardupilot"
          and st["stream_hz"].get("ATTITUDE", 0) > 40)
    tab.add("agc uav status", ok,
            f"exit {r.returncode} in {took:.1f} s: {st['autopilot']} {st['version']}, "
            f"{st['vehicle_type']}, {st['mode']}, armed {st['armed']}, GPS {st['gps_fix']}, "
            f"EKF pos {st['ekf_position_ok']}, battery {st['battery_pct']} % "
            f"({st['battery_v']} V); streams "
            + ", ".join(f"{k} {v}" for k, v in st["stream_hz"].items()),
            "ardupilot, ATTITUDE ~50 Hz")
    r = agc("uav", "monitor", conn, "--timeout", "30", "--duration", "5", "--hz", "2")
    lines = [ln for ln in r.stdout.splitlines() if " s  " in ln]
    ok = r.returncode == 0 and len(lines) >= 8 and all("ATT" in ln for ln in lines)
    tab.add("agc uav monitor --duration 5", ok,
            f"exit {r.returncode}, {len(lines)} lines; last: {lines[-1].strip() if lines else r.stderr[-200:]!r}",
            "10 lines at 2 Hz, attitude, position, rates")


def check_run_preflight(tab: Table, conn: str, tmp: Path) -> None:
    """``agc run --check`` with SITL as the UAV: the UAV items of the checklist."""
    try:
        import cv2
        import numpy as np
    except ImportError:
        tab.skip("agc run --check --uav", "opencv not installed")
        return
    video = tmp / "grey.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25, (320, 240))
    for _ in range(50):
        w.write(np.full((240, 320, 3), 90, np.uint8))
    w.release()
    r = agc("run", "--check", "--video", str(video), "--ugv", "loop://", "--uav", conn,
            timeout=120)
    uav_lines = [ln.strip() for ln in (r.stdout + r.stderr).splitlines() if "UAV" in ln]
    # "[WARN] UAV failsafe": SITL's default FS_GCS_ENABLE 0 is a warning, not a failure.
    ok = bool(uav_lines) and all(ln.startswith(("[ok]", "[WARN] UAV failsafe"))
                                 for ln in uav_lines if ln.startswith("[")) and \
        any("ardupilot" in ln for ln in uav_lines)
    tab.add("agc run --check --uav (UAV items)", ok, " | ".join(uav_lines)[:400] or
            (r.stdout + r.stderr)[-300:], "UAV items ok (video/UGV items fail: no robot here)")


def check_streams(tab: Table, link: RecordingLink) -> None:
    from ground.links.mavlink import OPTIONAL_STREAMS, STREAMS

    results = {}
    for mid, hz in STREAMS["ardupilot"].items():
        name = mavlink.mavlink_map[mid].msgname
        try:
            results[name] = (hz, mav_result(link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                         mid, 1e6 / hz)))
        except CommandRefused as exc:
            results[name] = (hz, f"refused: {exc}")
    acked = all(v == "ACCEPTED" for _, v in results.values())
    tab.add("SET_MESSAGE_INTERVAL acks", acked,
            ", ".join(f"{k} {v}" for k, (_, v) in results.items()), "every one ACCEPTED")
    t0 = link.clock.now()
    run_for(link, 5.0)
    span = link.clock.now() - t0
    measured = []
    ok = True
    for name, (hz, _) in results.items():
        n = len(link.since(t0, name))
        got = n / span
        measured.append(f"{name} {got:.1f}/{hz:g}")
        if name in ("LOCAL_POSITION_NED", "HOME_POSITION") and \
                not (link.ekf_flags or 0) & mavlink.EKF_POS_HORIZ_ABS:
            continue   # not sent before the EKF has an origin / home: measured later
        if name in OPTIONAL_STREAMS and n == 0:
            measured[-1] += " (no such hardware)"
            continue   # SITL's default copter has no mount / rangefinder: none is sent
        if hz >= 1.0 and abs(got - hz) > 0.15 * hz:
            ok = False
        if hz < 1.0 and n < 1:
            ok = False
    tab.add("stream rates over 5 s (measured/asked Hz)", ok, ", ".join(measured),
            "within 15 % of the asked rate")


def check_position_streams(tab: Table, link: RecordingLink) -> None:
    """LOCAL_POSITION_NED and HOME_POSITION once the EKF has an origin (GCS_Common.cpp
    send_local_position / send_home_position send nothing before)."""
    t0 = link.clock.now()
    run_for(link, 4.0)
    span = link.clock.now() - t0
    lp = len(link.since(t0, "LOCAL_POSITION_NED")) / span
    hp = len(link.since(t0, "HOME_POSITION"))
    tab.add("position streams once the EKF has an origin", abs(lp - 25) < 0.15 * 25 and hp >= 1,
            f"LOCAL_POSITION_NED {lp:.1f}/25 Hz, HOME_POSITION {hp} in {span:.0f} s",
            "25 Hz +-15 %, HOME_POSITION at 0.5 Hz")


def mav_result(r: int) -> str:
    from ground.links.mavlink import mav_name

    return mav_name("MAV_RESULT", r).replace("MAV_RESULT_", "")


def check_clock(tab: Table, link: RecordingLink) -> None:
    atts = link.since(0.0, "ATTITUDE")
    if len(atts) < 100:
        tab.add("time_boot_ms mapping", False, f"only {len(atts)} ATTITUDE", "")
        return
    (ta, ma), (tb, mb) = atts[0], atts[-1]
    rate = (mb.time_boot_ms - ma.time_boot_ms) * 1e-3 / (tb - ta)
    # Each sample as the link placed it on arrival (a map fitted at the end would judge
    # 10 s of samples by a clock SITL has since drifted from).
    lat = sorted(t - mapped for t, mapped in link.att_stamps[-500:])
    p50, p99 = lat[len(lat) // 2], lat[int(len(lat) * 0.99)]
    # SITL's clock lags the wall when the machine is loaded (0.994x at load 5 here):
    # the rate is reported; the check is that the map follows it.
    ok = abs(rate - 1.0) < 0.02 and lat[0] > -0.002 and p50 < 0.02
    tab.add("time_boot_ms mapping", ok,
            f"boot clock {rate:.5f}x wall over {tb - ta:.0f} s, drift estimate "
            f"{link.clockmap.drift * 1e6:.0f} ppm; arrival - mapped time min "
            f"{lat[0] * 1e3:.1f} ms, p50 {p50 * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms",
            "about 1x (SITL lags a loaded machine); mapped times never after arrival, p50 of a few ms")


def check_early_arm(tab: Table, link: RecordingLink) -> None:
    """Arming before the EKF has a position: ArduCopter refuses (AP_Arming_Copter.cpp)."""
    link.set_mode("GUIDED")
    t0 = link.clock.now()
    try:
        link.arm()
    except CommandRefused as exc:
        acks = [(t, m) for t, m in link.since(t0, "COMMAND_ACK")
                if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
        run_for(link, 1.0)
        texts = [(t, m.text) for t, m in link.since(t0, "STATUSTEXT")]
        t_ack = acks[0][0] if acks else math.nan
        idx = {id(m): i for i, (_t, m) in enumerate(link.log)}
        ack_i = idx.get(id(acks[0][1]), -1) if acks else -1
        texts_i = [idx.get(id(m), -1) for _t, m in link.since(t0, "STATUSTEXT")]
        arrival = ("ACK first, then the texts" if texts_i and min(texts_i) > ack_i
                   else "a text before the ACK" if texts_i else "no text")
        order = ", ".join(f"{(t - t_ack) * 1e3:+.0f} ms {x!r}" for t, x in texts[:4])
        has_text = "no STATUSTEXT" not in str(exc) and ("Arm" in str(exc))
        tab.add("arm before the EKF is ready: refused with the reason", has_text,
                f"{exc}  (arrival order: {arrival}; texts relative to the ACK: {order})",
                "CommandRefused naming MAV_RESULT and the 'Arm: ...'/'PreArm: ...' STATUSTEXT")
        return
    except LinkError as exc:
        tab.add("arm before the EKF is ready: refused with the reason", False, str(exc), "")
        return
    tab.add("arm before the EKF is ready: refused with the reason", None,
            "accepted (the EKF was ready already)", "refused")
    link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)


def try_mode(link: RecordingLink, name: str) -> tuple[bool, str]:
    t0 = link.clock.now()
    try:
        link.set_mode(name)
    except CommandRefused as exc:
        return False, f"refused: {exc}"
    except LinkError as exc:
        return False, f"error: {exc}"
    return True, f"{name} confirmed by HEARTBEAT in {(link.clock.now() - t0) * 1e3:.0f} ms"


def check_ground_modes(tab: Table, link: RecordingLink) -> None:
    for name in ("GUIDED", "GUIDED_NOGPS", "LAND", "RTL"):
        ok, what = try_mode(link, name)
        # RTL on the ground, disarmed, may be refused (mode_rtl.cpp needs home set);
        # what matters is that the link reports either outcome clearly.
        clear = ok or ("refused" in what and "(" in what)
        tab.add(f"mode {name} (disarmed, on the ground)", clear, what,
                "accepted + HEARTBEAT custom_mode, or one refusal naming the result and text")
    try_mode(link, "GUIDED")


def wait_ekf(tab: Table, link: RecordingLink, boot_t: float) -> bool:
    t0 = link.clock.now()
    while link.clock.now() - t0 < 120:
        if (link.ekf_flags or 0) & mavlink.EKF_POS_HORIZ_ABS and link.gps_fix and link.gps_fix >= 3:
            break
        run_for(link, 0.5)
    ok = bool((link.ekf_flags or 0) & mavlink.EKF_POS_HORIZ_ABS)
    tab.add("EKF horizontal position", ok,
            f"flags 0x{link.ekf_flags or 0:x}, GPS fix {link.gps_fix}, "
            f"{link.clock.now() - boot_t:.0f} s after the link opened",
            "EKF_POS_HORIZ_ABS within 120 s")
    return ok


def start_flight_retrying(link: RecordingLink, alt: float, tries: int = 12) -> str | None:
    """``start_flight``, tried again every 5 s while ArduCopter refuses to arm (its EKF
    and gyros settle after boot); None once accepted, else the last refusal."""
    err = None
    for _ in range(tries):
        try:
            link.start_flight(link.clock.now(), alt)
            return None
        except CommandRefused as exc:
            err = str(exc)
            run_for(link, 5.0)
    return err


def check_land(tab: Table, link: RecordingLink, name: str, height, timeout_s: float = 60.0) -> None:
    """LAND through the link's action until the vehicle disarms itself; ``height()``
    says where it ended (m)."""
    t0 = link.clock.now()
    try:
        link.action("land", t0)
    except LinkError as exc:
        tab.add(name, False, str(exc), "")
        return
    t_dis = math.nan
    while link.clock.now() - t0 < timeout_s:
        run_for(link, 0.2)
        if not link.armed:
            t_dis = link.clock.now() - t0
            break
    tab.add(name, math.isfinite(t_dis), f"mode {link.mode}, disarmed {t_dis:.1f} s after the "
            f"command, height {height():.2f} m", "lands and disarms itself")


def check_takeoff(tab: Table, link: RecordingLink, alt: float) -> bool:
    """start_flight in GUIDED: arm, MAV_CMD_NAV_TAKEOFF (mode_guided.cpp takeoff_run)."""
    link.gps_denied = False
    link.output = "velocity"
    t_try = link.clock.now()
    err = start_flight_retrying(link, alt)
    if err is not None:
        tab.add("GUIDED + arm + NAV_TAKEOFF", False, err, "accepted")
        return False
    tab.add("GUIDED + arm + NAV_TAKEOFF", True,
            f"accepted after {link.clock.now() - t_try:.0f} s of tries; mode {link.mode}, "
            f"armed {link.armed}", "accepted")
    t0 = link.clock.now()
    t95 = math.nan
    while link.clock.now() - t0 < 20:
        run_for(link, 0.1)
        p = link.latest_position
        if p and p.z >= 0.95 * alt and not math.isfinite(t95):
            t95 = link.clock.now() - t0
        if math.isfinite(t95) and link.clock.now() - t0 > t95 + 4:
            break
    z = link.latest_position.z
    ok = math.isfinite(t95) and abs(z - alt) < 0.3
    tab.add(f"take-off to {alt:g} m", ok, f"95 % in {t95:.1f} s, then {z:.2f} m",
            f"reaches {alt:g} m +-0.3")
    return ok


def check_velocity(tab: Table, link: RecordingLink, alt: float) -> None:
    """SET_POSITION_TARGET_LOCAL_NED with our type_mask (GCS_MAVLink_Copter.cpp
    handle_message_set_position_target_local_ned: pos ignored, vel used -> set_velaccel)."""
    from ground.links.mavlink import VELOCITY_TYPE_MASK

    link.output = "velocity"
    yaw = link.latest_attitude.yaw
    for label, (vx, vy), (en, ee) in (("north", (0.0, 1.0), (1.0, 0.0)),
                                      ("east", (1.0, 0.0), (0.0, 1.0))):
        run_for(link, 6.0, lambda t, vx=vx, vy=vy: link.send_velocity_target(t, vx, vy, yaw, alt))
        m = raw_local(link)
        p = link.latest_position
        ok = abs(m.vx - en) < 0.15 and abs(m.vy - ee) < 0.15 and abs(p.z - alt) < 0.3
        tab.add(f"velocity target 1 m/s {label} (type_mask {VELOCITY_TYPE_MASK})", ok,
                f"LOCAL_POSITION_NED vn {m.vx:+.2f} ve {m.vy:+.2f} vd {m.vz:+.2f} m/s, "
                f"altitude {p.z:.2f} m", f"v{label[0]} 1.0 +-0.15, altitude {alt:g} +-0.3")
    # yaw in the velocity target (type_mask bit 10 clear): turn 45 deg counter-clockwise (ENU)
    target_yaw = yaw + 45 * DEG
    run_for(link, 5.0, lambda t: link.send_velocity_target(t, 0.0, 0.0, target_yaw, alt))
    a = raw_attitude(link)
    dyaw = math.degrees(math.remainder(a.yaw - (math.pi / 2 - yaw), 2 * math.pi))
    tab.add("velocity target yaw +45 deg ENU (CCW)", abs(dyaw + 45) < 5,
            f"ATTITUDE.yaw changed by {dyaw:+.1f} deg (NED, clockwise)", "-45 deg NED +-5")
    # GUID_TIMEOUT for velocity control: mode_guided.cpp velaccel_control_run zeroes the target
    run_for(link, 4.0, lambda t: link.send_velocity_target(t, 0.0, 1.0, target_yaw, alt))
    t_stop = link.clock.now()
    t_slow = math.nan
    while link.clock.now() - t_stop < 10:
        run_for(link, 0.05)
        m = raw_local(link)
        if math.hypot(m.vx, m.vy) < 0.2:
            t_slow = link.clock.now() - t_stop
            break
    gt = link.params.get("GUID_TIMEOUT", 3.0)
    tab.add("velocity stream stops: GUID_TIMEOUT", math.isfinite(t_slow) and gt < t_slow < gt + 3,
            f"speed under 0.2 m/s {t_slow:.1f} s after the last target (GUID_TIMEOUT {gt:g} s)",
            "holds the last velocity GUID_TIMEOUT s, then stops")


def check_nogps(tab: Table, link: RecordingLink, alt: float) -> None:
    """SET_ATTITUDE_TARGET in GUIDED_NOGPS (GCS_MAVLink_Copter.cpp
    handle_message_set_attitude_target; mode_guided.cpp angle_control_run)."""
    ok, what = try_mode(link, "GUIDED_NOGPS")
    tab.add("mode GUIDED_NOGPS in flight", ok, what, "accepted")
    if not ok:
        return
    link.output = "attitude"
    link.gps_denied = True
    a0 = raw_attitude(link)
    yaw_ned = a0.yaw
    up = link.params.get("WPNAV_SPEED_UP") or link.read_param("WPNAV_SPEED_UP") or 250.0
    dn = link.params.get("WPNAV_SPEED_DN") or link.read_param("WPNAV_SPEED_DN") or 150.0
    for thrust, expect in ((0.5, 0.0), (0.6, 0.2 * up * 0.01), (0.4, -0.2 * dn * 0.01)):
        run_for(link, 1.0, lambda t: send_raw_attitude(link, 0, 0, yaw_ned, thrust))
        t0 = link.clock.now()
        run_for(link, 4.0, lambda t: send_raw_attitude(link, 0, 0, yaw_ned, thrust))
        rate = slope(alt_series(link, t0))
        tab.add(f"thrust {thrust} as climb rate", abs(rate - expect) < 0.1,
                f"climb {rate:+.2f} m/s", f"{expect:+.2f} m/s +-0.1 ((t - 0.5) * 2 * "
                f"WPNAV_SPEED_{'UP' if thrust >= 0.5 else 'DN'} {up if thrust >= 0.5 else dn:g} cm/s)")
    # our altitude loop back to alt
    yaw_enu = link.latest_attitude.yaw
    run_for(link, 10.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw_enu, alt))
    z = link.latest_position.z
    tab.add("our altitude loop (thrust from the altitude error)", abs(z - alt) < 0.3,
            f"altitude {z:.2f} m after 10 s", f"{alt:g} m +-0.3")
    # signs: ENU roll +5 (right wing down) and ENU pitch +5 (FLU: nose down)
    for label, r, p in (("roll +5 deg (ENU/FLU = right wing down)", 5 * DEG, 0.0),
                        ("pitch +5 deg (ENU/FLU = nose down)", 0.0, 5 * DEG)):
        run_for(link, 3.0, lambda t: link.send_attitude_target(t, r, p, yaw_enu, alt))
        rolls, pitches = [], []
        t0 = link.clock.now()
        run_for(link, 2.0, lambda t: link.send_attitude_target(t, r, p, yaw_enu, alt))
        for _t, m in link.since(t0, "ATTITUDE"):
            rolls.append(m.roll)
            pitches.append(m.pitch)
        mr, mp = (math.degrees(sum(v) / len(v)) for v in (rolls, pitches))
        m = raw_local(link)
        fwd = math.cos(yaw_ned) * m.vx + math.sin(yaw_ned) * m.vy
        right = -math.sin(yaw_ned) * m.vx + math.cos(yaw_ned) * m.vy
        enu = link.latest_attitude
        if r:
            ok = abs(mr - 5) < 1.0 and abs(mp) < 1.0 and right > 0.3
            want = "ATTITUDE roll +5 +-1 (NED/FRD), moving right"
        else:
            ok = abs(mp + 5) < 1.0 and abs(mr) < 1.0 and fwd > 0.3
            want = "ATTITUDE pitch -5 +-1 (NED/FRD nose down), moving forward"
        tab.add(label, ok,
                f"ATTITUDE roll {mr:+.2f} pitch {mp:+.2f} deg (NED); ours (ENU) roll "
                f"{math.degrees(enu.roll):+.2f} pitch {math.degrees(enu.pitch):+.2f}; body "
                f"velocity forward {fwd:+.2f} right {right:+.2f} m/s", want)
        run_for(link, 4.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw_enu, alt))
    # yaw +30 deg ENU = -30 deg NED
    target = yaw_enu + 30 * DEG
    run_for(link, 5.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, target, alt))
    dyaw = math.degrees(math.remainder(raw_attitude(link).yaw - yaw_ned, 2 * math.pi))
    tab.add("attitude target yaw +30 deg ENU (CCW)", abs(dyaw + 30) < 3,
            f"ATTITUDE.yaw changed by {dyaw:+.1f} deg (NED)", "-30 deg NED +-3")
    # GUID_TIMEOUT for angle control: the last target is held, then level
    run_for(link, 3.0, lambda t: link.send_attitude_target(t, 0.0, 5 * DEG, target, alt))
    t_stop = link.clock.now()
    t_level = math.nan
    while link.clock.now() - t_stop < 10:
        run_for(link, 0.02)
        if abs(raw_attitude(link).pitch) < 1.5 * DEG:
            t_level = link.clock.now() - t_stop
            break
    gt = link.params.get("GUID_TIMEOUT") or link.read_param("GUID_TIMEOUT") or 3.0
    tab.add("attitude stream stops: GUID_TIMEOUT", math.isfinite(t_level) and gt < t_level < gt + 1,
            f"|pitch| under 1.5 deg {t_level:.2f} s after the last target (GUID_TIMEOUT {gt:g} s)",
            "holds the last target GUID_TIMEOUT s, then levels")
    run_for(link, 3.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, target, alt))


def check_takeover(tab: Table, link: RecordingLink, pilot_conn: str) -> None:
    """A pilot changes the mode from a second connection: health().in_commanded_mode."""
    try:
        pilot = mavutil.mavlink_connection(pilot_conn, source_system=250, source_component=190,
                                           autoreconnect=False)
    except Exception as exc:  # noqa: BLE001
        tab.skip("pilot take-over", f"cannot open {pilot_conn}: {exc}")
        return
    try:
        yaw = link.latest_attitude.yaw
        z = link.latest_position.z
        run_for(link, 1.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw, z))
        commanded = link.mode
        t0 = link.clock.now()
        pilot.mav.command_long_send(link.target_system, link.target_component,
                                    mavlink.MAV_CMD_DO_SET_MODE, 0,
                                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2, 0, 0, 0, 0, 0)
        t_seen = math.nan
        while link.clock.now() - t0 < 5:
            run_for(link, 0.02, lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw, z))
            if not link.health(link.clock.now()).in_commanded_mode:
                t_seen = link.clock.now() - t0
                break
        h = link.health(link.clock.now())
        tab.add("pilot take-over (ALT_HOLD from a 2nd connection)",
                math.isfinite(t_seen) and t_seen < 1.5,
                f"commanded {commanded}; health says in_commanded_mode={h.in_commanded_mode}, "
                f"mode {h.mode}, {t_seen * 1e3:.0f} ms after the pilot's command",
                "seen within one HEARTBEAT (1 s)")
        link.release()
    finally:
        pilot.close()


def check_timesync(tab: Table, link: RecordingLink) -> None:
    """TIMESYNC (GCS_Common.cpp handle_timesync: tc1 == 0 is a request, answered)."""
    rtts = []
    for _ in range(5):
        ts1 = time.monotonic_ns()
        t0 = link.clock.now()
        link._send(link.conn.mav.timesync_encode(0, ts1))
        while link.clock.now() - t0 < 1.0:
            run_for(link, 0.01)
            got = [m for _t, m in link.since(t0, "TIMESYNC") if m.ts1 == ts1 and m.tc1 != 0]
            if got:
                rtts.append((time.monotonic_ns() - ts1) * 1e-6)
                break
    own = [m for _t, m in link.log if m.get_type() == "TIMESYNC" and m.tc1 == 0]
    answered = [m for m in (link.tx or []) if m.get_type() == "TIMESYNC" and m.tc1 != 0]
    tab.add("TIMESYNC answered by the vehicle", len(rtts) == 5,
            f"{len(rtts)}/5 answered, RTT " + (f"{min(rtts):.1f}-{max(rtts):.1f} ms" if rtts else "n/a"),
            "5/5")
    tab.add("the vehicle's own TIMESYNC requests answered by our link", None if not own else
            bool(answered), f"vehicle sent {len(own)} requests (tc1 = 0); the link answered "
            f"{len(answered)}", "answered (a GCS should; the mavlink2 work adds it)")


def check_rtl_land(tab: Table, link: RecordingLink) -> None:
    home_d = math.hypot(link.latest_position.x, link.latest_position.y)
    ok, what = try_mode(link, "RTL")
    run_for(link, 4.0)
    d = math.hypot(link.latest_position.x, link.latest_position.y)
    tab.add("mode RTL in flight", ok and link.mode == "RTL",
            f"{what}; distance from home {home_d:.1f} -> {d:.1f} m, altitude "
            f"{link.latest_position.z:.1f} m after 4 s", "accepted; climbs to RTL_ALT / returns")
    check_land(tab, link, "LAND (action) to disarm", lambda: link.latest_position.z)


def check_heartbeat_loss(tab: Table, link: RecordingLink, pid: int | None) -> None:
    if pid is None:
        tab.skip("vehicle heartbeat loss", "no SITL pid (--sitl-pid) to stop")
        return
    run_for(link, 1.0)
    os.kill(pid, signal.SIGSTOP)
    t0 = link.clock.now()
    t_det = math.nan
    try:
        while link.clock.now() - t0 < 4.0:
            run_for(link, 0.05)
            if link.health(link.clock.now()).heartbeat_age_s > 2.0 and not math.isfinite(t_det):
                t_det = link.clock.now() - t0
    finally:
        os.kill(pid, signal.SIGCONT)
    t1 = link.clock.now()
    t_back = math.nan
    while link.clock.now() - t1 < 5.0:
        run_for(link, 0.05)
        if link.health(link.clock.now()).heartbeat_age_s < 1.2:
            t_back = link.clock.now() - t1
            break
    tab.add("vehicle heartbeat loss (SITL stopped 4 s)",
            math.isfinite(t_det) and t_det < 3.1 and math.isfinite(t_back),
            f"heartbeat_age_s > 2 s seen {t_det:.1f} s after the stop (last HEARTBEAT up to 1 s "
            f"before); back {t_back:.1f} s after SIGCONT", "silence over 2 s seen by 3 s; recovers")


# ------------------------------------------------------------------ GPS-denied (--gps-denied)

#: Added to the SITL defaults for the GPS-denied pass: no GPS driver at all (what a
#: GPS-less airframe has; SIM_GPS1_ENABLE 0 would keep the driver and lose the fix),
#: and SITL's perfect downward rangefinder (RNGFND1_TYPE 100 = SIM), 20 m range.
GPS_DENIED_PARAMS = {"GPS1_TYPE": 0, "RNGFND1_TYPE": 100, "RNGFND1_MAX": 20,
                     "RNGFND1_ORIENT": 25}


def gps_denied_defaults(defaults: str, workdir: Path) -> str:
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / "gps_denied.parm"
    out.write_text(Path(defaults).read_text() + "\n# tools/sitl_check.py --gps-denied\n"
                   + "".join(f"{k} {v}\n" for k, v in GPS_DENIED_PARAMS.items()))
    return str(out)


def sim_height(link: RecordingLink, ground_amsl: float) -> float:
    """SITL's true height (m) above the take-off ground: SIM_STATE.alt is the simulated
    airframe's own altitude (SIM::sim_state_send, libraries/SITL/SITL.cpp)."""
    for _t, m in reversed(link.log):
        if m.get_type() == "SIM_STATE":
            return m.alt - ground_amsl
    return math.nan


def check_gps_denied_cli(tab: Table, conn: str) -> None:
    r = agc("uav", "status", conn, "--timeout", "30", "--listen", "3", "--json")
    try:
        st = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        tab.add("agc uav status (no GPS): altitude source", False,
                f"exit {r.returncode}: {(r.stderr or r.stdout)[-300:]!r}", "")
        return
    row = [ln for ln in r.stdout.splitlines() if ln.startswith("altitude")]
    tab.add("agc uav status (no GPS): altitude source",
            r.returncode == 0 and st["altitude_source"] == "SCALED_PRESSURE"
            and st["position_m"] is None,
            f"GPS {st['gps_fix']}, EKF pos {st['ekf_position_ok']}, position {st['position_m']}; "
            f"{row[0].strip() if row else '(no altitude row)'}",
            "SCALED_PRESSURE on the ground (the rangefinder reads under its minimum)")


def check_gps_denied_streams(tab: Table, link: RecordingLink) -> None:
    """What ArduCopter sends without an origin (GCS_Common.cpp send_local_position,
    send_global_position_int, send_vfr_hud, send_scaled_pressure, send_distance_sensor)."""
    for mid in (mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_AHRS2):
        link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 2e5)
    t0 = link.clock.now()
    run_for(link, 5.0)
    span = link.clock.now() - t0
    n = {k: len(link.since(t0, k)) for k in ("LOCAL_POSITION_NED", "HOME_POSITION",
                                             "SCALED_PRESSURE", "DISTANCE_SENSOR",
                                             "GLOBAL_POSITION_INT", "SIM_STATE")}
    gpi = link.since(t0, "GLOBAL_POSITION_INT")
    ds = link.since(t0, "DISTANCE_SENSOR")
    vfr = link.since(t0, "VFR_HUD")
    ahrs2 = link.since(t0, "AHRS2")
    g = gpi[-1][1] if gpi else None
    d = ds[-1][1] if ds else None
    ok = (n["LOCAL_POSITION_NED"] == 0 and n["HOME_POSITION"] == 0
          and abs(n["SCALED_PRESSURE"] / span - 20) < 3 and g is not None and g.lat == 0)
    tab.add("streams without an EKF origin (5 s)", ok,
            f"LOCAL_POSITION_NED {n['LOCAL_POSITION_NED']}, HOME_POSITION {n['HOME_POSITION']}, "
            f"SCALED_PRESSURE {n['SCALED_PRESSURE'] / span:.1f} Hz "
            f"({link.pressure_hpa:.2f} hPa), DISTANCE_SENSOR {n['DISTANCE_SENSOR'] / span:.1f} Hz"
            + (f" ({d.current_distance} cm, min {d.min_distance}, orient {d.orientation})" if d else "")
            + (f"; GLOBAL_POSITION_INT lat {g.lat} lon {g.lon} alt {g.alt} relative_alt "
               f"{g.relative_alt} mm" if g else "")
            + (f"; VFR_HUD.alt {vfr[-1][1].alt:g}" if vfr else "")
            + (f"; AHRS2 alt {ahrs2[-1][1].altitude:g} lat {ahrs2[-1][1].lat}" if ahrs2 else "")
            + f"; EKF flags 0x{link.ekf_flags or 0:x}",
            "no LOCAL_POSITION_NED / HOME_POSITION; SCALED_PRESSURE 20 Hz; GLOBAL_POSITION_INT lat 0")


def hold_stats(link: RecordingLink, seconds: float, alt: float, ground_amsl: float,
               command) -> dict:
    """Fly ``command`` for ``seconds``; at each SIM_STATE: truth, ours, relative_alt."""
    t0 = link.clock.now()
    run_for(link, seconds, command)
    truth = [m.alt - ground_amsl for _t, m in link.since(t0, "SIM_STATE")]
    rel = [m.relative_alt * 1e-3 for _t, m in link.since(t0, "GLOBAL_POSITION_INT")]
    p0 = link.ground_pressure_hpa
    ours = [baro_height(m.press_abs, p0) for _t, m in link.since(t0, "SCALED_PRESSURE")] \
        if p0 else []
    err = [z - alt for z in truth]
    mean = lambda v: sum(v) / len(v) if v else math.nan  # noqa: E731
    return {"n": len(truth), "mean_err": mean(err),
            "rms_err": math.sqrt(mean([e * e for e in err])) if err else math.nan,
            "max_err": max((abs(e) for e in err), default=math.nan),
            "baro_mean": mean(ours), "truth_mean": mean(truth), "rel_mean": mean(rel)}


def check_gps_denied_flight(tab: Table, link: RecordingLink, alt: float) -> None:
    """GUIDED_NOGPS without a GPS: arm, take off on the baro, hold, stale baro, the
    rangefinder, land (mode_guided.cpp angle_control_run; AP_Arming_Copter::arm)."""
    link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SIM_STATE, 1e5)
    link.gps_denied, link.output = True, "attitude"
    link.altitude_sources = ("LOCAL_POSITION_NED", "SCALED_PRESSURE")    # baro only first
    run_for(link, 1.0)
    ground_amsl = sim_height(link, 0.0)    # SIM_STATE.alt on the ground, before arming
    t_try = link.clock.now()
    err = start_flight_retrying(link, alt)
    if err is not None:
        tab.add("GUIDED_NOGPS + arm without GPS", False, err, "accepted")
        return
    tab.add("GUIDED_NOGPS + arm without GPS", link.mode == "GUIDED_NOGPS" and link.armed,
            f"after {link.clock.now() - t_try:.0f} s of tries; mode {link.mode}, armed "
            f"{link.armed}; ground pressure {link.ground_pressure_hpa:.3f} hPa, source "
            f"{link.altitude_source}", "GUIDED_NOGPS, armed, SCALED_PRESSURE")
    yaw = link.latest_attitude.yaw
    hold = lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw, alt)  # noqa: E731
    t0 = link.clock.now()
    t95, peak = math.nan, 0.0
    while link.clock.now() - t0 < 25:
        run_for(link, 0.1, hold)
        h = sim_height(link, ground_amsl)
        peak = max(peak, h)
        if h >= 0.95 * alt and not math.isfinite(t95):
            t95 = link.clock.now() - t0
        if math.isfinite(t95) and link.clock.now() - t0 > t95 + 5:
            break
    tab.add(f"take-off to {alt:g} m on the baro (our climb loop)",
            math.isfinite(t95) and peak < alt + 0.3,
            f"true height 95 % in {t95:.1f} s, peak {peak:.2f} m; source {link.altitude_source}",
            f"reaches {alt:g} m, overshoot < 0.3 m")
    st = hold_stats(link, 20.0, alt, ground_amsl, hold)
    tab.add(f"hold {alt:g} m on SCALED_PRESSURE, 20 s (error vs SIM_STATE truth)",
            st["n"] > 50 and abs(st["mean_err"]) < 0.3 and st["max_err"] < 0.5,
            f"{st['n']} SIM_STATE: true height mean error {st['mean_err']:+.3f} m, rms "
            f"{st['rms_err']:.3f}, max {st['max_err']:.3f}; our baro height mean "
            f"{st['baro_mean']:.3f} m vs true {st['truth_mean']:.3f}; ArduCopter's "
            f"relative_alt mean {st['rel_mean']:.3f} m", "mean error < 0.3 m, max < 0.5 m")
    # A stale baro: SCALED_PRESSURE stopped (interval -1); asked for 2 m more.
    link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, -1)
    run_for(link, 1.0, hold)
    h0 = sim_height(link, ground_amsl)
    n_tx = len(link.tx)
    src_stale = link.altitude_source
    run_for(link, 4.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw, alt + 2.0))
    thr = [m.thrust for m in link.tx[n_tx:] if m.get_type() == "SET_ATTITUDE_TARGET"]
    dh = sim_height(link, ground_amsl) - h0
    tab.add("stale baro (SCALED_PRESSURE stopped): no climb",
            src_stale == "none" and thr and all(x == 0.5 for x in thr) and abs(dh) < 0.3,
            f"source {src_stale}; {len(thr)} targets for {alt + 2:g} m, thrust "
            f"{min(thr, default=math.nan):g}..{max(thr, default=math.nan):g}; true height "
            f"changed {dh:+.2f} m in 4 s", "source none, thrust 0.5 (hold), |change| < 0.3 m")
    link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, 5e4)
    run_for(link, 8.0, hold)
    # The rangefinder: first in the default order once in range.
    link.altitude_sources = ALTITUDE_SOURCES
    run_for(link, 1.0, hold)
    src = link.altitude_source
    st = hold_stats(link, 10.0, alt, ground_amsl, hold)
    rng = link.altitude_reading("DISTANCE_SENSOR")
    tab.add(f"hold {alt:g} m on DISTANCE_SENSOR (default order), 10 s", src == "DISTANCE_SENSOR"
            and st["n"] > 25 and abs(st["mean_err"]) < 0.3 and st["max_err"] < 0.5,
            f"source {src}; true height mean error {st['mean_err']:+.3f} m, rms "
            f"{st['rms_err']:.3f}, max {st['max_err']:.3f}; rangefinder "
            f"{rng.z if rng else math.nan:.3f} m, baro {st['baro_mean']:.3f} m",
            "DISTANCE_SENSOR; mean error < 0.3 m, max < 0.5 m")
    check_land(tab, link, "LAND without GPS to disarm (SIM_STATE height)",
               lambda: sim_height(link, ground_amsl))


#: The vehicle-side failsafes the GPS-denied session relies on, set as a user would:
#: FS_GCS_ENABLE 1 (RTL, which without a position becomes LAND:
#: Copter::set_mode_RTL_or_land_with_pause), FS_GCS_TIMEOUT 5 s (its default), and the
#: low-battery failsafe: BATT_LOW_VOLT 11.0 V for BATT_LOW_TIMER 5 s -> BATT_FS_LOW_ACT
#: 1 (Land).  (All three default to off in ArduPilot's copter SITL parameters.)
FAILSAFE_PARAMS = {"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 5, "BATT_LOW_VOLT": 11.0,
                   "BATT_LOW_TIMER": 5, "BATT_FS_LOW_ACT": 1}


def set_param(link: RecordingLink, name: str, value: float) -> float | None:
    """PARAM_SET, then the vehicle's PARAM_VALUE echo (None when none came)."""
    link.params.pop(name, None)
    link._send(link.conn.mav.param_set_encode(link.target_system, link.target_component,
                                              name.encode(), float(value),
                                              mavlink.MAV_PARAM_TYPE_REAL32))
    t0 = link.clock.now()
    while link.clock.now() - t0 < 2.0 and name not in link.params:
        run_for(link, 0.05)
    return link.params.get(name)


def fly_nogps(tab: Table, link: RecordingLink, alt: float, label: str) -> bool:
    """GUIDED_NOGPS, arm, climb to ``alt`` on the link's altitude and hold 3 s."""
    link.gps_denied, link.output = True, "attitude"
    err = start_flight_retrying(link, alt)
    if err is not None:
        tab.add(f"{label}: GUIDED_NOGPS take-off", False, err, "accepted")
        return False
    yaw = link.latest_attitude.yaw
    run_for(link, 12.0, lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw, alt))
    a = link.fresh_altitude()
    ok = a is not None and abs(a.z - alt) < 0.3
    tab.add(f"{label}: GUIDED_NOGPS take-off", ok,
            f"mode {link.mode}, {a.z if a else math.nan:.2f} m from {link.altitude_source}",
            f"{alt:g} m +-0.3")
    return ok


def wait_mode_change(link: RecordingLink, from_mode: str, seconds: float, each=None) -> float:
    t0 = link.clock.now()
    while link.clock.now() - t0 < seconds:
        run_for(link, 0.05, each)
        if link.mode != from_mode:
            return link.clock.now() - t0
    return math.nan


def failsafe_pass(tab: Table, a) -> None:
    """The vehicle's own failsafes in the paper's setting (no GPS, GUIDED_NOGPS):
    the GCS failsafe when the ground station's HEARTBEATs stop
    (Copter::failsafe_gcs_check: only HEARTBEAT, RC override and MANUAL_CONTROL from
    MAV_GCS_SYSID count, GCS_Common.cpp sysid_mygcs_seen -- our attitude targets do
    not) and the low-battery failsafe (Copter::handle_battery_failsafe), the battery
    pulled down with SITL's SIM_BATT_VOLTAGE."""
    print("failsafes (GPS1_TYPE 0, GUIDED_NOGPS):", flush=True)
    link = RecordingLink(a.conn, heartbeat_timeout_s=30.0, stream_check_s=10.0,
                         gps_denied=True, output="attitude")
    try:
        got = {k: set_param(link, k, v) for k, v in FAILSAFE_PARAMS.items()}
        tab.add("failsafe parameters set (PARAM_SET echoed)",
                all(got[k] is not None and abs(got[k] - v) < 1e-3
                    for k, v in FAILSAFE_PARAMS.items()),
                ", ".join(f"{k} {v}" for k, v in got.items()), "each echoed")
        if not fly_nogps(tab, link, a.alt, "GCS failsafe"):
            return
        # The ground station dies: no HEARTBEAT, no target (the link's thread stopped).
        link._stop.set()
        link._hb_thread.join(2.0)
        t0 = link.hb_sent_t
        changed = wait_mode_change(link, "GUIDED_NOGPS", 15.0)
        dt = link.clock.now() - t0 if math.isfinite(changed) else math.nan   # since our last HB
        texts = [m.text for _t, m in link.since(t0, "STATUSTEXT")]
        gt = link.params.get("FS_GCS_TIMEOUT", 5.0)
        tab.add("GCS failsafe: our HEARTBEATs stop in GUIDED_NOGPS", link.mode == "LAND" and
                math.isfinite(dt) and gt - 1.2 < dt < gt + 2.0,
                f"mode {link.mode} {dt:.1f} s after our last HEARTBEAT; texts {texts[:3]}",
                f"LAND (RTL needs a position) after FS_GCS_TIMEOUT {gt:g} s")
        check_disarms(tab, link, "GCS failsafe")
    finally:
        link.close()
    # A new ground station (heartbeats again) for the battery failsafe.
    link = RecordingLink(a.conn, heartbeat_timeout_s=30.0, stream_check_s=10.0,
                         gps_denied=True, output="attitude")
    try:
        set_param(link, "SIM_BATT_VOLTAGE", 12.6)
        run_for(link, 2.0)
        if not fly_nogps(tab, link, a.alt, "battery failsafe"):
            return
        yaw = link.latest_attitude.yaw
        hold = lambda t: link.send_attitude_target(t, 0.0, 0.0, yaw, a.alt)  # noqa: E731
        v_before = link.battery_v
        t0 = link.clock.now()
        set_param(link, "SIM_BATT_VOLTAGE", 10.6)
        dt = wait_mode_change(link, "GUIDED_NOGPS", 25.0, hold)
        texts = [m.text for _t, m in link.since(t0, "STATUSTEXT")]
        h = link.health(link.clock.now())
        lt = link.params.get("BATT_LOW_TIMER", 5.0)
        tab.add("battery failsafe: BATT_LOW_VOLT crossed in GUIDED_NOGPS",
                link.mode == "LAND" and math.isfinite(dt) and lt - 0.5 < dt < lt + 4.0
                and not h.in_commanded_mode,
                f"battery {v_before:.2f} -> {link.battery_v:.2f} V; mode {link.mode} {dt:.1f} s "
                f"after SIM_BATT_VOLTAGE 10.6; link health in_commanded_mode "
                f"{h.in_commanded_mode}; texts {texts[:3]}",
                f"LAND after BATT_LOW_TIMER {lt:g} s; the link sees it leave GUIDED_NOGPS")
        link.release()
        check_disarms(tab, link, "battery failsafe")
    finally:
        link.close()


def check_disarms(tab: Table, link: RecordingLink, what: str, timeout_s: float = 40.0) -> None:
    """Wait (reading the link) until the vehicle disarms after a failsafe's LAND."""
    t1 = link.clock.now()
    while link.armed and link.clock.now() - t1 < timeout_s:
        run_for(link, 0.2)
    tab.add(f"{what}: lands and disarms", not link.armed,
            f"disarmed {link.clock.now() - t1:.1f} s after the mode change", "disarmed")


def gps_denied_pass(tab: Table, a) -> None:
    print("GPS-denied (GPS1_TYPE 0, SITL rangefinder):", flush=True)
    check_gps_denied_cli(tab, a.conn)
    link = RecordingLink(a.conn, heartbeat_timeout_s=30.0, stream_check_s=10.0,
                         gps_denied=True, output="attitude")
    try:
        check_gps_denied_streams(tab, link)
        check_gps_denied_flight(tab, link, a.alt)
    finally:
        link.close()


def default_pass(tab: Table, a, tmp: Path, pid: int | None) -> None:
    """The checks with ArduPilot's default SITL copter (GPS on)."""
    print("agc uav status / monitor / run --check against SITL:", flush=True)
    check_cli(tab, a.conn)
    check_run_preflight(tab, a.conn, tmp)
    print("the link:", flush=True)
    t0 = time.monotonic()
    link = RecordingLink(a.conn, heartbeat_timeout_s=30.0, stream_check_s=10.0,
                         gps_denied=False, output="velocity")
    tab.add("open (HEARTBEAT, streams)", link.autopilot == "ardupilot"
            and link.vehicle_type == mavlink.MAV_TYPE_QUADROTOR,
            f"{time.monotonic() - t0:.1f} s; autopilot {link.autopilot}, type "
            f"{link.vehicle_type}, system {link.target_system}/{link.target_component}, "
            f"mode {link.mode}", "ardupilot, MAV_TYPE_QUADROTOR")
    boot_t = link.clock.now()
    try:
        check_streams(tab, link)
        check_early_arm(tab, link)
        check_ground_modes(tab, link)
        for name in ("GUID_TIMEOUT", "GUID_OPTIONS", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN",
                     "FS_GCS_ENABLE", "DISARM_DELAY", "RTL_ALT"):
            link.read_param(name)
        tab.add("parameters read (PARAM_REQUEST_READ)", "GUID_TIMEOUT" in link.params,
                ", ".join(f"{k} {v:g}" for k, v in sorted(link.params.items())), "answered")
        ekf_ok = wait_ekf(tab, link, boot_t)
        if ekf_ok:
            check_position_streams(tab, link)
        if ekf_ok and check_takeoff(tab, link, a.alt):
            check_velocity(tab, link, a.alt)
            check_nogps(tab, link, a.alt)
            check_takeover(tab, link, a.pilot_conn)
            check_timesync(tab, link)
            check_rtl_land(tab, link)
        else:
            tab.skip("flight checks", "no take-off")
        check_clock(tab, link)
        check_heartbeat_loss(tab, link, pid)
    finally:
        link.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arducopter", help="the SITL binary (build/sitl/bin/arducopter)")
    ap.add_argument("--defaults", help="SITL default parameters "
                    "(Tools/autotest/default_params/copter.parm)")
    ap.add_argument("--no-start", action="store_true", help="check a SITL already running")
    ap.add_argument("--sitl-pid", type=int, default=None,
                    help="with --no-start: SITL's pid, for the heartbeat-loss check")
    ap.add_argument("--conn", default="tcp:127.0.0.1:5760", help="the link's connection")
    ap.add_argument("--pilot-conn", default="tcp:127.0.0.1:5762",
                    help="a second connection, for the pilot take-over check")
    ap.add_argument("--alt", type=float, default=5.0, help="take-off altitude (m)")
    ap.add_argument("--gps-denied", action="store_true",
                    help="the GPS-denied pass instead: SITL with GPS1_TYPE 0 and a simulated "
                         "rangefinder, GUIDED_NOGPS on the baro / rangefinder")
    ap.add_argument("--failsafes", action="store_true",
                    help="the failsafe pass instead: SITL without GPS, FAILSAFE_PARAMS set, "
                         "the GCS failsafe (our heartbeats stop) and the low-battery failsafe")
    ap.add_argument("--json", dest="json_path", default=None, help="write the table as JSON")
    ap.add_argument("--workdir", default=None, help="SITL's folder (default: a temporary one)")
    a = ap.parse_args(argv)
    tmp = Path(a.workdir or tempfile.mkdtemp(prefix="agc-sitl-"))
    proc = None
    pid = a.sitl_pid
    if not a.no_start:
        if not (a.arducopter and a.defaults):
            ap.error("give --arducopter and --defaults (or --no-start for a running SITL)")
        defaults = gps_denied_defaults(a.defaults, tmp) if a.gps_denied or a.failsafes \
            else a.defaults
        proc = start_sitl(a.arducopter, defaults, tmp)
        pid = proc.pid
        time.sleep(1.0)
    tab = Table()
    t_start = time.monotonic()
    try:
        if a.failsafes:
            failsafe_pass(tab, a)
        elif a.gps_denied:
            gps_denied_pass(tab, a)
        else:
            default_pass(tab, a, tmp, pid)
    except Exception as exc:  # noqa: BLE001 - a crash is a row too, then the table
        import traceback

        traceback.print_exc()
        tab.add("script", False, f"stopped by {type(exc).__name__}: {exc}", "runs to the end")
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
    tab.skip("PX4", "no PX4 SITL here: OFFBOARD entry, COM_OF_LOSS_T, MPC_THR_HOVER unchecked")
    tab.print()
    print(f"{time.monotonic() - t_start:.0f} s; load average {os.getloadavg()}")
    if a.json_path:
        Path(a.json_path).write_text(json.dumps(tab.rows, indent=1))
    return 1 if any(r["verdict"] == "FAIL" for r in tab.rows) else 0


if __name__ == "__main__":
    sys.exit(main())
