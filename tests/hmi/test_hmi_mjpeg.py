"""The HMI's MJPEG video (``GET /video.mjpg``) read by real HTTP clients on loopback:
parts that decode as the camera's frames, the very JPEG bytes the WebSocket viewers
get (one encode per frame), a client that stops reading never holds up another or
the publisher, and nothing is encoded while nobody watches."""

from __future__ import annotations

import asyncio
import http.client
import json
import socket
import struct
import threading
import time

import cv2
import numpy as np

from ground.hmi.server import MJPEG_BOUNDARY, HmiServer

from .test_hmi_server import _snap

JPEG_SOI = b"\xff\xd8"


class MjpegReader:
    """An HTTP client on a thread: reads ``/video.mjpg`` part by part (by Content-Length)."""

    def __init__(self, port: int):
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        self.conn.request("GET", "/video.mjpg")
        self.resp = self.conn.getresponse()
        self.parts: list[bytes] = []
        self.types: list[str] = []
        self.stop = False
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        fp = self.resp.fp
        try:
            while not self.stop:
                line = fp.readline()
                if not line:
                    return
                if line.strip() != f"--{MJPEG_BOUNDARY}".encode():
                    continue
                headers = {}
                while (h := fp.readline().strip()):
                    k, v = h.decode().split(":", 1)
                    headers[k.strip().lower()] = v.strip()
                self.types.append(headers["content-type"])
                self.parts.append(fp.read(int(headers["content-length"])))
        except (OSError, ValueError):
            return

    def close(self) -> None:
        self.stop = True
        try:   # wake the reading thread at once (a plain close waits for its timeout)
            self.conn.sock.shutdown(socket.SHUT_RDWR)
        except (OSError, AttributeError):
            pass
        self.conn.close()


def _ws_last_jpeg(port: int, out: list, stop: threading.Event) -> None:
    import aiohttp

    async def run() -> None:
        async with aiohttp.ClientSession() as http_:
            async with http_.ws_connect(f"http://127.0.0.1:{port}/ws?client=ws") as ws:
                while not stop.is_set():
                    try:
                        msg = await asyncio.wait_for(ws.receive(), 0.2)
                    except asyncio.TimeoutError:
                        continue
                    if msg.type == aiohttp.WSMsgType.BINARY and msg.data[0] == 1:
                        n = struct.unpack(">I", msg.data[1:5])[0]
                        header = json.loads(msg.data[5:5 + n])
                        out.append((header["index"], bytes(msg.data[5 + n:])))
                    elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                        return

    asyncio.run(run())


def _wait(pred, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def test_mjpeg_parts_are_the_frames_shared_with_websocket_and_a_stuck_client_stalls_nobody():
    with HmiServer("127.0.0.1", 0) as server:
        server.start()
        resp_head = None
        # A client that sends the request and then never reads (its buffer fills at
        # once with 1 MB frames).
        stuck = socket.create_connection(("127.0.0.1", server.port))
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stuck.sendall(b"GET /video.mjpg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        reader = MjpegReader(server.port)
        resp_head = reader.resp.getheader("Content-Type")
        ws_jpegs: list[bytes] = []
        stop = threading.Event()
        wst = threading.Thread(target=_ws_last_jpeg, args=(server.port, ws_jpegs, stop))
        wst.start()
        try:
            assert _wait(lambda: server._watchers == 3), "the three clients did not connect"
            n = 30
            for i in range(n):
                img = _snap(i)
                # Each frame distinct (its index in the corner), so "the newest" is checkable.
                img.image = img.image.copy()
                cv2.putText(img.image, str(i), (20, 80), cv2.FONT_HERSHEY_SIMPLEX, 3, (0, 0, 0), 8)
                server.publish_frame(img)      # returns at once: one slot
                time.sleep(1 / 30)
            # The last frame published is always sent (nothing replaces it): the WebSocket
            # viewer gets frame n-1, and the MJPEG reader the very same bytes.
            assert _wait(lambda: ws_jpegs and ws_jpegs[-1][0] == n - 1), "no frame n-1 by WebSocket"
            assert _wait(lambda: reader.parts and reader.parts[-1] == ws_jpegs[-1][1]), \
                "the MJPEG reader did not get frame n-1's JPEG"
            newest = reader.parts[-1]
        finally:
            stop.set()
            wst.join(10)
            reader.close()
            stuck.close()
        assert resp_head == f"multipart/x-mixed-replace; boundary={MJPEG_BOUNDARY}"
        assert len(reader.parts) >= 3 and set(reader.types) == {"image/jpeg"}
        for part in reader.parts:
            assert part[:2] == JPEG_SOI
            img = cv2.imdecode(np.frombuffer(part, np.uint8), cv2.IMREAD_COLOR)
            assert img is not None and img.shape == (720, 1280, 3)
        # The newest frame reached the reading clients although one client reads nothing:
        # the same bytes on both (one encode per frame, shared), frame n-1's.
        assert newest == ws_jpegs[-1][1]
        assert server.frames_unwatched == 0
        assert server.frames_encoded <= n      # once per frame, whatever the clients


def test_no_frame_is_encoded_while_nobody_watches():
    with HmiServer("127.0.0.1", 0) as server:
        server.start()
        for i in range(10):
            server.publish_frame(_snap(i))
            time.sleep(0.02)
        assert _wait(lambda: server.frames_unwatched + server.frames_dropped == 10)
        assert server.frames_encoded == 0
        reader = MjpegReader(server.port)
        try:
            assert _wait(lambda: server._watchers == 1)
            server.publish_frame(_snap(10))
            assert _wait(lambda: len(reader.parts) == 1)
        finally:
            reader.close()
        assert server.frames_encoded == 1
