"""Opening a video source: a file, a camera index (digits) or a stream URL.

All go through ``cv2.VideoCapture`` (the FFmpeg backend for files and URLs); a source
that cannot be opened is one ``SourceError`` that says what was tried and what to do.

Stream URLs (RTSP, UDP, HTTP: what drones' video links deliver) are opened for low
latency: FFmpeg's demuxer is told not to buffer input (``fflags nobuffer``) and its
decoder to output each frame as soon as it is decoded (``flags low_delay``), through
OpenCV's ``OPENCV_FFMPEG_CAPTURE_OPTIONS`` variable (``key;value`` pairs separated by
``|``; see OpenCV's videoio FFmpeg backend).  These are ``LOW_LATENCY_OPTIONS``; a
user who sets ``OPENCV_FFMPEG_CAPTURE_OPTIONS`` gets exactly that instead (e.g. to add
``rtsp_transport;tcp``).  A stream is then read as fast as it arrives; the newest frame
is what a control loop wants (``ground.mission.session.CaptureVideo``).  The delay
this path adds is measured by ``agc bench session`` (``stream_delay_ms_*``, a real
H.264 stream from ``ffmpeg`` over UDP loopback).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import cv2

from ground.errors import SourceError

LOW_LATENCY_OPTIONS = "fflags;nobuffer|flags;low_delay"
_OPTIONS_VAR = "OPENCV_FFMPEG_CAPTURE_OPTIONS"


def open_stream(url: str, options: str | None = None):
    """``cv2.VideoCapture`` of a stream URL with FFmpeg ``options`` (``key;value|...``;
    default: the user's ``OPENCV_FFMPEG_CAPTURE_OPTIONS`` if set, else
    ``LOW_LATENCY_OPTIONS``).  OpenCV reads the variable when it opens a capture, so it
    is set around the open only and restored afterwards."""
    user = os.environ.get(_OPTIONS_VAR)
    opts = options if options is not None else (user if user is not None else LOW_LATENCY_OPTIONS)
    os.environ[_OPTIONS_VAR] = opts
    try:
        return cv2.VideoCapture(url, cv2.CAP_FFMPEG)
    finally:
        if user is None:
            os.environ.pop(_OPTIONS_VAR, None)
        else:
            os.environ[_OPTIONS_VAR] = user


class VideoSource:
    """Frames of a video source with their times.

    ``kind`` is ``"file"``, ``"camera"`` or ``"stream"``.  ``frames()`` yields
    ``(index, t_s, frame_bgr)``: for a file t_s is index / fps (the container's frame
    rate, 30 when it gives none); for live sources the time since opening (monotonic
    clock).
    """

    def __init__(self, source: str):
        self.source = source
        s = source.strip()
        # OpenCV's own warnings about backends it tried are noise next to our one error.
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        try:
            cap = self._open(s)
        finally:
            cv2.utils.logging.setLogLevel(level)
        self.cap = cap
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and 0 < fps < 1000 else 30.0
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if self.kind == "file" else 0
        self.frame_count = n if n > 0 else None

    def _open(self, s: str):
        if s.isdigit():
            self.kind = "camera"
            cap = cv2.VideoCapture(int(s))
        elif "://" in s:
            self.kind = "stream"
            cap = open_stream(s)
        else:
            p = Path(s)
            if not p.exists():
                raise SourceError(f"video source {s!r}: no such file; give a video file, "
                                  "a camera index (0, 1, ...) or a stream URL (rtsp://..., http://...)")
            if p.is_dir():
                raise SourceError(f"video source {s!r} is a directory; give a video file")
            self.kind = "file"
            cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG)
        if not cap.isOpened():
            cap.release()
            hint = {"camera": "check that the camera is connected and not used by another program",
                    "stream": "check the URL and that the stream is up",
                    "file": "check that it is a video OpenCV's FFmpeg backend can read"}[self.kind]
            raise SourceError(f"cannot open video source {s!r} ({self.kind}): {hint}")
        return cap

    def frames(self, limit: int | None = None):
        t0 = time.monotonic()
        i = 0
        while limit is None or i < limit:
            ok, frame = self.cap.read()
            if not ok or frame is None:
                if i == 0:
                    raise SourceError(f"video source {self.source!r} opened but gave no frame; "
                                      "is the file empty or the stream silent?")
                return
            if self.kind == "file":
                t = i / self.fps
            else:
                t = time.monotonic() - t0
            yield i, t, frame
            i += 1

    def close(self) -> None:
        self.cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
