"""tartanvo_ros: TartanVO monocular visual odometry for ROS 2 (pure-Python core, thin rclpy node).

``tartanvo_ros.load_checkpoint`` is imported lazily so that tools that do not need torch (the synthetic
data generator, the evaluation package) start quickly.
"""
from __future__ import annotations

from typing import Any

__all__ = ["load_checkpoint"]


def __getattr__(name: str) -> Any:
    if name == "load_checkpoint":
        from .checkpoint import load_checkpoint

        return load_checkpoint
    raise AttributeError(f"module 'tartanvo_ros' has no attribute {name!r}")
