"""Quarter-resolution flow of a camera pair from depth and motion, rotation-only flow, and flow noise.

Pixel convention (the project's ROS/OpenCV one, see ``preprocess``): pixel centres at integer
coordinates; quarter cell ``(xq, yq)`` is centred at full-resolution ``(4 xq + 1.5, 4 yq + 1.5)`` and its
intrinsics layer value ``((4 xq + 1.5 - cx) / fx, (4 yq + 1.5 - cy) / fy)`` is the normalised coordinate
of that centre. All flows here are in pixels of the 640x448
network image, sampled at the 160x112 cell centres, from frame 1 to frame 2.
"""
from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from ..preprocess import Intrinsics, intrinsics_layer
from ..synthetic.camera import CameraSpec

F32 = npt.NDArray[np.float32]
FloatArray = npt.NDArray[np.float64]

MIN_DEPTH_M = 0.05
"""A point closer than this to camera 2 (optical Z, metres) has no usable flow."""


def render_camera(k: Intrinsics) -> CameraSpec:
    """Undistorted renderer camera of the intrinsics ``k`` (same pixel convention)."""
    return CameraSpec(k.width, k.height, k.fx, k.fy, k.cx, k.cy)


def quarter_camera(k: Intrinsics) -> CameraSpec:
    """Camera whose pixel ``(xq, yq)`` is the ray through quarter cell ``(xq, yq)`` of the image of ``k``."""
    return render_camera(k).scaled(0.25)


def cell_rays(k: Intrinsics) -> F32:
    """(2, H/4, W/4) normalised coordinates (x/z, y/z) of the quarter cell centres: the intrinsics layer."""
    return intrinsics_layer(k)


def flow_from_depth(k: Intrinsics, depth_q: npt.ArrayLike, T_c1_c2: npt.ArrayLike) -> "tuple[F32, npt.NDArray[np.bool_]]":
    """Flow (2, H/4, W/4) in pixels and validity mask of frame-1 points of optical depth ``depth_q`` (metres).

    ``T_c1_c2``: pose of camera 2 in camera 1 (optical frames). Invalid cells (behind camera 2, or
    non-finite depth) get flow 0; cells that leave the image keep their geometric flow.
    """
    rays = cell_rays(k).astype(np.float64)
    z1 = np.asarray(depth_q, dtype=np.float64)
    p1 = np.stack([rays[0] * z1, rays[1] * z1, z1], axis=-1)
    T = np.asarray(T_c1_c2, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    p2 = (p1 - t) @ R  # R^T (p1 - t)
    z2 = p2[..., 2]
    valid = np.isfinite(z2) & (z2 > MIN_DEPTH_M)
    zs = np.where(valid, z2, 1.0)
    flow = np.stack([k.fx * (p2[..., 0] / zs - rays[0]), k.fy * (p2[..., 1] / zs - rays[1])])
    flow[:, ~valid] = 0.0
    return flow.astype(np.float32), valid


def rotation_flow(k: Intrinsics, R_c1_c2: npt.ArrayLike) -> F32:
    """Flow (2, H/4, W/4) in pixels that the rotation ``R_c1_c2`` alone induces (points at infinity)."""
    rays = cell_rays(k).astype(np.float64)
    p1 = np.stack([rays[0], rays[1], np.ones_like(rays[0])], axis=-1)
    p2 = p1 @ np.asarray(R_c1_c2, dtype=np.float64)
    z2 = np.where(p2[..., 2] > 1e-6, p2[..., 2], 1e-6)
    return np.stack([k.fx * (p2[..., 0] / z2 - rays[0]), k.fy * (p2[..., 1] / z2 - rays[1])]).astype(np.float32)


def parallax_px(flow: F32, k: Intrinsics, R_c1_c2: npt.ArrayLike, valid: npt.NDArray[np.bool_]) -> float:
    """Median magnitude (pixels) of the translation-induced part of ``flow`` over valid cells."""
    d = flow - rotation_flow(k, R_c1_c2)
    mag = np.hypot(d[0], d[1])[valid]
    return float(np.median(mag)) if mag.size else 0.0


def augment_flow(flow: F32, rng: np.random.Generator, strength: float = 1.0) -> F32:
    """Exact flow made DIS-like: white + smooth noise, scattered outliers and a smeared patch (pixels).

    ``strength`` scales every noise amplitude (0 returns a copy of ``flow``).
    """
    out = flow.copy()
    if strength <= 0.0:
        return out
    _, h, w = out.shape
    out += rng.normal(0.0, rng.uniform(0.0, 0.3) * strength, out.shape).astype(np.float32)
    coarse = rng.normal(0.0, rng.uniform(0.0, 0.3) * strength, (2, 4, 5)).astype(np.float32)
    for c in range(2):
        out[c] += cv2.resize(coarse[c], (w, h), interpolation=cv2.INTER_CUBIC)
    n_out = int(rng.uniform(0.0, 0.04 * strength) * h * w)
    if n_out:
        idx = rng.integers(0, h * w, n_out)
        out.reshape(2, -1)[:, idx] = rng.normal(0.0, 6.0, (2, n_out)).astype(np.float32)
    if rng.uniform() < 0.3 * strength:  # a low-texture patch where the matcher smears the flow
        ph, pw = int(rng.integers(8, h // 2)), int(rng.integers(8, w // 2))
        y0, x0 = int(rng.integers(0, h - ph)), int(rng.integers(0, w - pw))
        patch = out[:, y0 : y0 + ph, x0 : x0 + pw]
        patch[:] = patch.mean(axis=(1, 2), keepdims=True) * rng.uniform(0.0, 1.0)
    return out
