"""msg_adapters.outputs: Odometry / PoseStamped / TransformStamped from SE(3), for rclpy and rosbags classes."""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, TransformStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

import msg_adapters
from msg_adapters.errors import MessageFieldError, TransformError
from msg_adapters.rotations import matrix_from_quat_xyzw

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types
CLASSES = {
    "rclpy": {"odom": Odometry, "pose": PoseStamped, "tf": TransformStamped},
    "rosbags": {
        "odom": T["nav_msgs/msg/Odometry"],
        "pose": T["geometry_msgs/msg/PoseStamped"],
        "tf": T["geometry_msgs/msg/TransformStamped"],
    },
}


@pytest.fixture(params=sorted(CLASSES))
def flavor(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def pose_matrix(rotvec: list[float], translation: list[float]) -> np.ndarray[Any, Any]:
    """4x4 T from a rotation vector (rad) and a translation (m), via Rodrigues' formula (no OpenCV)."""
    theta = float(np.linalg.norm(rotvec))
    axis = np.asarray(rotvec) / theta if theta > 0 else np.zeros(3)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    t = np.eye(4)
    t[:3, :3] = np.eye(3) + np.sin(theta) * skew + (1 - np.cos(theta)) * skew @ skew
    t[:3, 3] = translation
    return t


def quat(q_msg: Any) -> np.ndarray[Any, Any]:
    return np.array([q_msg.x, q_msg.y, q_msg.z, q_msg.w])


def round_trip(flavor: str, msg: Any) -> Any:
    """Serialise and deserialise with the flavour's own serializer (proves the field types are right)."""
    if flavor == "rclpy":
        return deserialize_message(serialize_message(msg), type(msg))
    name = type(msg).__msgtype__
    return TYPESTORE.deserialize_cdr(TYPESTORE.serialize_cdr(msg, name), name)


T_ODOM_BASE = pose_matrix([0.3, -1.2, 2.5], [1.0, -2.0, 0.5])
COVARIANCE = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03]) + 0.001 * (np.ones((6, 6)) - np.eye(6))


def test_odometry(flavor: str) -> None:
    odom_type = CLASSES[flavor]["odom"]
    msg = msg_adapters.odometry_msg(
        odom_type, T_ODOM_BASE, 1_700_000_000_000_000_123, "odom", "base_link",
        linear=[0.5, 0.0, -0.1], angular=(0.0, 0.02, 0.3), pose_covariance=COVARIANCE, twist_covariance=2 * COVARIANCE,
    )
    msg = round_trip(flavor, msg)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 123)
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    p = msg.pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], T_ODOM_BASE[:3, 3])
    q = quat(msg.pose.pose.orientation)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[3] >= 0.0
    np.testing.assert_allclose(matrix_from_quat_xyzw(q), T_ODOM_BASE[:3, :3], atol=1e-12)
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    np.testing.assert_allclose([v.x, v.y, v.z, w.x, w.y, w.z], [0.5, 0.0, -0.1, 0.0, 0.02, 0.3])
    np.testing.assert_allclose(np.reshape(msg.pose.covariance, (6, 6)), COVARIANCE)
    np.testing.assert_allclose(np.reshape(msg.twist.covariance, (6, 6)), 2 * COVARIANCE)


def test_odometry_defaults_zero_twist_and_covariance(flavor: str) -> None:
    msg = round_trip(flavor, msg_adapters.odometry_msg(CLASSES[flavor]["odom"], np.eye(4), 0, "odom", "base_link"))
    assert np.count_nonzero(msg.pose.covariance) == 0 and np.count_nonzero(msg.twist.covariance) == 0
    assert msg.twist.twist.linear.x == 0.0 and msg.pose.pose.orientation.w == 1.0


def test_pose_stamped(flavor: str) -> None:
    msg = round_trip(flavor, msg_adapters.pose_stamped_msg(CLASSES[flavor]["pose"], T_ODOM_BASE, 5, "map"))
    assert (msg.header.stamp.nanosec, msg.header.frame_id) == (5, "map")
    np.testing.assert_allclose(matrix_from_quat_xyzw(quat(msg.pose.orientation)), T_ODOM_BASE[:3, :3], atol=1e-12)
    assert msg.pose.position.z == 0.5


def test_transform_stamped(flavor: str) -> None:
    msg = msg_adapters.transform_stamped_msg(CLASSES[flavor]["tf"], T_ODOM_BASE, 7, "odom", "base_link")
    msg = round_trip(flavor, msg)
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    tr = msg.transform.translation
    np.testing.assert_allclose([tr.x, tr.y, tr.z], T_ODOM_BASE[:3, 3])
    np.testing.assert_allclose(matrix_from_quat_xyzw(quat(msg.transform.rotation)), T_ODOM_BASE[:3, :3], atol=1e-12)


def test_plain_factory_with_namespace() -> None:
    rclpy_namespace = {
        "std_msgs/msg/Header": __import__("std_msgs.msg", fromlist=["Header"]).Header,
        "builtin_interfaces/msg/Time": __import__("builtin_interfaces.msg", fromlist=["Time"]).Time,
        "geometry_msgs/msg/Pose": Pose,
        "geometry_msgs/msg/Point": Point,
        "geometry_msgs/msg/Quaternion": Quaternion,
    }

    def factory(**fields: Any) -> Any:
        return PoseStamped(**fields)

    msg = msg_adapters.pose_stamped_msg(factory, T_ODOM_BASE, 9, "map", namespace=rclpy_namespace)
    assert isinstance(msg, PoseStamped) and msg.header.stamp.nanosec == 9
    rosbags_msg = msg_adapters.odometry_msg(
        lambda **f: T["nav_msgs/msg/Odometry"](**f), T_ODOM_BASE, 1, "odom", "base_link", namespace=T
    )
    round_trip("rosbags", rosbags_msg)
    with pytest.raises(MessageFieldError, match="pass namespace="):
        msg_adapters.pose_stamped_msg(factory, T_ODOM_BASE, 9, "map")
    with pytest.raises(MessageFieldError, match="no message type 'geometry_msgs/msg/PoseWithCovariance'"):
        msg_adapters.odometry_msg(Odometry, T_ODOM_BASE, 1, "odom", "base_link", namespace=rclpy_namespace)


def scaled() -> np.ndarray[Any, Any]:
    t = np.eye(4)
    t[0, 0] = 1.1
    return t


def reflected() -> np.ndarray[Any, Any]:
    t = np.eye(4)
    t[2, 2] = -1.0
    return t


def nan_translation() -> np.ndarray[Any, Any]:
    t = np.eye(4)
    t[0, 3] = np.nan
    return t


def bad_last_row() -> np.ndarray[Any, Any]:
    t = np.eye(4)
    t[3, 0] = 0.1
    return t


@pytest.mark.parametrize(
    ("pose", "match"),
    [
        (np.eye(3), r"must be 4x4, got shape \(3, 3\)"),
        (scaled(), "not orthonormal"),
        (reflected(), "det \\+1"),
        (nan_translation(), "must be finite"),
        (bad_last_row(), r"last row must be \[0, 0, 0, 1\]"),
        ("eye", "4x4 array of numbers"),
    ],
)
def test_bad_poses(flavor: str, pose: Any, match: str) -> None:
    for build in (
        lambda: msg_adapters.odometry_msg(CLASSES[flavor]["odom"], pose, 0, "odom", "base_link"),
        lambda: msg_adapters.pose_stamped_msg(CLASSES[flavor]["pose"], pose, 0, "map"),
        lambda: msg_adapters.transform_stamped_msg(CLASSES[flavor]["tf"], pose, 0, "odom", "base_link"),
    ):
        with pytest.raises(TransformError, match=match):
            build()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"linear": [1.0, 2.0]}, "linear must be 3 finite numbers"),
        ({"angular": [0.0, np.inf, 0.0]}, "angular must be 3 finite numbers"),
        ({"pose_covariance": np.eye(5)}, r"pose_covariance must have shape \(6, 6\) or \(36,\)"),
        ({"twist_covariance": np.triu(np.ones((6, 6)))}, "twist_covariance must be symmetric"),
        ({"pose_covariance": -np.eye(6)}, "non-negative diagonal"),
        ({"pose_covariance": np.full((6, 6), np.nan)}, "pose_covariance must be finite"),
    ],
)
def test_bad_twist_and_covariance(flavor: str, kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(TransformError, match=match):
        msg_adapters.odometry_msg(CLASSES[flavor]["odom"], np.eye(4), 0, "odom", "base_link", **kwargs)


def test_flat_covariance_is_accepted() -> None:
    msg = msg_adapters.odometry_msg(Odometry, np.eye(4), 0, "o", "b", pose_covariance=COVARIANCE.reshape(36))
    np.testing.assert_allclose(msg.pose.covariance, COVARIANCE.reshape(36))


def test_bad_stamp_is_a_time_range_error(flavor: str) -> None:
    with pytest.raises(msg_adapters.errors.TimeRangeError):
        msg_adapters.pose_stamped_msg(CLASSES[flavor]["pose"], np.eye(4), -5, "map")


@settings(max_examples=60, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3),
    translation=st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
)
def test_random_poses_give_unit_quaternions_that_reproduce_the_rotation(rotvec: list[float], translation: list[float]) -> None:
    t = pose_matrix(rotvec, translation)
    for classes in CLASSES.values():
        msg = msg_adapters.transform_stamped_msg(classes["tf"], t, 1, "a", "b")
        q = quat(msg.transform.rotation)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[3] >= 0.0
        np.testing.assert_allclose(matrix_from_quat_xyzw(q), t[:3, :3], atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(
    pose=st.one_of(
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=20),
        st.lists(st.floats(-2, 2), min_size=16, max_size=16),
        st.text(max_size=3),
        st.none(),
    ),
    child=st.one_of(st.text(max_size=4), st.integers(), st.none()),
    stamp=st.one_of(st.integers(-5, 2**64), st.floats(), st.none()),
)
def test_malformed_inputs_only_raise_msg_adapter_error(pose: Any, child: Any, stamp: Any) -> None:
    if isinstance(pose, list) and len(pose) == 16:
        pose = np.reshape(pose, (4, 4))
    for classes in CLASSES.values():
        try:
            msg = msg_adapters.transform_stamped_msg(classes["tf"], pose, stamp, "odom", child)
        except msg_adapters.errors.MsgAdapterError:
            continue
        q = quat(msg.transform.rotation)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
