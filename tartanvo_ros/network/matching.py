"""Matching stages with one contract: encode a frame once, then flow between two encoded frames.

Both return flow as the published PWC-Net does: (B, 2, H/4, W/4), in pixels of the full-resolution
input divided by ``FLOW_NORM`` (20). ``PWCDCNet`` is the learned matcher; ``DISMatcher`` wraps
OpenCV's DIS optical flow (run at full resolution, then area-downscaled to 1/4).
"""
from __future__ import annotations

import threading
from typing import Dict, List, Tuple

import cv2
import numpy as np
import torch
import torch.nn as nn

from .pwcnet import FLOW_NORM

DIS_PRESETS: Dict[str, Tuple[int, Dict[str, int]]] = {
    "ultrafast": (cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, {}),
    "fast": (cv2.DISOPTICAL_FLOW_PRESET_FAST, {}),
    "medium": (cv2.DISOPTICAL_FLOW_PRESET_MEDIUM, {}),
    # OpenCV's fast preset (8 px patches, stride 4, 16 gradient-descent and 5 variational-refinement iterations)
    # run down to medium's finest scale (1/2 resolution): medium's held-out accuracy in ~2/3 of its time (README).
    "balanced": (cv2.DISOPTICAL_FLOW_PRESET_FAST, {"FinestScale": 1}),
    # balanced with patches every 6 px instead of 4: ~25 % less DIS time for a measured accuracy cost (README).
    "balanced-sparse": (cv2.DISOPTICAL_FLOW_PRESET_FAST, {"FinestScale": 1, "PatchStride": 6}),
    # balanced-sparse with 3 variational-refinement iterations instead of 5: ~40 % less DIS time than balanced
    # for a measured accuracy cost (README); the fastest setting measured to keep the held-out floors, and the
    # bundled model's preset since session 11 ('balanced' is the more accurate one).
    "balanced-lean": (cv2.DISOPTICAL_FLOW_PRESET_FAST,
                      {"FinestScale": 1, "PatchStride": 6, "VariationalRefinementIterations": 3}),
}
"""DIS presets by name: an OpenCV preset and the parameters set on top of it (``set<Name>(value)``)."""


def create_dis(preset: str) -> "cv2.DISOpticalFlow":
    """A configured ``cv2.DISOpticalFlow`` for one of ``DIS_PRESETS``."""
    if preset not in DIS_PRESETS:
        raise ValueError(f"unknown DIS preset {preset!r}; choose one of {sorted(DIS_PRESETS)}")
    base, overrides = DIS_PRESETS[preset]
    dis = cv2.DISOpticalFlow_create(base)
    for name, value in overrides.items():
        getattr(dis, f"set{name}")(value)
    return dis


def bgr_tensor_to_gray_u8(image: torch.Tensor) -> List[np.ndarray]:
    """(B, 3, H, W) BGR float in [0, 1] -> list of contiguous (H, W) uint8 grayscale images."""
    arr = (image.detach().clamp(0, 1) * 255.0).round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()
    return [np.ascontiguousarray(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)) for a in arr]


class DISMatcher(nn.Module):
    """OpenCV DIS optical flow as a drop-in for the matching network (no learnable parameters).

    ``encode`` takes (B, 3, H, W) BGR in [0, 1] like PWC-Net (or use ``encode_gray`` with uint8 images);
    ``decode`` returns (B, 2, H/4, W/4) flow / ``FLOW_NORM``. Thread-safe: each thread calling ``decode`` gets
    its own ``cv2.DISOpticalFlow`` (an instance is not safe to share), so pairs can be matched in parallel.
    """

    def __init__(self, preset: str = "medium") -> None:
        super().__init__()
        create_dis(preset)  # an unknown preset fails here, not in the first worker thread
        self.preset = preset
        self._per_thread = threading.local()

    def __getstate__(self) -> Dict[str, object]:
        """Picklable and deep-copyable: the per-thread DIS instances are not copied (each copy makes its own)."""
        state = dict(self.__dict__)
        state.pop("_per_thread", None)
        return state

    def __setstate__(self, state: Dict[str, object]) -> None:
        super().__setstate__(state)
        self._per_thread = threading.local()

    def _dis(self) -> "cv2.DISOpticalFlow":
        dis = getattr(self._per_thread, "dis", None)
        if dis is None:
            dis = self._per_thread.dis = create_dis(self.preset)
        return dis

    def encode(self, image: torch.Tensor) -> List[np.ndarray]:
        return bgr_tensor_to_gray_u8(image)

    @staticmethod
    def encode_gray(gray: np.ndarray) -> List[np.ndarray]:
        """Features of one (H, W) uint8 grayscale frame."""
        if gray.dtype != np.uint8 or gray.ndim != 2:
            raise ValueError(f"DIS needs (H, W) uint8 grayscale, got {gray.dtype} {gray.shape}")
        return [np.ascontiguousarray(gray)]

    def flow_pixels(self, gray1: np.ndarray, gray2: np.ndarray) -> np.ndarray:
        """Full-resolution DIS flow (H, W, 2) float32 in pixels, from gray1 to gray2."""
        return self._dis().calc(gray1, gray2, None)

    def decode(self, feats1: List[np.ndarray], feats2: List[np.ndarray]) -> torch.Tensor:
        flows = []
        for g1, g2 in zip(feats1, feats2):
            h, w = g1.shape
            full = self.flow_pixels(g1, g2)
            quarter = cv2.resize(full, (w // 4, h // 4), interpolation=cv2.INTER_AREA)
            flows.append(torch.from_numpy(np.ascontiguousarray(quarter.transpose(2, 0, 1))) / FLOW_NORM)
        return torch.stack(flows, 0)

    def forward(self, im1: torch.Tensor, im2: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(im1), self.encode(im2))
