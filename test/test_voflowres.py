"""The pose network's channels-last inference path: same outputs as the default layout, never stale kernels."""
from __future__ import annotations

import pytest
import torch

from tartanvo_ros.network.voflowres import INPUT_HEIGHT, INPUT_WIDTH, VOFlowRes


def _net(width: float, seed: int) -> VOFlowRes:
    torch.manual_seed(seed)
    net = VOFlowRes(width=width).eval()
    with torch.no_grad():  # default init gives near-zero outputs deep in the net; scale up so differences show
        for p in net.parameters():
            p.mul_(1.5)
    return net


def _input(seed: int, batch: int = 1) -> torch.Tensor:
    return torch.randn(batch, 4, INPUT_HEIGHT, INPUT_WIDTH, generator=torch.Generator().manual_seed(seed))


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max())


def _default_layout(net: VOFlowRes, x: torch.Tensor) -> torch.Tensor:
    """The forward with gradients on (the training path: default layout, no cached kernels)."""
    with torch.enable_grad():
        return net(x).detach()


@pytest.mark.parametrize("width,batch", [(0.25, 1), (1.0, 1), (0.25, 3)])
def test_channels_last_inference_equals_the_default_layout(width, batch):
    net, x = _net(width, 0), _input(1, batch)
    with torch.inference_mode():
        fast = net(x)
    assert net._derived, "CPU inference should take the channels-last path"
    reference = _default_layout(net, x)
    assert reference.abs().max() > 1e-3
    assert _rel(fast, reference) < 1e-5


def test_training_path_keeps_the_default_layout_and_no_cache():
    net = _net(0.25, 2).train()
    net(_input(3, 2)).square().sum().backward()
    assert not net._derived
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


def test_cached_kernels_follow_an_optimiser_step():
    net, x = _net(0.25, 4), _input(5)
    with torch.inference_mode():
        net(x)
    net.train()
    net(_input(6, 2)).square().sum().backward()
    torch.optim.SGD(net.parameters(), lr=0.5).step()  # in-place update: the version counters move
    net.eval()
    with torch.inference_mode():
        fast = net(x)
    assert _rel(fast, _default_layout(net, x)) < 1e-5


def test_cached_kernels_follow_weights_loaded_in_inference_mode():
    """Inference tensors have no version counter: loading a state dict clears the cache instead."""
    x = _input(7)
    with torch.inference_mode():
        net = VOFlowRes(width=0.25).eval()
        before = net(x)
        net.load_state_dict(_net(0.25, 8).state_dict())
        fast = net(x)
    reference = _net(0.25, 8)
    assert _rel(fast, _default_layout(reference, x)) < 1e-5
    assert _rel(fast, before) > 1e-3


@pytest.mark.parametrize("update", ["foreach_adam", "data_copy"])
def test_cached_kernels_follow_updates_that_bypass_the_version_counter(update):
    """foreach/fused optimiser steps and ``p.data.copy_`` leave the version counter: the eval() switch clears the cache."""
    net, x = _net(0.25, 9), _input(10)
    with torch.inference_mode():
        net(x)
    net.train()
    if update == "foreach_adam":
        net(_input(11, 2)).square().sum().backward()
        torch.optim.Adam(net.parameters(), lr=0.05, foreach=True).step()
    else:
        for p, q in zip(net.parameters(), _net(0.25, 12).parameters()):
            p.data.copy_(q.data)
    net.eval()
    with torch.inference_mode():
        fast = net(x)
    assert _rel(fast, _default_layout(net, x)) < 1e-5
