"""Depth-1 slot between the image callback and the inference worker (no ROS imports).

The callback ``put``s every image; an image that was never taken is replaced and counted as stale,
so the worker always processes the newest frame and memory holds at most one pending message.
"""
from __future__ import annotations

import threading
from typing import Generic, Optional, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Thread-safe single-item slot that keeps the newest item and counts the ones it replaced."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Optional[T] = None
        self._replaced = 0
        self._closed = False

    def put(self, item: T) -> bool:
        """Store ``item``; returns True if it replaced one that was not taken (that one is dropped)."""
        with self._cond:
            replaced = self._item is not None
            self._replaced += int(replaced)
            self._item = item
            self._cond.notify()
            return replaced

    def take(self, timeout_s: Optional[float] = None) -> Optional[T]:
        """The pending item (removing it), waiting up to ``timeout_s`` seconds; None on timeout or after close."""
        with self._cond:
            if self._item is None and not self._closed:
                self._cond.wait(timeout_s)
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        """Wake a waiting ``take`` and make later takes return at once."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def pending(self) -> int:
        """Items waiting (0 or 1)."""
        with self._cond:
            return int(self._item is not None)

    @property
    def replaced(self) -> int:
        """How many items were dropped because a newer one arrived first."""
        with self._cond:
            return self._replaced
