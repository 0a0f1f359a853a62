"""Shared pytest fixtures and path setup."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

torch.set_num_threads(2)


@pytest.fixture(scope="session")
def golden_model():
    """The two-stage network with the reference's deterministic weights, in eval mode."""
    from golden import deterministic_state_dict

    from tartanvo_ros.network import VONet

    model = VONet()
    model.load_state_dict(deterministic_state_dict())
    return model.eval()


@pytest.fixture(scope="session")
def golden_inputs():
    """The reference's two test images (the second shifted by (3, 1) px) and intrinsics layer, batched."""
    from golden import golden_image, golden_intrinsics_layer

    return (
        torch.from_numpy(golden_image(0, 0))[None],
        torch.from_numpy(golden_image(3, 1))[None],
        torch.from_numpy(golden_intrinsics_layer())[None],
    )
