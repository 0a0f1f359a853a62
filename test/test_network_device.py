"""The networks stay on their device: no host tensor, copy or sync inside a forward pass (issue #9's GPU path).

No GPU is lent here, so PyTorch's ``meta`` device stands in for CUDA: like CUDA it refuses an operand on the CPU
("Tensor on device cpu is not on the expected device meta"), ``.cpu()``/``.numpy()`` (no data to copy) and
``.item()``. A constant created on the CPU and mixed into the arithmetic, or a host round trip, fails these tests as
it would fail (or stall) on a GPU. Not caught: a host tensor moved to the device explicitly (``.to(device)``, a
blocking copy on a GPU; ``test_cuda.py`` runs under CUDA's sync-debug mode where a GPU is lent). What runs is the path
a GPU gets: the optimised decoder without the CPU-only Winograd convolutions, and the plain port when gradients are
on.
"""
from __future__ import annotations

import pytest
import torch

from tartanvo_ros.bench import _official_model
from tartanvo_ros.network import products, winograd

META = torch.device("meta")


@pytest.fixture(scope="module")
def model_on_meta() -> torch.nn.Module:
    return _official_model(torch.device("cpu"), plain=False).to(META).eval()


def _inputs() -> "tuple[torch.Tensor, torch.Tensor, torch.Tensor]":
    image = torch.empty(1, 3, 448, 640, device=META)
    return image, torch.empty_like(image), torch.empty(1, 2, 112, 160, device=META)


def test_the_streaming_path_runs_on_the_device_without_host_tensors(model_on_meta, monkeypatch) -> None:
    def no_winograd(*args: object, **kwargs: object) -> None:
        raise AssertionError("the Winograd convolutions are the CPU's; a GPU runs cuDNN's")

    monkeypatch.setattr(products, "use_onednn_products", True)  # as on an AMD host: the device still decides
    monkeypatch.setattr(winograd, "conv3x3", no_winograd)
    monkeypatch.setattr(winograd, "transform_input", no_winograd)
    monkeypatch.setattr(products, "batched_product", no_winograd)
    im1, im2, layer = _inputs()
    with torch.inference_mode():
        pyramid1, pyramid2 = model_on_meta.encode(im1), model_on_meta.encode(im2)  # each frame once, as VOSession does
        flow, pose = model_on_meta.forward_features(pyramid1, pyramid2, layer)
        pose_only = model_on_meta.pose_from_flow(flow, layer)
    assert flow.device == pose.device == pose_only.device == META
    assert flow.shape == (1, 2, 112, 160) and pose.shape == pose_only.shape == (1, 6)
    assert all(level.device == META for level in pyramid1)


def test_the_plain_port_runs_on_the_device_with_gradients(model_on_meta) -> None:
    im1, im2, layer = _inputs()
    flow, pose = model_on_meta(im1, im2, layer)
    assert flow.device == pose.device == META and pose.requires_grad
    assert flow.shape == (1, 2, 112, 160) and pose.shape == (1, 6)


def test_a_host_tensor_inside_a_forward_pass_is_caught(model_on_meta, monkeypatch) -> None:
    """The stand-in device does catch what a GPU would: a warp that built its grid on the CPU."""
    from tartanvo_ros.network import pwcnet

    real_warp = pwcnet.warp
    monkeypatch.setattr(pwcnet, "warp", lambda x, flow: real_warp(x, flow) + torch.zeros(x.shape[-1]))
    im1, im2, layer = _inputs()
    with torch.inference_mode(), pytest.raises(RuntimeError, match="device"):
        model_on_meta(im1, im2, layer)
