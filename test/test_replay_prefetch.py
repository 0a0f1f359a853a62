"""The offline replay's reader thread: order, bounded read-ahead, errors re-raised in order."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from msg_adapters import CameraModel
from tartanvo_ros.replay.offline import PREFETCH_DEPTH, prefetched
from tartanvo_ros.replay.recording import RawFrame

CAMERA = CameraModel.from_intrinsics(100.0, 100.0, 15.5, 11.5, 32, 24)


def frames(n: int, fail_at: int = -1, produced: "list[int] | None" = None):
    for i in range(n):
        if i == fail_at:
            raise OSError(f"bag truncated at message {i}")
        if produced is not None:
            produced.append(i)
        yield RawFrame(i, np.full((24, 32, 3), i, np.uint8), CAMERA, True)


def test_order_and_content_are_kept():
    out = [(f.stamp_ns, int(image[0, 0, 0]), k.width) for f, image, k in prefetched(frames(20))]
    assert out == [(i, i, 32) for i in range(20)]


def test_reader_error_is_raised_after_the_frames_before_it():
    seen = []
    with pytest.raises(OSError, match="truncated at message 5"):
        for f, _, _ in prefetched(frames(10, fail_at=5)):
            seen.append(f.stamp_ns)
    assert seen == [0, 1, 2, 3, 4]


def test_read_ahead_is_bounded_and_abandoning_stops_the_reader():
    produced: "list[int]" = []
    it = prefetched(frames(1000, produced=produced))
    next(it)
    for _ in range(50):
        threading.Event().wait(0.01)
        if len(produced) >= PREFETCH_DEPTH + 1:
            break
    assert len(produced) <= PREFETCH_DEPTH + 2  # the queue plus the one in hand
    it.close()
    assert len(produced) < 1000
    assert not any(t.name == "replay-reader" and t.is_alive() for t in threading.enumerate())  # the reader stopped
