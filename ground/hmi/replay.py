"""A session record served in the web HMI (``agc replay RECORD --hmi``): the recorded
video, overlays, telemetry and route, read-only, with play/pause and speed.

``ReplayFeed`` walks ``ground.mission.replay.states`` on its own thread, paced by
``paced`` against a *replay clock* (session seconds that advance at ``speed`` times
the wall clock and stand still while paused), and hands the ``HmiServer`` what the
live ``HmiBridge`` hands it:

* each recorded camera frame as it comes -- the record keeps JPEGs at the session's
  ``image_hz`` (2 Hz by default), so the replayed video is that rate, not the camera's
  -- sent as the recorded JPEG bytes (no decode, no re-encode), with the overlay of
  that frame: the markers found in it, the route projected from the pose the session
  had for that frame (``/ground/pose`` of its capture time, the visual ground frame's,
  else the UAV's reported ``/uav/pose``), d and alpha of the last setpoint;
* a state dict of the same shape as ``HmiBridge.state`` (the page's telemetry panel
  and waypoint list) ``state_hz`` times a second, from the record's phase, waypoint
  events, setpoints, UGV TELEMETRY, UAV command and pose, and the links' health
  (``/session/links``: UGV link rates and rejects, the UAV's mode, armed state, battery).

Nothing goes to a vehicle: the server runs with ``replay=`` set, so the page shows a
"replay" banner and disables waypoints, E-STOP and start/stop; only ``replay``
messages (``op``: ``play``, ``pause``, ``speed`` with ``speed`` > 0) reach
``control``.  Units: metres, radians, seconds of the session clock.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from ground.core.clicks import FramePose
from ground.hmi.bridge import UGV_STATES, link_rates, link_rejects
from ground.hmi.server import FrameSnapshot, HmiServer
from ground.infra.record import RecordData
from ground.mission.replay import SessionState, _camera, paced, states



class ReplayClock:
    """Session seconds of the replay: ``speed`` times the wall clock, frozen while paused."""

    def __init__(self, t0: float, speed: float = 1.0):
        self._lock = threading.Lock()
        self._t = t0
        self._wall = time.monotonic()
        self.speed = speed
        self.playing = True

    def now(self) -> float:
        with self._lock:
            w = time.monotonic()
            if self.playing:
                self._t += (w - self._wall) * self.speed
            self._wall = w
            return self._t

    def set(self, playing: bool | None = None, speed: float | None = None) -> None:
        self.now()   # bank the time run so far at the old rate
        with self._lock:
            if playing is not None:
                self.playing = playing
            if speed is not None:
                self.speed = speed

    def sleep(self, ahead: float) -> None:
        """Wait until ``ahead`` replay seconds have passed (however long a pause is)."""
        target = self.now() + ahead
        while not getattr(self, "stopped", False):
            left = target - self.now()
            if left <= 0:
                return
            time.sleep(min(0.05, left / self.speed) if self.playing else 0.05)


def _num(v: Any, nd: int = 3) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return round(f, nd) if math.isfinite(f) else None


class ReplayFeed:
    """Plays ``data`` into ``server``; ``start()``, then ``done`` is set at the record's end."""

    def __init__(self, data: RecordData, server: HmiServer, speed: float = 1.0,
                 state_hz: float = 10.0):
        self.data = data
        self.server = server
        span = data.time_span()
        self.span = span if span is not None else (0.0, 0.0)
        self.clock = ReplayClock(self.span[0], speed)
        self.state_period = 1.0 / state_hz
        self.camera = _camera(data.meta)
        self.frames = 0
        self.done = threading.Event()
        self.last: SessionState | None = None
        self._frame_times: list[float] = []
        self._thread: threading.Thread | None = None
        server.set_replay_control(self.control)

    def status(self) -> dict[str, Any]:
        return {"playing": self.clock.playing, "speed": self.clock.speed,
                "t": round(self.clock.now(), 2), "start": self.span[0], "end": self.span[1],
                "ended": self.done.is_set()}

    def control(self, msg: dict[str, Any]) -> dict[str, Any]:
        """A viewer's ``{"type": "replay", "op": "play" | "pause" | "speed", "speed": x}``."""
        op = msg.get("op")
        if op == "play":
            self.clock.set(playing=True)
        elif op == "pause":
            self.clock.set(playing=False)
        elif op == "speed":
            sp = _num(msg.get("speed"))
            if sp is None or not 0 < sp <= 64:
                raise ValueError(f"replay speed {msg.get('speed')!r}: give a number in (0, 64]")
            self.clock.set(speed=sp)
        else:
            raise ValueError(f"unknown replay op {op!r} (play, pause or speed)")
        if self.last is not None:   # every page shows the new status at once, paused too
            self.server.publish_state(self.state(self.last))
        return self.status()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="agc-replay", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self.clock.stopped = True
        if self._thread is not None:
            self._thread.join(5.0)

    # -- the feed's thread -------------------------------------------------------------
    def _run(self) -> None:
        next_state = -math.inf
        try:
            for st in paced(states(self.data, step_s=0.05), 1.0, clock=self.clock.now,
                            sleep=self.clock.sleep):
                if getattr(self.clock, "stopped", False):
                    return
                self.last = st
                if st.view is not None:
                    self._frame(st)
                if st.t >= next_state:
                    next_state = st.t + self.state_period
                    self.server.publish_state(self.state(st))
        finally:
            self.done.set()
            if self.last is not None:
                end = self.state(self.last)
                reason = self.data.summary.get("reason") if not self.data.truncated else \
                    f"TRUNCATED record ({self.data.recovered()})"
                end.update(ended=True, reason=f"end of the record: {reason or 'no summary'}")
                self.server.publish_state(end)

    def _pose(self, st: SessionState) -> FramePose | None:
        uav = st.uav_pose
        g = st.view.ground if st.view is not None else None
        if uav is None:
            return None
        if g is not None and g.get("x") is not None:
            return FramePose(g["x"], g["y"], max(float(g.get("z") or uav["z"]), 0.05),
                             uav["roll"], uav["pitch"], g.get("yaw", uav["yaw"]))
        return FramePose(uav["x"], uav["y"], max(uav["z"], 0.05), uav["roll"], uav["pitch"],
                         uav["yaw"])

    def _frame(self, st: SessionState) -> None:
        import cv2
        import numpy as np

        view = st.view
        if self.camera is None or not hasattr(self, "_size"):
            img = cv2.imdecode(np.frombuffer(view.jpeg, np.uint8), cv2.IMREAD_COLOR)
            if img is None:
                return
            self._size = (img.shape[1], img.shape[0])
            if self.camera is None:
                from ground.core.camera import CameraModel

                w, h = self._size
                self.camera = CameraModel(fx=w / 2, fy=w / 2, cx=(w - 1) / 2, cy=(h - 1) / 2,
                                          width=w, height=h)
        cam = self.camera.for_frame(*self._size)
        det = view.detection or {}
        found = bool(det.get("found"))
        sp = st.setpoint or {}
        self.frames += 1
        self._frame_times = (self._frame_times + [view.t_capture])[-16:]
        self.server.publish_frame(FrameSnapshot(
            index=self.frames, t=view.t_capture, image=None, camera=cam, pose=self._pose(st),
            rc=tuple(det["rc"]) if found and det.get("rc") else None,
            rh=tuple(det["rh"]) if found and det.get("rh") else None,
            lost=not found, route=list(st.route),
            active=st.waypoint["index"] if st.waypoint else None,
            d=_num(sp.get("d")), alpha=_num(sp.get("alpha"), 4), jpeg=view.jpeg))

    def state(self, st: SessionState) -> dict[str, Any]:
        """The telemetry panel's content at ``st`` (the shape of ``HmiBridge.state``)."""
        current = st.waypoint["index"] if st.waypoint else (0 if st.waypoints_reached == 0 else None)
        reached = st.waypoints_reached
        route = []
        for i, (x, y) in enumerate(st.route):
            status = "reached" if i < reached else ("current" if i == current else "pending")
            route.append({"x": round(x, 3), "y": round(y, 3), "status": status})
        tel = (st.telemetry or {}).get("fields", {})
        code = tel.get("state")
        sp = st.setpoint or {}
        uav, cmd = st.uav_pose, st.command or {}
        # The links once a second (/session/links; records before it have none).
        ln, lp = st.links or {}, st.links_prev
        counters, health = ln.get("ugv_counters") or {}, ln.get("uav") or {}
        rates = (link_rates(lp.get("ugv_counters") or {}, lp["t"], counters, ln["t"])
                 if lp and ln else {})
        mode = cmd.get("mode")
        if health.get("mode"):
            mode = f"{mode} / {health['mode']}" if mode else health["mode"]
        ft = self._frame_times
        fps = (len(ft) - 1) / (ft[-1] - ft[0]) if len(ft) >= 2 and ft[-1] > ft[0] else None
        return {
            "type": "state", "t": round(st.t, 3), "wall": time.time(),
            "phase": st.phase or "-", "hold": None, "uav_task": None, "lost": False,
            "reason": None, "route": route, "wp_index": current if current is not None else reached,
            "wp_id": st.waypoint.get("wp_id") if st.waypoint else None, "reached": reached,
            "open_route": False,
            "d": _num(sp.get("d")), "alpha": _num(sp.get("alpha"), 4),
            "ugv": {
                "state": UGV_STATES.get(int(code), str(code)) if code is not None else None,
                "left": _num(tel.get("left")), "right": _num(tel.get("right")),
                "wp_id": tel.get("wp_id"), "rates": rates, "rejects": link_rejects(counters),
                "board_rx": {k: tel.get(k) for k in ("rx_ok", "rx_crc", "rx_version", "seq_gaps")
                             if k in tel},
            },
            "uav": {
                "mode": mode, "armed": health.get("armed"),
                "battery": _num(health.get("battery_pct"), 1),
                "heartbeat_age_s": _num(health.get("heartbeat_age_s"), 2),
                "roll_deg": _num(math.degrees(uav["roll"]), 2) if uav else None,
                "pitch_deg": _num(math.degrees(uav["pitch"]), 2) if uav else None,
                "yaw_deg": _num(math.degrees(uav["yaw"]), 2) if uav else None,
                "altitude": _num(uav["z"]) if uav else None,
                "x": _num(uav["x"]) if uav else None, "y": _num(uav["y"]) if uav else None,
            },
            "video": {"fps": _num(fps, 1), "latency_ms": None, "frames": self.frames,
                      "detected": None},
            "replay": self.status(),
        }
