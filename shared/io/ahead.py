"""Reading ahead: decode (and prepare) the next frames on a thread while the caller
tracks the current one.

OpenCV's decoding and colour conversions release the GIL, so on two cores the next
frame's decoding and features cost the tracking loop nothing but a queue hand-off.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["read_ahead"]

_END = object()


def read_ahead(frames: Iterator[Any], prepare: Callable[[Any], Any] | None = None,
               depth: int = 2) -> Iterator[tuple[Any, Any]]:
    """``(frame, prepare(frame))`` for every frame of ``frames``, produced up to ``depth``
    frames ahead on a background thread (``prepare`` None: ``(frame, None)``).

    The thread alone advances ``frames``; its exceptions are raised here, in order. When
    the caller stops early (``close()`` or garbage collection of this generator), the
    thread stops at its next frame and closes ``frames``."""
    if depth < 1:
        raise ValueError(f"read_ahead: depth must be >= 1, got {depth}")
    out: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                out.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for frame in frames:
                if not put((frame, prepare(frame) if prepare is not None else None)):
                    break
            put(_END)
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, raised there
            put(exc)
        finally:
            close = getattr(frames, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=work, name="read-ahead", daemon=True)
    thread.start()
    try:
        while True:
            item = out.get()
            if item is _END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join(timeout=10)
