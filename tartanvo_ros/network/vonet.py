"""The two-stage TartanVO network: matching (PWC-DC or DIS) then pose (VOFlowRes) on flow + intrinsics layer."""
from __future__ import annotations

from typing import Any, Optional, Tuple

import torch
import torch.nn as nn

from .pwcnet import PWCDCNet
from .voflowres import VOFlowRes


class VONet(nn.Module):
    """``flow, pose = model(img1, img2, intrinsics_layer)``.

    Shapes: images (B, 3, 448, 640) BGR in [0, 1]; intrinsics layer (B, 2, 112, 160);
    returns flow (B, 2, 112, 160) / ``FLOW_NORM`` and pose (B, 6) / ``POSE_STD``.
    With the default PWC-DC matcher the ``state_dict`` keys are those of the published
    ``tartanvo_1914.pkl``; a parameter-free matcher (DIS) contributes no keys.
    """

    def __init__(self, matcher: Optional[nn.Module] = None, pose_width: float = 1.0) -> None:
        super().__init__()
        self.flowNet = PWCDCNet() if matcher is None else matcher
        self.flowPoseNet = VOFlowRes(width=pose_width)

    def encode(self, image: torch.Tensor) -> Any:
        """Per-frame features of the matcher (feature pyramid, or grayscale images for DIS)."""
        return self.flowNet.encode(image)

    def pose_from_flow(self, flow: torch.Tensor, intrinsics_layer: torch.Tensor) -> torch.Tensor:
        """Pose (B, 6) from normalised flow (B, 2, 112, 160) and intrinsics layer (B, 2, 112, 160).

        The flow is moved to the intrinsics layer's device (a CPU matcher such as DIS in front of a pose
        network on CUDA); with a network matcher both already live there and nothing is copied.
        """
        flow = flow.to(device=intrinsics_layer.device, dtype=intrinsics_layer.dtype)
        return self.flowPoseNet(torch.cat((flow, intrinsics_layer), dim=1))

    def forward_features(self, feats1: Any, feats2: Any, intrinsics_layer: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """Both stages from cached per-frame features (streaming: each frame encoded once)."""
        flow = self.flowNet.decode(feats1, feats2)
        return flow, self.pose_from_flow(flow, intrinsics_layer)

    def forward(
        self, img1: torch.Tensor, img2: torch.Tensor, intrinsics_layer: torch.Tensor
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        return self.forward_features(self.encode(img1), self.encode(img2), intrinsics_layer)
