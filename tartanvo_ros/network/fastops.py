"""Exact re-formulations of layers that oneDNN runs inefficiently (few output channels), for inference.

A 3x3 convolution (or a 4x4 stride-2 transposed convolution) with only 2 output channels reaches a few
percent of the CPU's peak in oneDNN. Written as one matrix product ``(taps x out, C) @ (C, H*W)`` that
reads the input once, followed by shifted sums of the small per-tap maps, it computes the same values
(up to floating-point summation order) several times faster.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def conv3x3_few_outputs(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, dilation: int = 1) -> torch.Tensor:
    """``F.conv2d(x, weight, bias, padding=dilation, dilation=dilation)`` for a 3x3 kernel."""
    b, c, h, w = x.shape
    o = weight.shape[0]
    taps = torch.matmul(weight.permute(2, 3, 0, 1).reshape(9 * o, c), x.reshape(b, c, h * w))
    p = dilation
    padded = F.pad(taps.reshape(b, 9 * o, h, w), (p, p, p, p)).reshape(b, 3, 3, o, h + 2 * p, w + 2 * p)
    out = bias.view(1, o, 1, 1).expand(b, o, h, w).clone()
    for ky in range(3):
        for kx in range(3):
            out += padded[:, ky, kx, :, ky * p : ky * p + h, kx * p : kx * p + w]
    return out


def conv_transpose4x4s2_few_outputs(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``F.conv_transpose2d(x, weight, bias, stride=2, padding=1)`` for a 4x4 kernel; (B, C, H, W) -> (B, O, 2H, 2W)."""
    b, c, h, w = x.shape
    o = weight.shape[1]
    taps = torch.matmul(weight.permute(2, 3, 1, 0).reshape(16 * o, c), x.reshape(b, c, h * w)).reshape(b, 4, 4, o, h, w)
    # Output row Y = 2 y - 1 + ky; shifted by one so that Y + 1 = 2 y + ky indexes a padded buffer.
    padded = x.new_zeros((b, o, 2 * h + 2, 2 * w + 2))
    for ky in range(4):
        for kx in range(4):
            padded[:, :, ky : ky + 2 * h : 2, kx : kx + 2 * w : 2] += taps[:, ky, kx]
    return padded[:, :, 1 : 2 * h + 1, 1 : 2 * w + 1] + bias.view(1, o, 1, 1)
