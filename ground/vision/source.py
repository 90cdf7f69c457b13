"""Opening a video source: a file, a camera index (digits) or a stream URL.

All go through ``cv2.VideoCapture`` (the FFmpeg backend for files and URLs); a source
that cannot be opened is one ``SourceError`` that says what was tried and what to do.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2

from ground.errors import SourceError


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
            cap = cv2.VideoCapture(s, cv2.CAP_FFMPEG)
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
