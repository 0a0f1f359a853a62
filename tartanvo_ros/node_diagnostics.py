"""Bookkeeping behind ``/diagnostics``: counters per drop reason, rates, inference time (no ROS imports).

All methods are thread-safe (the image callback, the worker and the diagnostics timer share one instance).
Times are ``time.monotonic()`` seconds passed in by the caller.
"""
from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Deque, Dict, List, Mapping, Tuple

DROP_REASONS: Mapping[str, str] = {
    "stale": "replaced by a newer image before inference (load shedding)",
    "no_intrinsics": "no CameraInfo yet and no fx/fy parameters",
    "bad_camera_info": "CameraInfo rejected (uncalibrated, zero/non-finite K or P, bad distortion)",
    "unsupported_encoding": "image encoding (or CompressedImage format, e.g. compressedDepth) cannot be converted to BGR",
    "bad_image": "image data/step/size inconsistent, or compressed data empty or not decodable",
    "size_mismatch": "image size differs from the CameraInfo size",
    "bad_stamp": "image stamp invalid, repeated or going backwards",
    "no_scale": "no usable metric scale for the frame (scale_source topic/odometry)",
    "bad_scale": "scale message not finite or negative",
    "model_failure": "the network raised or produced non-finite values",
    "non_finite_output": "pose/twist/covariance not finite (nothing published)",
    "internal_error": "unexpected exception in the node (a bug; logged with its type)",
}
"""Reason -> meaning of every frame-drop counter (``CameraInfo`` rejections count under bad_camera_info)."""

OK, WARN, ERROR = 0, 1, 2
RATE_WINDOW_S = 5.0


@dataclass(frozen=True)
class Snapshot:
    """Counters and rates at one instant (rates in Hz over the last RATE_WINDOW_S, times in ms)."""

    received: int
    processed: int
    published: int
    drops: Dict[str, int]
    input_rate_hz: float
    output_rate_hz: float
    inference_ms_last: float
    inference_ms_mean: float
    gap_restarts: int
    resets: int
    camera_model_builds: int
    missed_steps: int
    """Pairs admitted whose motion was lost (their drop is counted too): the pose held, its covariance grew."""


class NodeStats:
    """Counts what happens to each frame; produces ``Snapshot`` and diagnostics key/values."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._drops: Dict[str, int] = {r: 0 for r in DROP_REASONS}
        self._received = self._processed = self._published = 0
        self._gap_restarts = self._resets = self._camera_model_builds = self._missed_steps = 0
        self._in_times: Deque[float] = deque(maxlen=4096)
        self._out_times: Deque[float] = deque(maxlen=4096)
        self._inference_ms: Deque[float] = deque(maxlen=50)
        self._last_log: Dict[str, float] = {}
        self._last_drop_total = 0

    def received(self, now_s: float) -> None:
        with self._lock:
            self._received += 1
            self._in_times.append(now_s)

    def processed(self, inference_ms: float) -> None:
        """A frame went through the network (or started a pair) in ``inference_ms``."""
        with self._lock:
            self._processed += 1
            self._inference_ms.append(float(inference_ms))

    def published(self, now_s: float) -> None:
        with self._lock:
            self._published += 1
            self._out_times.append(now_s)

    def drop(self, reason: str) -> None:
        if reason not in DROP_REASONS:
            raise KeyError(f"unknown drop reason {reason!r}; known: {sorted(DROP_REASONS)}")
        with self._lock:
            self._drops[reason] += 1

    def gap_restart(self) -> None:
        with self._lock:
            self._gap_restarts += 1

    def reset(self) -> None:
        with self._lock:
            self._resets += 1

    def camera_model_built(self) -> None:
        with self._lock:
            self._camera_model_builds += 1

    def missed_step(self) -> None:
        with self._lock:
            self._missed_steps += 1

    def should_log(self, key: str, now_s: float, period_s: float = 5.0) -> bool:
        """Throttle per key: True at most once per ``period_s`` for each key."""
        with self._lock:
            last = self._last_log.get(key)
            if last is not None and now_s - last < period_s:
                return False
            self._last_log[key] = now_s
            return True

    def snapshot(self, now_s: float) -> Snapshot:
        with self._lock:
            inf = list(self._inference_ms)
            return Snapshot(
                received=self._received,
                processed=self._processed,
                published=self._published,
                drops=dict(self._drops),
                input_rate_hz=_rate(self._in_times, now_s),
                output_rate_hz=_rate(self._out_times, now_s),
                inference_ms_last=inf[-1] if inf else 0.0,
                inference_ms_mean=sum(inf) / len(inf) if inf else 0.0,
                gap_restarts=self._gap_restarts,
                resets=self._resets,
                camera_model_builds=self._camera_model_builds,
                missed_steps=self._missed_steps,
            )

    def status(self, snap: Snapshot) -> Tuple[int, str]:
        """(level, message) for a snapshot; WARN when inputs arrive but nothing is published or new drops occur."""
        total = sum(v for k, v in snap.drops.items() if k != "stale")
        new_drops, self._last_drop_total = total - self._last_drop_total, total
        if snap.input_rate_hz > 0 and snap.output_rate_hz == 0 and snap.processed > 1:
            return WARN, "images arrive but no odometry is published (see drop counters)"
        if snap.input_rate_hz > 0 and snap.processed == 0:
            return WARN, "images arrive but none could be processed yet (see drop counters)"
        if new_drops > 0:
            worst = max((k for k in snap.drops if k != "stale"), key=lambda k: snap.drops[k])
            return WARN, f"{new_drops} frame(s) dropped since the last report (most: {worst})"
        if snap.received == 0:
            return OK, "waiting for images"
        return OK, "publishing odometry"


def key_values(snap: Snapshot, model_info: Mapping[str, str]) -> List[Tuple[str, str]]:
    """Flat diagnostics key/value strings for a snapshot plus the model description."""
    kv = [
        ("input_rate_hz", f"{snap.input_rate_hz:.2f}"),
        ("output_rate_hz", f"{snap.output_rate_hz:.2f}"),
        ("frames_received", str(snap.received)),
        ("frames_processed", str(snap.processed)),
        ("odometry_published", str(snap.published)),
        ("inference_ms_last", f"{snap.inference_ms_last:.1f}"),
        ("inference_ms_mean", f"{snap.inference_ms_mean:.1f}"),
        ("gap_restarts", str(snap.gap_restarts)),
        ("resets", str(snap.resets)),
        ("camera_model_builds", str(snap.camera_model_builds)),
        ("missed_steps", str(snap.missed_steps)),
        ("dropped_total", str(sum(snap.drops.values()))),
    ]
    kv += [(f"dropped_{reason}", str(count)) for reason, count in snap.drops.items()]
    kv += [(f"model_{k}", v) for k, v in model_info.items()]
    return kv


def _rate(times: Deque[float], now_s: float) -> float:
    """Events per second over the last RATE_WINDOW_S (0 with fewer than 2 events)."""
    recent = [t for t in times if now_s - t <= RATE_WINDOW_S]
    if len(recent) < 2:
        return 0.0
    span = max(now_s - recent[0], 1e-9)
    return (len(recent) - 1) / span if span < RATE_WINDOW_S else len(recent) / RATE_WINDOW_S
