"""The fault campaign: faults injected where a field team meets them, judged from the
wire and the wheels, the same table from a local process pool and from a Dask cluster."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ground.errors import ConfigError
from ground.infra.firmware_files import load_firmware_module
from ground.sim.campaign import (campaign_from_dict, comparable, format_table, load_campaign,
                                 run_tasks, summarize, DEFAULT_CAMPAIGN)
from ground.sim.faults import Fault, Judge, RadioFaults
from protocol import messages as pm
from protocol.codec import Encoder


def _setpoint(d_mm: int, alpha_e4: int, wp: int = 1) -> bytes:
    enc = Encoder()
    n = enc.encode(pm.SETPOINT, [d_mm, alpha_e4, wp, 0])
    return bytes(enc.buf[:n])


def _law(d_mm: int, alpha_e4: int) -> tuple[int, int]:
    law = load_firmware_module("law")
    cfg = load_firmware_module("config").DEFAULTS
    return law.wheel_speeds(d_mm, alpha_e4, cfg["k_e4"], cfg["l_mm"], cfg["track_mm"], cfg["vmax_mm_s"])


# ---------------------------------------------------------------------------- the judge
def test_judge_accepts_the_law_of_a_sent_setpoint_and_flags_any_other_motion():
    judge = Judge({})
    judge.sent(1.00, _setpoint(1500, 4005))
    left, right = _law(1500, 4005)
    assert (left, right) != (0, 0)
    judge.output(1.01, left, right, pm.ST_DRIVING)
    judge.output(1.02, 0, 0, pm.ST_FAILSAFE)  # stopping is never wrong
    assert judge.wrong_motion == []
    assert judge.stale_ms_max == pytest.approx(10.0)
    # What a board that trusted a corrupted frame (d 1.5 m -> 2.5 m) would drive:
    bad = _law(2500, 4005)
    judge.output(1.03, *bad, pm.ST_DRIVING)
    assert len(judge.wrong_motion) == 1 and judge.wrong_motion[0]["left_mm_s"] == bad[0]
    assert judge.stopped_after(1.015) == pytest.approx(1.02)


def test_judge_uses_the_genuine_config_and_refuses_a_slew_limit():
    cfg_mod = load_firmware_module("config")
    cfg = dict(cfg_mod.DEFAULTS, k_e4=1500, vmax_mm_s=300)
    wire = [0] * 6
    cfg_mod.wire_values(cfg, wire)
    enc = Encoder()
    n = enc.encode(pm.CONFIG, wire)
    judge = Judge({})
    judge.sent(0.5, bytes(enc.buf[:n]))
    assert judge.cfg["k_e4"] == 1500 and judge.cfg["vmax_mm_s"] == 300
    judge.sent(1.0, _setpoint(3000, 0))
    law = load_firmware_module("law")
    new = law.wheel_speeds(3000, 0, 1500, cfg["l_mm"], cfg["track_mm"], 300)
    assert new != _law(3000, 0)  # the CONFIG matters for this setpoint
    judge.output(1.0, *new, pm.ST_DRIVING)
    assert judge.wrong_motion == []
    judge.output(1.01, *_law(3000, 0), pm.ST_DRIVING)  # the boot config's law: not sent
    assert len(judge.wrong_motion) == 1
    with pytest.raises(ConfigError, match="slew"):
        Judge({"accel_mm_s2": 500})


# ---------------------------------------------------------------------------- the radio
class _Link:
    def __init__(self):
        self.wire = []
        self.rx = b""

    def _write(self, data):
        self.wire.append(data)

    def _read(self):
        out, self.rx = self.rx, b""
        return out


def _radio(fault, t):
    link = _Link()
    judge = Judge({})
    radio = RadioFaults(fault, 0, lambda: t[0], judge)
    radio.wrap(link)
    return link, radio, judge


def test_dropout_silences_both_directions_only_inside_its_window():
    t = [0.0]
    link, radio, judge = _radio(Fault("dropout", at_s=1.0, duration_s=0.5), t)
    for k in range(20):
        t[0] = 0.1 * k
        link.rx = b"\x01\x02"
        assert link._read() == (b"" if 1.0 <= t[0] < 1.5 else b"\x01\x02")
        link._write(_setpoint(1000 + k, 0))
    assert judge.setpoints_sent == 20  # the judge saw every genuine frame
    assert len(link.wire) == 15 and radio.frames_dropped == 5
    assert radio.last_intact_t == pytest.approx(1.9)


@pytest.mark.parametrize("kind", ["none", "gps_loss", "uav_silent", "occlusion", "freeze"])
def test_faults_that_are_not_the_radios_pass_every_frame(kind):
    """A GPS loss, a silent UAV, a video fault (and the reference run, whose Fault()
    still has a default window) must not touch the radio inside their window: the
    board gets every frame the ground wrote, both ways."""
    t = [0.0]
    link, radio, judge = _radio(Fault(kind, at_s=0.5, duration_s=math.inf), t)
    for k in range(20):
        t[0] = 0.1 * k
        link.rx = b"\x01\x02"
        assert link._read() == b"\x01\x02"
        link._write(_setpoint(1000 + k, 0))
    assert len(link.wire) == 20 and radio.frames_dropped == 0 and radio.frames_altered == 0


def test_corruption_delay_reorder_and_duplicates_on_the_uplink():
    t = [0.0]
    link, radio, _ = _radio(Fault("corrupt", at_s=0.0, duration_s=math.inf, rate=1.0), t)
    f = _setpoint(1500, 4005)
    link._write(f)
    assert all(a != b for a, b in zip(link.wire[0], f))  # every byte replaced

    link, radio, _ = _radio(Fault("delay", at_s=0.0, duration_s=1.0, delay_s=0.06), t)
    t[0] = 0.0
    link._write(b"A")
    t[0] = 0.02
    link._write(b"B")
    radio.release(0.05)
    assert link.wire == []
    radio.release(0.06)
    assert link.wire == [b"A"]
    radio.release(0.08)
    assert link.wire == [b"A", b"B"]

    link, radio, _ = _radio(Fault("reorder", at_s=0.0, duration_s=math.inf, rate=1.0), t)
    for b in (b"1", b"2", b"3", b"4"):
        link._write(b)
    assert link.wire == [b"2", b"1", b"4", b"3"]

    link, radio, _ = _radio(Fault("duplicate", at_s=0.0, duration_s=math.inf, rate=1.0), t)
    link._write(b"X")
    assert link.wire == [b"X", b"X"]


# ---------------------------------------------------------------------------- the file
@pytest.mark.parametrize("doc, match", [
    ({"fault": [{"kind": "lightning"}]}, "fault #1: kind must be one of"),
    ({"fault": [{"kind": "corrupt"}]}, "fault #1: fault corrupt needs a rate"),
    ({"fault": [{"kind": "dropout", "at": 3}]}, "fault #1: unknown key 'at'"),
    ({"fault": [{"kind": "dropout", "at_s": "soon"}]}, "fault #1: at_s must be a number"),
    ({"seeds": []}, "seeds must be a non-empty list"),
    ({"mode": "hil"}, "mode 'hil'"),
    ({"mavlink_duration_s": -1}, "mavlink_duration_s must be a number of seconds > 0"),
    ({"faults": []}, "unknown key 'faults'"),
])
def test_campaign_file_errors_name_the_key(doc, match):
    with pytest.raises(ConfigError, match=match):
        campaign_from_dict(doc, source="c.toml")


def test_the_default_campaign_covers_every_fault_kind(tmp_path):
    cs = load_campaign(DEFAULT_CAMPAIGN)
    kinds = {f.kind for _, f in cs.faults}
    assert kinds == {"dropout", "corrupt", "duplicate", "delay", "reorder", "occlusion",
                     "freeze", "kill", "uav_silent", "gps_loss"}
    tasks = cs.tasks()
    # radio faults run the real firmware; UAV faults fly through the MAVLink vehicle
    for t in tasks:
        kind = t["fault"]["kind"]
        assert (t["mode"] == "sil") if kind in ("dropout", "corrupt", "duplicate", "delay", "reorder") else True
        uav = kind in ("uav_silent", "gps_loss") or t["name"] == "no fault (via MAVLink)"
        assert t["uav_link"] == ("mavlink" if uav else "sim")
    rates = sorted(f.rate for _, f in cs.faults if f.kind == "corrupt")
    assert rates == [1e-4, 1e-3, 1e-2]
    bad = tmp_path / "bad.toml"
    bad.write_text("scenario = \n")
    with pytest.raises(ConfigError, match="line 1"):
        load_campaign(bad)


# ---------------------------------------------------------------------------- closed loop
SMALL = {
    "scenario": "short", "seeds": [3], "duration_s": 11.0, "baseline": False,
    "mode": "dynamics",
    "fault": [
        # the real firmware in MicroPython (a radio fault always runs it)
        {"name": "radio dropout 1 s", "kind": "dropout", "at_s": 9.0, "duration_s": 1.0},
        # the in-process board is enough for a video fault
        {"name": "occluded", "kind": "occlusion", "at_s": 9.0, "duration_s": 1.5},
    ],
}


@pytest.fixture(scope="module")
def small_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    tasks = campaign_from_dict(SMALL).tasks(out)
    return tasks, run_tasks(tasks, engine="process", workers=2)


def test_faulted_sessions_never_move_on_a_wrong_command_and_stop_in_time(small_rows):
    tasks, rows = small_rows
    assert [t["mode"] for t in tasks] == ["sil", "dynamics"]
    for r in rows:
        assert r["wrong_motion_events"] == 0, r
        assert r["moving_at_fault"], r  # the fault hit a UGV on its way
        assert r["record_complete"], r
    drop, occl = rows
    # the board's link timeout (100 ms) from the last frame that reached it
    assert drop["extra"]["last_intact_frame_to_stop_ms"] <= 110.0
    assert drop["fault_to_stop_ms"] <= 110.0
    assert drop["stale_motion_ms_max"] <= 110.0
    # the session stops a UGV it cannot see (DES lost after its horizon)
    assert occl["fault_to_stop_ms"] is not None and occl["fault_to_stop_ms"] <= 1500.0
    s = summarize(rows)
    assert s["wrong_motion_events"] == 0 and s["records_complete"] == 2
    assert "radio dropout 1 s" in format_table(rows)


def test_dask_local_cluster_gives_the_same_table_as_the_process_pool(small_rows, tmp_path):
    pytest.importorskip("distributed")
    tasks, rows = small_rows
    again = [dict(t, out=str(tmp_path / Path(t["out"]).name)) for t in tasks]
    dask_rows = run_tasks(again, engine="dask", dask="local", workers=2)
    assert comparable(dask_rows) == comparable(rows)


def test_a_killed_ground_station_leaves_the_wheels_stopped_and_its_record_readable(tmp_path):
    spec = {"scenario": "short", "seeds": [0], "baseline": False, "duration_s": 12.0,
            "fault": [{"kind": "kill", "at_s": 8.5}]}
    rows = run_tasks(campaign_from_dict(spec).tasks(tmp_path), workers=1)
    (r,) = rows
    assert r["reason"].startswith("ground process killed") and r["outcome"] == "stopped by failsafe"
    assert r["moving_at_fault"] and r["wrong_motion_events"] == 0
    assert r["extra"]["last_intact_frame_to_stop_ms"] <= 110.0
    assert r["extra"]["recovered_fraction_1s_before_kill"] >= 0.99


def test_agc_sweep_runs_each_grid_point_and_names_a_bad_key(tmp_path):
    from click.testing import CliRunner

    from ground.cli import cli

    res = CliRunner().invoke(cli, ["sweep", "short", "--set", "gains.K=0.1,0.2", "--duration", "6",
                                   "--workers", "1", "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("gains.K=")]
    assert [ln.split()[0] for ln in lines] == ["gains.K=0.1", "gains.K=0.2"]
    assert (tmp_path / "results.json").is_file()
    res = CliRunner().invoke(cli, ["sweep", "short", "--set", "gains.Kx=0.1", "--out", str(tmp_path)])
    assert isinstance(res.exception, ConfigError)
    assert "--set on scenario short" in str(res.exception) and "gains.Kx" in str(res.exception)
    assert "sweep.toml" not in str(res.exception)


def test_uav_faults_get_their_own_mavlink_reference_and_runs_can_be_picked():
    """The UAV faults fly through MAVLink with its sensing errors: a no-fault run through
    the same path separates what the fault costs; --only picks runs by name."""
    from ground.sim.campaign import MAVLINK_BASELINE, select_tasks

    cs = load_campaign(DEFAULT_CAMPAIGN)
    tasks = cs.tasks()
    ref = [t for t in tasks if t["name"] == MAVLINK_BASELINE]
    assert len(ref) == len(cs.seeds)
    assert all(t["uav_link"] == "mavlink" and t["fault"]["kind"] == "none" for t in ref)
    assert [t["uav_link"] for t in tasks if t["name"] == "no fault"] == ["sim"] * len(cs.seeds)
    # ... with the longer cap of the runs through MAVLink, the others the scenario's own
    assert {t["duration_s"] for t in tasks if t["uav_link"] == "mavlink"} == {90.0}
    assert {t["duration_s"] for t in tasks if t["uav_link"] == "sim"} == {None}
    picked = select_tasks(tasks, ["via mavlink", "gps"])
    assert {t["name"] for t in picked} == {MAVLINK_BASELINE, "GPS lost"}
    assert select_tasks(tasks, []) == tasks
    with pytest.raises(ConfigError, match="the runs are .*UAV heartbeat lost 3 s"):
        select_tasks(tasks, ["lightning"])
    # a spec that flies everything through MAVLink needs no second reference
    mav = campaign_from_dict({"uav_link": "mavlink", "fault": [{"kind": "gps_loss"}]})
    assert [t["name"] for t in mav.tasks()].count("no fault") == 1
    assert not [t for t in mav.tasks() if t["name"] == MAVLINK_BASELINE]
