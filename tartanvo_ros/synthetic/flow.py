"""Exact optical flow between two rendered frames from depth and relative camera motion.

Flow at pixel ``(u, v)`` of frame 1 is ``pixel_in_frame_2 - (u, v)`` (pixels, float32) of the scene
point seen there: back-projected with frame 1's depth (optical Z, metres) through the camera's
(undistorted) ray, moved by ``T_cam2_cam1`` and projected through the same (possibly distorted)
camera. A pixel is valid when that point lies in front of camera 2, inside its image, and is not
occluded: its Z in camera 2 must not exceed the depth rendered in frame 2 around the landing pixel.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..geometry import se3_inverse
from .camera import CameraSpec

F32 = npt.NDArray[np.float32]

OCCLUSION_REL_TOL = 0.01
"""Relative depth tolerance of the occlusion test (1 %)."""


def exact_flow(
    camera: CameraSpec,
    depth1: npt.NDArray[np.floating],
    T_world_cam1: npt.ArrayLike,
    T_world_cam2: npt.ArrayLike,
    depth2: npt.NDArray[np.floating] | None = None,
) -> tuple[F32, npt.NDArray[np.bool_]]:
    """Flow (H, W, 2) in pixels from frame 1 to frame 2 and its validity mask (H, W).

    Without ``depth2`` the occlusion test is skipped (only visibility in front/inside the image).
    """
    h, w = camera.height, camera.width
    if depth1.shape != (h, w):
        raise ValueError(f"depth1 has shape {depth1.shape}, camera is {h}x{w}")
    T_cam2_cam1 = se3_inverse(T_world_cam2) @ np.asarray(T_world_cam1, dtype=np.float64)
    rays = camera.pixel_rays
    z1 = np.asarray(depth1, dtype=np.float64)
    p1 = rays * z1[..., None]
    p2 = p1 @ T_cam2_cam1[:3, :3].T + T_cam2_cam1[:3, 3]
    z2 = p2[..., 2]
    front = z2 > 1e-3
    safe = np.where(front[..., None], p2, np.array([0.0, 0.0, 1.0]))
    pix2 = camera.project(safe)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    flow = np.stack([pix2[..., 0] - u, pix2[..., 1] - v], axis=-1)
    inside = (pix2[..., 0] >= 0) & (pix2[..., 0] <= w - 1) & (pix2[..., 1] >= 0) & (pix2[..., 1] <= h - 1)
    valid = front & inside & np.isfinite(z1)
    if depth2 is not None:
        if depth2.shape != (h, w):
            raise ValueError(f"depth2 has shape {depth2.shape}, camera is {h}x{w}")
        u2 = np.clip(pix2[..., 0], 0, w - 1)
        v2 = np.clip(pix2[..., 1], 0, h - 1)
        u0, v0 = np.floor(u2).astype(np.intp), np.floor(v2).astype(np.intp)
        u1, v1 = np.minimum(u0 + 1, w - 1), np.minimum(v0 + 1, h - 1)
        d2 = np.asarray(depth2, dtype=np.float64)
        dmax = np.maximum(np.maximum(d2[v0, u0], d2[v0, u1]), np.maximum(d2[v1, u0], d2[v1, u1]))
        valid &= z2 <= dmax * (1.0 + OCCLUSION_REL_TOL)
    flow[~valid] = 0.0
    return flow.astype(np.float32), valid
