"""Exact re-formulations of layers that oneDNN runs inefficiently (few output channels), for inference.

A 3x3 convolution (or a 4x4 stride-2 transposed convolution) with only 2 output channels reaches a few
percent of the CPU's peak in oneDNN. Written as one matrix product ``(taps x out, C) @ (C, H*W)`` that
reads the input once, followed by shifted sums of the small per-tap maps, it computes the same values
(up to floating-point summation order) several times faster. The products are ``products.matmul`` (oneDNN on AMD
CPUs with AVX-512).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .products import matmul


def _per_image(weights: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``weights @ x[i]`` for every image: ``(R, C)`` and ``(B, C, N)`` -> ``(B, R, N)``."""
    if x.shape[0] == 1:
        return matmul(weights, x[0]).unsqueeze(0)
    return torch.stack([matmul(weights, image) for image in x.unbind(0)])


def _sum_3x3_taps(taps: torch.Tensor, bias: torch.Tensor, h: int, w: int, dilation: int) -> torch.Tensor:
    """Sum of the per-tap maps ``taps`` (B, 3, 3, O, H + 2d, W + 2d) (zero-padded by ``d``), shifted: (B, O, H, W)."""
    b, o = taps.shape[0], taps.shape[3]
    p = dilation
    out = bias.view(1, o, 1, 1).expand(b, o, h, w).clone()
    for ky in range(3):
        for kx in range(3):
            out += taps[:, ky, kx, :, ky * p : ky * p + h, kx * p : kx * p + w]
    return out


def _scatter_4x4s2_taps(taps: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """Transposed-convolution output (B, O, 2H, 2W) from the per-tap maps ``taps`` (B, 4, 4, O, H, W) (stride 2, pad 1)."""
    b, o, h, w = taps.shape[0], taps.shape[3], taps.shape[4], taps.shape[5]
    # Output row Y = 2 y - 1 + ky; shifted by one so that Y + 1 = 2 y + ky indexes a padded buffer.
    padded = taps.new_zeros((b, o, 2 * h + 2, 2 * w + 2))
    for ky in range(4):
        for kx in range(4):
            padded[:, :, ky : ky + 2 * h : 2, kx : kx + 2 * w : 2] += taps[:, ky, kx]
    return padded[:, :, 1 : 2 * h + 1, 1 : 2 * w + 1] + bias.view(1, o, 1, 1)


def conv3x3_few_outputs(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, dilation: int = 1) -> torch.Tensor:
    """``F.conv2d(x, weight, bias, padding=dilation, dilation=dilation)`` for a 3x3 kernel."""
    b, c, h, w = x.shape
    o = weight.shape[0]
    taps = _per_image(weight.permute(2, 3, 0, 1).reshape(9 * o, c), x.reshape(b, c, h * w))
    p = dilation
    padded = F.pad(taps.reshape(b, 9 * o, h, w), (p, p, p, p)).reshape(b, 3, 3, o, h + 2 * p, w + 2 * p)
    return _sum_3x3_taps(padded, bias, h, w, p)


def conv3x3_few_outputs_padded(buffer: torch.Tensor, h: int, w: int, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``conv3x3_few_outputs`` of the ``h x w`` map held at offset (1, 1) of a zero-bordered channels-last buffer.

    ``buffer`` is ``(B, Hp, Wp, C)`` with ``Hp >= h + 2``, ``Wp >= w + 2`` and zeros outside the map (as made by
    ``winograd.padded_buffer``); the result is NCHW ``(B, O, h, w)``.
    """
    b, hp, wp, c = buffer.shape
    o = weight.shape[0]
    taps = matmul(buffer.reshape(b * hp * wp, c), weight.permute(2, 3, 0, 1).reshape(9 * o, c).t())
    return _sum_3x3_taps(taps.view(b, hp, wp, 3, 3, o).permute(0, 3, 4, 5, 1, 2), bias, h, w, 1)


def conv_transpose4x4s2_few_outputs(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``F.conv_transpose2d(x, weight, bias, stride=2, padding=1)`` for a 4x4 kernel; (B, C, H, W) -> (B, O, 2H, 2W)."""
    b, c, h, w = x.shape
    o = weight.shape[1]
    taps = _per_image(weight.permute(2, 3, 1, 0).reshape(16 * o, c), x.reshape(b, c, h * w)).reshape(b, 4, 4, o, h, w)
    return _scatter_4x4s2_taps(taps, bias)


def conv_transpose4x4s2_few_outputs_padded(
    buffer: torch.Tensor, h: int, w: int, weight: torch.Tensor, bias: torch.Tensor
) -> torch.Tensor:
    """``conv_transpose4x4s2_few_outputs`` of the ``h x w`` map at offset (1, 1) of a channels-last buffer (B, Hp, Wp, C)."""
    b, hp, wp, c = buffer.shape
    o = weight.shape[1]
    taps = matmul(buffer.reshape(b * hp * wp, c), weight.permute(2, 3, 1, 0).reshape(16 * o, c).t())
    interior = taps.view(b, hp, wp, 4, 4, o)[:, 1 : h + 1, 1 : w + 1]
    return _scatter_4x4s2_taps(interior.permute(0, 3, 4, 5, 1, 2), bias)
