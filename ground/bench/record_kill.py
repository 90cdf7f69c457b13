"""How much of a session record survives ``kill -9``: a writer process, killed, read back.

``python -m ground.bench.record_kill PATH`` is the writer: a ``Recorder`` at ``PATH``
fed the traffic of a session (``--no-images``: without the camera frames; a SETPOINT, an attitude command and a wire frame every
20 ms, a detection, an estimate and the truth at 30 fps, a 60 kB JPEG camera frame at
2 Hz), printing each message's sequence number on stdout after ``write`` returned.

``kill_trial(path, after_s)`` starts it, notes on its own clock when each sequence
number arrived, kills it with SIGKILL after ``after_s`` seconds, then reads the file
in *another* process with the ``mcap`` library's stream reader alone (no agc code), and
returns how many of the messages written up to 1 s before the kill were recovered.
The test (tests/session/test_record.py) and ``agc bench session``
(``record_kill_figures``) both use it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

# Reads a possibly truncated MCAP file with the mcap library only; prints one JSON line.
READER = r"""
import json, struct, sys
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader
seqs = []
error = None
try:
    with open(sys.argv[1], "rb") as fh:
        for rec in StreamReader(fh, skip_magic=False).records:
            if isinstance(rec, Message):
                seqs.append(rec.sequence)
except (McapError, EOFError, ValueError, struct.error) as exc:
    error = type(exc).__name__
print(json.dumps({"sequences": seqs, "error": error}))
"""


def _writer(path: str, images: bool = True) -> None:
    from ground.infra.record import Recorder

    rec = Recorder(path)
    jpeg = b"\xff\xd8" + os.urandom(60_000)  # incompressible, like a real JPEG
    out = sys.stdout
    k = 0
    t0 = time.monotonic()
    while True:
        k += 1
        t = k * 0.02
        rec.write("/ugv/setpoint", t, {"t": t, "d": 1.0, "alpha": 0.1, "e_x": 0.8, "e_y": 0.1,
                                       "wp_id": 1, "predicted": False, "stop": False})
        rec.write("/uav/command", t, {"t": t, "roll": 0.01, "pitch": -0.02, "yaw": 0.0,
                                      "z": 3.0, "e_x": 0.1, "e_y": 0.0, "mode": "servo"})
        rec.write("/ugv/wire", t, {"t": t, "dir": "tx", "hex": "a5" * 14})
        n = 3
        if k % 2 == 0:
            rec.write("/vision/detection", t, {"t": t, "t_capture": t, "found": True,
                                               "rc": [640.0, 360.0], "rh": [660.0, 360.0],
                                               "quality": 1.0, "reason": None})
            rec.pose("/truth/ugv/pose", t, 1.0, 2.0, 0.0, 0.0, 0.0, 0.3)
            n += 2
        if images and k % 25 == 0:
            rec.image("/uav/camera", t, jpeg)
            n += 1
        out.write(f"{rec._seq}\n")
        out.flush()
        # 50 Hz, as the session's ticks.
        delay = t0 + k * 0.02 - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def read_sequences(path: str | Path, timeout_s: float = 60.0) -> dict:
    """Sequence numbers of every message a separate mcap-only process reads from ``path``."""
    proc = subprocess.run([sys.executable, "-c", READER, str(path)], capture_output=True,
                          text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise RuntimeError(f"the mcap reader failed: {proc.stderr.strip()}")
    return json.loads(proc.stdout)


def kill_trial(path: str | Path, after_s: float = 3.0, margin_s: float = 1.0,
               images: bool = True) -> dict:
    """Kill a writer after ``after_s`` s; the share of its messages up to ``margin_s``
    before the kill that a plain mcap reader recovers (see the module docstring).
    ``images=False`` leaves the camera frames out: small messages alone take many
    seconds to fill a chunk, so only the time-based flush can save them."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-m", "ground.bench.record_kill", str(path)]
                            + ([] if images else ["--no-images"]),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    arrivals: list[tuple[float, int]] = []

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            arrivals.append((time.monotonic(), int(line)))

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    # Count from the first message: the interpreter's start-up is not the record's.
    deadline = time.monotonic() + 30.0
    while not arrivals and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    if not arrivals:
        proc.kill()
        raise RuntimeError(f"the record writer did not start: {proc.stderr.read() if proc.stderr else ''}")
    time.sleep(after_s)
    t_kill = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    reader.join(timeout=5.0)
    written = max((seq for t, seq in arrivals if t <= t_kill - margin_s), default=0)
    got = read_sequences(path)
    recovered = sum(1 for s in got["sequences"] if s <= written)
    return {"written_before_margin": written, "written_total": arrivals[-1][1],
            "recovered_total": len(got["sequences"]), "recovered_before_margin": recovered,
            "fraction": recovered / written if written else 0.0, "reader_error": got["error"],
            "returncode": proc.returncode}


def record_kill_figures(work: Path, kills_after_s: tuple[float, ...] = (2.3, 3.1, 4.4)) -> dict:
    """``agc bench session``: kill -9 a session-like writer (camera frames included) at
    several moments; ``record_recovered_fraction_after_kill`` is the worst share of the
    messages written up to 1 s before the kill that the mcap reader got back (target
    >= 0.99).  Baseline in the same run: ``record_recovered_fraction_of_all``, the share
    of *everything* written that came back (the last second may be lost)."""
    trials = [kill_trial(Path(work) / f"kill-{i}.mcap", after_s=a) for i, a in enumerate(kills_after_s)]
    return {
        "record_recovered_fraction_after_kill": min(t["fraction"] for t in trials),
        "record_recovered_fraction_of_all": min(t["recovered_total"] / t["written_total"]
                                                for t in trials if t["written_total"]),
        "record_kill_trials": len(trials),
        "record_messages_written_before_margin": sum(t["written_before_margin"] for t in trials),
    }


if __name__ == "__main__":
    _writer(sys.argv[1], images="--no-images" not in sys.argv[2:])
