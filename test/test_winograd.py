"""Winograd F(4x4, 3x3) convolutions and the matching network's Winograd path, against torch's direct ones."""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from tartanvo_ros.bench import init_he_normal_
from tartanvo_ros.network import PWCDCNet, products, pwcnet, winograd
from tartanvo_ros.network.fastops import conv3x3_few_outputs_padded, conv_transpose4x4s2_few_outputs_padded


def _rel(actual: torch.Tensor, expected: torch.Tensor) -> float:
    return float((actual - expected).abs().max() / expected.abs().max())


def test_one_dimensional_transforms_compute_a_valid_correlation_exactly():
    """A^T [(G g) * (B^T d)] is the 4 outputs of correlating a 6-sample window with a 3-tap kernel."""
    gen = torch.Generator().manual_seed(0)
    d = torch.randn(6, generator=gen, dtype=torch.float64)
    g = torch.randn(3, generator=gen, dtype=torch.float64)
    expected = torch.stack([(d[i : i + 3] * g).sum() for i in range(4)])
    actual = winograd._AT @ ((winograd._G @ g) * (winograd._BT @ d))
    torch.testing.assert_close(actual, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("onednn", [True, False], ids=["onednn-products", "torch-products"])
@pytest.mark.parametrize(
    ("shape", "dilation"),
    [((1, 5, 8, 12), 1), ((2, 7, 9, 13), 1), ((1, 3, 1, 1), 1), ((2, 6, 16, 24), 2), ((1, 4, 16, 32), 4), ((1, 3, 14, 20), 2)],
    ids=["tiles", "ragged-batched", "one-pixel", "dilated-2", "dilated-4", "dilated-ragged"],
)
def test_conv3x3_equals_conv2d(shape, dilation, onednn: bool, monkeypatch: pytest.MonkeyPatch):
    if onednn and products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", onednn)
    gen = torch.Generator().manual_seed(1)
    b, c, h, w = shape
    x = torch.randn(b, c, h, w, generator=gen, dtype=torch.float64).permute(0, 2, 3, 1)  # channels-last view
    weight = torch.randn(11, c, 3, 3, generator=gen, dtype=torch.float64)
    bias = torch.randn(11, generator=gen, dtype=torch.float64)
    expected = F.conv2d(x.permute(0, 3, 1, 2), weight, bias, padding=dilation, dilation=dilation).permute(0, 2, 3, 1)
    # float64 (torch's products): exact up to rounding; float32: the rounding error stays ~1e-5 of the output range.
    actual = winograd.conv3x3(x, winograd.transform_weight(weight), bias, dilation)
    torch.testing.assert_close(actual, expected, rtol=0, atol=1e-10)
    actual32 = winograd.conv3x3(x.float(), winograd.transform_weight(weight.float()), bias.float(), dilation)
    assert _rel(actual32.double(), expected) < 1e-4


def test_conv3x3_rejects_what_it_cannot_compute():
    with pytest.raises(ValueError, match="3x3"):
        winograd.transform_weight(torch.zeros(4, 2, 5, 5))
    with pytest.raises(ValueError, match="sub-images"):
        winograd.conv3x3(torch.zeros(1, 9, 8, 2), winograd.transform_weight(torch.zeros(3, 2, 3, 3)), torch.zeros(3), 2)


def test_transform_input_step_size_does_not_change_results():
    gen = torch.Generator().manual_seed(2)
    buffer = winograd.padded_buffer(2, 10, 14, 5, torch.empty(0))
    buffer[:, 1:11, 1:15] = torch.randn(2, 10, 14, 5, generator=gen)
    out = [torch.empty(36, 2 * 3 * 4, 5) for _ in range(3)]
    for rows, o in zip((1, 2, 3), out):
        winograd.transform_input(buffer, o, rows_per_step=rows)
    assert torch.equal(out[0], out[1]) and torch.equal(out[0], out[2])


@pytest.mark.parametrize("onednn", [True, False], ids=["onednn-products", "torch-products"])
def test_few_output_convolutions_on_padded_buffers_equal_torch(onednn: bool, monkeypatch: pytest.MonkeyPatch):
    if onednn and products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", onednn)
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(2, 37, 9, 13, generator=gen)
    buffer = winograd.padded_buffer(2, 9, 13, 37, x)
    buffer[:, 1:10, 1:14] = x.permute(0, 2, 3, 1)
    w, b = torch.randn(2, 37, 3, 3, generator=gen), torch.randn(2, generator=gen)
    torch.testing.assert_close(
        conv3x3_few_outputs_padded(buffer, 9, 13, w, b), F.conv2d(x, w, b, padding=1), rtol=1e-4, atol=1e-4
    )
    wt = torch.randn(37, 2, 4, 4, generator=gen)
    torch.testing.assert_close(
        conv_transpose4x4s2_few_outputs_padded(buffer, 9, 13, wt, b),
        F.conv_transpose2d(x, wt, b, stride=2, padding=1),
        rtol=1e-4,
        atol=1e-4,
    )


def _random_net(seed: int) -> PWCDCNet:
    torch.manual_seed(seed)
    net = PWCDCNet().eval()
    init_he_normal_(net)
    return net


def _decode(net: PWCDCNet, im1: torch.Tensor, im2: torch.Tensor, winograd: bool) -> torch.Tensor:
    net.winograd = winograd
    with torch.inference_mode():
        return net.decode(net.encode(im1), net.encode(im2))


def _dirty_interiors(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``padded_buffer`` fill the interior it leaves to its caller with NaN, as reused memory may hold anything
    (in the test process large buffers come zeroed from the kernel): a caller that leaves part of it unwritten
    then fails the comparison."""
    plain = winograd.padded_buffer

    def dirty(batch: int, height: int, width: int, channels: int, like: torch.Tensor) -> torch.Tensor:
        buffer = plain(batch, height, width, channels, like)
        buffer[:, 1 : height + 1, 1 : width + 1] = float("nan")
        return buffer

    monkeypatch.setattr(winograd, "padded_buffer", dirty)


@pytest.mark.parametrize("direct_context", [True, False], ids=["direct-context", "winograd-context"])
@pytest.mark.parametrize("onednn", [True, False], ids=["onednn-products", "torch-products"])
def test_winograd_decoder_equals_the_direct_one(onednn: bool, direct_context: bool, monkeypatch: pytest.MonkeyPatch):
    """Levels 2-3 dense blocks and the context network's first layer (and, unless ``DIRECT_DILATED_CONTEXT``, its
    other layers) as Winograd convolutions, batched, within 1e-4 relative of the direct decoder, with the products
    through oneDNN or through torch's, in buffers whose interiors start as NaN."""
    if onednn and products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", onednn)
    monkeypatch.setattr(pwcnet, "DIRECT_DILATED_CONTEXT", direct_context)
    _dirty_interiors(monkeypatch)
    net = _random_net(4)
    gen = torch.Generator().manual_seed(5)
    im1 = torch.rand(2, 3, 128, 192, generator=gen)
    im2 = torch.roll(im1, shifts=(3, -5), dims=(2, 3))
    direct = _decode(net, im1, im2, False)
    fast = _decode(net, im1, im2, True)
    assert _rel(fast, direct) < 1e-4


def test_transformed_kernels_follow_new_weights():
    """The cached Winograd kernels are recomputed when the weights change (no stale weights after loading)."""
    net = _random_net(6)
    im1 = torch.rand(1, 3, 64, 128, generator=torch.Generator().manual_seed(7))
    im2 = im1.flip(3)
    _decode(net, im1, im2, True)
    net.load_state_dict(_random_net(8).state_dict())
    fast = _decode(net, im1, im2, True)
    direct = _decode(net, im1, im2, False)
    assert _rel(fast, direct) < 1e-4


def test_winograd_is_only_used_for_fp32_cpu_inference():
    net = PWCDCNet()
    x = torch.zeros(1)
    assert pwcnet.WINOGRAD_LEVELS == (2, 3)
    with torch.inference_mode():
        assert net._use_winograd(x)
        net.winograd = False
        assert not net._use_winograd(x)
        net.winograd = True
        assert not net._use_winograd(x.double())
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert not net._use_winograd(x)
    assert not net._use_winograd(x)  # gradients on: training uses the direct convolutions


def test_transformed_kernels_follow_weights_loaded_in_inference_mode():
    """Inference tensors have no version counter: loading a state dict clears the cache instead."""
    im1 = torch.rand(1, 3, 64, 128, generator=torch.Generator().manual_seed(9))
    im2 = im1.flip(2)
    with torch.inference_mode():
        net = PWCDCNet().eval()
        net.decode(net.encode(im1), net.encode(im2))
        net.load_state_dict(_random_net(10).state_dict())
        fast = net.decode(net.encode(im1), net.encode(im2))
    net.winograd = False
    with torch.inference_mode():
        direct = net.decode(net.encode(im1), net.encode(im2))
    assert _rel(fast, direct) < 1e-4


def test_default_decoder_can_be_trained_through():
    """With gradients on, ``decode`` of a default (``fast=True``) network runs the plain port: backward works."""
    net = _random_net(6).train()
    gen = torch.Generator().manual_seed(7)
    im1 = torch.rand(1, 3, 64, 128, generator=gen)
    im2 = torch.roll(im1, shifts=(1, 2), dims=(2, 3))
    assert net.fast
    net.decode(net.encode(im1), net.encode(im2)).square().mean().backward()
    grad = net.conv2_0[0].weight.grad
    assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0


def test_padded_buffer_zeroes_everything_outside_the_map():
    """The interior is left for the caller; the border and the rows and columns past the map must be zero even in
    memory that held other values (here: a ``like`` whose new tensors are all NaN)."""

    class DirtyMemory:
        def new_empty(self, shape: "tuple[int, ...]") -> torch.Tensor:
            return torch.full(shape, float("nan"))

    buffer = winograd.padded_buffer(2, 9, 13, 3, DirtyMemory())  # type: ignore[arg-type]
    assert buffer.shape == (2, 14, 18, 3)
    outside = torch.ones(buffer.shape, dtype=torch.bool)
    outside[:, 1:10, 1:14] = False
    assert torch.equal(buffer[outside], torch.zeros(int(outside.sum())))
    assert torch.isnan(buffer[:, 1:10, 1:14]).all()
