"""A real H.264 video stream over UDP loopback, as a drone's video link delivers it, whose
frames carry their own send time: for measuring what the receiving side adds.

``StampedUdpStream(port, width, height, fps)`` starts Debian's ``ffmpeg`` encoding raw
frames from a pipe with libx264 (``ultrafast``, ``zerolatency``: what a low-latency
link's encoder does) into MPEG-TS over ``udp://127.0.0.1:PORT`` (loopback only).  A
thread writes the frames at ``fps``; each shows its index as a row of black and white
blocks along the top edge (large enough to survive the encoder), and ``sent_at[index]``
is the ``time.monotonic()`` at which it went into the encoder.  ``read_index(image)``
decodes the blocks of a received frame, so ``arrival - sent_at[index]`` is the delay of
encoding, the network and the receiver's demuxing, buffering and decoding.

``url`` is the address a receiver opens (``ground.vision.source.VideoSource(url)``).
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import time

import numpy as np

from ground.errors import SourceError

BITS = 16
_BLOCK_H = 48


def _block_w(width: int) -> int:
    return width // (BITS + 2)


def stamp(image: np.ndarray, index: int) -> None:
    """Draw ``index`` (16 bits, MSB first) as blocks along the top edge, in place."""
    bw = _block_w(image.shape[1])
    image[:_BLOCK_H + 8, :] = 128
    for b in range(BITS):
        on = (index >> (BITS - 1 - b)) & 1
        x0 = (b + 1) * bw
        image[4:4 + _BLOCK_H, x0 + 2:x0 + bw - 2] = 255 if on else 0


def read_index(image: np.ndarray) -> int:
    """The index ``stamp`` drew into a (decoded, lossy) frame."""
    bw = _block_w(image.shape[1])
    grey = image[4 + _BLOCK_H // 4:4 + 3 * _BLOCK_H // 4].mean(axis=2)
    out = 0
    for b in range(BITS):
        x0 = (b + 1) * bw
        out = (out << 1) | int(grey[:, x0 + bw // 4:x0 + 3 * bw // 4].mean() > 128)
    return out


class StampedUdpStream:
    """See the module docstring.  A context manager; ``close()`` stops ffmpeg."""

    def __init__(self, port: int, width: int = 1280, height: int = 720, fps: float = 30.0,
                 background: np.ndarray | None = None, gop: int = 15):
        exe = shutil.which("ffmpeg")
        if exe is None:
            raise SourceError("the `ffmpeg` command is not installed: apt-get install ffmpeg")
        self.port = int(port)
        self.url = f"udp://127.0.0.1:{self.port}"
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.background = (background if background is not None else
                           np.full((self.height, self.width, 3), 90, np.uint8))
        self.sent_at: dict[int, float] = {}
        self._stop = threading.Event()
        self._proc = subprocess.Popen(
            [exe, "-hide_banner", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "bgr24",
             "-s", f"{self.width}x{self.height}", "-r", f"{self.fps:g}", "-i", "-",
             "-c:v", "libx264", "-preset", "ultrafast", "-tune", "zerolatency",
             "-g", str(gop), "-pix_fmt", "yuv420p", "-f", "mpegts",
             f"{self.url}?pkt_size=1316"],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self._thread = threading.Thread(target=self._feed, name="agc-teststream", daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        img = self.background.copy()
        period = 1.0 / self.fps
        t0 = time.monotonic()
        k = 0
        try:
            while not self._stop.is_set():
                ahead = t0 + k * period - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
                index = k % (1 << BITS)
                stamp(img, index)
                self.sent_at[index] = time.monotonic()
                self._proc.stdin.write(img.tobytes())
                self._proc.stdin.flush()
                k += 1
        except (BrokenPipeError, OSError, ValueError):
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=3.0)
        self._proc.stderr.close()

    def __enter__(self) -> "StampedUdpStream":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
