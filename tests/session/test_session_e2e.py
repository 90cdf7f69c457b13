"""End to end: `agc sim` with the real firmware in the real MicroPython interpreter, the
record it writes, `agc plot` from that record alone, and the orderly stop on Ctrl-C and
on errors."""

from __future__ import annotations

import base64
import math

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.sim.rig import run_simulation
from ground.infra.record import TOPICS, read_record
from protocol import messages as pm
from protocol.host import decode


def test_agc_sim_short_with_the_firmware_in_micropython(tmp_path):
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["sim", "short", "--quiet", "--out", str(out), "--seed", "1"])
    assert res.exit_code == 0, res.output
    assert "waypoints reached      2/2" in res.output
    assert "UGV in view            100.0 %" in res.output
    for name in ("trajectories", "d_alpha", "attitude", "tracking"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000

    data = read_record(out / "record.mcap")
    assert data.meta["mode"] == "sil" and data.summary["reason"] == "route complete"
    for topic in ("/uav/pose", "/ugv/pose_estimate", "/truth/uav/pose", "/truth/ugv/pose",
                  "/uav/camera", "/log", "/vision/detection", "/session/estimate", "/ugv/setpoint", "/uav/command", "/ugv/wire",
                  "/ugv/telemetry", "/session/waypoint", "/sim/truth", "/session/phase"):
        assert data.messages(topic), topic
    # Estimate and truth apart, under the same Foxglove schema: the video's UGV pose
    # lands within a few cm of the true one at the same capture time.
    truth = {round(t, 6): m["pose"]["position"] for t, m in data.messages("/truth/ugv/pose")}
    est = [(round(t, 6), m["pose"]["position"]) for t, m in data.messages("/ugv/pose_estimate")]
    errs = [math.hypot(p["x"] - truth[t]["x"], p["y"] - truth[t]["y"]) for t, p in est if t in truth]
    assert len(errs) > 0.9 * len(est) and sorted(errs)[len(errs) // 2] < 0.05
    # The firmware answered over the pty: its HELLO (unix board), ACK and TELEMETRY.
    rx = b"".join(bytes.fromhex(m["hex"]) for _, m in data.messages("/ugv/wire") if m["dir"] == "rx")
    msgs = [m for m in decode(rx) if hasattr(m, "fields")]
    names = {m.name for m in msgs}
    assert {"HELLO", "ACK", "TELEMETRY"} <= names
    hello = next(m for m in msgs if m.name == "HELLO")
    assert hello.fields["role"] in (pm.ROLE_UNIX, "unix")
    driving = [m for m in msgs if m.name == "TELEMETRY" and m.fields["state"] in (pm.ST_DRIVING, "driving")]
    assert driving and max(abs(m.fields["left"]) + abs(m.fields["right"]) for m in driving) > 0.05
    # ~50 Hz SETPOINT frames on the wire while tracking.
    tx = b"".join(bytes.fromhex(m["hex"]) for _, m in data.messages("/ugv/wire") if m["dir"] == "tx")
    sp = [m for m in decode(tx) if getattr(m, "name", "") == "SETPOINT"]
    t_track = next(t for t, m in data.messages("/session/phase") if m["phase"] == "track")
    assert len(sp) >= 0.9 * 50 * (data.messages("/ugv/setpoint")[-1][0] - t_track)
    # JPEG camera frames at the reduced rate.
    imgs = data.messages("/uav/camera")
    assert base64.b64decode(imgs[0][1]["data"])[:2] == b"\xff\xd8"
    assert 1.5 <= len(imgs) / data.summary["duration_s"] <= 2.5
    # Foxglove's schema names.
    assert TOPICS["/uav/pose"] == "foxglove.PoseInFrame"

    again = tmp_path / "again"
    res = CliRunner().invoke(cli, ["plot", str(out / "record.mcap"), "--out", str(again)])
    assert res.exit_code == 0, res.output
    assert "waypoints reached      2/2" in res.output
    assert sorted(p.name for p in again.glob("*.png")) == sorted(p.name for p in out.glob("*.png"))


@pytest.mark.parametrize("exc, reason", [(KeyboardInterrupt, "interrupted"),
                                         (RuntimeError, "error: boom")])
def test_orderly_stop_on_ctrl_c_and_on_errors(tmp_path, scenario_factory, exc, reason):
    def on_tick(session, t):
        if t >= 8.0:
            raise exc("boom")

    sc = scenario_factory(duration=30.0)
    with pytest.raises(exc):
        run_simulation(sc, tmp_path, mode="dynamics", on_tick=on_tick)
    data = read_record(tmp_path / "record.mcap")
    assert reason in data.summary["reason"]
    phases = data.messages("/session/phase")
    assert phases[-1][1]["phase"] == "stop" and reason in phases[-1][1]["reason"]
    # The last frame to the UGV is a STOP, and the UAV's last command is a level hover.
    tx = [bytes.fromhex(m["hex"]) for _, m in data.messages("/ugv/wire") if m["dir"] == "tx"]
    last = decode(tx[-1])[0]
    assert last.name == "STOP"
    cmd = data.messages("/uav/command")[-1][1]
    assert cmd["mode"] == "stop" and (cmd["roll"], cmd["pitch"]) == (0.0, 0.0)
    assert cmd["z"] == sc.uav.hover_altitude
    # Nothing recorded before the stop is lost: 8 s of 50 Hz setpoints are there.
    assert len(data.messages("/ugv/setpoint")) > 40 * 5
    assert data.messages("/sim/truth")[-1][0] >= 7.9


def test_unknown_scenario_and_bad_options_are_one_line_errors(tmp_path):
    res = CliRunner().invoke(cli, ["sim", "nosuchscenario", "--quiet", "--out", str(tmp_path)])
    assert res.exit_code != 0 and "unknown scenario" in str(res.exception or res.output)
    res = CliRunner().invoke(cli, ["sim", "--seed", "x"])
    assert res.exit_code == 2 and "seed" in res.output
    res = CliRunner().invoke(cli, ["plot", str(tmp_path / "missing.mcap")])
    assert res.exit_code != 0 and "no session record" in str(res.exception or res.output)


def test_software_in_the_loop_is_deterministic_for_a_seed(tmp_path, scenario_factory):
    def run(name):
        sc = scenario_factory(duration=10.0)
        run_simulation(sc, tmp_path / name, seed=5, mode="sil")
        d = read_record(tmp_path / name / "record.mcap")
        # The robots' trajectories and every frame sent to the firmware, with its time.
        # (Frames *from* the firmware are not compared: a pty may hand them over a
        # tick later, see the report; the control path does not depend on them.)
        return ([m for _, m in d.messages("/sim/truth")],
                [(t, m["hex"]) for t, m in d.messages("/ugv/wire") if m["dir"] == "tx"])

    a, b = run("a"), run("b")
    assert len(a[0]) > 250 and len(a[1]) > 300 and a == b


def test_a_board_that_goes_silent_or_refuses_stops_the_session(tmp_path, scenario_factory):
    from ground.errors import LinkError, ProtocolMismatch

    def silence(session, t):
        if t >= 6.0:
            session.ugv.board.read = lambda: b""  # the downlink died: nothing reaches us

    with pytest.raises(LinkError, match="has sent nothing"):
        run_simulation(scenario_factory(duration=30.0), tmp_path / "silent", mode="dynamics",
                       on_tick=silence)
    data = read_record(tmp_path / "silent" / "record.mcap")
    assert data.messages("/session/phase")[-1][1]["phase"] == "stop"

    def refuse(session, t):
        if t >= 6.0 and not refused:
            # Another ground station of protocol major 2 says HELLO on the same radio
            # channel: the firmware refuses to drive and flags TF_REFUSING in TELEMETRY.
            from protocol.host import encode

            session.ugv.board.feed(encode("HELLO", major=2, minor=0, fingerprint=1, sw_major=0,
                                          sw_minor=1, sw_patch=0, role=pm.ROLE_GROUND, status=0))
            refused.append(t)

    refused: list[float] = []

    with pytest.raises(ProtocolMismatch, match="agc flash"):
        run_simulation(scenario_factory(duration=30.0), tmp_path / "refuse", mode="dynamics",
                       on_tick=refuse)
