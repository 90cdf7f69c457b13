"""Hooks an ``HmiServer`` to a running ``Session``: snapshots out, commands in.

Runs on the session's thread, inside its ``on_frame``/``on_tick`` hooks, and does
only cheap things there: a ``FrameSnapshot`` of each frame (the image is the frame's
own array, which nobody writes after capture; the route and detection are copied),
a state dict ``state_hz`` times a second, and -- in the simulator -- a request for the
UGV camera's frame ``ugv_view_hz`` times a second.  Encoding and sending happen on
the server's threads.  Operator commands go the other way through ``Session.post``.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

from ground.errors import AgcError
from ground.hmi.server import FrameSnapshot, HmiServer
from protocol import messages as pm

UGV_STATES = {pm.ST_IDLE: "idle", pm.ST_DRIVING: "driving", pm.ST_FAILSAFE: "failsafe",
              pm.ST_ESTOP: "e-stop", pm.ST_ERROR: "error"}


def _num(v: Any, nd: int = 3) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return round(f, nd) if math.isfinite(f) else None


RATE_KEYS = ("tx_SETPOINT", "tx_STOP", "rx_TELEMETRY", "bytes_rx")


def link_rates(c0: dict[str, int], t0: float, c1: dict[str, int], t1: float) -> dict[str, float]:
    """Per-second rates of the UGV link's counters between two snapshots (s, counts)."""
    dt = t1 - t0
    if not dt > 0:
        return {}
    return {k: round((c1.get(k, 0) - c0.get(k, 0)) / dt, 1) for k in RATE_KEYS}


def link_rejects(counters: dict[str, int]) -> dict[str, int]:
    """The decoder's reject counters that are not zero, by reason (``dec_`` dropped)."""
    return {k[4:]: v for k, v in counters.items() if k.startswith("dec_") and k != "dec_ok" and v}


class HmiBridge:
    """``attach(session)`` hooks ``server`` to ``session``; see the module docstring.

    ``ugv_view``: optional ``callable()`` on the session's thread returning the UGV
    camera's frame (an image or a Future of one; ``SimRig.render_ugv_view``).
    """

    def __init__(self, server: HmiServer, ugv_view: Callable[[], Any] | None = None,
                 state_hz: float = 10.0, ugv_view_hz: float = 5.0):
        self.server = server
        self.ugv_view = ugv_view
        self.state_period = 1.0 / state_hz
        self.ugv_period = 1.0 / ugv_view_hz
        self.session: Any = None
        self._next_state = -math.inf
        self._next_ugv = -math.inf
        self._frame_times: list[float] = []
        self._latency_s: float | None = None
        self._rate_ref: tuple[float, dict[str, int]] | None = None
        self._rates: dict[str, float] = {}
        self._camera = None

    def attach(self, session: Any) -> None:
        self.session = session
        prev = session.on_tick

        def on_tick(s: Any, t: float) -> None:
            if prev is not None:
                prev(s, t)
            self._tick(s, t)

        session.on_tick = on_tick
        session.on_frame = self._frame
        self.server.set_sink(session.post)

    # -- frames -------------------------------------------------------------------------
    def _frame(self, s: Any, frame: Any) -> None:
        self._frame_times.append(frame.t)
        if len(self._frame_times) > 64:
            del self._frame_times[:32]
        self._latency_s = s.t - frame.t
        img = frame.image
        if img is None or not hasattr(img, "shape"):
            return  # the dynamics-only mode draws no pixels
        h, w = img.shape[:2]
        if self._camera is None or (self._camera.width, self._camera.height) != (w, h):
            self._camera = s.cfg.camera.for_frame(w, h)
        try:
            pose = s.frame_pose(frame.t)
        except (AgcError, ValueError, AttributeError):
            pose = None
        det = s.last_detection
        found = bool(det is not None and det.found)
        sp = s.last_setpoint
        self.server.publish_frame(FrameSnapshot(
            index=int(frame.index), t=float(frame.t), image=img, camera=self._camera, pose=pose,
            rc=tuple(det.rc) if found and det.rc is not None else None,
            rh=tuple(det.rh) if found and det.rh is not None else None,
            lost=s._lost_since is not None or not found,
            route=list(s.route), active=s.wp_index if s.waypoint is not None else None,
            d=_num(sp[0]) if sp else None, alpha=_num(sp[1], 4) if sp else None))

    # -- state --------------------------------------------------------------------------
    def _tick(self, s: Any, t: float) -> None:
        if self.ugv_view is not None and t >= self._next_ugv:
            self._next_ugv = t + self.ugv_period
            try:
                self.server.publish_ugv(self.ugv_view())
            except Exception:  # noqa: BLE001 - the UGV view is a nicety, never fatal
                self.ugv_view = None
        if t >= self._next_state:
            self._next_state = t + self.state_period
            self.server.publish_state(self.state(s, t))

    def finished(self, reason: str) -> None:
        """Tell the viewers the session is over (after ``Session.run`` returned)."""
        s = self.session
        st = self.state(s, s.t) if s is not None else {"type": "state"}
        st.update(phase="stop", ended=True, reason=reason)
        self.server.publish_state(st)

    def _link_rates(self, t: float, counters: dict[str, int]) -> dict[str, float]:
        if self._rate_ref is None or t - self._rate_ref[0] >= 1.0:
            if self._rate_ref is not None:
                t0, c0 = self._rate_ref
                self._rates = link_rates(c0, t0, counters, t)
            self._rate_ref = (t, dict(counters))
        return self._rates

    def state(self, s: Any, t: float) -> dict[str, Any]:
        """The telemetry panel's content, waypoint list and run state (JSON-ready)."""
        ugv_c = s.ugv.counters
        tel = s.ugv.last_telemetry
        f = tel.fields if tel is not None else {}
        att = s.uav.latest_attitude
        where = s.uav_where(t)
        ft = self._frame_times
        fps = (len(ft) - 1) / (ft[-1] - ft[0]) if len(ft) >= 2 and ft[-1] > ft[0] else None
        route = []
        for i, (x, y) in enumerate(s.route):
            status = "reached" if i < s.wp_index else ("current" if i == s.wp_index else "pending")
            route.append({"x": round(x, 3), "y": round(y, 3), "status": status})
        sp = s.last_setpoint
        try:
            health = s.uav.health(t)
        except Exception:  # noqa: BLE001 - a link without health: shown as unknown
            health = None
        return {
            "type": "state", "t": round(t, 3), "wall": time.time(),
            "phase": s.phase, "hold": s.hold, "uav_task": s.uav_task,
            "lost": s._lost_since is not None, "reason": s.stop_reason,
            "route": route, "wp_index": s.wp_index, "wp_id": s.wp_id,
            "reached": s.reached, "open_route": bool(s.cfg.open_route),
            "d": _num(sp[0]) if sp else None, "alpha": _num(sp[1], 4) if sp else None,
            "ugv": {
                "state": UGV_STATES.get(int(f["state"]), str(f["state"])) if "state" in f else None,
                "left": _num(f.get("left")), "right": _num(f.get("right")),
                "wp_id": f.get("wp_id"), "rates": self._link_rates(t, ugv_c),
                "rejects": link_rejects(ugv_c),
                "board_rx": {k: f.get(k) for k in ("rx_ok", "rx_crc", "rx_version", "seq_gaps")
                             if k in f},
            },
            "uav": {
                # The session's own mode (servo, lost, hold, ...) and the autopilot's.
                "mode": f"{s.last_mode} / {health.mode}" if health else s.last_mode,
                "armed": health.armed if health else None,
                "battery": _num(health.battery_pct, 1) if health else None,
                "heartbeat_age_s": _num(health.heartbeat_age_s, 2) if health else None,
                "roll_deg": _num(math.degrees(att.roll), 2) if att else None,
                "pitch_deg": _num(math.degrees(att.pitch), 2) if att else None,
                "yaw_deg": _num(math.degrees(att.yaw), 2) if att else None,
                "altitude": _num(where[2]), "x": _num(where[0]), "y": _num(where[1]),
            },
            "video": {"fps": _num(fps, 1), "latency_ms": _num(1e3 * self._latency_s, 1)
                      if self._latency_s is not None else None,
                      "frames": s.frames, "detected": s.frames_detected},
        }
