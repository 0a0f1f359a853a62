"""tartanvo_ros: TartanVO monocular visual odometry for ROS 2 (pure-Python core, thin rclpy node)."""
from .checkpoint import load_checkpoint

__all__ = ["load_checkpoint"]
