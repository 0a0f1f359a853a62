"""run_ahead: items in order, a producer's exception after the items before it, exception objects as items, close."""
from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from tartanvo_ros.background import run_ahead


def test_items_come_in_order_then_the_producers_error() -> None:
    def produce() -> Iterator[int]:
        yield 1
        yield 2
        raise KeyError("reader broke")

    got = []
    with pytest.raises(KeyError, match="reader broke"):
        for item in run_ahead(produce(), depth=1, name="test-producer"):
            got.append(item)
    assert got == [1, 2]


def test_an_exception_object_is_an_item_not_an_error() -> None:
    items = [ValueError("a value"), 3]
    assert list(run_ahead(iter(items), depth=2, name="test-producer")) == items


def test_depth_must_be_at_least_one() -> None:
    with pytest.raises(ValueError, match="depth >= 1"):
        next(run_ahead(iter([1]), depth=0, name="test-producer"))


def test_the_producer_stays_at_most_depth_ahead_and_stops_on_close() -> None:
    produced = []

    def produce() -> Iterator[int]:
        for i in range(1000):
            produced.append(i)
            yield i

    it = run_ahead(produce(), depth=2, name="test-producer-close")
    assert next(it) == 0
    time.sleep(0.3)
    assert len(produced) <= 4  # the item taken, `depth` queued, one blocked in put
    it.close()
    assert not any(t.name == "test-producer-close" and t.is_alive() for t in threading.enumerate())
