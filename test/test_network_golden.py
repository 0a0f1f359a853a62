"""Golden equivalence with the authors' network code (vectors of ../shared/reference, outputs in test/data)."""
from __future__ import annotations

import json

import pytest
import torch
from golden import (
    LAYOUT_FILE,
    REL_TOL,
    golden_corr_inputs,
    golden_outputs,
    golden_posenet_input,
    rel_error,
)

from tartanvo_ros.network import VONet, correlation, correlation_reference, products, pwcnet
from tartanvo_ros.network.pwcnet import warp


def test_state_dict_layout_matches_the_release_exactly():
    expected = json.loads(LAYOUT_FILE.read_text())["tensors"]
    state = VONet().state_dict()
    assert len(state) == len(expected) == 248
    assert [(k, list(v.shape), str(v.dtype).replace("torch.", "")) for k, v in state.items()] == [
        (e["key"], e["shape"], e["dtype"]) for e in expected
    ]


def test_parameter_counts_match_the_release():
    counts = json.loads(LAYOUT_FILE.read_text())["parameter_counts"]
    model = VONet()
    assert sum(p.numel() for p in model.flowNet.parameters()) == counts["flowNet"]
    assert sum(p.numel() for p in model.flowPoseNet.parameters()) == counts["flowPoseNet"]


@pytest.mark.parametrize("fn", [correlation, correlation_reference], ids=["vectorised", "reference"])
def test_correlation_golden(fn):
    first, second = golden_corr_inputs()
    out = fn(torch.from_numpy(first), torch.from_numpy(second)).numpy()
    assert out.shape == (1, 81, 6, 7)
    assert rel_error(out, golden_outputs()["corr_out"]) < REL_TOL


def test_correlation_channel_order_and_zero_padding():
    """Channel (dy+4)*9 + (dx+4) is f1(y, x) . f2(y+dy, x+dx) / C, zero outside the image."""
    f1 = torch.zeros(1, 2, 5, 6)
    f2 = torch.zeros(1, 2, 5, 6)
    f1[0, :, 2, 3] = torch.tensor([1.0, 2.0])
    f2[0, :, 3, 1] = torch.tensor([3.0, 5.0])  # dy = +1, dx = -2 from (2, 3)
    out = correlation(f1, f2)
    channel = (1 + 4) * 9 + (-2 + 4)
    assert out[0, channel, 2, 3].item() == pytest.approx((1 * 3 + 2 * 5) / 2)
    assert torch.count_nonzero(out).item() == 1
    edge = correlation(torch.ones(1, 1, 3, 3), torch.ones(1, 1, 3, 3))
    assert edge[0, 0, 0, 0].item() == 0.0  # (dy, dx) = (-4, -4) leaves the image
    assert edge[0, 40, 0, 0].item() == 1.0  # centre channel


def test_vectorised_correlation_equals_reference_batched():
    gen = torch.Generator().manual_seed(0)
    f1 = torch.randn(3, 16, 14, 20, generator=gen)
    f2 = torch.randn(3, 16, 14, 20, generator=gen)
    torch.testing.assert_close(correlation(f1, f2), correlation_reference(f1, f2), rtol=1e-4, atol=1e-6)


def test_posenet_golden(golden_model):
    with torch.inference_mode():
        out = golden_model.flowPoseNet(torch.from_numpy(golden_posenet_input())).numpy()
    assert rel_error(out, golden_outputs()["posenet_out"]) < REL_TOL


@pytest.mark.parametrize(
    "fast, onednn",
    [(True, True), (True, False), (False, False)],
    ids=["optimised-decoder-onednn-products", "optimised-decoder-torch-products", "plain-decoder"],
)
def test_full_network_golden(golden_model, golden_inputs, fast, onednn, monkeypatch):
    """Every path we ship reproduces the golden outputs: the optimised decoder as on AMD CPUs with AVX-512 (products
    through oneDNN, the context network's dilated layers direct) and as elsewhere (torch's products, Winograd context
    layers), and the plain decoder."""
    if onednn and products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", onednn)
    monkeypatch.setattr(pwcnet, "DIRECT_DILATED_CONTEXT", onednn)
    golden_model.flowNet.fast = fast
    try:
        with torch.inference_mode():
            flow, pose = golden_model(*golden_inputs)
    finally:
        golden_model.flowNet.fast = True
    expected = golden_outputs()
    assert flow.shape == (1, 2, 112, 160) and pose.shape == (1, 6)
    assert rel_error(flow.numpy(), expected["flow"]) < REL_TOL
    assert rel_error(pose.numpy(), expected["pose"]) < REL_TOL


def test_streaming_features_and_plain_correlation_give_the_same_outputs(golden_model, golden_inputs):
    """Optimised paths (cached pyramids, vectorised correlation) vs the plain port, within 1e-4 relative."""
    im1, im2, layer = golden_inputs
    with torch.inference_mode():
        flow_fast, pose_fast = golden_model.forward_features(golden_model.encode(im1), golden_model.encode(im2), layer)
        golden_model.flowNet.correlation_fn = correlation_reference
        golden_model.flowNet.fast = False
        try:
            flow_plain, pose_plain = golden_model(im1, im2, layer)
        finally:
            golden_model.flowNet.correlation_fn = correlation
            golden_model.flowNet.fast = True
    assert rel_error(flow_fast.numpy(), flow_plain.numpy()) < 1e-4
    assert rel_error(pose_fast.numpy(), pose_plain.numpy()) < 1e-4


def test_batched_forward_equals_single(golden_model):
    torch.manual_seed(0)
    im = torch.rand(2, 3, 128, 192)
    with torch.inference_mode():
        both = golden_model.flowNet(im, im.flip(3))
        single = golden_model.flowNet(im[1:], im[1:].flip(3))
    torch.testing.assert_close(both[1:], single, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("onednn", [True, False], ids=["onednn-products", "torch-products"])
@pytest.mark.parametrize("batch", [1, 2])
@pytest.mark.parametrize("dilation", [1, 4])
def test_few_output_convolutions_equal_torch(dilation: int, batch: int, onednn: bool, monkeypatch: pytest.MonkeyPatch):
    from tartanvo_ros.network.fastops import conv3x3_few_outputs, conv_transpose4x4s2_few_outputs

    if onednn and products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", onednn)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(batch, 37, 9, 13, generator=gen)
    w = torch.randn(2, 37, 3, 3, generator=gen)
    b = torch.randn(2, generator=gen)
    expected = torch.nn.functional.conv2d(x, w, b, padding=dilation, dilation=dilation)
    torch.testing.assert_close(conv3x3_few_outputs(x, w, b, dilation), expected, rtol=1e-4, atol=1e-4)
    wt = torch.randn(37, 2, 4, 4, generator=gen)
    expected_t = torch.nn.functional.conv_transpose2d(x, wt, b, stride=2, padding=1)
    torch.testing.assert_close(conv_transpose4x4s2_few_outputs(x, wt, b), expected_t, rtol=1e-4, atol=1e-4)


def test_correlation_tile_size_does_not_change_results():
    gen = torch.Generator().manual_seed(2)
    f1, f2 = torch.randn(1, 8, 7, 45, generator=gen), torch.randn(1, 8, 7, 45, generator=gen)
    torch.testing.assert_close(correlation(f1, f2, tile=8), correlation(f1, f2, tile=64), rtol=1e-5, atol=1e-6)


def test_warp_zero_flow_is_identity_and_outside_is_zero():
    x = torch.arange(12.0).reshape(1, 1, 3, 4)
    torch.testing.assert_close(warp(x, torch.zeros(1, 2, 3, 4)), x)
    shifted = warp(x, torch.full((1, 2, 3, 4), 0.0).index_fill_(1, torch.tensor([0]), 1.0))
    assert torch.all(shifted[0, 0, :, 3] == 0)  # sampling beyond the right edge is masked
    torch.testing.assert_close(shifted[0, 0, :, :3], x[0, 0, :, 1:])


def test_pwcnet_rejects_sizes_that_are_not_multiples_of_64():
    with pytest.raises(ValueError, match="multiples of 64"):
        VONet().flowNet.encode(torch.zeros(1, 3, 100, 128))


def test_posenet_width_option_scales_channels():
    from tartanvo_ros.network import VOFlowRes

    half = VOFlowRes(width=0.5)
    assert half.layer5[0].conv2.out_channels == 128
    assert half(torch.zeros(2, 4, 112, 160)).shape == (2, 6)
    with pytest.raises(ValueError, match="width"):
        VOFlowRes(width=0.0)


def test_bf16_matching_deviates_from_the_golden_flow_by_the_measured_amount(golden_model, golden_inputs):
    """precision='bf16' (autocast around the matcher, as VOSession does): README records 0.19 px median EPE here."""
    im1, im2, layer = golden_inputs
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        flow = golden_model.flowNet.decode(golden_model.encode(im1), golden_model.encode(im2)).float()
    assert flow.dtype == torch.float32
    expected = torch.from_numpy(golden_outputs()["flow"])
    epe_px = ((flow - expected) * 20.0).norm(dim=1)
    assert 0.0 < float(epe_px.median()) < 0.5  # bf16 does change the result, by well under a pixel
    with torch.inference_mode():
        pose = golden_model.pose_from_flow(flow, layer).numpy()
    assert rel_error(pose, golden_outputs()["pose"]) < 0.02


def test_onnx_runtime_parts_reproduce_the_golden_outputs(golden_model, golden_inputs):
    """inference_backend 'onnxruntime' (encoder and pose network exported, decoder in torch): the golden flow and pose."""
    from tartanvo_ros.network.onnx_backend import OnnxEncoder, OnnxPoseNet, onnxruntime_available

    if not onnxruntime_available():
        pytest.skip("onnxruntime / onnx not installed")
    im1, im2, layer = golden_inputs
    encoder = OnnxEncoder(golden_model.flowNet, 448, 640, threads=1)
    with torch.inference_mode():
        flow = golden_model.flowNet.decode(encoder(im1), encoder(im2))
    pose = OnnxPoseNet(golden_model.flowPoseNet, threads=1)(torch.cat((flow, layer), dim=1).numpy())
    expected = golden_outputs()
    assert rel_error(flow.numpy(), expected["flow"]) < REL_TOL
    assert rel_error(pose, expected["pose"]) < REL_TOL
    with torch.inference_mode():
        flow_torch, pose_torch = golden_model(im1, im2, layer)
    assert rel_error(flow.numpy(), flow_torch.numpy()) < 1e-4
    assert rel_error(pose, pose_torch.numpy()) < 1e-4
