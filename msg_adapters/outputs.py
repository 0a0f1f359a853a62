"""Build ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` and ``TransformStamped`` from SE(3) poses.

``msg_type`` is an rclpy or rosbags message class, or a factory taking every field as a keyword; nested classes
(Header, Pose, Point, ...) come from ``msg_type`` itself, or from ``namespace`` (ROS type name -> class, e.g. a
rosbags typestore's ``.types``) which a plain factory needs. Quaternions are unit ``quat_xyzw`` with ``w >= 0``.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from msg_adapters._fields import MsgFactory, Namespace, nested_type
from msg_adapters.errors import TransformError
from msg_adapters.rotations import quat_xyzw_from_matrix
from msg_adapters.stamps import make_header

FloatArray = npt.NDArray[np.float64]
_ROTATION_TOL = 1e-6


def _pose_matrix(name: str, transform: npt.ArrayLike) -> FloatArray:
    """Checked 4x4 rigid transform: finite, last row [0, 0, 0, 1], orthonormal rotation with det +1."""
    try:
        t = np.asarray(transform, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TransformError(f"{name} must be a 4x4 array of numbers: {exc}") from exc
    if t.shape != (4, 4):
        raise TransformError(f"{name} must be 4x4, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise TransformError(f"{name} must be finite, got {t.tolist()}")
    if not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise TransformError(f"{name} last row must be [0, 0, 0, 1], got {t[3].tolist()}")
    r = t[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=_ROTATION_TOL) or np.linalg.det(r) <= 0.0:
        raise TransformError(f"{name} rotation is not orthonormal with det +1: {r.tolist()}")
    return t


def _vector3(name: str, value: npt.ArrayLike) -> FloatArray:
    """Checked finite 3-vector."""
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TransformError(f"{name} must be 3 numbers: {exc}") from exc
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise TransformError(f"{name} must be 3 finite numbers, got {v.tolist()}")
    return v


def _covariance(name: str, value: npt.ArrayLike | None) -> FloatArray:
    """Row-major 36-vector of a symmetric 6x6 covariance with a non-negative diagonal (None means all zero)."""
    if value is None:
        return np.zeros(36)
    try:
        c = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TransformError(f"{name} must be 6x6 numbers: {exc}") from exc
    if c.size != 36 or c.shape not in ((6, 6), (36,)):
        raise TransformError(f"{name} must have shape (6, 6) or (36,), got {c.shape}")
    c = c.reshape(6, 6)
    if not np.all(np.isfinite(c)):
        raise TransformError(f"{name} must be finite")
    scale = float(np.max(np.abs(c)))
    if not np.allclose(c, c.T, rtol=0.0, atol=1e-9 * max(scale, 1.0)) or np.any(np.diag(c) < 0.0):
        raise TransformError(f"{name} must be symmetric with a non-negative diagonal, got diag {np.diag(c).tolist()}")
    return np.ascontiguousarray(c.reshape(36))


def _xyz(cls: MsgFactory, v: FloatArray) -> Any:
    """``cls(x=, y=, z=)`` (Point or Vector3)."""
    return cls(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quaternion(cls: MsgFactory, t: FloatArray) -> Any:
    """Unit quaternion message of ``t``'s rotation."""
    q = quat_xyzw_from_matrix(t[:3, :3])
    return cls(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _frame_id(name: str, value: object) -> str:
    """A frame id, which must be a str."""
    if not isinstance(value, str):
        raise TransformError(f"{name} must be a str, got {type(value).__name__} {value!r}")
    return value


def _header(msg_type: MsgFactory, stamp_ns: int, frame_id: str, namespace: Namespace | None) -> Any:
    """Header of ``msg_type`` with ``stamp_ns`` and ``frame_id``."""
    header_type = nested_type(msg_type, "header", "std_msgs/msg/Header", namespace)
    return make_header(header_type, stamp_ns, frame_id, namespace=namespace)


def _pose(pose_type: MsgFactory, t: FloatArray, namespace: Namespace | None) -> Any:
    """``geometry_msgs/Pose`` of ``t``."""
    point = nested_type(pose_type, "position", "geometry_msgs/msg/Point", namespace)
    quat = nested_type(pose_type, "orientation", "geometry_msgs/msg/Quaternion", namespace)
    return pose_type(position=_xyz(point, t[:3, 3]), orientation=_quaternion(quat, t))


def pose_stamped_msg(
    msg_type: MsgFactory,
    T_frame_body: npt.ArrayLike,  # noqa: N803 - project naming convention T_a_b
    stamp_ns: int,
    frame_id: str,
    *,
    namespace: Namespace | None = None,
) -> Any:
    """``geometry_msgs/PoseStamped``: pose of the body in ``frame_id`` (``T_frame_body`` 4x4) at ``stamp_ns``."""
    t = _pose_matrix("T_frame_body", T_frame_body)
    pose_type = nested_type(msg_type, "pose", "geometry_msgs/msg/Pose", namespace)
    return msg_type(header=_header(msg_type, stamp_ns, frame_id, namespace), pose=_pose(pose_type, t, namespace))


def transform_stamped_msg(
    msg_type: MsgFactory,
    T_parent_child: npt.ArrayLike,  # noqa: N803
    stamp_ns: int,
    frame_id: str,
    child_frame_id: str,
    *,
    namespace: Namespace | None = None,
) -> Any:
    """``geometry_msgs/TransformStamped`` (tf): ``T_parent_child`` maps ``child_frame_id`` points into ``frame_id``."""
    t = _pose_matrix("T_parent_child", T_parent_child)
    transform_type = nested_type(msg_type, "transform", "geometry_msgs/msg/Transform", namespace)
    vector = nested_type(transform_type, "translation", "geometry_msgs/msg/Vector3", namespace)
    quat = nested_type(transform_type, "rotation", "geometry_msgs/msg/Quaternion", namespace)
    return msg_type(
        header=_header(msg_type, stamp_ns, frame_id, namespace),
        child_frame_id=_frame_id("child_frame_id", child_frame_id),
        transform=transform_type(translation=_xyz(vector, t[:3, 3]), rotation=_quaternion(quat, t)),
    )


def odometry_msg(
    msg_type: MsgFactory,
    T_odom_base: npt.ArrayLike,  # noqa: N803
    stamp_ns: int,
    frame_id: str,
    child_frame_id: str,
    *,
    linear: npt.ArrayLike = (0.0, 0.0, 0.0),
    angular: npt.ArrayLike = (0.0, 0.0, 0.0),
    pose_covariance: npt.ArrayLike | None = None,
    twist_covariance: npt.ArrayLike | None = None,
    namespace: Namespace | None = None,
) -> Any:
    """``nav_msgs/Odometry``: pose ``T_odom_base`` of ``child_frame_id`` in ``frame_id``; twist in ``child_frame_id``.

    ``linear`` in m/s, ``angular`` in rad/s (REP-105: the twist is expressed in the child frame). Covariances are
    6x6 (or 36 row-major) over (x, y, z, rot_x, rot_y, rot_z), symmetric with a non-negative diagonal; None = zero.
    """
    t = _pose_matrix("T_odom_base", T_odom_base)
    v = _vector3("linear", linear)
    w = _vector3("angular", angular)
    pose_cov = _covariance("pose_covariance", pose_covariance)
    twist_cov = _covariance("twist_covariance", twist_covariance)
    pwc_type = nested_type(msg_type, "pose", "geometry_msgs/msg/PoseWithCovariance", namespace)
    pose_type = nested_type(pwc_type, "pose", "geometry_msgs/msg/Pose", namespace)
    twc_type = nested_type(msg_type, "twist", "geometry_msgs/msg/TwistWithCovariance", namespace)
    twist_type = nested_type(twc_type, "twist", "geometry_msgs/msg/Twist", namespace)
    vector = nested_type(twist_type, "linear", "geometry_msgs/msg/Vector3", namespace)
    return msg_type(
        header=_header(msg_type, stamp_ns, frame_id, namespace),
        child_frame_id=_frame_id("child_frame_id", child_frame_id),
        pose=pwc_type(pose=_pose(pose_type, t, namespace), covariance=pose_cov),
        twist=twc_type(twist=twist_type(linear=_xyz(vector, v), angular=_xyz(vector, w)), covariance=twist_cov),
    )
