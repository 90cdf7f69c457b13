"""Replay of a session record: a generator of timestamped session states, and the
UAV video with its overlays rendered from them.

``states(data, step_s)`` walks a record (``ground.infra.record.RecordData``) in
session time and yields a ``SessionState`` every ``step_s`` seconds: the latest of
everything the session knew at that instant (phase, current waypoint, the UAV's
reported pose, the UGV's estimated pose, the setpoint sent, the attitude command,
the last detection and estimate), the simulator's truth when the record has it, the
log lines since the previous state, and ``view`` -- the camera frame captured since
the previous state (JPEG) with the detection and the estimate the session made of
that very frame.  A viewer (``agc replay`` here, the HMI) consumes the states;
``paced(states, speed)`` spaces them on the wall clock (``speed`` times real time;
None: as fast as they come).

``render_video(data, path)`` writes the recorded UAV camera frames (the record keeps
JPEG frames at the session's ``image_hz``, 2 Hz by default) as an MP4 at that rate,
each with the overlays of a report: the markers R_c and R_h found in it, the heading
R_c -> R_h, every waypoint of the route projected into the image (the current one
ringed) from the UAV's reported pose and attitude at the frame's capture time, and a
text panel with t, phase, waypoint, d and alpha.  A truncated record is marked
TRUNCATED on every frame.

Units: metres, radians, seconds of the session clock; pixels (u right, v down).
"""

from __future__ import annotations

import base64
import heapq
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from ground.errors import AgcError
from ground.infra.record import RecordData, euler_from_quaternion

# Topics a viewer needs; the wire dump (every byte on the UGV link) is left out.
REPLAY_TOPICS = ("/session/meta", "/session/phase", "/session/waypoint", "/uav/pose",
                 "/ugv/pose_estimate", "/truth/uav/pose", "/truth/ugv/pose", "/ugv/setpoint",
                 "/uav/command", "/vision/detection", "/session/estimate", "/uav/camera",
                 "/log", "/sim/truth", "/ground/pose", "/session/latency",
                 "/session/operator", "/ugv/telemetry", "/session/links")


@dataclass
class CameraView:
    """One recorded camera frame: capture time (s), JPEG bytes, and what the session made
    of it (``detection``: marker pixels; ``estimate``: level-frame pose, d, alpha)."""

    t_capture: float
    jpeg: bytes
    detection: dict[str, Any] | None = None
    estimate: dict[str, Any] | None = None
    ground: dict[str, Any] | None = None   # /ground/pose of this frame (x, y, z, yaw, source)


@dataclass
class SessionState:
    """What the session knew at time ``t`` (s); see the module docstring.

    Poses are dicts ``x, y, z`` (ENU, m) and ``roll, pitch, yaw`` (rad).
    ``telemetry``: the UGV board's last TELEMETRY (``fields``: state, wheel speeds in
    m/s, link counters); ``route``: the waypoints (m) as the session had them (the
    planned ones, then each "current" waypoint event at its index: clicked or moved
    waypoints appear as they became current); ``links`` / ``links_prev``: the last two
    ``/session/links`` records (the links' counters and the UAV's mode, armed state and
    battery, once a second), their difference gives the link rates.
    """

    t: float
    phase: str = ""
    waypoint: dict[str, Any] | None = None
    waypoints_total: int = 0
    waypoints_reached: int = 0
    uav_pose: dict[str, float] | None = None
    ugv_estimate: dict[str, float] | None = None
    truth_uav: dict[str, float] | None = None
    truth_ugv: dict[str, float] | None = None
    setpoint: dict[str, Any] | None = None
    command: dict[str, Any] | None = None
    detection: dict[str, Any] | None = None
    estimate: dict[str, Any] | None = None
    view: CameraView | None = None
    logs: list[str] = field(default_factory=list)
    messages: int = 0
    telemetry: dict[str, Any] | None = None
    route: list[tuple[float, float]] = field(default_factory=list)
    links: dict[str, Any] | None = None
    links_prev: dict[str, Any] | None = None


def _pose(m: dict[str, Any]) -> dict[str, float]:
    p = m["pose"]["position"]
    roll, pitch, yaw = euler_from_quaternion(m["pose"]["orientation"])
    return {"x": p["x"], "y": p["y"], "z": p["z"], "roll": roll, "pitch": pitch, "yaw": yaw}


def states(data: RecordData, step_s: float = 0.05) -> Iterator[SessionState]:
    """Session states every ``step_s`` s of session time, from the first message to the last."""
    if not step_s > 0:
        raise ValueError("step_s must be > 0")
    span = data.time_span()
    if span is None:
        return
    by_capture = {topic: {round(m["t_capture"], 6): m for _, m in data.messages(topic)}
                  for topic in ("/vision/detection", "/session/estimate", "/ground/pose")}
    streams = [[(t, topic, m) for t, m in data.messages(topic)] for topic in REPLAY_TOPICS]
    merged = heapq.merge(*streams, key=lambda x: x[0])
    s = SessionState(t=span[0], waypoints_total=int(data.meta.get("waypoints_total", 0)),
                     route=[(float(x), float(y)) for x, y in data.meta.get("waypoints", [])])
    k = 0
    pending = next(merged, None)
    while True:
        t_state = span[0] + k * step_s
        view: CameraView | None = None
        logs: list[str] = []
        while pending is not None and pending[0] <= t_state + 1e-9:
            t, topic, m = pending
            s.messages += 1
            if topic == "/session/phase":
                s.phase = m["phase"]
            elif topic == "/session/waypoint":
                if m.get("event") == "current":
                    s.waypoint = m
                    i = int(m.get("index", len(s.route)))
                    if m.get("x") is not None and 0 <= i <= len(s.route):
                        s.route = list(s.route)
                        pt = (float(m["x"]), float(m["y"]))
                        if i == len(s.route):
                            s.route.append(pt)
                        else:
                            s.route[i] = pt
                elif m.get("event") == "reached":
                    s.waypoints_reached += 1
            elif topic == "/uav/pose":
                s.uav_pose = _pose(m)
            elif topic == "/ugv/pose_estimate":
                s.ugv_estimate = _pose(m)
            elif topic == "/truth/uav/pose":
                s.truth_uav = _pose(m)
            elif topic == "/truth/ugv/pose":
                s.truth_ugv = _pose(m)
            elif topic == "/ugv/setpoint":
                s.setpoint = m
            elif topic == "/uav/command":
                s.command = m
            elif topic == "/vision/detection":
                s.detection = m
            elif topic == "/session/estimate":
                s.estimate = m
            elif topic == "/ugv/telemetry":
                s.telemetry = m
            elif topic == "/session/links":
                s.links_prev, s.links = s.links, m
            elif topic == "/log":
                logs.append(m.get("message", ""))
            elif topic == "/uav/camera":
                key = round(t, 6)
                view = CameraView(t, base64.b64decode(m["data"]),
                                  by_capture["/vision/detection"].get(key),
                                  by_capture["/session/estimate"].get(key),
                                  by_capture["/ground/pose"].get(key))
            pending = next(merged, None)
        yield SessionState(**{**s.__dict__, "t": t_state, "view": view, "logs": logs})
        if pending is None and t_state >= span[1] - 1e-9:
            return
        k += 1


def paced(items: Iterable[SessionState], speed: float | None,
          clock: Callable[[], float] = time.monotonic,
          sleep: Callable[[float], None] = time.sleep) -> Iterator[SessionState]:
    """The states, each released when ``(state.t - first.t) / speed`` s of wall time have
    passed (``speed=None``: at once)."""
    if speed is not None and not speed > 0:
        raise ValueError("speed must be > 0")
    t0 = w0 = None
    for st in items:
        if speed is not None:
            if t0 is None:
                t0, w0 = st.t, clock()
            ahead = w0 + (st.t - t0) / speed - clock()
            if ahead > 0:
                sleep(ahead)
        yield st


# ------------------------------------------------------------------------------ video

def _camera(meta: dict[str, Any]):
    from ground.core.camera import CameraModel

    c = meta.get("camera")
    if not c:
        return None
    return CameraModel(fx=c["fx"], fy=c["fy"], cx=c["cx"], cy=c["cy"], width=int(c["width"]),
                       height=int(c["height"]))


def _text(img, line: str, y: int, colour=(255, 255, 255), scale: float = 0.6) -> None:
    from ground.vision.overlay import draw_label

    draw_label(img, line, (10, y), colour, scale)


def waypoint_pixels(meta: dict[str, Any], uav: dict[str, float], camera) -> list[tuple[float, float] | None]:
    """Pixel of every route waypoint in a frame taken from ``uav`` (reported pose and
    attitude at capture), or None where it is behind the camera or off the image."""
    from ground.core.frames import world_to_level_xy

    out: list[tuple[float, float] | None] = []
    for wx, wy in meta.get("waypoints", []):
        x, y = world_to_level_xy(wx - uav["x"], wy - uav["y"], uav["yaw"])
        try:
            u, v = camera.level_to_pixel(x, y, max(uav["z"], 0.05), uav["roll"], uav["pitch"])
        except ValueError:
            out.append(None)
            continue
        inside = 0 <= u < camera.width and 0 <= v < camera.height
        out.append((u, v) if inside else None)
    return out


def draw_overlays(img, state: SessionState, meta: dict[str, Any], camera,
                  truncated: str | None = None):
    """Draw the report overlays on ``img`` (BGR, in place) for ``state.view``; returns it."""
    import cv2

    from ground.commands.track import annotate  # the same marker drawing as `agc track`

    view = state.view
    det = view.detection if view is not None else None
    if det is not None:
        class _Det:  # annotate() takes a Detection; the record holds its fields
            found = det.get("found", False)
            rc = det.get("rc")
            rh = det.get("rh")
            quality = det.get("quality", 0.0)
            reason = det.get("reason")

        est = view.estimate if view is not None else None
        annotate(img, _Det, est.get("beta") if est else None, est.get("z") if est else None)
    if camera is not None and state.uav_pose is not None:
        current = state.waypoint["index"] if state.waypoint else None
        for i, px in enumerate(waypoint_pixels(meta, state.uav_pose, camera)):
            if px is None:
                continue
            p = (int(round(px[0])), int(round(px[1])))
            cv2.drawMarker(img, p, (255, 0, 255), cv2.MARKER_TILTED_CROSS, 18, 2, cv2.LINE_AA)
            if i == current:
                cv2.circle(img, p, 16, (255, 0, 255), 2, cv2.LINE_AA)
            cv2.putText(img, str(i + 1), (p[0] + 10, p[1] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                        (255, 0, 255), 2, cv2.LINE_AA)
    est = view.estimate if view is not None else None
    wp = state.waypoint
    lines = [f"t {state.t:7.2f} s  {state.phase or '-'}",
             f"waypoint {wp['index'] + 1}/{state.waypoints_total}" if wp else "waypoint -"]
    if est is not None:
        lines.append(f"d {est['d']:.2f} m  alpha {math.degrees(est['alpha']):+.1f} deg")
    for i, line in enumerate(lines):
        _text(img, line, 26 + 24 * i)
    if truncated:
        _text(img, f"TRUNCATED record: {truncated}", img.shape[0] - 40, (0, 0, 255), 0.55)
    return img


def render_video(data: RecordData, path: str | Path,
                 on_frame: Callable[[SessionState], None] | None = None) -> dict[str, Any]:
    """Write the record's camera frames with overlays to ``path`` (MP4); returns
    ``{"frames", "fps", "width", "height"}``.  One AgcError when the record holds no
    camera frames or the file cannot be written."""
    import cv2
    import numpy as np

    imgs = data.messages("/uav/camera")
    if not imgs:
        raise AgcError(f"{data.path} holds no camera frames (/uav/camera): it was recorded "
                       "without video (agc sim --mode dynamics, or image_hz = 0); nothing to render")
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AgcError(f"cannot write the video {out}: {exc.strerror}; choose another path") from exc
    gaps = sorted(b[0] - a[0] for a, b in zip(imgs, imgs[1:]))
    fps = 1.0 / gaps[len(gaps) // 2] if gaps and gaps[len(gaps) // 2] > 0 else 2.0
    meta = data.meta
    camera = _camera(meta)
    truncated = data.recovered() if data.truncated else None
    writer = None
    n = 0
    size = (0, 0)
    try:
        for st in states(data, step_s=min(0.05, 0.5 / fps)):
            if st.view is None:
                continue
            img = cv2.imdecode(np.frombuffer(st.view.jpeg, np.uint8), cv2.IMREAD_COLOR)
            if img is None:
                continue
            if writer is None:
                size = (img.shape[1], img.shape[0])
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"mp4v"), fps, size)
                if not writer.isOpened():
                    raise AgcError(f"cannot write the video {out}: OpenCV could not open it "
                                   "for MP4 (mp4v); give a writable .mp4 path")
            cam = camera.for_frame(size[0], size[1]) if camera is not None else None
            writer.write(draw_overlays(img, st, meta, cam, truncated))
            n += 1
            if on_frame is not None:
                on_frame(st)
    finally:
        if writer is not None:
            writer.release()
    return {"frames": n, "fps": fps, "width": size[0], "height": size[1]}
