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
CORRELATION_TILE = 16
"""Columns per tile of the matmul-based correlation (a speed setting; results do not depend on it). Each tile's
product also computes ``2d`` columns that are thrown away, so small tiles waste less: 16 made a pair of the official
network 1.04-1.06x faster than 32 in lock step on a 2-core AMD EPYC, and equal to 8 (docs/speed_history.md, session 15)."""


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


def correlation(
    f1: torch.Tensor, f2: torch.Tensor, max_displacement: int = MAX_DISPLACEMENT, tile: int = CORRELATION_TILE
) -> torch.Tensor:
    """Matmul-based correlation: banded tile products, no Python loop over displacements.

    For every row offset ``dy`` and every tile of ``tile`` columns, one small matrix product
    ``f1_tile (tile x C) @ f2_window^T (C x (tile + 2d))`` gives all horizontal offsets at once; the
    ``2d+1`` diagonals of each product are the correlation values. All tiles and row offsets go through
    a single batched ``matmul`` (about ``(tile + 2d) / (2d + 1)`` times the minimal multiply count, in
    exchange for GEMM efficiency).
    """
    _check(f1, f2)
    d = max_displacement
    k = 2 * d + 1
    b, c, h, w = f1.shape
    n_tiles = -(-w // tile)
    wt = n_tiles * tile
    a = F.pad(f1, (0, wt - w)).permute(0, 2, 3, 1).reshape(b, h, n_tiles, tile, c)
    f2p = F.pad(f2, (d, d + wt - w, d, d)).permute(0, 2, 3, 1).contiguous()  # (B, H+2d, Wt+2d, C)
    s = f2p.stride()
    # windows[b, i, y, t] = f2p[b, y + i, t*tile : t*tile + tile + 2d, :]  (overlapping strided view)
    windows = f2p.as_strided((b, k, h, n_tiles, tile + 2 * d, c), (s[0], s[1], s[1], tile * s[2], s[2], s[3]))
    scores = torch.matmul(a.unsqueeze(1), windows.transpose(-1, -2)).contiguous()  # (B, k, H, T, tile, tile+2d)
    st = scores.stride()
    # band[..., x, j] = scores[..., x, x + j]: the displacement dx = j - d of column x
    band = scores.as_strided((b, k, h, n_tiles, tile, k), (st[0], st[1], st[2], st[3], st[4] + st[5], st[5]))
    out = band.reshape(b, k, h, wt, k)[:, :, :, :w, :]
    return out.permute(0, 1, 4, 2, 3).reshape(b, k * k, h, w) / c
