"""The HMI's web server: static page, one WebSocket per viewer, JPEG video, commands.

Threads (ARCHITECTURE.md, "Who owns what thread"):

* the session's control loop only *publishes*: ``publish_frame`` / ``publish_ugv`` /
  ``publish_state`` put the newest value into a slot (a lock held for one
  assignment) and return; the loop never waits on a viewer, an encoder or a socket;
* an encoder thread takes the newest frame from its slot (older ones are dropped),
  computes the overlay's pixels (``ground.core.clicks.ground_to_pixel``), encodes the
  JPEG once for every viewer (OpenCV releases the GIL) and hands the packet to
* the asyncio thread (aiohttp), which serves the page and the WebSockets.  Each viewer
  has one sender task that always sends the *newest* packet and state: a slow viewer
  skips frames instead of queueing them (its own ``send`` waits, nobody else does).

Why aiohttp: one well-kept package gives the HTTP server, WebSockets and static files
on asyncio, runs in a thread's own event loop, and needs no ASGI server beside it.

Video also goes out as MJPEG (``GET /video.mjpg``, ``multipart/x-mixed-replace``) for
an ``<img src>``, VLC or ffplay: the same JPEG bytes, newest frame only per client.
Nothing is encoded while nobody watches (no WebSocket viewer, no MJPEG client).

Wire format to the browser: text messages are JSON (``{"type": "state" | "hello" |
"control" | "ack" | "error", ...}``); binary messages are video packets:
``kind`` (1 byte: 1 = UAV camera, 2 = UGV camera), the length of a JSON header
(4 bytes, big-endian), the header (frame index, capture time, size, overlay) and the
JPEG.  From the browser: JSON ``{"type": "take" | "drop" | "cmd" | "stats", ...}``; a ``cmd``
names an ``op`` of ``ground.mission.operator`` and, for add/move, the frame index and
pixel clicked; the server places the pixel on the ground with the pose of THAT frame.
A ``stats`` message (every second, from any viewer, never answered) says how many video
frames that browser has received and drawn so far: the server knows each viewer's real
drawn frame rate (``viewer_stats()``, the telemetry's ``viewers`` row, ``agc bench
hmi``), measured by the browser itself, without DevTools attached to it.

Security: bound to 127.0.0.1 by default.  On any other address an access token
(random, printed at start in the URL) is required: a viewer without it may watch
but every command (taking control, E-STOP included) is refused.  Control is one
token-like seat: one viewer holds it (taken over explicitly, ``take``); commands
other than ``estop`` come only from the holder; an E-STOP is taken from any
authorised viewer (anyone watching may stop the robot).  WebSocket upgrades from
another origin (a web page on another site) are refused.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import re
import secrets
import struct
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Callable

from ground.core.camera import CameraModel
from ground.core.clicks import FramePose, ground_to_pixel, pixel_to_ground
from ground.errors import AgcError
from ground.mission.operator import OperatorCommand, OperatorError

KIND_UAV, KIND_UGV = 1, 2
MJPEG_BOUNDARY = "agcframe"
JPEG_QUALITY = 80
POSE_MEMORY = 300          # frames whose pose is kept for clicks (10 s at 30 fps)
_CLIENT_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class HmiError(AgcError):
    """The HMI cannot start (address in use, bad address)."""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class FrameSnapshot:
    """What the session hands over with one frame (all copies, owned by the HMI).

    ``image``: BGR uint8; ``pose``: the camera's pose at capture (None when the
    UAV's state was not known); ``rc``/``rh``: marker pixels or None; ``route``:
    the ground points (m); ``active``: the current waypoint's index or None;
    ``d`` (m), ``alpha`` (rad): the last setpoint, None when none was sent;
    ``jpeg``: the frame already encoded (``agc replay --hmi``: the record's JPEG), so
    it is sent without decoding and encoding it again.
    """

    index: int
    t: float
    image: Any
    camera: CameraModel
    pose: FramePose | None
    rc: tuple[float, float] | None = None
    rh: tuple[float, float] | None = None
    lost: bool = False
    route: list[tuple[float, float]] = field(default_factory=list)
    active: int | None = None
    d: float | None = None
    alpha: float | None = None
    jpeg: bytes | None = None   # already encoded (a recorded frame): sent as it is


def overlay(snap: FrameSnapshot) -> dict[str, Any]:
    """The JSON header of a frame: its index/time/size and the overlay's pixels."""
    cam = snap.camera
    route_px: list[list[float] | None] = []
    for x, y in snap.route:
        px = None
        if snap.pose is not None:
            try:
                u, v = ground_to_pixel(cam, snap.pose, x, y)
                if abs(u) < 1e5 and abs(v) < 1e5:
                    px = [round(u, 1), round(v, 1)]
            except ValueError:
                px = None
        route_px.append(px)
    return {
        "index": snap.index, "t": round(snap.t, 4), "w": cam.width, "h": cam.height,
        "cx": cam.cx, "cy": cam.cy,
        "rc": [round(c, 1) for c in snap.rc] if snap.rc is not None else None,
        "rh": [round(c, 1) for c in snap.rh] if snap.rh is not None else None,
        "lost": snap.lost, "route": route_px, "active": snap.active,
        "d": snap.d, "alpha": snap.alpha,
        "z": round(snap.pose.z, 3) if snap.pose is not None else None,
    }


def pack(kind: int, header: dict[str, Any], jpeg: bytes) -> bytes:
    """One binary video packet (see the module docstring)."""
    h = json.dumps(header, separators=(",", ":")).encode()
    return struct.pack(">BI", kind, len(h)) + h + jpeg


class _Viewer:
    def __init__(self, ws: Any, client: str, authorised: bool):
        self.ws = ws
        self.client = client
        self.authorised = authorised
        self.wake = asyncio.Event()
        self.seq = {"state": -1, KIND_UAV: -1, KIND_UGV: -1}
        # The browser's own counts (``stats`` messages): frames received and drawn, at
        # server time ``t`` (monotonic s); ``fps`` over the last two reports.
        self.received = 0
        self.shown = 0
        self.t: float | None = None
        self.fps: float | None = None

    def report(self, received: int, shown: int) -> None:
        now = time.monotonic()
        if self.t is not None and now > self.t and shown >= self.shown:
            self.fps = (shown - self.shown) / (now - self.t)
        self.received, self.shown, self.t = received, shown, now


class HmiServer:
    """The web HMI on ``host``:``port`` (0 = any free port); see the module docstring.

    ``set_sink(post)`` names where operator commands go (``Session.post``);
    ``start()`` binds and returns the URL to print; ``close()`` stops everything.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 replay: dict[str, Any] | None = None):
        self.host, self.port = host, int(port)
        # A replay (``agc replay --hmi``): the page shows a banner and disables every
        # control; only play/pause/speed messages go to ``set_replay_control``'s callable.
        self.replay = replay
        self._replay_control: Callable[[dict[str, Any]], dict[str, Any]] | None = None
        self.loopback = is_loopback(host)
        self.token = None if self.loopback else (token or secrets.token_urlsafe(16))
        self._sink: Callable[[OperatorCommand], None] | None = None
        self._lock = threading.Lock()
        self._frame_in: FrameSnapshot | None = None
        self._ugv_in: Any = None
        self._work = threading.Event()
        self._poses: OrderedDict[int, tuple[FramePose | None, CameraModel, float]] = OrderedDict()
        self._stop = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._encoder: threading.Thread | None = None
        self._runner: Any = None
        self._viewers: set[_Viewer] = set()
        self._mjpeg: set[asyncio.Event] = set()     # one wake-up per MJPEG client
        self._watchers = 0                          # viewers + MJPEG clients (any thread reads)
        self._latest: dict[Any, Any] = {"state": None, KIND_UAV: None, KIND_UGV: None,
                                        "jpeg": None}
        self._seq: dict[Any, int] = {"state": 0, KIND_UAV: 0, KIND_UGV: 0, "jpeg": 0}
        self.controller: str | None = None
        # Figures (read by tests and the benchmark; written on the server's threads).
        self.frames_encoded = 0
        self.frames_dropped = 0
        self.frames_unwatched = 0   # not encoded: nobody was watching
        self.encode_s = 0.0
        self.refused = 0

    # -- the session's side (any thread, never blocks) ------------------------------------
    def set_sink(self, post: Callable[[OperatorCommand], None]) -> None:
        self._sink = post

    def set_replay_control(self, control: Callable[[dict[str, Any]], dict[str, Any]]) -> None:
        """Where a replay's play/pause/speed messages go (returns the new replay status)."""
        self._replay_control = control

    @property
    def watched(self) -> bool:
        """True while a browser or an MJPEG client is connected (frames are encoded
        only then: nobody watching costs the control loop's machine no JPEG)."""
        return self._watchers > 0

    def publish_frame(self, snap: FrameSnapshot) -> None:
        with self._lock:
            if self._frame_in is not None:
                self.frames_dropped += 1
            self._frame_in = snap
        self._work.set()

    def publish_ugv(self, image_or_future: Any) -> None:
        """The UGV camera's newest frame (an image, or a Future of one)."""
        with self._lock:
            self._ugv_in = image_or_future
        self._work.set()

    def publish_state(self, state: dict[str, Any]) -> None:
        """The telemetry/route state (a fresh dict the caller no longer touches)."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._deliver, "state", state)
            except RuntimeError:  # the loop is shutting down
                pass

    def viewer_stats(self) -> list[dict[str, Any]]:
        """Each connected browser's own counts (any thread): ``client``, ``received``
        and ``shown`` (video frames received / decoded and drawn since it connected),
        ``t`` (monotonic s of its last report, None before the first) and ``fps``
        (frames drawn per second between its last two reports, about 1 s apart)."""
        return [{"client": v.client, "received": v.received, "shown": v.shown, "t": v.t,
                 "fps": v.fps} for v in list(self._viewers)]

    def set_realtime(self, priority: int) -> str | None:
        """SCHED_FIFO ``priority`` for the server's threads (the asyncio thread and the
        JPEG encoder), to run under a real-time control loop of a higher priority
        (``ground.infra.realtime``: no priority inversion on the interpreter lock).
        Call after ``start()``; returns None, or why it could not."""
        from ground.infra.realtime import set_fifo

        for th in (self._thread, self._encoder):
            if th is not None and th.native_id is not None:
                err = set_fifo(th.native_id, priority)
                if err is not None:
                    return err
        return None

    # -- life cycle ------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> str:
        """Bind and serve on a thread; return the URL (with the token when needed)."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            asyncio.set_event_loop(loop)
            try:
                loop.run_until_complete(self._serve())
            except BaseException as exc:  # noqa: BLE001 - reported to start()
                failure.append(exc)
                ready.set()
                return
            ready.set()
            try:
                loop.run_forever()
            finally:
                loop.run_until_complete(self._shutdown())
                loop.close()

        self._thread = threading.Thread(target=run, name="agc-hmi", daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s):
            raise HmiError(f"the HMI did not start within {timeout_s:g} s")
        if failure:
            exc = failure[0]
            raise HmiError(f"cannot serve the HMI on {self._hostport()}: {exc} "
                           "(choose another address with --hmi HOST:PORT)") from None
        self._encoder = threading.Thread(target=self._encode_loop, name="agc-hmi-jpeg",
                                         daemon=True)
        self._encoder.start()
        return self.url

    def _hostport(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"{h}:{self.port}"

    @property
    def url(self) -> str:
        return f"http://{self._hostport()}/" + (f"?token={self.token}" if self.token else "")

    def close(self, linger_s: float = 0.0) -> None:
        """Stop serving; ``linger_s``: first give the viewers that long to receive the
        last state (the session's end)."""
        if linger_s > 0 and self._viewers:
            time.sleep(linger_s)
        self._stop = True
        self._work.set()
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._encoder is not None:
            self._encoder.join(timeout=5.0)

    def __enter__(self) -> "HmiServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- encoder thread ------------------------------------------------------------------
    def _encode_loop(self) -> None:
        import cv2

        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
        while not self._stop:
            self._work.wait(0.5)
            self._work.clear()
            with self._lock:
                snap, self._frame_in = self._frame_in, None
                ugv, self._ugv_in = self._ugv_in, None
            if snap is not None and not self.watched:
                self.frames_unwatched += 1
                snap = None
            if snap is not None:
                t0 = time.perf_counter()
                if snap.jpeg is not None:
                    ok, data = True, snap.jpeg
                else:
                    ok, jpg = cv2.imencode(".jpg", snap.image, params)
                    data = jpg.tobytes() if ok else b""
                header = overlay(snap)
                self.encode_s += time.perf_counter() - t0
                if ok:
                    with self._lock:
                        self._poses[snap.index] = (snap.pose, snap.camera, snap.t)
                        while len(self._poses) > POSE_MEMORY:
                            self._poses.popitem(last=False)
                    self.frames_encoded += 1
                    # One encode for everyone: the WebSocket packet and the MJPEG part
                    # share the same JPEG bytes.
                    self._hand(KIND_UAV, pack(KIND_UAV, header, data))
                    self._hand("jpeg", data)
            if ugv is not None:
                try:
                    img = ugv.result(timeout=2.0) if hasattr(ugv, "result") else ugv
                except Exception:  # noqa: BLE001 - a lost UGV frame is not an error
                    img = None
                if img is not None:
                    ok, jpg = cv2.imencode(".jpg", img, params)
                    if ok:
                        h = {"w": int(img.shape[1]), "h": int(img.shape[0])}
                        self._hand(KIND_UGV, pack(KIND_UGV, h, jpg.tobytes()))

    def _hand(self, kind: Any, packet: Any) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._deliver, kind, packet)
            except RuntimeError:
                pass

    # -- asyncio thread ------------------------------------------------------------------
    def _deliver(self, kind: Any, item: Any) -> None:
        if kind == "state":
            fps = [v.fps for v in self._viewers if v.fps is not None]
            item = dict(item, control={"viewers": len(self._viewers),
                                       "held": self.controller is not None,
                                       "slowest_fps": round(min(fps), 1) if fps else None},
                        hmi={"frames_encoded": self.frames_encoded,
                             "frames_dropped": self.frames_dropped,
                             "encode_ms": round(1e3 * self.encode_s / max(1, self.frames_encoded), 2)})
            item = json.dumps(item, separators=(",", ":"), allow_nan=False, default=str)
        self._latest[kind] = item
        self._seq[kind] += 1
        if kind == "jpeg":
            for ev in self._mjpeg:
                ev.set()
            return
        for v in self._viewers:
            v.wake.set()

    async def _serve(self) -> None:
        from aiohttp import web

        app = web.Application()
        static = resources.files("ground.hmi") / "static"
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/video.mjpg", self._mjpeg_stream)
        app.router.add_get("/favicon.ico", self._no_content)
        app.router.add_static("/static/", str(static), show_index=False)
        # shutdown_timeout: at close, a streaming client (MJPEG) that stopped reading
        # would otherwise hold the shutdown for aiohttp's default 60 s.
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False,
                                     shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, reuse_address=True)
        await site.start()
        if self.port == 0:
            self.port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]

    async def _shutdown(self) -> None:
        for ev in list(self._mjpeg):
            ev.set()            # each MJPEG handler sees _stop and returns
        for v in list(self._viewers):
            try:
                await v.ws.close()
            except Exception:  # noqa: BLE001
                pass
        if self._runner is not None:
            await self._runner.cleanup()

    async def _no_content(self, request: Any) -> Any:
        from aiohttp import web

        return web.Response(status=204)

    async def _index(self, request: Any) -> Any:
        from aiohttp import web

        html = (resources.files("ground.hmi") / "static" / "index.html").read_text("utf-8")
        return web.Response(text=html, content_type="text/html",
                            headers={"Cache-Control": "no-store"})

    async def _ws(self, request: Any) -> Any:
        from aiohttp import web

        origin = request.headers.get("Origin")
        if origin is not None and origin.split("://", 1)[-1] != request.host:
            return web.Response(status=403, text="cross-origin WebSocket refused")
        # No permessage-deflate: JPEG does not compress, and deflating 30 frames a
        # second per viewer would cost the CPU the control loop shares.
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=1 << 16, compress=False)
        await ws.prepare(request)
        client = request.query.get("client", "")
        if not _CLIENT_ID.match(client):
            client = secrets.token_hex(8)
        given = request.query.get("token", "")
        authorised = self.token is None or hmac.compare_digest(given.encode(), self.token.encode())
        v = _Viewer(ws, client, authorised)
        self._viewers.add(v)
        self._watchers += 1
        sender = asyncio.ensure_future(self._sender(v))
        try:
            await ws.send_json({"type": "hello", "client": client, "authorised": authorised,
                                "token_required": self.token is not None,
                                "replay": self.replay})
            await self._control_changed()
            v.wake.set()
            async for msg in ws:
                if msg.type == web.WSMsgType.TEXT:
                    await self._handle(v, msg.data)
                elif msg.type == web.WSMsgType.ERROR:
                    break
        finally:
            self._viewers.discard(v)
            self._watchers -= 1
            sender.cancel()
            await self._control_changed()
        return ws

    async def _mjpeg_stream(self, request: Any) -> Any:
        """``GET /video.mjpg``: the UAV video as ``multipart/x-mixed-replace`` (an
        ``<img src>``, VLC or ffplay reads it), the same JPEG bytes the WebSocket
        viewers get.  Newest frame only: while this client's socket is full (aiohttp's
        write waits for the transport to drain), newer frames replace the one it has
        not had yet; nothing queues, and no other client or the loop waits.  Viewing
        follows the WebSocket's rule: anyone who reaches the address may watch (on a
        non-loopback bind the token guards control, not the picture)."""
        from aiohttp import web

        resp = web.StreamResponse(headers={
            "Content-Type": f"multipart/x-mixed-replace; boundary={MJPEG_BOUNDARY}",
            "Cache-Control": "no-store", "Pragma": "no-cache"})
        await resp.prepare(request)
        wake = asyncio.Event()
        self._mjpeg.add(wake)
        self._watchers += 1
        seen = -1
        if self._latest["jpeg"] is not None:
            wake.set()
        try:
            while not self._stop:
                await wake.wait()
                wake.clear()
                if self._seq["jpeg"] == seen or self._latest["jpeg"] is None:
                    continue
                seen, jpeg = self._seq["jpeg"], self._latest["jpeg"]
                head = (f"--{MJPEG_BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                        f"Content-Length: {len(jpeg)}\r\n\r\n").encode()
                await resp.write(head + jpeg + b"\r\n")
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass
        finally:
            self._mjpeg.discard(wake)
            self._watchers -= 1
        return resp

    async def _sender(self, v: _Viewer) -> None:
        try:
            while not v.ws.closed:
                await v.wake.wait()
                v.wake.clear()
                for kind in ("state", KIND_UAV, KIND_UGV):
                    if v.seq[kind] != self._seq[kind] and self._latest[kind] is not None:
                        v.seq[kind] = self._seq[kind]
                        item = self._latest[kind]
                        if kind == "state":
                            await v.ws.send_str(item)
                        else:
                            await v.ws.send_bytes(item)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass

    async def _control_changed(self) -> None:
        for w in list(self._viewers):
            try:
                await w.ws.send_json({"type": "control", "you": self.controller == w.client,
                                      "held": self.controller is not None,
                                      "viewers": len(self._viewers)})
            except (ConnectionError, RuntimeError):
                pass

    async def _reply(self, v: _Viewer, msg_id: Any, error: str | None = None, **extra: Any) -> None:
        body = {"type": "error" if error else "ack", "id": msg_id, **extra}
        if error:
            body["message"] = error
        try:
            await v.ws.send_json(body)
        except (ConnectionError, RuntimeError):
            pass

    async def _handle(self, v: _Viewer, text: str) -> None:
        try:
            msg = json.loads(text)
            if not isinstance(msg, dict):
                raise ValueError("not an object")
        except ValueError:
            await self._reply(v, None, "a message must be a JSON object")
            return
        mid, kind = msg.get("id"), msg.get("type")
        if kind == "stats":  # from any viewer (it commands nothing); never answered
            received, shown = msg.get("frames"), msg.get("shown")
            if isinstance(received, int) and isinstance(shown, int):
                v.report(received, shown)
            return
        if kind not in ("take", "drop", "cmd", "replay"):
            await self._reply(v, mid, f"unknown message type {kind!r} (take, drop, cmd or replay)")
            return
        if self.replay is not None and kind != "replay":
            self.refused += 1
            await self._reply(v, mid, "refused: this is a replay of a record; nothing can be "
                                      "sent to a vehicle")
            return
        if not v.authorised:
            self.refused += 1
            await self._reply(v, mid, "refused: this HMI is not on 127.0.0.1, so control needs "
                                      "the access token printed at start (open the URL with "
                                      "?token=...)")
            return
        if kind == "replay":
            if self._replay_control is None:
                await self._reply(v, mid, "refused: this is a live session, not a replay")
                return
            try:
                status = self._replay_control(msg)
            except ValueError as exc:
                await self._reply(v, mid, str(exc))
                return
            await self._reply(v, mid, replay=status)
            return
        if kind == "take":
            self.controller = v.client
            await self._reply(v, mid)
            await self._control_changed()
            return
        if kind == "drop":
            if self.controller == v.client:
                self.controller = None
            await self._reply(v, mid)
            await self._control_changed()
            return
        op = msg.get("op")
        if op != "estop" and self.controller != v.client:
            self.refused += 1
            await self._reply(v, mid, "refused: take control first (another viewer may hold it)")
            return
        try:
            cmd = self._command(v, op, msg)
        except (OperatorError, ValueError) as exc:
            await self._reply(v, mid, str(exc))
            return
        if self._sink is None:
            await self._reply(v, mid, "no session is running")
            return
        self._sink(cmd)
        extra = {"x": cmd.x, "y": cmd.y} if cmd.x is not None else {}
        await self._reply(v, mid, op=op, **extra)

    def _command(self, v: _Viewer, op: Any, msg: dict[str, Any]) -> OperatorCommand:
        index = msg.get("index")
        if op in ("add", "move"):
            frame = msg.get("frame")
            with self._lock:
                entry = self._poses.get(frame) if isinstance(frame, int) else None
            if entry is None:
                raise ValueError(f"frame {frame!r} is no longer known: click again on the live video")
            pose, cam, t_frame = entry
            if pose is None:
                raise ValueError("the UAV's position was unknown for that frame: click on a later one")
            try:
                u, vv = float(msg.get("u")), float(msg.get("v"))
            except (TypeError, ValueError):
                raise ValueError("a click needs the pixel u, v") from None
            x, y = pixel_to_ground(cam, pose, u, vv)
            src = {"frame": frame, "t_frame": t_frame, "u": round(u, 2), "v": round(vv, 2),
                   "client": v.client}
            return OperatorCommand(op, x, y, index=index if op == "move" else None, source=src)
        return OperatorCommand(str(op), index=index, source={"client": v.client})
