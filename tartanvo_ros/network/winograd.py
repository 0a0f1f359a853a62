"""Winograd F(4x4, 3x3) convolutions for fp32 CPU inference (Lavin & Gray, CVPR 2016).

A 3x3 convolution computed tile by tile: every 6x6 input window (stride 4) is transformed by ``B^T d B``,
the transformed maps are multiplied by the transformed kernels ``G g G^T`` as 36 independent matrix products
(one per window position), and ``A^T m A`` turns each product back into a 4x4 output tile. That is 36
multiply-adds per output tile and input channel instead of 144: 4x fewer than the direct convolution, in
exchange for the transforms (memory-bound) and a larger rounding error (~1e-5 relative in fp32 instead of
~3e-7; pinned against ``F.conv2d`` in the tests).

Layout: feature maps are channels-last (``(B, H, W, C)``) in a zero-bordered buffer ``(B, Hp, Wp, C)`` with
``Hp = 4 * ceil(H / 4) + 2`` (one zero row above, the rest below), so the 6x6 windows are strided views whose
channel runs are contiguous; transformed maps are ``(36, P, C)`` with ``P = B * tiles``, so a convolution
reading channels ``[c0, c1)`` of a densely connected block is one batched product on a column slice (no
concatenation; oneDNN copies the strided slice before its products, ``torch.bmm`` reads it in place).

The 36 products are ``products.batched_product`` and the transforms' products ``products.matmul``: torch's (MKL), or on
AMD CPUs with AVX-512 oneDNN's (MKL runs AVX2 code there).

Only the matching network's CPU path uses this (``PWCDCNet`` with ``fast=True``, gradients off, no autocast):
oneDNN has no Winograd kernels for these CPUs, while cuDNN picks its own on a GPU, and in bf16 the transforms'
rounding error would be too large.
"""
from __future__ import annotations

import torch

from .products import batched_product, matmul

TILE = 4
"""Output tile side of F(4x4, 3x3)."""
WINDOW = TILE + 2
"""Input window side (tile + kernel - 1)."""

# Transform matrices for the interpolation points 0, 1, -1, 2, -2 and infinity (Lavin & Gray, eq. 8 ff.).
_BT = torch.tensor(
    [
        [4, 0, -5, 0, 1, 0],
        [0, -4, -4, 1, 1, 0],
        [0, 4, -4, -1, 1, 0],
        [0, -2, -1, 2, 1, 0],
        [0, 2, -1, -2, 1, 0],
        [0, 4, 0, -5, 0, 1],
    ],
    dtype=torch.float64,
)
_G = torch.tensor(
    [
        [1 / 4, 0, 0],
        [-1 / 6, -1 / 6, -1 / 6],
        [-1 / 6, 1 / 6, -1 / 6],
        [1 / 24, 1 / 12, 1 / 6],
        [1 / 24, -1 / 12, 1 / 6],
        [0, 0, 1],
    ],
    dtype=torch.float64,
)
_AT = torch.tensor(
    [[1, 1, 1, 1, 1, 0], [0, 1, -1, 2, -2, 0], [0, 1, 1, 4, 4, 0], [0, 1, -1, 8, -8, 1]], dtype=torch.float64
)
# Two-dimensional transforms as single matrices over the flattened (row, column) window positions.
_INPUT_TRANSFORM = torch.kron(_BT, _BT)  # (36, 36)
_OUTPUT_TRANSFORM = torch.kron(_AT, _AT)  # (16, 36)
_KERNEL_TRANSFORM = torch.kron(_G, _G)  # (36, 9)


def tiles(size: int) -> int:
    """Number of 4-pixel output tiles covering ``size`` pixels."""
    return -(-size // TILE)


def padded_buffer(batch: int, height: int, width: int, channels: int, like: torch.Tensor) -> torch.Tensor:
    """Channels-last buffer ``(B, 4*ceil(H/4) + 2, 4*ceil(W/4) + 2, C)`` for an ``H x W`` map at offset (1, 1).

    Everything outside the map is zero; the ``H x W`` interior is left uninitialised, for the caller to write in full
    (zeroing the whole buffer cost ~7 ms a pair at level 2, which the interior's writes then overwrite).
    """
    buffer = like.new_empty((batch, TILE * tiles(height) + 2, TILE * tiles(width) + 2, channels))
    buffer[:, 0].zero_()
    buffer[:, height + 1 :].zero_()
    buffer[:, 1 : height + 1, 0].zero_()
    buffer[:, 1 : height + 1, width + 1 :].zero_()
    return buffer


def transform_weight(weight: torch.Tensor) -> torch.Tensor:
    """Kernels ``(K, C, 3, 3)`` as the transformed ``(36, C, K)`` matrices ``G g G^T`` (computed in float64).

    The result is the transposed view of a contiguous ``(36, K, C)`` tensor: ``torch.bmm`` takes it as MKL's
    transposed operand (as fast as a contiguous one on session 12's AMD EPYC; not compared on Intel CPUs), and oneDNN's
    product (``products.batched_product``) takes each ``(K, C)`` matrix without a copy."""
    if weight.dim() != 4 or weight.shape[2:] != (3, 3):
        raise ValueError(f"Winograd F(4x4, 3x3) needs (K, C, 3, 3) kernels, got {tuple(weight.shape)}")
    k, c = weight.shape[:2]
    g = _KERNEL_TRANSFORM.to(weight.device)
    u = g @ weight.detach().to(torch.float64).reshape(k * c, 9).T  # (36, K*C)
    return u.to(weight.dtype).reshape(36, k, c).transpose(1, 2)


def transform_input(buffer: torch.Tensor, out: torch.Tensor, rows_per_step: int = 2) -> None:
    """Transformed windows ``B^T d B`` of a zero-bordered channels-last map ``(B, Hp, Wp, C)`` into ``out`` (36, P, C).

    ``buffer`` may be a channel slice of a wider buffer and ``out`` a channel slice of a wider transformed map.
    Computed ``rows_per_step`` tile rows at a time, so that the windows and their transform stay in cache
    (a speed setting; the result does not depend on it).
    """
    b, hp, wp, c = buffer.shape
    th, tw = (hp - 2) // TILE, (wp - 2) // TILE
    s = buffer.stride()
    if s[3] != 1:
        raise ValueError("transform_input needs channels-last runs (stride 1 along C)")
    windows = buffer.as_strided((WINDOW, WINDOW, b, th, tw, c), (s[1], s[2], s[0], TILE * s[1], TILE * s[2], 1))
    transform = _INPUT_TRANSFORM.to(buffer)
    out_tiles = out.view(WINDOW * WINDOW, b, th, tw, c)
    for a0 in range(0, th, rows_per_step):
        a1 = min(th, a0 + rows_per_step)
        transformed = matmul(transform, windows[:, :, :, a0:a1].reshape(WINDOW * WINDOW, -1))
        out_tiles[:, :, a0:a1].copy_(transformed.view(WINDOW * WINDOW, b, a1 - a0, tw, c))


def transform_output(products: torch.Tensor, bias: torch.Tensor, out: torch.Tensor) -> None:
    """Output tiles ``A^T m A`` of the products ``(36, P, K)`` plus ``bias``, written into ``out`` (*lead, H, W, K).

    ``out`` may be any strided view (a channel slice of a buffer's interior, a permuted sub-image view);
    ``P = prod(lead) * ceil(H/4) * ceil(W/4)``, tiles beyond ``H x W`` are dropped.
    """
    *lead, h, w, k = out.shape
    th, tw = tiles(h), tiles(w)
    y = matmul(_OUTPUT_TRANSFORM.to(products), products.reshape(WINDOW * WINDOW, -1))
    n = len(lead)
    # (u, v, *lead, ty, tx, K) -> (*lead, ty, u, tx, v, K): output pixel (4 ty + u, 4 tx + v).
    y = y.view(TILE, TILE, *lead, th, tw, k).permute(*range(2, n + 2), n + 2, 0, n + 3, 1, n + 4)
    if h == TILE * th and w == TILE * tw:
        torch.add(y, bias, out=out.unflatten(n, (th, TILE)).unflatten(n + 2, (tw, TILE)))
    else:
        out.copy_(y.reshape(*lead, TILE * th, TILE * tw, k)[..., :h, :w, :] + bias)


def conv3x3(x: torch.Tensor, weight_t: torch.Tensor, bias: torch.Tensor, dilation: int = 1) -> torch.Tensor:
    """``F.conv2d(x, w, bias, padding=dilation, dilation=dilation)`` on a channels-last map ``(B, H, W, C)``.

    ``weight_t`` is ``transform_weight(w)``. A dilated convolution is the undilated one on each of the
    ``dilation**2`` interleaved sub-images, which are batched; ``H`` and ``W`` must then be multiples of ``dilation``.
    Returns a contiguous ``(B, H, W, K)`` map without activation.
    """
    b, h, w, c = x.shape
    d = dilation
    if h % d or w % d:
        raise ValueError(f"a {h}x{w} map cannot be split into {d}x{d} sub-images for a dilated Winograd convolution")
    sh, sw = h // d, w // d
    buffer = padded_buffer(b * d * d, sh, sw, c, x)
    # Sub-image (ry, rx) holds pixels (d * sy + ry, d * sx + rx); d = 1 is the map itself.
    buffer.view(b, d, d, *buffer.shape[1:])[:, :, :, 1 : sh + 1, 1 : sw + 1] = x.reshape(b, sh, d, sw, d, c).permute(
        0, 2, 4, 1, 3, 5
    )
    th, tw = tiles(sh), tiles(sw)
    transformed = x.new_empty((WINDOW * WINDOW, b * d * d * th * tw, c))
    transform_input(buffer, transformed)
    k = weight_t.shape[2]
    out = x.new_empty((b, h, w, k))
    transform_output(batched_product(transformed, weight_t), bias, out.view(b, sh, d, sw, d, k).permute(0, 2, 4, 1, 3, 5))
    return out
