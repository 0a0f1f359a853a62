"""VOFlowRes pose network (TartanVO): a ResNet-style encoder without batch norm and two MLP heads.

Input: (B, 4, 112, 160) = normalised flow (2 channels) + intrinsics layer (2 channels).
Output: (B, 6) = ``[tx, ty, tz, rx, ry, rz]`` divided by ``POSE_STD`` (the network's normalised units).
Layer names match ``flowPoseNet.*`` of the published checkpoint. ``width`` scales every channel count
(1.0 is the published network).
"""
from __future__ import annotations

from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

POSE_STD = (0.13, 0.13, 0.13, 0.013, 0.013, 0.013)
"""Multiply the network's output by this to get translation (direction) and rotation vector (rad)."""

INPUT_HEIGHT, INPUT_WIDTH = 112, 160
_BLOCKS = (3, 4, 6, 7, 3)
_CHANNELS = (64, 128, 128, 256, 256)
_STEM = 32
_FC_SPATIAL = 6  # 2 x 3 cells after five stride-2 stages on 56 x 80


def _conv_relu(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1), nn.ReLU(inplace=True))


def _linear_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cin, cout), nn.ReLU(inplace=True))


class BasicBlock(nn.Module):
    """conv-relu-conv + (downsampled) identity, then ReLU."""

    def __init__(self, cin: int, cout: int, stride: int, downsample: Optional[nn.Module]) -> None:
        super().__init__()
        self.conv1 = _conv_relu(cin, cout, stride)
        self.conv2 = nn.Conv2d(cout, cout, kernel_size=3, stride=1, padding=1)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.conv2(self.conv1(x))
        identity = x if self.downsample is None else self.downsample(x)
        return F.relu(out + identity)


def _scaled(channels: int, width: float) -> int:
    return max(8, int(round(channels * width)))


class VOFlowRes(nn.Module):
    """The pose network. ``width`` = 1.0 reproduces the published layer shapes."""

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
        x = self.firstconv(x)
        for i in range(1, len(_BLOCKS) + 1):
            x = getattr(self, f"layer{i}")(x)
        x = x.flatten(1)
        return torch.cat((self.voflow_trans(x), self.voflow_rot(x)), dim=1)
