"""The session record: one MCAP file with JSON messages under Foxglove's schema names.

Everything a session sees and sends goes into the record, so that the figures
(``agc plot``) and any later analysis need nothing but the file.  Messages are JSON
(``message_encoding = "json"``) with a JSON Schema per channel; the well-known
channels use Foxglove's schema names, so the file opens in Foxglove Studio:

========================  =========================  ==========================================
topic                     schema                     content
========================  =========================  ==========================================
``/uav/pose``             foxglove.PoseInFrame       UAV position (ENU, m) and attitude, as the
                                                     UAV link *reported* them (25 Hz)
``/ugv/pose_estimate``    foxglove.PoseInFrame       UGV pose estimated from the video (ENU),
                                                     one per frame with both markers
``/truth/uav/pose``       foxglove.PoseInFrame       simulation only: the quadcopter's true
                                                     pose at each camera frame
``/truth/ugv/pose``       foxglove.PoseInFrame       simulation only: the UGV's true pose
                                                     (R_c, heading) at each camera frame
``/uav/camera``           foxglove.CompressedImage   UAV camera frames, JPEG, reduced rate
``/log``                  foxglove.Log               session events (waypoints, stops, errors)
``/vision/detection``     agc.Detection              marker pixels per processed frame
``/session/estimate``     agc.Estimate               level-frame pose, d, alpha (raw, smoothed)
``/ugv/setpoint``         agc.Setpoint               d (m), alpha (rad), e_X, waypoint id
``/uav/command``          agc.AttitudeCommand        desired roll, pitch, yaw (rad), z (m)
``/ugv/wire``             agc.WireFrame              every frame on the UGV link, hex
``/ugv/telemetry``        agc.Telemetry              decoded TELEMETRY/ACK/HELLO (SI units)
``/session/waypoint``     agc.Waypoint               each waypoint made current / reached (ENU)
``/session/phase``        agc.Phase                  takeoff, acquire, track, stop (and why)
``/sim/truth``            agc.SimTruth               simulation only: ground truth at a camera
                                                     frame (poses, in view, image offset on
                                                     the ground)
``/session/latency``      agc.Latency                the video latency the session estimated
``/session/meta``         agc.SessionMeta            scenario, gains, options (JSON), once
========================  =========================  ==========================================

What a link reported and what the simulator knows are kept apart: ``/uav/pose`` is
what the ground station was told (a real run has nothing else), ``/truth/...`` and
``/sim/truth`` exist only in a simulation; the UGV has no reported pose at all, only
the estimate from the video.

The schemas are hand-written JSON Schemas under Foxglove's names (``foxglove.PoseInFrame``
and so on, field for field as Foxglove's published JSON schemas), not taken from the
``foxglove-sdk`` package: that package (0.30) ships its well-known messages as
protobuf only (``PoseInFrame.get_schema().encoding == "protobuf"``) inside a 54 MB
native extension, so adopting it would turn the record into protobuf that nothing
but the SDK can decode, for three small schemas.

Times: ``log_time`` is the session clock in nanoseconds (simulated seconds in a
simulation, Unix time in a real run); the ``timestamp`` fields carry the same time.
A run's summary is stored as MCAP metadata ``summary`` when the record is closed.

Crash safety: ``Recorder.write`` only encodes the message and queues it; a writer
thread adds it to the MCAP file and ends the chunk (writes it and its message index
to the file, then fsyncs) at least every ``flush_interval_s`` (0.5 s) while there is
anything unwritten.  So a process killed with ``kill -9`` leaves a file that any MCAP
stream reader reads up to the last chunk, i.e. everything written until at most
``flush_interval_s`` (plus the time to write one chunk) before the kill; the control
loop never waits on the disk.  ``close()`` (also on errors, via the session's
``finally``) writes the summary and the index.  ``read_record`` reads a record cut
short too, and says so (``RecordData.truncated``): the figures and the replay of such
a record are marked TRUNCATED with what was recovered.
"""

from __future__ import annotations

import base64
import json
import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from ground.errors import AgcError

FOXGLOVE_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}


def _obj(props: dict[str, Any], title: str) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "properties": props}


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_NUM_OR_NULL = {"type": ["number", "null"]}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": _obj({
        "timestamp": FOXGLOVE_TIME, "frame_id": _STR,
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}},
    }, "foxglove.PoseInFrame"),
    "foxglove.CompressedImage": _obj({
        "timestamp": FOXGLOVE_TIME, "frame_id": _STR,
        "data": {"type": "string", "contentEncoding": "base64"}, "format": _STR,
    }, "foxglove.CompressedImage"),
    "foxglove.Log": _obj({
        "timestamp": FOXGLOVE_TIME, "level": _INT, "message": _STR, "name": _STR,
        "file": _STR, "line": _INT,
    }, "foxglove.Log"),
    "agc.Detection": _obj({
        "t": _NUM, "t_capture": _NUM, "found": _BOOL, "rc": {"type": ["array", "null"]},
        "rh": {"type": ["array", "null"]}, "quality": _NUM, "reason": {"type": ["string", "null"]},
    }, "agc.Detection: marker centroids (px) in one UAV camera frame"),
    "agc.Estimate": _obj({
        "t": _NUM, "t_capture": _NUM, "rc": {"type": "array"}, "rh": {"type": "array"},
        "beta": _NUM, "z": _NUM, "roll": _NUM, "pitch": _NUM, "wp_level": {"type": "array"},
        "d": _NUM, "alpha": _NUM, "compensated": _BOOL,
    }, "agc.Estimate: level-frame pose (m, rad) from one frame, d and alpha to the waypoint"),
    "agc.Setpoint": _obj({
        "t": _NUM, "d": _NUM, "alpha": _NUM, "e_x": _NUM, "e_y": _NUM, "wp_id": _INT,
        "predicted": _BOOL, "stop": _BOOL,
    }, "agc.Setpoint: what was sent to the UGV (m, rad)"),
    "agc.AttitudeCommand": _obj({
        "t": _NUM, "roll": _NUM, "pitch": _NUM, "yaw": _NUM, "z": _NUM,
        "e_x": _NUM_OR_NULL, "e_y": _NUM_OR_NULL, "mode": _STR,
    }, "agc.AttitudeCommand: desired attitude (rad) and altitude (m) sent to the UAV"),
    "agc.WireFrame": _obj({
        "t": _NUM, "dir": {"enum": ["tx", "rx"]}, "hex": _STR,
    }, "agc.WireFrame: raw bytes on the UGV link"),
    "agc.Telemetry": _obj({
        "t": _NUM, "name": _STR, "seq": _INT, "fields": {"type": "object"},
    }, "agc.Telemetry: one decoded message from the UGV (SI units)"),
    "agc.Waypoint": _obj({
        "t": _NUM, "index": _INT, "wp_id": _INT, "x": _NUM, "y": _NUM,
        "event": {"enum": ["current", "reached", "added", "moved", "deleted"]}, "reason": _STR,
        "source": {"type": "object"},
    }, "agc.Waypoint: a waypoint (ENU, m) becoming current, reached, or edited by the "
       "operator (source: the click's frame time and pixel)"),
    "agc.OperatorCommand": _obj({
        "t": _NUM, "op": _STR, "x": _NUM_OR_NULL, "y": _NUM_OR_NULL,
        "index": {"type": ["integer", "null"]}, "source": {"type": "object"}, "result": _STR,
    }, "agc.OperatorCommand: a command from the operator (HMI) and what the session did"),
    "agc.Phase": _obj({"t": _NUM, "phase": _STR, "reason": _STR},
                      "agc.Phase: the session's phase (takeoff, acquire, track, stop)"),
    "agc.SimTruth": _obj({
        "t": _NUM, "uav": {"type": "array"}, "uav_att": {"type": "array"},
        "ugv": {"type": "array"}, "in_view": _BOOL, "offset_m": _NUM_OR_NULL,
        "offset_nadir_m": _NUM, "clock_error_s": _NUM_OR_NULL,
    }, "agc.SimTruth: simulator ground truth at a camera frame (ENU m, rad)"),
    "agc.Latency": _obj({
        "t": _NUM, "estimate_s": _NUM, "std_s": _NUM_OR_NULL, "trusted": _BOOL, "frames": _INT,
        "used_s": _NUM,
    }, "agc.Latency: the session's estimate of the video latency (s) and the delay it uses"),
    "agc.SessionMeta": _obj({"meta": {"type": "object"}}, "agc.SessionMeta"),
    "agc.LinkStatus": _obj({
        "t": _NUM, "ugv_counters": {"type": "object"}, "uav": {"type": "object"},
    }, "agc.LinkStatus: once a second, the UGV link's cumulative counters (tx_/rx_ frames "
       "by kind, dec_ decoder rejects, bytes) and the UAV's mode, armed, battery_pct (%), "
       "heartbeat_age_s (s) and in_commanded_mode"),
    "agc.GroundPose": _obj({
        "t": _NUM, "t_capture": _NUM, "x": _NUM, "y": _NUM, "yaw": _NUM, "z": _NUM,
        "source": {"enum": ["vision", "reported", "predicted"]}, "reason": _STR,
        "sigma_m": _NUM, "inliers": _NUM_OR_NULL, "rms_px": _NUM_OR_NULL, "keyframes": _INT,
    }, "agc.GroundPose: the UAV's nadir (m) and yaw (rad) in the visual ground frame, and "
       "where they came from (ground.core.groundframe)"),
}

TOPICS: dict[str, str] = {
    "/uav/pose": "foxglove.PoseInFrame",
    "/ugv/pose_estimate": "foxglove.PoseInFrame",
    "/truth/uav/pose": "foxglove.PoseInFrame",
    "/truth/ugv/pose": "foxglove.PoseInFrame",
    "/uav/camera": "foxglove.CompressedImage",
    "/log": "foxglove.Log",
    "/vision/detection": "agc.Detection",
    "/session/estimate": "agc.Estimate",
    "/ugv/setpoint": "agc.Setpoint",
    "/uav/command": "agc.AttitudeCommand",
    "/ugv/wire": "agc.WireFrame",
    "/ugv/telemetry": "agc.Telemetry",
    "/session/waypoint": "agc.Waypoint",
    "/session/phase": "agc.Phase",
    "/session/operator": "agc.OperatorCommand",
    "/sim/truth": "agc.SimTruth",
    "/session/latency": "agc.Latency",
    "/session/meta": "agc.SessionMeta",
    "/ground/pose": "agc.GroundPose",
    "/session/links": "agc.LinkStatus",
}

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def foxglove_time(t: float) -> dict[str, int]:
    """Foxglove's {sec, nsec} for a time in seconds (>= 0)."""
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> dict[str, float]:
    """Quaternion (x, y, z, w) of the ZYX Euler angles of ``ground.core.frames`` (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


def euler_from_quaternion(q: dict[str, float]) -> tuple[float, float, float]:
    """Inverse of ``quaternion_from_euler``: (roll, pitch, yaw) in rad."""
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _default(o: Any) -> Any:
    # numpy scalars and arrays reach the recorder from the math modules.
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "_asdict"):
        return o._asdict()
    raise TypeError(f"cannot record {type(o).__name__}")


def existing_record_error(path: Path, replace_hint: str = "remove it first") -> AgcError:
    """The error for a record that would be replaced without being asked to."""
    return AgcError(f"{path} already holds a session record: choose another --out folder "
                    f"(or {replace_hint} to replace it)")


class Recorder:
    """Writes one session record (MCAP) at ``path``; use as a context manager.

    ``write(topic, t, payload)`` takes a JSON-able dict for one of ``TOPICS``;
    the helpers ``pose``, ``image`` and ``log`` build the Foxglove messages.  The
    MCAP writing happens on a thread of its own (see the module docstring): ``write``
    encodes and queues, the thread writes and ends a chunk at least every
    ``flush_interval_s`` seconds (wall time) while anything is unwritten, and fsyncs
    it (``fsync=False`` skips that; a killed process loses nothing the kernel has,
    only a power cut needs it).  ``overwrite=False`` refuses an existing file (one
    AgcError) instead of replacing a record.  A failure of the disk is raised by the
    next ``write`` or by ``close`` as an AgcError.
    """

    def __init__(self, path: str | Path, flush_interval_s: float = 0.5,
                 chunk_size: int = 256 * 1024, fsync: bool = True, overwrite: bool = True):
        import queue
        import threading

        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError:
            raise existing_record_error(self.path) from None
        except OSError as exc:
            raise AgcError(f"cannot write the session record {self.path}: {exc.strerror}; "
                           "choose another --out folder") from exc
        self._writer = Writer(self._fh, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="agc")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._seq = 0
        self._flush_interval = float(flush_interval_s)
        self._fsync = fsync
        self.closed = False
        self.counts: dict[str, int] = {}
        self.flushes = 0
        self._error: BaseException | None = None
        self._dumps = json.JSONEncoder(separators=(",", ":"), default=_default,
                                       allow_nan=False).encode
        # Unbounded on purpose: a record message is never dropped, and the writer
        # thread keeps up with a session by orders of magnitude (bench session).
        self._queue: queue.SimpleQueue[tuple[str, int, bytes, int] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="agc-record", daemon=True)
        self._thread.start()

    # -- the writer thread ----------------------------------------------------------------
    def _run(self) -> None:
        import queue

        dirty = False
        last_flush = time.monotonic()
        try:
            while True:
                timeout = None
                if dirty:
                    timeout = max(0.0, last_flush + self._flush_interval - time.monotonic())
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    item = ()
                if item is None:
                    return  # close(): the rest is written by close itself
                if item:
                    topic, ns, data, seq = item
                    self._writer.add_message(self._channel(topic), log_time=ns, data=data,
                                             publish_time=ns, sequence=seq)
                    dirty = True
                if dirty and time.monotonic() - last_flush >= self._flush_interval:
                    self._flush()
                    dirty = False
                    last_flush = time.monotonic()
                elif not dirty:
                    last_flush = time.monotonic()
        except BaseException as exc:  # noqa: BLE001 - handed to the session's thread
            self._error = exc

    def _flush(self) -> None:
        self._writer.flush()  # ends the chunk, writes it and its index, flushes the file
        if self._fsync:
            import os

            os.fsync(self._fh.fileno())
        self.flushes += 1

    def _channel(self, topic: str) -> int:
        ch = self._channels.get(topic)
        if ch is not None:
            return ch
        schema_name = TOPICS[topic]
        sid = self._schemas.get(schema_name)
        if sid is None:
            sid = self._writer.register_schema(
                name=schema_name, encoding="jsonschema",
                data=json.dumps(SCHEMAS[schema_name]).encode())
            self._schemas[schema_name] = sid
        ch = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels[topic] = ch
        return ch

    def _failed(self) -> AgcError:
        exc = self._error
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        return AgcError(f"the session record {self.path} could not be written ({why}); "
                        "what was written before is readable with `agc plot`")

    def write(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        """Record one message on ``topic`` at session time ``t`` (s)."""
        if self.closed:
            return
        if self._error is not None:
            raise self._failed()
        if topic not in TOPICS:
            raise ValueError(f"unknown record topic {topic!r}")
        ns = int(round(t * 1e9))
        try:
            data = self._dumps(payload).encode()
        except ValueError:
            # NaN/inf are not JSON; record them as null rather than lose the message.
            data = json.dumps(_nan_to_none(payload), separators=(",", ":"),
                              default=_default).encode()
        self._seq += 1
        self._queue.put((topic, ns, data, self._seq))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def pose(self, topic: str, t: float, x: float, y: float, z: float,
             roll: float, pitch: float, yaw: float, frame_id: str = "world") -> None:
        """A foxglove.PoseInFrame (ENU position in m; attitude in rad, ``ground.core.frames``)."""
        self.write(topic, t, {
            "timestamp": foxglove_time(t), "frame_id": frame_id,
            "pose": {"position": {"x": x, "y": y, "z": z},
                     "orientation": quaternion_from_euler(roll, pitch, yaw)}})

    def image(self, topic: str, t: float, jpeg: bytes, frame_id: str = "uav_camera") -> None:
        """A foxglove.CompressedImage holding JPEG bytes."""
        self.write(topic, t, {"timestamp": foxglove_time(t), "frame_id": frame_id,
                              "data": base64.b64encode(jpeg).decode("ascii"),
                              "format": "jpeg"})

    def log(self, t: float, message: str, level: str = "info", name: str = "session") -> None:
        """A foxglove.Log line."""
        self.write("/log", t, {"timestamp": foxglove_time(t), "level": LOG_LEVELS[level],
                               "message": message, "name": name, "file": "", "line": 0})

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Write what is queued, the summary (as MCAP metadata) and the index; idempotent."""
        if self.closed:
            return
        self.closed = True
        self._queue.put(None)
        self._thread.join()
        try:
            if self._error is not None:
                raise self._failed()
            while True:
                # Messages queued after the sentinel (none in one thread; cheap to check).
                try:
                    item = self._queue.get_nowait()
                except Exception:  # noqa: BLE001 - queue.Empty
                    break
                if item:
                    topic, ns, data, seq = item
                    self._writer.add_message(self._channel(topic), log_time=ns, data=data,
                                             publish_time=ns, sequence=seq)
            if summary is not None:
                self._writer.add_metadata(
                    "summary", {k: json.dumps(_nan_to_none(v), default=_default)
                                for k, v in summary.items()})
            self._writer.finish()
        except OSError as exc:
            self._error = exc
            raise self._failed() from exc
        finally:
            self._fh.close()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _nan_to_none(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _nan_to_none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_nan_to_none(x) for x in v]
    return v


@dataclass
class RecordData:
    """A record read back: per topic a list of (t, message dict), plus metadata.

    ``truncated``: the file ends without MCAP's footer (the writing process died, or
    the file was cut); everything up to its last whole chunk was still read, and
    ``recovered()`` says how much.  A truncated record has no summary.
    """

    path: Path
    topics: dict[str, list[tuple[float, dict[str, Any]]]] = field(default_factory=dict)
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    truncated: bool = False

    def messages(self, topic: str) -> list[tuple[float, dict[str, Any]]]:
        return self.topics.get(topic, [])

    @property
    def meta(self) -> dict[str, Any]:
        msgs = self.messages("/session/meta")
        return msgs[0][1].get("meta", {}) if msgs else {}

    @property
    def summary(self) -> dict[str, Any]:
        return self.metadata.get("summary", {})

    def time_span(self) -> tuple[float, float] | None:
        """(first, last) message time (s, session clock), or None without messages."""
        firsts = [m[0][0] for m in self.topics.values() if m]
        lasts = [m[-1][0] for m in self.topics.values() if m]
        return (min(firsts), max(lasts)) if firsts else None

    def recovered(self) -> str:
        """One line: how many messages over which span were read (for a truncated record)."""
        n = sum(len(m) for m in self.topics.values())
        span = self.time_span()
        if span is None:
            return "0 messages"
        return (f"{n} messages from t = {span[0]:.2f} s to {span[1]:.2f} s "
                f"({span[1] - span[0]:.2f} s)")


_READ_ERRORS: tuple[type[BaseException], ...] = (EOFError, ValueError, KeyError, struct.error)


def read_record(path: str | Path, topics: Iterable[str] | None = None) -> RecordData:
    """Read a session record written by ``Recorder`` (also one cut short by a crash).

    A complete record is read through its index; one without a footer (the process
    was killed) is read as a stream up to its last whole record, and comes back with
    ``truncated = True``.  Raises ``AgcError`` when the file is missing or is not an
    MCAP record.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    p = Path(path)
    if not p.is_file():
        raise AgcError(f"no session record at {p}: give the record.mcap written by `agc sim`")
    out = RecordData(path=p)
    wanted = set(topics) if topics is not None else None
    try:
        with open(p, "rb") as fh:
            try:
                reader = make_reader(fh)
                reader.get_summary()  # the footer: missing when the writer died
                for _schema, channel, message in reader.iter_messages(
                        topics=wanted, log_time_order=False):
                    out.topics.setdefault(channel.topic, []).append(
                        (message.log_time * 1e-9, json.loads(message.data)))
                fh.seek(0)
                for md in make_reader(fh).iter_metadata():
                    out.metadata[md.name] = {k: json.loads(v) for k, v in md.metadata.items()}
            except (McapError, OSError, *_READ_ERRORS) as exc:
                # A record cut short (no footer/index; seeking to the footer may fail
                # with EINVAL): read it as a stream instead.
                out.topics.clear()
                out.metadata.clear()
                _read_stream(p, out, wanted, exc)
    except OSError as exc:
        raise AgcError(f"cannot read {p}: {exc.strerror}") from exc
    for msgs in out.topics.values():
        msgs.sort(key=lambda m: m[0])
    return out


def _read_stream(p: Path, out: RecordData, wanted: set[str] | None, first: Exception) -> None:
    from mcap.exceptions import McapError
    from mcap.records import Channel, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    footer = False
    n = 0
    try:
        with open(p, "rb") as fh:
            for rec in StreamReader(fh, skip_magic=False).records:
                n += 1
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id)
                    if topic is not None and (wanted is None or topic in wanted):
                        out.topics.setdefault(topic, []).append(
                            (rec.log_time * 1e-9, json.loads(rec.data)))
                elif isinstance(rec, Metadata):
                    out.metadata[rec.name] = {k: json.loads(v) for k, v in rec.metadata.items()}
                elif isinstance(rec, Footer):
                    footer = True
    except (McapError, *_READ_ERRORS) as exc:
        if not n:
            raise AgcError(f"{p} is not a readable agc session record ({first or exc}); "
                           "give the record.mcap written by `agc sim`") from exc
    out.truncated = not footer

# ---------------------------------------------------------------------------------------
# Figures of merit, computed from a record alone (``agc sim`` summary, ``agc plot``,
# ``agc bench sim`` and the tests all use these).


def fit_time_constant(ts: list[float], es: list[float], min_r2: float = 0.98) -> float | None:
    """Least-squares fit of e(t) = e0 exp(-t / tau) on positive samples; tau (s) or None.

    None also when the samples are not an exponential decay: fewer than 5, not
    decreasing, or a log-linear fit explaining less than ``min_r2`` of the variance.
    """
    pts = [(t, math.log(e)) for t, e in zip(ts, es) if e is not None and e > 0.0]
    if len(pts) < 5:
        return None
    n = len(pts)
    mt = sum(p[0] for p in pts) / n
    ml = sum(p[1] for p in pts) / n
    sxx = sum((p[0] - mt) ** 2 for p in pts)
    syy = sum((p[1] - ml) ** 2 for p in pts)
    if sxx <= 0.0 or syy <= 0.0:
        return None
    sxy = sum((p[0] - mt) * (p[1] - ml) for p in pts)
    slope = sxy / sxx
    r2 = sxy * sxy / (sxx * syy)
    if slope >= 0.0 or r2 < min_r2:
        return None
    return -1.0 / slope


def tau_segments(data: RecordData, floor_m: float = 0.02, min_span_s: float = 3.0,
                 fit_tail_factor: float = 0.9) -> list[dict[str, Any]]:
    """Per waypoint: the time constant of e_X = d cos(alpha) - L on its unsaturated part.

    The segment of a waypoint runs from its "current" event to the next one.  Its
    unsaturated part starts after the last TELEMETRY reporting a saturated wheel
    command (``TF_SATURATED``) and ends where e_X falls below ``floor_m`` (the
    measurement noise floor) or the waypoint changes.  Only e_X > 0 is fitted (the
    law's first-order claim is on e_X; a waypoint behind starts with e_X < 0 and
    crosses zero while turning).  The fit starts after the peak of e_X, once e_X is
    below ``fit_tail_factor`` of it (the wheel lag and the DES settle there).
    """
    from protocol import messages as pm

    wps = [m for _, m in data.messages("/session/waypoint") if m.get("event") == "current"]
    sp = data.messages("/ugv/setpoint")
    tel = [(t, m["fields"]) for t, m in data.messages("/ugv/telemetry")
           if m.get("name") == "TELEMETRY"]
    end_t = sp[-1][0] if sp else 0.0
    out: list[dict[str, Any]] = []
    for i, wp in enumerate(wps):
        t_start = wp["t"]
        t_end = wps[i + 1]["t"] if i + 1 < len(wps) else end_t
        sat_times = [t for t, f in tel if t_start <= t < t_end
                     and int(f.get("flags", 0)) & pm.TF_SATURATED]
        t_unsat = max(sat_times) if sat_times else t_start
        pts = [(t, m["e_x"]) for t, m in sp if t_unsat < t < t_end
               and m.get("wp_id") == wp["wp_id"] and not m.get("stop")
               and m.get("e_x") is not None]
        seg: dict[str, Any] = {"index": wp["index"], "t_wp": t_start, "t_unsat": t_unsat,
                               "tau": None}
        tail: list[tuple[float, float]] = []
        if pts:
            # From the peak of e_X (a turn first raises it) down to the noise floor.
            k = max(range(len(pts)), key=lambda i: pts[i][1])
            e_peak = pts[k][1]
            for t, e in pts[k:]:
                if e <= floor_m:
                    break
                if e <= fit_tail_factor * e_peak:
                    tail.append((t, e))
        if len(tail) >= 5 and tail[-1][0] - tail[0][0] >= min_span_s:
            tau = fit_time_constant([p[0] for p in tail], [p[1] for p in tail])
            seg.update(t0=tail[0][0], t1=tail[-1][0], e0=tail[0][1], tau=tau)
        out.append(seg)
    return out


def _rms(xs: list[float]) -> float | None:
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else None


def record_metrics(data: RecordData) -> dict[str, Any]:
    """Waypoints, duration, in-view share, image offset RMS and tau fit of a record."""
    meta = data.meta
    phases = data.messages("/session/phase")
    t_acquire = next((t for t, m in phases if m["phase"] == "acquire"), None)
    t_track = next((t for t, m in phases if m["phase"] == "track"), None)
    settle = float(meta.get("settle_s", 3.0))
    settle0 = max(settle, float(meta.get("initial_settle_s", 10.0)))
    wp_times = [t for t, m in data.messages("/session/waypoint") if m.get("event") == "current"]

    def is_settled(t: float) -> bool:
        # After the first convergence, and not within settle_s of a waypoint change.
        if t_track is None or t < t_track + settle0:
            return False
        return not any(tw <= t < tw + settle for tw in wp_times)
    times = [msgs[-1][0] for msgs in data.topics.values() if msgs]
    firsts = [msgs[0][0] for msgs in data.topics.values() if msgs]
    reached = [m for _, m in data.messages("/session/waypoint") if m.get("event") == "reached"]
    out: dict[str, Any] = {
        "waypoints_total": int(meta.get("waypoints_total", len(meta.get("waypoints", [])))),
        "waypoints_reached": len(reached),
        "duration_s": (max(times) - min(firsts)) if times else 0.0,
        "truncated": (f"the writing process stopped without closing it; recovered "
                      f"{data.recovered()}") if data.truncated else None,
    }
    truth = data.messages("/sim/truth")
    after = [m for t, m in truth if t_acquire is not None and t >= t_acquire]
    out["in_view_fraction"] = (sum(1 for m in after if m["in_view"]) / len(after)
                               if after else None)
    dets = [m for t, m in data.messages("/vision/detection")
            if t_acquire is not None and t >= t_acquire]
    out["detected_fraction"] = (sum(1 for m in dets if m["found"]) / len(dets)
                                if dets else None)
    # Two offset figures: "settled" leaves out the first convergence (initial_settle_s
    # after tracking began) and the settle_s after each new waypoint, where the UAV is
    # expected to lag; "after acquisition" takes every frame from tracking on.
    settled = [m for t, m in truth if is_settled(t)]
    tracked = [m for t, m in truth if t_track is not None and t >= t_track]
    out["settled_window"] = {"t_from": (t_track + settle0) if t_track is not None else None,
                             "initial_settle_s": settle0, "settle_s": settle,
                             "frames": len(settled), "frames_tracked": len(tracked),
                             "t_track": t_track}
    offs = [m["offset_m"] for m in settled if m.get("offset_m") is not None]
    out["image_offset_rms_m"] = _rms(offs)
    out["image_offset_rms_after_acquire_m"] = _rms(
        [m["offset_m"] for m in tracked if m.get("offset_m") is not None])
    out["nadir_offset_rms_m"] = _rms([m["offset_nadir_m"] for m in settled])
    out["offset_source"] = "truth"
    if not truth:
        # A real run has no ground truth: the offset the session itself measured (of
        # R_c from the nadir, in the level frame).
        out["offset_source"] = "estimate"
        est = data.messages("/session/estimate")
        settled_est = [m for t, m in est if is_settled(t)]
        tracked_est = [m for t, m in est if t_track is not None and t >= t_track]
        out["settled_window"].update(frames=len(settled_est), frames_tracked=len(tracked_est))
        out["image_offset_rms_m"] = _rms([math.hypot(m["rc"][0], m["rc"][1]) for m in settled_est])
        out["image_offset_rms_after_acquire_m"] = _rms(
            [math.hypot(m["rc"][0], m["rc"][1]) for m in tracked_est])
    # Where the UGV really was (its axle point, R_c) when each waypoint was declared
    # reached: the session decides from its own estimate, which GPS errors shift.
    errs = []
    for t_r, m in data.messages("/session/waypoint"):
        if m.get("event") != "reached":
            continue
        before = [tm for tt, tm in truth if tt <= t_r + 1e-9]
        if before:
            ugv = before[-1]["ugv"]
            errs.append(math.hypot(ugv[0] - m["x"], ugv[1] - m["y"]))
    out["waypoint_errors_m"] = errs
    out["waypoint_error_m"] = max(errs) if errs else None
    # The video latency the session estimated, against the simulator's (when it knows).
    lat = data.messages("/session/latency")
    out["latency_estimate_s"] = lat[-1][1]["estimate_s"] if lat else None
    out["latency_trusted"] = bool(lat[-1][1]["trusted"]) if lat else None
    true_lat = meta.get("latency_s") if meta.get("sensing") else None
    out["latency_true_s"] = true_lat
    out["latency_estimate_error_ms"] = (abs(out["latency_estimate_s"] - true_lat) * 1e3
                                        if lat and true_lat is not None else None)
    # Against the delay as the UAV link's timeline has it (the video latency less the
    # link's clock-mapping error, which the simulator knows): what de-rotation needs.
    errs_c = sorted(m["clock_error_s"] for m in after if m.get("clock_error_s") is not None)
    out["attitude_clock_error_ms"] = errs_c[len(errs_c) // 2] * 1e3 if errs_c else None
    out["latency_estimate_error_ms_link_timeline"] = (
        abs(out["latency_estimate_s"] - (true_lat - errs_c[len(errs_c) // 2])) * 1e3
        if lat and true_lat is not None and errs_c else None)
    segs = tau_segments(data)
    out["tau_segments"] = segs
    K = meta.get("K")
    taus = [s["tau"] for s in segs if s.get("tau")]
    if K and taus:
        errs = [abs(tau * K - 1.0) for tau in taus]
        out["tau_fit_s"] = taus
        out["tau_fit_error"] = max(errs)
        out["tau_fit_error_mean"] = sum(errs) / len(errs)
    else:
        out["tau_fit_error"] = None
    return out
