"""Random crop-and-resize (RCR, TartanVO Sec. 3.3) of quarter-resolution flow and intrinsics layer together.

A crop of the 640x448 image, ``640/sx`` x ``448/sy`` pixels starting at pixel edge ``x0`` (``y0``),
resized back to 640x448 maps a pixel-centre coordinate ``x`` (ROS/OpenCV convention) to
``(x - x0 + 0.5) sx - 0.5``: the new camera has ``fx' = sx fx``, ``cx' = (cx - x0 + 0.5) sx - 0.5``
(same for y), flow in pixels is multiplied by ``(sx, sy)``, and new quarter cell ``xq'`` (centre
``4 xq' + 1.5``) looks up the old quarter grid at ``xq = ((4 xq' + 2) / sx + x0 - 2) / 4``. The intrinsics layer is linear in the pixel position, so
bilinear resampling reproduces the new camera's layer exactly; ``x0`` is kept in
``[2 - 2/sx, 638 - 638/sx]`` so that no look-up leaves the old grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from ..preprocess import NET_HEIGHT, NET_WIDTH, Intrinsics


@dataclass(frozen=True)
class CropResize:
    """One crop-and-resize: scales ``sx``, ``sy`` (>= 1) and crop origin ``(x0, y0)`` in full-resolution pixels."""

    sx: float
    sy: float
    x0: float
    y0: float

    def apply_to_intrinsics(self, k: Intrinsics) -> Intrinsics:
        return Intrinsics(k.fx * self.sx, k.fy * self.sy, (k.cx - self.x0 + 0.5) * self.sx - 0.5,
                          (k.cy - self.y0 + 0.5) * self.sy - 0.5, k.width, k.height)


IDENTITY = CropResize(1.0, 1.0, 0.0, 0.0)


def _origin_range(s: float, size: int) -> "tuple[float, float]":
    return 2.0 - 2.0 / s, (size - 2.0) - (size - 2.0) / s


def random_crop_resize(rng: np.random.Generator, scale: "tuple[float, float]", aspect_jitter: float,
                       probability: float) -> CropResize:
    """A random crop (``probability``), scale uniform in ``scale``, origin uniform over the valid range."""
    if rng.uniform() >= probability:
        return IDENTITY
    sx = float(rng.uniform(*scale))
    sy = max(1.0, sx * (1.0 + float(rng.uniform(-aspect_jitter, aspect_jitter))))
    x_lo, x_hi = _origin_range(sx, NET_WIDTH)
    y_lo, y_hi = _origin_range(sy, NET_HEIGHT)
    return CropResize(sx, sy, float(rng.uniform(x_lo, x_hi)), float(rng.uniform(y_lo, y_hi)))


def apply_crop_resize(flow_px: torch.Tensor, layer: torch.Tensor, crops: "list[CropResize]") -> "tuple[torch.Tensor, torch.Tensor]":
    """Crop-and-resize a batch: flow (B, 2, h, w) in pixels and layer (B, 2, h, w); returns both resampled."""
    b, _, h, w = flow_px.shape
    if len(crops) != b:
        raise ValueError(f"{len(crops)} crops for a batch of {b}")
    xs = torch.arange(w, dtype=torch.float64)
    ys = torch.arange(h, dtype=torch.float64)
    grids = []
    for c in crops:
        xq = ((4.0 * xs + 2.0) / c.sx + c.x0 - 2.0) / 4.0
        yq = ((4.0 * ys + 2.0) / c.sy + c.y0 - 2.0) / 4.0
        gx = (2.0 * xq / (w - 1) - 1.0)[None, :].expand(h, w)
        gy = (2.0 * yq / (h - 1) - 1.0)[:, None].expand(h, w)
        grids.append(torch.stack((gx, gy), dim=-1))
    grid = torch.stack(grids).to(flow_px.dtype)
    both = F.grid_sample(torch.cat((flow_px, layer.to(flow_px.dtype)), 1), grid, mode="bilinear",
                         padding_mode="border", align_corners=True)
    scale = torch.tensor([[c.sx, c.sy] for c in crops], dtype=flow_px.dtype)[:, :, None, None]
    return both[:, :2] * scale, both[:, 2:]
