"""Covariance model of the published odometry (no ROS imports).

Per step (one image pair) the relative motion gets a diagonal 6x6 covariance over
(x, y, z, rot_x, rot_y, rot_z) in the body frame (base_link of the previous frame):

    sigma_t = k * (cov_translation_rel * step_m + cov_translation_floor_m)       (m, per axis)
    sigma_r = k * cov_rotation_rad                                              (rad, per axis)
    k = min(K_MAX, k_texture * k_flow * k_epipolar * k_norm)                    (inflation, >= 1)

    k_texture  = max(1, TEXTURE_REF / max(texture_fraction, 1e-3))               few textured pixels
    k_flow     = 1 + (max(0, flow_median_px - FLOW_REF_PX) / FLOW_REF_PX)^2      huge apparent motion
    k_epipolar = 1 + (epipolar_residual_px / EPIPOLAR_REF_PX)^2                  flow disagrees with the motion
    k_norm     = max(1, NORM_REF / max(translation_norm_raw, 1e-6))              tiny raw step: direction ill-defined

Twist covariance = step covariance / dt^2 (the twist is the step divided by dt).
Pose covariance (odom frame: position, orientation error about the odom axes) is propagated to first order
through each composition ``p' = p + R t``, ``R' = R dR`` (R = orientation before the step, t = step translation):
``P' = F P F^T + G S G^T`` with ``F = [[I, -[R t]x], [0, I]]`` (orientation error moves the new position) and
``G = blockdiag(R, R)`` (step noise rotated into odom). It only grows, as for any odometry; the node's reset
service sets it back to zero.

A missed step (a pair admitted but its motion lost: the network failed on it, no essential matrix, a non-finite
result) leaves the pose where it was and propagates, with ``t = 0``, the covariance of an unknown motion of the
order of one step:

    sigma_t = step_m                                                            (m, per axis)
    sigma_r = MISSED_STEP_ROTATION_RAD = 0.1                                    (rad, per axis)

(0.1 rad is ~6 deg per frame: a fast turn at 20-30 Hz.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

TEXTURE_REF = 0.2
"""Texture fraction at and above which the image counts as well textured."""
FLOW_REF_PX = 64.0
"""Median flow (px of the 640x448 network image) above which matching becomes unreliable."""
EPIPOLAR_REF_PX = 1.0
"""Median Sampson residual (px) at which the inflation for epipolar inconsistency is 2."""
NORM_REF = 0.02
"""Raw (de-normalised) network translation norm below which the direction is considered ill-defined."""
K_MAX = 1.0e4
"""Upper bound of the inflation factor (keeps covariances finite)."""
MISSED_STEP_ROTATION_RAD = 0.1
"""Per-axis rotation std (rad) of a missed step: ~6 deg per frame, a fast turn at 20-30 Hz."""


@dataclass(frozen=True)
class CovarianceParams:
    """Base standard deviations of a reliable step (see the module docstring)."""

    translation_rel: float = 0.05
    translation_floor_m: float = 0.001
    rotation_rad: float = 0.002


def inflation(texture_fraction: float, flow_median_px: float, epipolar_residual_px: float, translation_norm_raw: float) -> float:
    """Reliability inflation factor ``k`` in [1, K_MAX]; non-finite cues give K_MAX, and so do cues so large that a
    factor alone reaches it (each factor is capped before the squares and the product: no overflow)."""
    cues = (texture_fraction, flow_median_px, epipolar_residual_px, translation_norm_raw)
    if not all(np.isfinite(c) for c in cues):
        return K_MAX
    k_texture = min(K_MAX, max(1.0, TEXTURE_REF / max(texture_fraction, 1e-3)))
    k_flow = 1.0 + min(K_MAX, max(0.0, flow_median_px - FLOW_REF_PX) / FLOW_REF_PX) ** 2
    k_epipolar = 1.0 + min(K_MAX, max(0.0, epipolar_residual_px) / EPIPOLAR_REF_PX) ** 2
    k_norm = min(K_MAX, max(1.0, NORM_REF / max(translation_norm_raw, 1e-6)))
    return float(min(K_MAX, k_texture * k_flow * k_epipolar * k_norm))


def step_covariance(params: CovarianceParams, step_m: float, k: float) -> FloatArray:
    """Diagonal 6x6 covariance of one step of length ``step_m`` with inflation ``k`` (body frame)."""
    sigma_t = k * (params.translation_rel * abs(step_m) + params.translation_floor_m)
    sigma_r = k * params.rotation_rad
    return np.diag([sigma_t**2] * 3 + [sigma_r**2] * 3)


def missed_step_covariance(step_m: float) -> FloatArray:
    """Diagonal 6x6 covariance (body frame) of a step of length ``step_m`` whose motion is unknown: ``step_m`` per
    translation axis (m, or steps without scale), ``MISSED_STEP_ROTATION_RAD`` per rotation axis."""
    return np.diag([float(step_m) ** 2] * 3 + [MISSED_STEP_ROTATION_RAD**2] * 3)


def twist_covariance(step_cov: FloatArray, dt_s: float) -> FloatArray:
    """Covariance of step / dt (m/s, rad/s) for a step covariance over ``dt_s`` seconds."""
    if not dt_s > 0:
        raise ValueError(f"dt must be > 0 s, got {dt_s}")
    return step_cov / (dt_s * dt_s)


def propagate_pose_covariance(
    pose_cov: FloatArray, R_odom_prevbase: FloatArray, t_prevbase_currbase: FloatArray, step_cov: FloatArray
) -> FloatArray:
    """First-order pose covariance (6x6, odom frame) after composing one body-frame step.

    ``p' = p + R t``, ``R' = R dR`` with orientation errors on the left (odom axes):
    ``P' = F P F^T + G S G^T``, ``F = [[I, -[R t]x], [0, I]]``, ``G = blockdiag(R, R)``.
    """
    moved = R_odom_prevbase @ np.asarray(t_prevbase_currbase, dtype=np.float64).reshape(3)
    f = np.eye(6)
    f[:3, 3:] = -np.array([[0.0, -moved[2], moved[1]], [moved[2], 0.0, -moved[0]], [-moved[1], moved[0], 0.0]])
    g = np.zeros((6, 6))
    g[:3, :3] = R_odom_prevbase
    g[3:, 3:] = R_odom_prevbase
    new = f @ pose_cov @ f.T + g @ step_cov @ g.T
    return np.asarray(0.5 * (new + new.T), dtype=np.float64)
