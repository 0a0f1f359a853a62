"""VOFlowRes pose network (TartanVO): a ResNet-style encoder without batch norm and two MLP heads.

Input: (B, 4, 112, 160) = normalised flow (2 channels) + intrinsics layer (2 channels).
Output: (B, 6) = ``[tx, ty, tz, rx, ry, rz]`` divided by ``POSE_STD`` (the network's normalised units).
Layer names match ``flowPoseNet.*`` of the published checkpoint. ``width`` scales every channel count
(1.0 is the published network).
"""
from __future__ import annotations

from typing import Callable, Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from .derived import DerivedWeights

POSE_STD = (0.13, 0.13, 0.13, 0.013, 0.013, 0.013)
"""Multiply the network's output by this to get translation (direction) and rotation vector (rad)."""

INPUT_HEIGHT, INPUT_WIDTH = 112, 160
_BLOCKS = (3, 4, 6, 7, 3)
_CHANNELS = (64, 128, 128, 256, 256)
_STEM = 32
_FC_SPATIAL = 6  # 2 x 3 cells after five stride-2 stages on 56 x 80


def _conv_relu(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1), nn.ReLU(inplace=True))


ConvFn = Callable[[nn.Conv2d, torch.Tensor], torch.Tensor]
"""How a block applies one of its convolutions: ``fn(conv, x)``."""


def _conv(conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """``conv(x)`` without ``nn.Module.__call__`` (a few us a call; this network makes ~150 calls on small maps)."""
    return F.conv2d(x, conv.weight, conv.bias, conv.stride, conv.padding)


def _linear_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cin, cout), nn.ReLU(inplace=True))


class BasicBlock(nn.Module):
    """conv-relu-conv + (downsampled) identity, then ReLU."""

    def __init__(self, cin: int, cout: int, stride: int, downsample: Optional[nn.Module]) -> None:
        super().__init__()
        self.conv1 = _conv_relu(cin, cout, stride)
        self.conv2 = nn.Conv2d(cout, cout, kernel_size=3, stride=1, padding=1)
        self.downsample = downsample

    def forward(self, x: torch.Tensor, conv: ConvFn = _conv) -> torch.Tensor:
        out = conv(self.conv2, conv(self.conv1[0], x).relu_())
        identity = x if self.downsample is None else conv(self.downsample, x)
        return out.add_(identity).relu_()


def _scaled(channels: int, width: float) -> int:
    return max(8, int(round(channels * width)))


class VOFlowRes(DerivedWeights):
    """The pose network. ``width`` = 1.0 reproduces the published layer shapes.

    CPU inference (gradients off) runs channels-last, with channels-last copies of the kernels kept (``derived``):
    PyTorch's convolutions are faster that way on these small maps (width 0.25: 3.1-3.4 against 4.1-4.4 ms a pair on one
    core, docs/speed_history.md). Training keeps the default layout (torch 2.13's CPU backward crashed on this network
    channels-last).
    """

    def __init__(self, width: float = 1.0, in_channels: int = 4) -> None:
        super().__init__()
        if not 0.0 < width <= 4.0:
            raise ValueError(f"pose-net width must be in (0, 4], got {width}")
        self.width = width
        stem = _scaled(_STEM, width)
        self.firstconv = nn.Sequential(
            _conv_relu(in_channels, stem, 2), _conv_relu(stem, stem, 1), _conv_relu(stem, stem, 1)
        )
        cin = stem
        for i, (blocks, cout) in enumerate(zip(_BLOCKS, _CHANNELS), start=1):
            cout = _scaled(cout, width)
            setattr(self, f"layer{i}", self._make_layer(cin, cout, blocks))
            cin = cout
        fc_in = cin * _FC_SPATIAL
        self.voflow_trans = nn.Sequential(_linear_relu(fc_in, 128), _linear_relu(128, 32), nn.Linear(32, 3))
        self.voflow_rot = nn.Sequential(_linear_relu(fc_in, 128), _linear_relu(128, 32), nn.Linear(32, 3))

    def _conv_channels_last(self, conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
        weight = self.derived(conv, conv.weight, lambda w: w.contiguous(memory_format=torch.channels_last))
        return F.conv2d(x, weight, conv.bias, conv.stride, conv.padding)

    @staticmethod
    def _make_layer(cin: int, cout: int, blocks: int) -> nn.Sequential:
        downsample = nn.Conv2d(cin, cout, kernel_size=1, stride=2)
        layers = [BasicBlock(cin, cout, 2, downsample)]
        layers += [BasicBlock(cout, cout, 1, None) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 4, 112, 160) -> (B, 6) normalised ``[t, r]``."""
        if x.dim() != 4 or tuple(x.shape[1:]) != (self.firstconv[0][0].in_channels, INPUT_HEIGHT, INPUT_WIDTH):
            raise ValueError(
                f"VOFlowRes needs (B, {self.firstconv[0][0].in_channels}, {INPUT_HEIGHT}, {INPUT_WIDTH}), got {tuple(x.shape)}"
            )
        conv: ConvFn = _conv
        if x.device.type == "cpu" and not torch.is_grad_enabled():
            x, conv = x.contiguous(memory_format=torch.channels_last), self._conv_channels_last
        for conv_relu in self.firstconv:
            x = conv(conv_relu[0], x).relu_()
        for i in range(1, len(_BLOCKS) + 1):
            for block in getattr(self, f"layer{i}"):
                x = block.forward(x, conv)  # forward, not __call__: see _conv
        x = x.flatten(1)
        return torch.cat((self.voflow_trans(x), self.voflow_rot(x)), dim=1)
