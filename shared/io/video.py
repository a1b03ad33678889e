"""Decoding video (files, image folders, anything OpenCV opens) frame by frame.

OpenCV is imported when a video is opened, not with this module (command-line
parsers import it).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from crowdtrack.errors import InputError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["VideoInfo", "open_timed_video", "open_video"]

_IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


@dataclass(frozen=True)
class VideoInfo:
    """What a video source is.

    Attributes:
        source: the path or URL.
        width, height: frame size, pixels.
        fps: frames per second (25 when the source does not say).
        frames: number of frames if known, else None (cameras, streams).
    """

    source: str
    width: int
    height: int
    fps: float
    frames: int | None


class _Folder:
    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths
        self.i = 0

    def read(self):
        import cv2

        while self.i < len(self.paths):
            img = cv2.imread(str(self.paths[self.i]), cv2.IMREAD_COLOR)
            self.i += 1
            if img is not None:
                return True, img
        return False, None

    def release(self) -> None:
        self.i = len(self.paths)


def _open(source: str | Path):
    """``(info, capture, first frame, live)``; InputError naming the source if unusable."""
    import cv2

    text = str(source)
    p = Path(text)
    live = text.isdigit() or ("://" in text and not text.startswith("file://"))
    if p.is_dir():
        paths = sorted(q for q in p.iterdir() if q.suffix.lower() in _IMAGE_EXT)
        if not paths:
            raise InputError(f"{p}: folder has no images ({', '.join(sorted(_IMAGE_EXT))})")
        cap = _Folder(paths)
        fps, count = 25.0, len(paths)
        live = False
    else:
        if "://" not in text and not text.isdigit() and not p.exists():
            raise InputError(f"{p}: no such video file")
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # one-line errors
        try:
            cap = cv2.VideoCapture(int(text) if text.isdigit() else text)
        finally:
            cv2.utils.logging.setLogLevel(level)
        if not cap.isOpened():
            if text.isdigit():
                raise InputError(f"{text}: OpenCV cannot open camera {text} (no such device, "
                                 "or no camera backend in this OpenCV)")
            if live:
                raise InputError(f"{text}: OpenCV cannot open this stream (unreachable, or a "
                                 "protocol or codec this OpenCV lacks)")
            raise InputError(f"{text}: OpenCV cannot open this video (not a video, or a codec "
                             "this OpenCV lacks)")
        fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        count = n if n > 0 and not live else None
    ok, first = cap.read()
    if not ok or first is None:
        cap.release()
        raise InputError(f"{text}: no frame could be decoded (empty or corrupt video)")
    info = VideoInfo(source=text, width=int(first.shape[1]), height=int(first.shape[0]),
                     fps=float(fps if 0 < fps < 1000 else 25.0), frames=count)
    return info, cap, first, live


def open_video(source: str | Path) -> tuple[VideoInfo, Iterator[np.ndarray]]:
    """Open ``source`` and return its info and an iterator of ``(H, W, 3)`` uint8 BGR frames.

    The first frame is decoded here, so an unreadable or empty source fails at once
    with :class:`InputError`; the iterator yields that frame first.
    """
    info, cap, first, _ = _open(source)

    def frames() -> Iterator[np.ndarray]:
        try:
            yield first
            while True:
                ok, img = cap.read()
                if not ok or img is None:
                    return
                yield img
        finally:
            cap.release()

    return info, frames()


def open_timed_video(source: str | Path) -> tuple[VideoInfo, Iterator[tuple[float, np.ndarray]]]:
    """Like :func:`open_video`, but the iterator yields ``(ts, frame)``: the same frames
    (the same decoder, the same pixels) with their source timestamp ``ts`` in seconds.

    ``ts`` is the container's presentation time for video files (``frame / fps``
    where the container gives none or it does not advance), ``frame / fps`` for
    image folders, and the wall-clock capture time (``time.time()``) for cameras
    and network streams (``live`` sources: a digit string or a non-file URL).
    """
    import cv2

    info, cap, first, live = _open(source)
    position = isinstance(cap, cv2.VideoCapture) and not live

    def stamp(i: int, last: float | None) -> float:
        if live:
            return time.time()
        t = i / info.fps
        if position:
            ms = cap.get(cv2.CAP_PROP_POS_MSEC)
            if ms >= 0 and (last is None or ms / 1e3 > last):
                t = ms / 1e3
        return t

    def frames() -> Iterator[tuple[float, np.ndarray]]:
        try:
            ts = stamp(0, None)
            yield ts, first
            i = 1
            while True:
                ok, img = cap.read()
                if not ok or img is None:
                    return
                ts = stamp(i, ts)
                yield ts, img
                i += 1
        finally:
            cap.release()

    return info, frames()
