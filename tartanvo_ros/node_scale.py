"""Metric length of each VO step from the configured scale source (no ROS imports).

- ``none``: 1.0 per step (unit-length steps: the trajectory is up to an unknown scale);
- ``fixed``: ``fixed_step_m`` per frame, or ``fixed_speed_mps * dt``;
- ``topic``: the latest ``std_msgs/Float32`` (metres of this step, as the original ROS 1 node), if it was
  received less than ``timeout_ns`` ago (receive time, ``time.monotonic_ns``);
- ``odometry``: ``|linear velocity|`` of the latest Odometry/TwistStamped times dt, if its stamp is within
  ``timeout_ns`` of the image stamp.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

from .errors import TartanVOError

MODES = ("none", "fixed", "topic", "odometry")


class ScaleUnavailable(TartanVOError):
    """No usable scale for this frame; ``reason`` is a drop-counter name (no_scale)."""


@dataclass
class ScaleSource:
    """Step length in metres for a frame pair; thread-safe enough for one writer and one reader (atomic tuples)."""

    mode: str
    fixed_speed_mps: float = 0.0
    fixed_step_m: float = 0.0
    timeout_ns: int = 500_000_000
    _topic: Optional[Tuple[float, int]] = None
    _speed: Optional[Tuple[float, int]] = None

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
        self._speed = (speed, int(stamp_ns))
        return None

    def step_m(self, dt_ns: int, image_stamp_ns: int, now_ns: int) -> float:
        """Length of the step between two frames ``dt_ns`` apart; raises ``ScaleUnavailable``."""
        if self.mode == "none":
            return 1.0
        if self.mode == "fixed":
            return self.fixed_step_m if self.fixed_step_m > 0 else self.fixed_speed_mps * dt_ns * 1e-9
        if self.mode == "topic":
            topic = self._topic
            if topic is None:
                raise ScaleUnavailable("no message on the scale topic yet")
            if now_ns - topic[1] > self.timeout_ns:
                raise ScaleUnavailable(f"last scale message is {(now_ns - topic[1]) * 1e-9:.3f} s old")
            return topic[0]
        speed = self._speed
        if speed is None:
            raise ScaleUnavailable("no message on the speed topic yet")
        if abs(image_stamp_ns - speed[1]) > self.timeout_ns:
            raise ScaleUnavailable(f"speed stamp is {(image_stamp_ns - speed[1]) * 1e-9:+.3f} s from the image stamp")
        return speed[0] * dt_ns * 1e-9
