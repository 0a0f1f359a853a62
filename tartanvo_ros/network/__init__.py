"""TartanVO networks in pure PyTorch (no CUDA extension, no cupy)."""
from .correlation import correlation, correlation_reference
from .matching import DISMatcher
from .pwcnet import FLOW_NORM, PWCDCNet
from .voflowres import POSE_STD, VOFlowRes
from .vonet import VONet

__all__ = [
    "FLOW_NORM",
    "POSE_STD",
    "DISMatcher",
    "PWCDCNet",
    "VOFlowRes",
    "VONet",
    "correlation",
    "correlation_reference",
]
