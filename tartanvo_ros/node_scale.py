"""Metric length of each VO step from the configured scale source (no ROS imports).

- ``none``: 1.0 per step (unit-length steps: the trajectory is up to an unknown scale);
- ``fixed``: ``fixed_speed_mps * dt`` if ``fixed_speed_mps > 0`` (it takes precedence), else ``fixed_step_m`` per frame;
- ``topic``: the latest ``std_msgs/Float32`` (metres of this step, as the original ROS 1 node), if it was
  received less than ``timeout_ns`` ago (receive time, ``time.monotonic_ns``);
- ``odometry``: the distance travelled between the two frames' stamps by the speed ``|linear velocity|`` of the
  Odometry/TwistStamped messages (``SPEED_HISTORY`` kept, by stamp; the speed interpolated linearly between them and
  held beyond them, integrated over the interval), if a speed sample lies within ``timeout_ns`` of the image stamp.
  Matching by stamp, not taking the latest message, keeps the scale right when the frame was processed late (a
  slow matcher, a queue) and when a step spans dropped frames.
"""
from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from .errors import TartanVOError

SPEED_HISTORY = 2000
"""Speed samples kept (by stamp): 20 s of a 100 Hz odometry topic."""

MODES = ("none", "fixed", "topic", "odometry")


class ScaleUnavailable(TartanVOError):
    """No usable scale for this frame; ``reason`` is a drop-counter name (no_scale)."""


@dataclass
class ScaleSource:
    """Step length in metres for a frame pair; one writer (the executor) and one reader (the matching thread): the topic
    scale is an atomic tuple, the speed history is guarded by a lock."""

    mode: str
    fixed_speed_mps: float = 0.0
    fixed_step_m: float = 0.0
    timeout_ns: int = 500_000_000
    _topic: Optional[Tuple[float, int]] = None
    _speed_stamps: List[int] = field(default_factory=list)
    _speeds: List[float] = field(default_factory=list)
    _speed_lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"scale mode must be one of {MODES}, got {self.mode!r}")

    @property
    def metric(self) -> bool:
        """True if steps are in metres (False for ``none``: unit-length steps)."""
        return self.mode != "none"

    def set_topic_scale(self, step_m: float, received_ns: int) -> Optional[str]:
        """Store a per-frame scale; returns a reason string if it is rejected (not finite or negative)."""
        if not math.isfinite(step_m) or step_m < 0:
            return f"scale {step_m} m is not a finite, non-negative number"
        self._topic = (float(step_m), int(received_ns))
        return None

    def set_speed(self, linear_xyz: Tuple[float, float, float], stamp_ns: int) -> Optional[str]:
        """Store the speed (m/s) of a velocity measurement stamped ``stamp_ns``; returns a reason if rejected."""
        if not all(math.isfinite(v) for v in linear_xyz):
            return f"velocity {list(linear_xyz)} m/s is not finite"
        speed = math.sqrt(sum(v * v for v in linear_xyz))
        if not math.isfinite(speed):
            return f"speed |{list(linear_xyz)}| m/s is not finite"
        with self._speed_lock:
            if self._speed_stamps and int(stamp_ns) < self._speed_stamps[-1] - self.timeout_ns:
                self._speed_stamps.clear()  # the clock jumped back (a looped bag, a restarted clock): a new history
                self._speeds.clear()
            i = bisect.bisect_right(self._speed_stamps, int(stamp_ns))
            if i and self._speed_stamps[i - 1] == int(stamp_ns):  # a repeated stamp: the newer value
                self._speeds[i - 1] = speed
                return None
            self._speed_stamps.insert(i, int(stamp_ns))
            self._speeds.insert(i, speed)
            if len(self._speeds) > SPEED_HISTORY:
                del self._speed_stamps[0], self._speeds[0]
        return None

    def step_m(self, dt_ns: int, image_stamp_ns: int, now_ns: int) -> float:
        """Length of the step between two frames ``dt_ns`` apart; raises ``ScaleUnavailable``."""
        if self.mode == "none":
            return 1.0
        if self.mode == "fixed":
            return self.fixed_speed_mps * dt_ns * 1e-9 if self.fixed_speed_mps > 0 else self.fixed_step_m
        if self.mode == "topic":
            topic = self._topic
            if topic is None:
                raise ScaleUnavailable("no message on the scale topic yet")
            if now_ns - topic[1] > self.timeout_ns:
                raise ScaleUnavailable(f"last scale message is {(now_ns - topic[1]) * 1e-9:.3f} s old")
            return topic[0]
        with self._speed_lock:
            stamps = np.asarray(self._speed_stamps, dtype=np.int64)
            speeds = np.asarray(self._speeds, dtype=np.float64)
        if not len(stamps):
            raise ScaleUnavailable("no message on the speed topic yet")
        nearest = int(stamps[np.argmin(np.abs(stamps - image_stamp_ns))])
        if abs(image_stamp_ns - nearest) > self.timeout_ns:
            raise ScaleUnavailable(f"nearest speed stamp is {(image_stamp_ns - nearest) * 1e-9:+.3f} s from the image stamp")
        start = image_stamp_ns - dt_ns
        inside = stamps[(stamps > start) & (stamps < image_stamp_ns)]
        t = np.concatenate(([start], inside, [image_stamp_ns])).astype(np.float64)
        v = np.interp(t, stamps.astype(np.float64), speeds)
        return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)) * 1e-9)
