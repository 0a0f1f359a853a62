"""Launch tartanvo_node beside a camera driver: ``ros2 launch tartanvo_ros tartanvo.launch.py image:=... camera_info:=...``.

``image_transport:=compressed`` subscribes ``<image>/compressed`` (sensor_msgs/CompressedImage) instead of ``image``;
left empty (the default), the parameters file decides (``raw`` if it does not say).

Needs ``launch`` and ``launch_ros`` (a full ROS 2 install); the pip/wheel environment has neither, run the node with
``ros2 run`` / ``python -m tartanvo_ros.node`` there.
"""
import os
from typing import List

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _node(context: LaunchContext) -> List[Node]:
    """The node with the parameters file, then ``image_transport`` only where the argument sets it (so it wins)."""
    transport = LaunchConfiguration("image_transport").perform(context)
    overrides = [{"image_transport": transport}] if transport else []
    return [
        Node(
            package="tartanvo_ros",
            executable="tartanvo_node",
            name="tartanvo_node",
            output="screen",
            parameters=[LaunchConfiguration("params_file"), *overrides],
            remappings=[("image", LaunchConfiguration("image")), ("camera_info", LaunchConfiguration("camera_info"))],
            arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
        )
    ]


def generate_launch_description() -> LaunchDescription:
    """Node with the camera topic remaps, a parameters file (default: config/tartanvo.yaml) and, if given, the image
    transport."""
    default_params = os.path.join(get_package_share_directory("tartanvo_ros"), "config", "tartanvo.yaml")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "image", default_value="/camera/image_raw",
                description="base image topic (sensor_msgs/Image; with image_transport compressed <image>/compressed is used)",
            ),
            DeclareLaunchArgument("camera_info", default_value="/camera/camera_info", description="sensor_msgs/CameraInfo topic"),
            DeclareLaunchArgument("params_file", default_value=default_params, description="tartanvo_node parameters (YAML)"),
            DeclareLaunchArgument(
                "image_transport", default_value="", choices=["", "raw", "compressed"],
                description="'' = the parameters file's; raw: sensor_msgs/Image on image; compressed: "
                            "sensor_msgs/CompressedImage on <image>/compressed",
            ),
            DeclareLaunchArgument("log_level", default_value="info", description="rclpy log level"),
            OpaqueFunction(function=_node),
        ]
    )
