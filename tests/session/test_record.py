"""The session record: Foxglove-named schemas, read back whole or cut short, figures
and figures of merit from the record alone."""

from __future__ import annotations

import json
import math
import shutil

import pytest

from ground.errors import AgcError
from ground.infra.record import (Recorder, euler_from_quaternion, fit_time_constant,
                           quaternion_from_euler, read_record)


def test_round_trip_schemas_and_summary(tmp_path):
    p = tmp_path / "r.mcap"
    with Recorder(p) as rec:
        rec.pose("/uav/pose", 1.5, 1.0, 2.0, 3.0, 0.1, -0.2, 2.5)
        rec.image("/uav/camera", 1.5, b"\xff\xd8jpeg")
        rec.log(2.0, "hello", "warning")
        rec.write("/ugv/setpoint", 2.0, {"t": 2.0, "d": math.nan, "alpha": 0.1})
        with pytest.raises(ValueError, match="unknown record topic"):
            rec.write("/nope", 0.0, {})
        rec.close({"reason": "done", "n": [1, 2]})
    from mcap.reader import make_reader

    with open(p, "rb") as fh:
        summary = make_reader(fh).get_summary()
    names = {s.name for s in summary.schemas.values()}
    assert {"foxglove.PoseInFrame", "foxglove.CompressedImage", "foxglove.Log"} <= names
    assert all(s.encoding == "jsonschema" and json.loads(s.data) for s in summary.schemas.values())
    d = read_record(p)
    (t, pose), = d.messages("/uav/pose")
    assert t == 1.5 and pose["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert euler_from_quaternion(pose["pose"]["orientation"]) == pytest.approx((0.1, -0.2, 2.5))
    assert d.messages("/ugv/setpoint")[0][1]["d"] is None  # NaN is not JSON: null
    assert d.messages("/log")[0][1]["level"] == 3
    assert d.summary == {"reason": "done", "n": [1, 2]}


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    """A real writer process killed with SIGKILL mid-run; the file read back by the plain
    mcap library in another process holds every message written up to 1 s before."""
    from ground.bench.record_kill import kill_trial

    p = tmp_path / "killed.mcap"
    r = kill_trial(p, after_s=3.5, images=False)
    assert r["returncode"] == -9
    assert r["written_before_margin"] > 200  # the writer really ran (50 Hz, 5+ msgs/tick)
    assert r["recovered_before_margin"] == r["written_before_margin"], r
    # agc's reader sees the same messages and says the record is cut short.
    d = read_record(p)
    assert d.truncated and d.summary == {}
    assert sum(len(m) for m in d.topics.values()) == r["recovered_total"]
    assert "messages from t = 0.02 s" in d.recovered()


def test_a_closed_record_is_not_truncated(tmp_path):
    p = tmp_path / "r.mcap"
    with Recorder(p) as rec:
        for k in range(50):
            rec.log(k * 0.1, f"line {k}")
    d = read_record(p)
    assert not d.truncated and len(d.messages("/log")) == 50
    assert d.time_span() == pytest.approx((0.0, 4.9))


def test_an_existing_record_is_not_overwritten_unless_asked(tmp_path):
    p = tmp_path / "r.mcap"
    with Recorder(p) as rec:
        rec.log(0.0, "first run")
    with pytest.raises(AgcError, match="already holds a session record"):
        Recorder(p, overwrite=False)
    assert read_record(p).messages("/log")[0][1]["message"] == "first run"


def test_not_a_record_is_one_clear_error(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(AgcError, match="not a readable agc session record"):
        read_record(bad)
    with pytest.raises(AgcError, match="no session record"):
        read_record(tmp_path / "missing.mcap")


def test_quaternions_and_the_time_constant_fit():
    for e in [(0.0, 0.0, 0.0), (0.3, -0.4, 3.0), (-1.0, 0.5, -2.0)]:
        assert euler_from_quaternion(quaternion_from_euler(*e)) == pytest.approx(e)
    ts = [0.1 * k for k in range(100)]
    assert fit_time_constant(ts, [2.0 * math.exp(-t / 7.0) for t in ts]) == pytest.approx(7.0)
    assert fit_time_constant(ts, [1.0 + t for t in ts]) is None  # growing: no decay
    assert fit_time_constant(ts[:3], [1.0, 0.5, 0.25]) is None  # too few samples
    wobble = [math.exp(-t / 7.0) * (1.0 + 0.8 * math.sin(3.0 * t)) for t in ts]
    assert fit_time_constant(ts, wobble) is None  # not an exponential decay
