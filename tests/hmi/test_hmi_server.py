"""The HMI server without a browser: its option, its errors, and frames dropped (never
queued) for a viewer that does not read."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import threading

import numpy as np
import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.core.camera import CameraModel
from ground.core.clicks import FramePose, pixel_to_ground
from ground.hmi.cli import HostPortType
from ground.hmi.server import FrameSnapshot, HmiError, HmiServer, is_loopback

CAM = CameraModel(640.0, 640.0, 640.0, 360.0, 1280, 720)
POSE = FramePose(1.0, 2.0, 3.0, 0.05, -0.03, 0.4)


@pytest.mark.parametrize("text,expect", [
    ("8080", ("127.0.0.1", 8080)), ("0.0.0.0:0", ("0.0.0.0", 0)),
    ("localhost:9000", ("localhost", 9000)), ("[::1]:8081", ("::1", 8081)),
])
def test_host_port_values(text, expect):
    assert HostPortType().convert(text, None, None) == expect


@pytest.mark.parametrize("text,msg", [
    ("http", "port must be a number"), ("1.2.3.4:99999", "port must be a number"),
    (":80", "host before ':' is empty"), ("[::1]8080", "IPv6"),
])
def test_bad_hmi_addresses_are_one_clear_error(text, msg):
    r = CliRunner().invoke(cli, ["sim", "--hmi", text])
    assert r.exit_code == 2 and msg in r.output and "Traceback" not in r.output


def test_no_route_needs_the_hmi():
    r = CliRunner().invoke(cli, ["sim", "short", "--no-route"], standalone_mode=False)
    assert "--no-route needs --hmi" in str(r.exception)


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert HmiServer("127.0.0.1", 0).token is None
    assert len(HmiServer("0.0.0.0", 0).token) >= 16


def test_a_busy_port_is_one_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(HmiError, match=f"cannot serve the HMI on 127.0.0.1:{port}.*--hmi HOST:PORT"):
            HmiServer("127.0.0.1", port).start()


NOISE = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)  # ~1 MB JPEGs


def _snap(i: int) -> FrameSnapshot:
    return FrameSnapshot(i, i / 30.0, NOISE, CAM, POSE, route=[(1.5, 2.5)], active=0)


async def _viewer(port: int, frames: list, stop: asyncio.Event, origin: str | None = None,
                  replies: list | None = None, send: list | None = None) -> None:
    import aiohttp

    headers = {"Origin": origin} if origin else {}
    async with aiohttp.ClientSession() as http:
        async with http.ws_connect(f"http://127.0.0.1:{port}/ws?client=fast", headers=headers) as ws:
            for m in send or []:
                await ws.send_str(json.dumps(m))
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.receive(), 0.2)
                except asyncio.TimeoutError:
                    continue
                if msg.type == aiohttp.WSMsgType.BINARY:
                    kind, n = struct.unpack(">BI", msg.data[:5])
                    frames.append(json.loads(msg.data[5:5 + n]))
                elif msg.type == aiohttp.WSMsgType.TEXT and replies is not None:
                    replies.append(json.loads(msg.data))
                elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                    return


def test_a_viewer_that_does_not_read_neither_blocks_the_publisher_nor_the_others():
    with HmiServer("127.0.0.1", 0) as server:
        server.start()
        # A viewer that upgrades and then never reads a byte (its socket buffer fills).
        stuck = socket.create_connection(("127.0.0.1", server.port))
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stuck.sendall(b"GET /ws?client=stuck HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
                      b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                      b"Sec-WebSocket-Version: 13\r\n\r\n")
        frames: list = []
        stop = asyncio.Event()
        t = threading.Thread(target=lambda: asyncio.run(_viewer(server.port, frames, stop)))
        t.start()
        try:
            n = 40
            for i in range(n):
                server.publish_frame(_snap(i))       # returns at once: a slot, no queue
                threading.Event().wait(1 / 60)
            deadline = threading.Event()
            for _ in range(100):
                if frames and frames[-1]["index"] == n - 1:
                    break
                deadline.wait(0.05)
        finally:
            stop.set()
            t.join(10)
            stuck.close()
        got = [f["index"] for f in frames]
        assert got and got[-1] == n - 1                  # the reading viewer got the newest
        assert got == sorted(got)                        # in order, older ones skipped
        assert server.frames_encoded + server.frames_dropped + server.frames_unwatched == n
        # The overlay is computed for the frame it goes with.
        u, v = frames[-1]["route"][0]
        assert pixel_to_ground(CAM, POSE, u, v) == pytest.approx((1.5, 2.5), abs=1e-3)


def test_a_websocket_from_another_origin_is_refused():
    import aiohttp

    errors: list = []

    def client(port: int) -> None:
        # On a thread of its own: Playwright's sync API may own this thread's loop.
        try:
            asyncio.run(_viewer(port, [], asyncio.Event(), origin="http://evil.example"))
        except Exception as exc:  # noqa: BLE001 - checked below
            errors.append(exc)

    with HmiServer("127.0.0.1", 0) as server:
        server.start()
        t = threading.Thread(target=client, args=(server.port,))
        t.start()
        t.join(10)
    assert len(errors) == 1 and isinstance(errors[0], aiohttp.WSServerHandshakeError)
    assert errors[0].status == 403


def test_each_viewer_reports_what_it_drew_and_the_state_carries_the_slowest_rate():
    """A browser's ``stats`` messages (what it received and drew) are taken from any
    viewer -- even one without the token on a non-loopback bind, since they command
    nothing -- are never answered, and give the server each viewer's drawn rate."""
    import aiohttp

    seen: dict = {}

    async def viewer(port: int) -> None:
        async with aiohttp.ClientSession() as http:
            async with http.ws_connect(f"http://127.0.0.1:{port}/ws?client=slow") as ws:
                for received, shown in ((10, 8), (40, 20)):
                    await ws.send_str(json.dumps({"type": "stats", "frames": received, "shown": shown}))
                    await asyncio.sleep(0.5)
                await ws.send_str(json.dumps({"type": "stats", "frames": "many", "shown": None}))
                server.publish_state({"type": "state", "phase": "track"})
                texts = []
                while True:
                    try:
                        msg = await asyncio.wait_for(ws.receive(), 1.0)
                    except asyncio.TimeoutError:
                        break
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        texts.append(json.loads(msg.data))
                seen["texts"] = texts
                seen["stats"] = server.viewer_stats()

    with HmiServer("0.0.0.0", 0) as server:   # no token given: a watcher without control
        server.start()
        t = threading.Thread(target=lambda: asyncio.run(viewer(server.port)))
        t.start()
        t.join(15)
    [st] = seen["stats"]
    assert (st["client"], st["received"], st["shown"]) == ("slow", 40, 20)  # the bad one ignored
    assert st["fps"] == pytest.approx(12 / 0.5, rel=0.3)
    types = [m["type"] for m in seen["texts"]]
    assert "ack" not in types and "error" not in types       # never answered, never refused
    assert server.refused == 0
    [state] = [m for m in seen["texts"] if m["type"] == "state"]
    assert state["control"]["slowest_fps"] == pytest.approx(st["fps"], abs=0.1)
