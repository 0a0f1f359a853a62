"""ROS message <-> numpy adapters (cv_bridge / image_geometry replacement), duck-typed over rclpy and rosbags."""
from msg_adapters import errors
from msg_adapters.image import (
    ENCODINGS,
    EncodingInfo,
    encoding_info,
    image_to_bgr8,
    image_to_mono8,
    image_to_numpy,
    numpy_to_image,
)
from msg_adapters.stamps import MAX_STAMP_NS, header_stamp_ns, make_header, ns_to_time, time_to_ns

__all__ = [
    "ENCODINGS",
    "MAX_STAMP_NS",
    "EncodingInfo",
    "encoding_info",
    "errors",
    "header_stamp_ns",
    "image_to_bgr8",
    "image_to_mono8",
    "image_to_numpy",
    "make_header",
    "ns_to_time",
    "numpy_to_image",
    "time_to_ns",
]
