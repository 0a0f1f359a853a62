"""ROS message <-> numpy adapters (cv_bridge / image_geometry replacement), duck-typed over rclpy and rosbags."""
from msg_adapters import errors
from msg_adapters.compressed import (
    CODECS,
    CompressedFormat,
    base_image_topic,
    compressed_image_to_mono8_or_bgr8,
    compressed_image_to_numpy,
    numpy_to_compressed_image,
    parse_compressed_format,
)
from msg_adapters.camera import (
    DISTORTION_COEFFICIENTS,
    MIN_RECTIFIED_COVERAGE,
    CameraModel,
    PinholeIntrinsics,
    camera_info_key,
    check_rectified_coverage,
    is_rectified_topic,
)
from msg_adapters.image import (
    ENCODINGS,
    EncodingInfo,
    encoding_info,
    image_to_bgr8,
    image_to_mono8,
    image_to_mono8_or_bgr8,
    image_to_numpy,
    numpy_to_image,
)
from msg_adapters.outputs import odometry_msg, pose_stamped_msg, transform_stamped_msg
from msg_adapters.stamps import MAX_STAMP_NS, header_stamp_ns, make_header, ns_to_time, time_to_ns

__all__ = [
    "CODECS",
    "DISTORTION_COEFFICIENTS",
    "ENCODINGS",
    "MAX_STAMP_NS",
    "MIN_RECTIFIED_COVERAGE",
    "CameraModel",
    "CompressedFormat",
    "EncodingInfo",
    "PinholeIntrinsics",
    "base_image_topic",
    "camera_info_key",
    "check_rectified_coverage",
    "compressed_image_to_mono8_or_bgr8",
    "compressed_image_to_numpy",
    "encoding_info",
    "errors",
    "header_stamp_ns",
    "image_to_bgr8",
    "image_to_mono8",
    "image_to_mono8_or_bgr8",
    "image_to_numpy",
    "is_rectified_topic",
    "make_header",
    "ns_to_time",
    "numpy_to_compressed_image",
    "numpy_to_image",
    "odometry_msg",
    "parse_compressed_format",
    "pose_stamped_msg",
    "time_to_ns",
    "transform_stamped_msg",
]
