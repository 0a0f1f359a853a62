"""PWC-DC optical-flow network (Sun et al., CVPR 2018) with the layer names of the TartanVO release.

The module layout (attribute names, order, shapes) matches ``flowNet.*`` of ``tartanvo_1914.pkl``
exactly, so the published weights load unchanged. The forward pass is split into ``encode`` (the
per-image feature pyramid) and ``decode`` (correlation + coarse-to-fine estimation) so a streaming
caller can encode each frame once and reuse its pyramid for the next pair.

``decode`` has two implementations of the same function: the plain port (``fast=False``: the authors'
sequence of ``torch.cat`` and layers) and the optimised one used by default for inference (``fast=True``:
each densely connected block is one preallocated buffer that every convolution reads a contiguous
channel slice of and writes its output into, so nothing is concatenated; LeakyReLU in place; the
2-channel flow/feature predictors as single matrix products, see ``fastops``). For fp32 inference on the
CPU (gradients off, no autocast) the dense blocks of levels 2-3 and the context network's first layer, ~73 % of
the FLOPs, run as Winograd F(4x4, 3x3) convolutions in channels-last buffers (``winograd``): 4x fewer
multiplications, ~1e-5 relative rounding error; the context network's other layers (~16 %) as oneDNN's direct
convolutions on the channels-last map or as Winograd ones too (``DIRECT_DILATED_CONTEXT``). With gradients enabled
``decode`` always runs the plain port (the optimised one writes into buffers that autograd has saved for the
backward pass).

Output: flow at 1/4 of the input resolution, in the network's normalised units (pixels of the
full-resolution input divided by ``FLOW_NORM``).
"""
from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from .correlation import MAX_DISPLACEMENT, correlation
from . import products, winograd
from .derived import DerivedWeights
from .fastops import (
    conv3x3_few_outputs,
    conv3x3_few_outputs_padded,
    conv_transpose4x4s2_few_outputs,
    conv_transpose4x4s2_few_outputs_padded,
)

FLOW_NORM = 20.0
"""Flow of the published network is in pixels of the 640x448 input divided by this."""

Pyramid = List[torch.Tensor]
"""Feature pyramid ``[c1, ..., c6]`` of one image, strides 2..64."""

CorrelationFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

_ENCODER_CHANNELS = (16, 32, 64, 96, 128, 196)
_DENSE_CHANNELS = (128, 128, 96, 64, 32)
WINOGRAD_LEVELS = (2, 3)
"""Levels whose dense blocks (and, at level 2, the context network's first layer) run as Winograd convolutions on
the CPU.

Coarser levels are too small for the transforms to pay off (level 4 is ~3 % of the FLOPs)."""
DIRECT_DILATED_CONTEXT = products.use_onednn_products
"""Whether the context network's ``dc_conv2..6`` run as oneDNN's direct convolutions on the channels-last map (True) or
as Winograd convolutions, the dilated ones on interleaved sub-images (False), in the CPU's Winograd path.

On the AMD EPYC host of sessions 12-15 (AVX-512; oneDNN's direct convolution at ~420 GFLOP/s) the direct ones took
0.3-0.9x the Winograd ones' time per layer, a pair 1.01-1.07x less in lock step (docs/speed_history.md, session 15). The
Winograd ones were part of the measured gain on the Intel host of sessions 1-11 and were not compared on AVX2 CPUs,
where compute-bound direct convolutions lose more than the memory-bound transforms; so the direct ones are chosen with
the same CPU test as ``products.use_onednn_products`` (AMD with AVX-512). A module-level switch, also for tests."""
# Upsampled flow from level l+1 is in units of flow_norm / 4 at 1/4 resolution; scale to level l pixels.
_WARP_SCALE = {5: 0.625, 4: 1.25, 3: 2.5, 2: 5.0}


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=dilation, dilation=dilation, bias=True),
        nn.LeakyReLU(0.1),
    )


def _predict_flow(cin: int) -> nn.Conv2d:
    return nn.Conv2d(cin, 2, kernel_size=3, stride=1, padding=1, bias=True)


def _deconv(cin: int, cout: int) -> nn.ConvTranspose2d:
    return nn.ConvTranspose2d(cin, cout, kernel_size=4, stride=2, padding=1, bias=True)


def warp(x: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Backward-warp ``x`` (B, C, H, W) by ``flow`` (B, 2, H, W) in pixels of x; zero where sampling leaves the image.

    Same rule as the published network: bilinear ``grid_sample`` with ``align_corners=True`` and a
    validity mask thresholded at 0.9999. The sample positions and the sampling are at least fp32 (under bf16
    autocast too: bf16 cannot resolve sub-pixel positions beyond x = 128); the result has ``x``'s dtype.
    """
    b, _, h, w = x.shape
    dtype = torch.promote_types(x.dtype, torch.float32)
    ys, xs = torch.meshgrid(
        torch.arange(h, device=x.device, dtype=dtype), torch.arange(w, device=x.device, dtype=dtype), indexing="ij"
    )
    flow = flow.to(dtype)
    gx = 2.0 * (xs + flow[:, 0]) / max(w - 1, 1) - 1.0
    gy = 2.0 * (ys + flow[:, 1]) / max(h - 1, 1) - 1.0
    grid = torch.stack((gx, gy), dim=3)
    out = F.grid_sample(x.to(dtype), grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    ones = torch.ones((b, 1, h, w), device=x.device, dtype=dtype)
    mask = F.grid_sample(ones, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return (out * (mask >= 0.9999).to(dtype)).to(x.dtype)


class PWCDCNet(DerivedWeights):
    """PWC-DC matching network; ``forward(im1, im2)`` with (B, 3, H, W) inputs, H and W multiples of 64."""

    def __init__(
        self, md: int = MAX_DISPLACEMENT, correlation_fn: CorrelationFn = correlation, fast: bool = True, winograd: bool = True
    ) -> None:
        super().__init__()
        self.correlation_fn = correlation_fn
        self.fast = fast
        self.winograd = winograd
        """Let the optimised decoder use Winograd convolutions where it can (fp32 CPU inference)."""
        c = _ENCODER_CHANNELS
        self.conv1a = _conv(3, c[0], stride=2)
        self.conv1aa = _conv(c[0], c[0])
        self.conv1b = _conv(c[0], c[0])
        self.conv2a = _conv(c[0], c[1], stride=2)
        self.conv2aa = _conv(c[1], c[1])
        self.conv2b = _conv(c[1], c[1])
        self.conv3a = _conv(c[1], c[2], stride=2)
        self.conv3aa = _conv(c[2], c[2])
        self.conv3b = _conv(c[2], c[2])
        self.conv4a = _conv(c[2], c[3], stride=2)
        self.conv4aa = _conv(c[3], c[3])
        self.conv4b = _conv(c[3], c[3])
        self.conv5a = _conv(c[3], c[4], stride=2)
        self.conv5aa = _conv(c[4], c[4])
        self.conv5b = _conv(c[4], c[4])
        self.conv6aa = _conv(c[4], c[5], stride=2)
        self.conv6a = _conv(c[5], c[5])
        self.conv6b = _conv(c[5], c[5])
        self.leakyRELU = nn.LeakyReLU(0.1)

        nd = (2 * md + 1) ** 2
        dd = [sum(_DENSE_CHANNELS[: i + 1]) for i in range(len(_DENSE_CHANNELS))]
        # Decoder input width per level: cost volume (+ image features, upsampled flow and features).
        inputs = {6: nd, 5: nd + c[4] + 4, 4: nd + c[3] + 4, 3: nd + c[2] + 4, 2: nd + c[1] + 4}
        for level in (6, 5, 4, 3, 2):
            od = inputs[level]
            for i, cout in enumerate(_DENSE_CHANNELS):
                setattr(self, f"conv{level}_{i}", _conv(od + (dd[i - 1] if i else 0), cout))
            setattr(self, f"predict_flow{level}", _predict_flow(od + dd[-1]))
            setattr(self, f"deconv{level}", _deconv(2, 2))
            if level > 2:
                setattr(self, f"upfeat{level}", _deconv(od + dd[-1], 2))

        od = inputs[2] + dd[-1]
        self.dc_conv1 = _conv(od, 128, dilation=1)
        self.dc_conv2 = _conv(128, 128, dilation=2)
        self.dc_conv3 = _conv(128, 128, dilation=4)
        self.dc_conv4 = _conv(128, 96, dilation=8)
        self.dc_conv5 = _conv(96, 64, dilation=16)
        self.dc_conv6 = _conv(64, 32, dilation=1)
        self.dc_conv7 = _predict_flow(32)

    def encode(self, image: torch.Tensor) -> Pyramid:
        """Feature pyramid of one batch of images (B, 3, H, W), BGR in [0, 1]."""
        if image.dim() != 4 or image.shape[1] != 3 or image.shape[2] % 64 or image.shape[3] % 64:
            raise ValueError(f"PWC-Net needs (B, 3, H, W) with H, W multiples of 64, got {tuple(image.shape)}")
        pyramid: Pyramid = []
        x = image
        for level in range(1, 7):
            first = "conv6aa" if level == 6 else f"conv{level}a"
            second = "conv6a" if level == 6 else f"conv{level}aa"
            x = getattr(self, f"conv{level}b")(getattr(self, second)(getattr(self, first)(x)))
            pyramid.append(x)
        return pyramid

    def _dense_block(self, level: int, x: torch.Tensor) -> torch.Tensor:
        for i in range(len(_DENSE_CHANNELS)):
            x = torch.cat((getattr(self, f"conv{level}_{i}")(x), x), 1)
        return x

    def decode(self, pyr1: Pyramid, pyr2: Pyramid) -> torch.Tensor:
        """Flow (B, 2, H/4, W/4) from image 1 to image 2, normalised by ``FLOW_NORM`` (the plain port when gradients
        are enabled, whatever ``fast`` says)."""
        if self.fast and not torch.is_grad_enabled():
            return self._decode_fast(pyr1, pyr2)
        return self._decode_plain(pyr1, pyr2)

    def _decode_plain(self, pyr1: Pyramid, pyr2: Pyramid) -> torch.Tensor:
        corr = self.leakyRELU(self.correlation_fn(pyr1[5], pyr2[5]))
        x = self._dense_block(6, corr)
        flow = self.predict_flow6(x)
        up_flow = self.deconv6(flow)
        up_feat = self.upfeat6(x)
        for level in (5, 4, 3, 2):
            f1, f2 = pyr1[level - 1], pyr2[level - 1]
            warped = warp(f2, up_flow * _WARP_SCALE[level])
            corr = self.leakyRELU(self.correlation_fn(f1, warped))
            x = self._dense_block(level, torch.cat((corr, f1, up_flow, up_feat), 1))
            flow = getattr(self, f"predict_flow{level}")(x)
            if level > 2:
                up_flow = getattr(self, f"deconv{level}")(flow)
                up_feat = getattr(self, f"upfeat{level}")(x)
        x = self.dc_conv4(self.dc_conv3(self.dc_conv2(self.dc_conv1(x))))
        return flow + self.dc_conv7(self.dc_conv6(self.dc_conv5(x)))

    def _dense_block_fast(self, level: int, parts: List[torch.Tensor]) -> torch.Tensor:
        """The dense block of ``level`` on ``cat(parts)``, written into one buffer (same result as ``_dense_block``)."""
        first = parts[0]
        b, _, h, w = first.shape
        width_in = sum(p.shape[1] for p in parts)
        total = width_in + sum(_DENSE_CHANNELS)
        buf = first.new_empty((b, total, h, w))
        start = total - width_in
        offset = start
        for part in parts:
            buf[:, offset : offset + part.shape[1]] = part
            offset += part.shape[1]
        for i, cout in enumerate(_DENSE_CHANNELS):
            conv = getattr(self, f"conv{level}_{i}")[0]
            out = F.conv2d(buf[:, start:], conv.weight, conv.bias, padding=1)
            start -= cout
            F.leaky_relu(out, 0.1, inplace=True)
            buf[:, start : start + cout] = out
        return buf

    def _use_winograd(self, x: torch.Tensor) -> bool:
        """Winograd convolutions: enabled, fp32 on the CPU, gradients off, no autocast."""
        return (
            self.winograd
            and x.device.type == "cpu"
            and x.dtype == torch.float32
            and not torch.is_grad_enabled()
            and not torch.is_autocast_enabled("cpu")
        )

    def _winograd_weight(self, name: str) -> Tuple[torch.Tensor, torch.Tensor]:
        """Transformed kernels and bias of the 3x3 convolution ``name`` (cached while its weights are unchanged)."""
        conv = getattr(self, name)[0]
        return self.derived(name, conv.weight, winograd.transform_weight), conv.bias

    def _dense_block_winograd(
        self, level: int, parts: List[torch.Tensor], transform_all: bool
    ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        """The dense block of ``level`` on ``cat(parts)`` as Winograd convolutions (same result as ``_dense_block``).

        Returns the block's output as a zero-bordered channels-last buffer ``(B, Hp, Wp, C)`` and, when
        ``transform_all``, its transformed windows ``(36, P, C)`` (the context network's input at level 2).
        """
        first = parts[0]
        b, _, h, w = first.shape
        th, tw = winograd.tiles(h), winograd.tiles(w)
        width_in = sum(p.shape[1] for p in parts)
        total = width_in + sum(_DENSE_CHANNELS)
        buf = winograd.padded_buffer(b, h, w, total, first)
        transformed = first.new_empty((winograd.WINDOW**2, b * th * tw, total))
        start = total - width_in
        offset = start
        for part in parts:
            buf[:, 1 : h + 1, 1 : w + 1, offset : offset + part.shape[1]] = part.permute(0, 2, 3, 1)
            offset += part.shape[1]
        winograd.transform_input(buf[..., start:], transformed[..., start:])
        for i, cout in enumerate(_DENSE_CHANNELS):
            kernels, bias = self._winograd_weight(f"conv{level}_{i}")
            product_maps = products.batched_product(transformed[..., start:], kernels)
            start -= cout
            out = buf[:, 1 : h + 1, 1 : w + 1, start : start + cout]
            winograd.transform_output(product_maps, bias, out)
            F.leaky_relu(out, 0.1, inplace=True)
            if transform_all or i + 1 < len(_DENSE_CHANNELS):
                winograd.transform_input(buf[..., start : start + cout], transformed[..., start : start + cout])
        return buf, (transformed if transform_all else None)

    def _context_winograd(self, buf: torch.Tensor, transformed: torch.Tensor, h: int, w: int) -> torch.Tensor:
        """``dc_conv1..6`` on the level-2 block output, NCHW result.

        ``dc_conv1`` is a Winograd convolution on the block's transformed windows (it needs no transform of its own);
        ``dc_conv2..6`` are oneDNN's direct convolutions on the channels-last map or Winograd ones
        (``DIRECT_DILATED_CONTEXT``)."""
        b = buf.shape[0]
        kernels, bias = self._winograd_weight("dc_conv1")
        x = buf.new_empty((b, h, w, kernels.shape[2]))
        winograd.transform_output(products.batched_product(transformed, kernels), bias, x)
        F.leaky_relu(x, 0.1, inplace=True)
        if DIRECT_DILATED_CONTEXT:
            x = x.permute(0, 3, 1, 2)  # NCHW view of channels-last memory: oneDNN keeps that format layer to layer
            for i in range(2, 7):
                x = self._leaky_conv(f"dc_conv{i}", x)
            return x.contiguous()
        for i in range(2, 7):
            kernels, bias = self._winograd_weight(f"dc_conv{i}")
            dilation = getattr(self, f"dc_conv{i}")[0].dilation[0]
            x = F.leaky_relu(winograd.conv3x3(x, kernels, bias, dilation), 0.1, inplace=True)
        return x.permute(0, 3, 1, 2).contiguous()

    def _leaky_conv(self, name: str, x: torch.Tensor) -> torch.Tensor:
        conv = getattr(self, name)[0]
        return F.leaky_relu(conv(x), 0.1, inplace=True)

    def _decode_fast(self, pyr1: Pyramid, pyr2: Pyramid) -> torch.Tensor:
        corr = F.leaky_relu(self.correlation_fn(pyr1[5], pyr2[5]), 0.1, inplace=True)
        x = self._dense_block_fast(6, [corr])
        flow = conv3x3_few_outputs(x, self.predict_flow6.weight, self.predict_flow6.bias)
        up_flow = self.deconv6(flow)
        up_feat = conv_transpose4x4s2_few_outputs(x, self.upfeat6.weight, self.upfeat6.bias)
        for level in (5, 4, 3, 2):
            f1, f2 = pyr1[level - 1], pyr2[level - 1]
            warped = warp(f2, up_flow * _WARP_SCALE[level])
            corr = F.leaky_relu(self.correlation_fn(f1, warped), 0.1, inplace=True)
            parts = [corr, f1, up_flow, up_feat]
            predict = getattr(self, f"predict_flow{level}")
            upfeat = getattr(self, f"upfeat{level}", None)
            h, w = corr.shape[2:]
            if level in WINOGRAD_LEVELS and self._use_winograd(corr):
                # x stays a zero-bordered channels-last buffer: no NCHW copy of the block output.
                buf, transformed = self._dense_block_winograd(level, parts, transform_all=level == 2)
                flow = conv3x3_few_outputs_padded(buf, h, w, predict.weight, predict.bias)
                if upfeat is not None:
                    up_feat = conv_transpose4x4s2_few_outputs_padded(buf, h, w, upfeat.weight, upfeat.bias)
            else:
                x, transformed = self._dense_block_fast(level, parts), None
                flow = conv3x3_few_outputs(x, predict.weight, predict.bias)
                if upfeat is not None:
                    up_feat = conv_transpose4x4s2_few_outputs(x, upfeat.weight, upfeat.bias)
            if level > 2:
                up_flow = getattr(self, f"deconv{level}")(flow)
        if transformed is not None:
            x = self._context_winograd(buf, transformed, h, w)
        else:
            for i in range(1, 7):
                x = self._leaky_conv(f"dc_conv{i}", x)
        return flow + conv3x3_few_outputs(x, self.dc_conv7.weight, self.dc_conv7.bias)

    def forward(self, im1: torch.Tensor, im2: torch.Tensor) -> torch.Tensor:
        """Flow from ``im1`` to ``im2``; both (B, 3, H, W), BGR in [0, 1]."""
        return self.decode(self.encode(im1), self.encode(im2))
