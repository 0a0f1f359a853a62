"""Pose targets in the network's units and the training losses (TartanVO Sec. 3.2).

Target of a pair: the motion ``T_c1_c2`` (optical frames) expressed in the TartanAir camera frame
(x forward, y right, z down) as ``[t, r] / pose_std`` with ``r`` the rotation vector (radians).
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch

from ..geometry import R_TARTAN_OPTICAL, change_basis, rotvec_from_matrix
from ..network import POSE_STD

EPS = 1e-6
"""Floor of a translation norm (normalised units) in the up-to-scale loss."""


def pose_target(T_c1_c2: npt.ArrayLike, pose_std: "tuple[float, ...]" = POSE_STD) -> npt.NDArray[np.float64]:
    """(6,) ``[tx, ty, tz, rx, ry, rz] / pose_std`` in the TartanAir frame of an optical-frame motion."""
    T = change_basis(T_c1_c2, R_TARTAN_OPTICAL)
    return np.concatenate([T[:3, 3], rotvec_from_matrix(T[:3, :3])]) / np.asarray(pose_std, dtype=np.float64)


def up_to_scale_loss(pred: torch.Tensor, target: torch.Tensor, trans_weight: torch.Tensor) -> "tuple[torch.Tensor, torch.Tensor]":
    """(translation, rotation) losses, each a batch mean: ``|t/|t| - t*/|t*||`` (weighted) and ``|r - r*|``.

    ``pred``, ``target``: (B, 6) in normalised units; ``trans_weight`` (B,) down-weights pairs whose
    translation direction is unobservable (no parallax).
    """
    t, tg = pred[:, :3], target[:, :3]
    tn = t / t.norm(dim=1, keepdim=True).clamp_min(EPS)
    tgn = tg / tg.norm(dim=1, keepdim=True).clamp_min(EPS)
    lt = ((tn - tgn).norm(dim=1) * trans_weight).sum() / trans_weight.sum().clamp_min(EPS)
    lr = (pred[:, 3:] - target[:, 3:]).norm(dim=1).mean()
    return lt, lr


def plain_loss(pred: torch.Tensor, target: torch.Tensor, trans_weight: torch.Tensor) -> "tuple[torch.Tensor, torch.Tensor]":
    """(translation, rotation) losses with the translation compared un-normalised: ``|t - t*|`` (normalised units)."""
    lt = ((pred[:, :3] - target[:, :3]).norm(dim=1) * trans_weight).sum() / trans_weight.sum().clamp_min(EPS)
    lr = (pred[:, 3:] - target[:, 3:]).norm(dim=1).mean()
    return lt, lr


def angular_errors_deg(pred: torch.Tensor, target: torch.Tensor) -> "tuple[torch.Tensor, torch.Tensor]":
    """Per pair: rotation error (deg, of the rotation vectors' difference) and translation direction error (deg)."""
    std = torch.tensor(POSE_STD, dtype=pred.dtype)
    p, g = pred * std, target * std
    rot = torch.rad2deg((p[:, 3:] - g[:, 3:]).norm(dim=1))
    cos = torch.nn.functional.cosine_similarity(p[:, :3], g[:, :3], dim=1, eps=1e-12).clamp(-1.0, 1.0)
    return rot, torch.rad2deg(torch.arccos(cos))


def translation_weight(parallax_px: npt.ArrayLike, full_at_px: float = 1.0) -> npt.NDArray[np.float64]:
    """Weight of a pair's translation loss: median translational flow / ``full_at_px``, clipped to [0.05, 1]."""
    return np.clip(np.asarray(parallax_px, dtype=np.float64) / full_at_px, 0.05, 1.0)
