"""The two-stage TartanVO network: matching (PWC-DC) then pose (VOFlowRes) on flow + intrinsics layer."""
from __future__ import annotations

from typing import Tuple

import torch
import torch.nn as nn

from .pwcnet import PWCDCNet, Pyramid
from .voflowres import VOFlowRes


class VONet(nn.Module):
    """``flow, pose = model(img1, img2, intrinsics_layer)``.

    Shapes: images (B, 3, 448, 640) BGR in [0, 1]; intrinsics layer (B, 2, 112, 160);
    returns flow (B, 2, 112, 160) / ``FLOW_NORM`` and pose (B, 6) / ``POSE_STD``.
    The ``state_dict`` keys are those of the published ``tartanvo_1914.pkl``.
    """

    def __init__(self, pose_width: float = 1.0) -> None:
        super().__init__()
        self.flowNet = PWCDCNet()
        self.flowPoseNet = VOFlowRes(width=pose_width)

    def pose_from_flow(self, flow: torch.Tensor, intrinsics_layer: torch.Tensor) -> torch.Tensor:
        """Pose (B, 6) from normalised flow (B, 2, 112, 160) and intrinsics layer (B, 2, 112, 160)."""
        return self.flowPoseNet(torch.cat((flow, intrinsics_layer), dim=1))

    def forward_pyramids(
        self, pyr1: Pyramid, pyr2: Pyramid, intrinsics_layer: torch.Tensor
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        """Both stages from cached feature pyramids (streaming: each frame encoded once)."""
        flow = self.flowNet.decode(pyr1, pyr2)
        return flow, self.pose_from_flow(flow, intrinsics_layer)

    def forward(
        self, img1: torch.Tensor, img2: torch.Tensor, intrinsics_layer: torch.Tensor
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        flow = self.flowNet(img1, img2)
        return flow, self.pose_from_flow(flow, intrinsics_layer)
