"""Produce an iterator's items in a background thread, a bounded number ahead of the consumer (no ROS).

The offline replay reads and rectifies frames this way, and ``pipeline.pipelined`` admits frames (and hands
their flows to its worker threads) this way: OpenCV and torch release the GIL, so producer and consumer overlap
on a 2-core machine.
"""
from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar, Union

T = TypeVar("T")

JOIN_TIMEOUT_S = 5.0
"""How long closing the iterator waits for the producer thread to notice and stop."""


class _End:
    """Marks the end of the producer's stream."""


class _Raised:
    """Carries an exception the producer raised (an item that is itself an exception is yielded as an item)."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def run_ahead(items: Iterable[T], depth: int, name: str) -> Iterator[T]:
    """Yield ``items`` in order while a daemon thread named ``name`` produces them, at most ``depth`` ahead.

    An exception raised while producing is re-raised here, after the items produced before it; closing the
    iterator (``close()``, or its garbage collection) stops the producer. ``depth`` must be at least 1.
    """
    if depth < 1:
        raise ValueError(f"run_ahead needs depth >= 1, got {depth}")
    slots: "queue.Queue[Union[T, _Raised, _End]]" = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: "Union[T, _Raised, _End]") -> bool:
        while not stop.is_set():
            try:
                slots.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(item):
                    return
        except BaseException as exc:  # handed to the consumer, which re-raises it
            put(_Raised(exc))
            return
        put(_End())

    thread = threading.Thread(target=produce, name=name, daemon=True)
    thread.start()
    try:
        while True:
            item = slots.get()
            if isinstance(item, _End):
                return
            if isinstance(item, _Raised):
                raise item.exc
            yield item
    finally:
        stop.set()
        thread.join(timeout=JOIN_TIMEOUT_S)
