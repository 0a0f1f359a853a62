"""Cost-volume correlation of PWC-Net, in pure PyTorch (CPU and CUDA, batched).

Convention (the published model's): max displacement ``d = 4``, ``(2d+1)^2 = 81`` output channels;
channel ``(dy + d) * (2d+1) + (dx + d)`` holds ``mean_c f1[c, y, x] * f2[c, y + dy, x + dx]``, with
``f2`` taken as zero outside the image. No activation is applied here (PWC-Net follows it with
LeakyReLU(0.1)).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

MAX_DISPLACEMENT = 4


def _check(f1: torch.Tensor, f2: torch.Tensor) -> None:
    if f1.dim() != 4 or f1.shape != f2.shape:
        raise ValueError(
            f"correlation needs two (B, C, H, W) tensors of equal shape, got {tuple(f1.shape)} and {tuple(f2.shape)}"
        )


def correlation_reference(f1: torch.Tensor, f2: torch.Tensor, max_displacement: int = MAX_DISPLACEMENT) -> torch.Tensor:
    """Straightforward correlation: one product per displacement (the 'plain port', used as the oracle)."""
    _check(f1, f2)
    d = max_displacement
    _, c, h, w = f1.shape
    f2p = F.pad(f2, (d, d, d, d))
    out = []
    for dy in range(-d, d + 1):
        for dx in range(-d, d + 1):
            shifted = f2p[:, :, d + dy : d + dy + h, d + dx : d + dx + w]
            out.append((f1 * shifted).sum(dim=1))
    return torch.stack(out, dim=1) / c


def correlation(f1: torch.Tensor, f2: torch.Tensor, max_displacement: int = MAX_DISPLACEMENT) -> torch.Tensor:
    """Vectorised correlation: every displacement in one contraction, no Python loop.

    ``f2`` is padded once and unfolded along x and y into ``(2d+1)^2`` windows (a strided view), and
    the channel reduction for all 81 displacements is a single ``einsum``.
    """
    _check(f1, f2)
    d = max_displacement
    k = 2 * d + 1
    b, c, h, w = f1.shape
    f2p = F.pad(f2, (d, d, d, d))  # (B, C, H+2d, W+2d)
    # windows[b, c, y, x, j, i] = f2p[b, c, y + i, x + j]
    windows = f2p.unfold(3, k, 1).unfold(2, k, 1)  # (B, C, H, W, k, k)
    out = torch.einsum("bchw,bchwji->bijhw", f1, windows)
    return out.reshape(b, k * k, h, w) / c
