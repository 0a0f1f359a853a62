"""Image preparation for the network: resize/crop to 640x448 and the matching intrinsics layer.

Rule of the published model: images smaller than 640x448 in either dimension are first upscaled
(aspect ratio kept) so both dimensions fit; then the centre 640x448 window is cropped. The camera
matrix goes through the same transform, so the intrinsics layer stays consistent with the pixels.

Pixel convention: ``Intrinsics`` are in the ROS/OpenCV convention of ``CameraInfo.K``: the centre of
pixel column ``x`` (integer index) has coordinate ``x``, so the principal point of a 640-wide image
centred exactly is ``cx = 319.5``.

Intrinsics layer, the published rule: ``Kx = (x - ox + 0.5) / fx``, ``Ky = (y - oy + 0.5) / fy`` with
``x``, ``y`` integer indices and ``ox`` the principal point in the *edge* convention (TartanAir's
``ox = 320`` for 640 columns), i.e. ``ox = cx + 0.5``: in our convention ``Kx = (x - cx) / fx``, the
normalised coordinate of each pixel centre. Built at full resolution and resized to 1/4 (160x112)
bilinearly; at 1/4 resolution that is exactly ``Kx(xq) = (4 xq + 1.5 - cx) / fx``.
The authors' ROS node and EuRoC script pass a calibration's ``cx`` straight in as ``ox`` (their layer is then
half a pixel, ``0.5 / fx``, from ours); we keep the reading of their training data, where ``ox = 320`` is the
centre of 640 columns.
A resize by ``s`` maps ``(fx, cx) -> (s fx, s (cx + 0.5) - 0.5)`` (OpenCV's pixel-centre rule) and a
crop at ``x0`` maps ``cx -> cx - x0``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import cv2
import numpy as np
import numpy.typing as npt

from .errors import InputError

NET_WIDTH, NET_HEIGHT = 640, 448
LAYER_DOWNSCALE = 4
MAX_UPSCALED_AREA = 16 * NET_WIDTH * NET_HEIGHT
"""Largest image the upscaling step may make (pixels): a strip like 8000x1 would need a 3.6-million-pixel-wide
intermediate (gigabytes) to fit 640x448; such an aspect ratio is rejected instead."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels of an image of ``width`` x ``height`` (ROS ``K`` convention: pixel centres at integers)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise InputError(f"intrinsics {name} must be finite, got {value}")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"image size must be positive, got {self.width}x{self.height}")


@dataclass(frozen=True)
class ImageTransform:
    """Resize to ``resized_width`` x ``resized_height`` (scales ``scale_x``, ``scale_y``), then crop at (``x0``, ``y0``)."""

    scale_x: float
    scale_y: float
    x0: int
    y0: int
    resized_width: int
    resized_height: int

    def apply_to_intrinsics(self, k: Intrinsics) -> Intrinsics:
        return Intrinsics(
            fx=k.fx * self.scale_x,
            fy=k.fy * self.scale_y,
            cx=(k.cx + 0.5) * self.scale_x - 0.5 - self.x0,
            cy=(k.cy + 0.5) * self.scale_y - 0.5 - self.y0,
            width=NET_WIDTH,
            height=NET_HEIGHT,
        )


def network_transform(width: int, height: int) -> ImageTransform:
    """The published resize-then-centre-crop rule for an input of ``width`` x ``height``."""
    if width <= 0 or height <= 0:
        raise InputError(f"image size must be positive, got {width}x{height}")
    scale = 1.0
    if width < NET_WIDTH or height < NET_HEIGHT:
        scale = max(NET_WIDTH / width, NET_HEIGHT / height)
    rw, rh = max(NET_WIDTH, int(round(width * scale))), max(NET_HEIGHT, int(round(height * scale)))
    if scale > 1.0 and rw * rh > MAX_UPSCALED_AREA:
        raise InputError(
            f"a {width}x{height} image would have to be upscaled to {rw}x{rh} to cover {NET_WIDTH}x{NET_HEIGHT}: "
            f"aspect ratio too far from the network's (at most {MAX_UPSCALED_AREA // (NET_WIDTH * NET_HEIGHT)}x its area)"
        )
    return ImageTransform(rw / width, rh / height, (rw - NET_WIDTH) // 2, (rh - NET_HEIGHT) // 2, rw, rh)


def apply_transform(image: npt.NDArray[np.uint8], t: ImageTransform) -> npt.NDArray[np.uint8]:
    """Resize (bilinear) and crop an (H, W[, C]) image to 640x448; the result is C-contiguous."""
    if image.shape[1] != t.resized_width or image.shape[0] != t.resized_height:
        image = cv2.resize(image, (t.resized_width, t.resized_height), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(image[t.y0 : t.y0 + NET_HEIGHT, t.x0 : t.x0 + NET_WIDTH])


def intrinsics_layer(k: Intrinsics, downscale: int = LAYER_DOWNSCALE) -> npt.NDArray[np.float32]:
    """(2, H/downscale, W/downscale) float32 layer ``[(x - cx)/fx, (y - cy)/fy]``, bilinear-downscaled."""
    hq, wq = k.height // downscale, k.width // downscale
    centre = (downscale - 1) / 2.0  # full-resolution index at the centre of each low-resolution cell
    xs = (np.arange(wq, dtype=np.float64) * downscale + centre - k.cx) / k.fx
    ys = (np.arange(hq, dtype=np.float64) * downscale + centre - k.cy) / k.fy
    layer = np.empty((2, hq, wq), dtype=np.float32)
    layer[0] = xs[None, :]
    layer[1] = ys[:, None]
    return layer


def intrinsics_layer_full_resolution(k: Intrinsics) -> npt.NDArray[np.float32]:
    """(2, H, W) layer at full resolution (reference for tests and for cropping with the image)."""
    xs = (np.arange(k.width, dtype=np.float64) - k.cx) / k.fx
    ys = (np.arange(k.height, dtype=np.float64) - k.cy) / k.fy
    gx, gy = np.meshgrid(xs, ys)
    return np.stack((gx, gy)).astype(np.float32)


def to_network_tensor_layout(bgr: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
    """(448, 640, 3) uint8 BGR -> (3, 448, 640) float32 in [0, 1] (the published input: BGR / 255)."""
    if bgr.shape != (NET_HEIGHT, NET_WIDTH, 3) or bgr.dtype != np.uint8:
        raise InputError(f"expected a ({NET_HEIGHT}, {NET_WIDTH}, 3) uint8 BGR image, got {bgr.dtype} {bgr.shape}")
    return np.ascontiguousarray(bgr.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)
