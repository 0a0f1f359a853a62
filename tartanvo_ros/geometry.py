"""SE(3) helpers and the frame conventions of TartanVO and ROS.

Naming: ``T_a_b`` is a 4x4 homogeneous transform (float64) that maps points from frame ``b`` to
frame ``a`` (equivalently, the pose of ``b`` expressed in ``a``). Quaternions are ``quat_xyzw``.

Frames:
- TartanAir camera frame (the published network's output): x forward (optical axis), y right, z down.
- ROS optical frame (REP-103 ``*_optical_frame``): x right, y down, z forward.
- ROS body frame (REP-103 ``base_link``): x forward, y left, z up.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from msg_adapters.rotations import matrix_from_quat_xyzw, quat_xyzw_from_matrix

FloatArray = npt.NDArray[np.float64]

R_TARTAN_OPTICAL: FloatArray = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Maps optical-frame coordinates to TartanAir camera coordinates: x_t = z_o, y_t = x_o, z_t = y_o."""

R_BASE_OPTICAL: FloatArray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Maps optical-frame coordinates to a body frame whose x axis is the optical axis (REP-103)."""

__all__ = [
    "R_BASE_OPTICAL",
    "R_TARTAN_OPTICAL",
    "hat",
    "make_transform",
    "matrix_from_quat_xyzw",
    "quat_xyzw_from_matrix",
    "rotation_angle",
    "rotvec_from_matrix",
    "matrix_from_rotvec",
    "se3_inverse",
    "xyz_quat_xyzw",
    "change_basis",
    "transform_from_rotvec_translation",
]


def hat(v: npt.ArrayLike) -> FloatArray:
    """Skew-symmetric matrix ``[v]_x`` with ``[v]_x @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3).tolist()  # Python floats: ~2x faster to build from
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def matrix_from_rotvec(rotvec: npt.ArrayLike) -> FloatArray:
    """Rotation matrix of a rotation vector (axis * angle, radians), Rodrigues' formula."""
    r = np.asarray(rotvec, dtype=np.float64).reshape(3)
    x, y, z = r.tolist()  # scalar maths: called per refinement step
    theta = math.sqrt(x * x + y * y + z * z)
    k = hat(r)
    if theta < 1e-8:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * (k @ k)  # NaN, not an error, for inf


def rotvec_from_matrix(rotation: npt.ArrayLike) -> FloatArray:
    """Rotation vector (axis * angle, radians, angle in [0, pi]) of a 3x3 rotation matrix."""
    q = quat_xyzw_from_matrix(rotation)  # w >= 0
    s = float(np.linalg.norm(q[:3]))
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, q[3])
    return np.asarray(q[:3] / s * angle, dtype=np.float64)


def rotation_angle(rotation: npt.ArrayLike) -> float:
    """Rotation angle (radians, in [0, pi]) of a 3x3 rotation matrix."""
    return float(np.linalg.norm(rotvec_from_matrix(rotation)))


def make_transform(rotation: npt.ArrayLike, translation: npt.ArrayLike) -> FloatArray:
    """4x4 transform from a 3x3 rotation and a 3-vector translation."""
    t = np.eye(4)
    t[:3, :3] = np.asarray(rotation, dtype=np.float64)
    t[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return t


def transform_from_rotvec_translation(rotvec: npt.ArrayLike, translation: npt.ArrayLike) -> FloatArray:
    """4x4 transform from a rotation vector (radians) and a translation."""
    return make_transform(matrix_from_rotvec(rotvec), translation)


def xyz_quat_xyzw(t: npt.ArrayLike) -> "tuple[float, ...]":
    """``(x, y, z, qx, qy, qz, qw)`` of a 4x4 rigid transform (metres, unit ``quat_xyzw`` with ``w >= 0``), as
    ``tartanvo-replay``'s ``--gt-offset`` / ``--est-offset`` take it; ``-0.0`` comes out as ``0.0``."""
    m = np.asarray(t, dtype=np.float64)
    return tuple(float(v) + 0.0 for v in (*m[:3, 3], *quat_xyzw_from_matrix(m[:3, :3])))


def se3_inverse(t: npt.ArrayLike) -> FloatArray:
    """Inverse of a 4x4 rigid transform."""
    m = np.asarray(t, dtype=np.float64)
    r = m[:3, :3]
    return make_transform(r.T, -r.T @ m[:3, 3])


def body_twist_from_step(T_prev_curr: npt.ArrayLike, dt_s: float) -> "tuple[FloatArray, FloatArray]":
    """(linear m/s, angular rad/s) of the constant body twist that moves the body by ``T_prev_curr`` in ``dt_s``.

    The SE(3) logarithm over dt: ``angular = rotvec(R) / dt``, ``linear = V(rotvec)^-1 t / dt`` with V the SO(3)
    left Jacobian. A constant body twist has the same coordinates in the body frame at the start and at the end of
    the step, so this is the twist "in the child frame" of ``nav_msgs/Odometry`` (``t / dt`` would be the mean
    velocity in the start frame, off by about half the step's rotation).
    """
    m = np.asarray(T_prev_curr, dtype=np.float64)
    theta_v = rotvec_from_matrix(m[:3, :3])
    theta = float(np.linalg.norm(theta_v))
    k = hat(theta_v)
    # V^-1 = I - K/2 + c K^2 with c = (1 - theta sin(theta) / (2 (1 - cos(theta)))) / theta^2 (-> 1/12 at 0)
    c = 1.0 / 12.0 + theta**2 / 720.0 if theta < 1e-4 else (1.0 - theta * np.sin(theta) / (2.0 * (1.0 - np.cos(theta)))) / theta**2
    v_inv = np.eye(3) - 0.5 * k + c * (k @ k)
    return v_inv @ m[:3, 3] / dt_s, theta_v / dt_s


def change_basis(t_in_b: npt.ArrayLike, r_a_b: npt.ArrayLike) -> FloatArray:
    """Express a motion given in basis ``b`` in basis ``a``: ``R T R^-1`` with R = ``r_a_b`` (3x3).

    E.g. a relative camera motion in the TartanAir frame -> optical frame:
    ``change_basis(T_tartan, R_TARTAN_OPTICAL.T)``.
    """
    r = make_transform(r_a_b, np.zeros(3))
    return r @ np.asarray(t_in_b, dtype=np.float64) @ se3_inverse(r)
