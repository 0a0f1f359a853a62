"""The optional ONNX Runtime backend (pose network, PWC-Net encoder): the torch networks' outputs (1e-4 relative),
chosen as configured."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tartanvo_ros.bench import init_he_normal_
from tartanvo_ros.checkpoint import ModelMetadata, build_model
from tartanvo_ros.errors import InputError
from tartanvo_ros.network import VOFlowRes
from tartanvo_ros.network import onnx_backend
from tartanvo_ros.network.onnx_backend import BackendError, OnnxEncoder, OnnxPoseNet, onnxruntime_available
from tartanvo_ros.pipeline import PipelineConfig, VOSession
from tartanvo_ros.preprocess import Intrinsics

K752 = Intrinsics(458.654, 457.296, 367.215, 248.375, 752, 480)
needs_ort = pytest.mark.skipif(not onnxruntime_available(), reason="onnxruntime / onnx not installed")


def _net(width: float) -> VOFlowRes:
    torch.manual_seed(0)
    net = VOFlowRes(width).eval()
    init_he_normal_(net)  # activations of realistic size all the way to the heads (default init fades them)
    return net


@needs_ort
@pytest.mark.parametrize("width", [1.0, 0.25])
def test_onnx_runtime_gives_the_torch_networks_output(width):
    """Every width, a batch of two (dynamic batch axis), against the torch network within 1e-4 relative."""
    net = _net(width)
    x = torch.randn(2, 4, 112, 160, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        expected = net(x).numpy()
    got = OnnxPoseNet(net, threads=1)(x.numpy())
    assert got.shape == (2, 6) and got.dtype == np.float32
    assert np.abs(expected).max() > 1e-2  # a meaningful comparison, not two near-zero outputs
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4 * np.abs(expected).max())


@needs_ort
def test_runner_checks_its_input_and_follows_changes_of_the_weights():
    net = _net(0.25)
    runner = OnnxPoseNet(net, threads=1)
    with pytest.raises(ValueError, match=r"needs \(B, 4, 112, 160\) float32, got float64"):
        runner(np.zeros((1, 4, 112, 160)))
    with pytest.raises(ValueError, match="got float32 \\(1, 2, 112, 160\\)"):
        runner(np.zeros((1, 2, 112, 160), np.float32))
    x = np.random.default_rng(0).standard_normal((1, 4, 112, 160)).astype(np.float32)
    before = runner(x)
    with torch.no_grad():
        net.voflow_trans[2].bias.add_(1.0)  # in place, as an optimiser step
    after = runner(x)
    with torch.inference_mode():
        expected = net(torch.from_numpy(x)).numpy()
    assert np.abs(after - before).max() > 0.5  # re-exported: the new weights, not the snapshot
    np.testing.assert_allclose(after, expected, rtol=0, atol=1e-4 * np.abs(expected).max())
    net.load_state_dict(_net(0.25).state_dict())  # loaded: a fresh copy of the same weights as at first
    np.testing.assert_allclose(runner(x), before, rtol=0, atol=1e-4 * np.abs(before).max())
    with pytest.raises(BackendError, match="at least one thread"):
        OnnxPoseNet(net, threads=0)


@pytest.fixture(scope="module")
def random_model():
    torch.manual_seed(0)
    model = build_model(ModelMetadata(matcher="dis", pose_width=0.25))
    init_he_normal_(model.flowPoseNet)
    model.metadata = ModelMetadata(matcher="dis", pose_width=0.25)
    return model


def textured(seed: int) -> np.ndarray:
    """A smooth random 752x480 gray texture (DIS finds its flow)."""
    import cv2

    small = np.random.default_rng(seed).integers(0, 256, (60, 94), dtype=np.uint8)
    return cv2.resize(small, (752, 480), interpolation=cv2.INTER_CUBIC)


def _motions(session: VOSession, frames: int = 4) -> np.ndarray:
    img = textured(3)
    out = []
    for i in range(frames):
        estimate = session.process(np.roll(img, 2 * i, axis=1), i * 50_000_000, K752)
        if estimate is not None:
            out.append(np.concatenate((estimate.T_prev_curr[:3].ravel(), [estimate.translation_norm_raw])))
    return np.array(out)


@needs_ort
@pytest.mark.parametrize("motion", ["network", "refined"])
def test_session_motions_match_between_backends(random_model, motion):
    on_ort = VOSession(random_model, PipelineConfig(motion=motion, inference_backend="onnxruntime"))
    on_torch = VOSession(random_model, PipelineConfig(motion=motion, inference_backend="torch"))
    assert (on_ort.inference_backend, on_torch.inference_backend) == ("onnxruntime", "torch")
    got, expected = _motions(on_ort), _motions(on_torch)
    assert got.shape == expected.shape == (3, 13)
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)


def test_auto_picks_onnx_runtime_when_installed_and_torch_otherwise(random_model, monkeypatch):
    expected = "onnxruntime" if onnxruntime_available() else "torch"
    assert VOSession(random_model).inference_backend == expected
    monkeypatch.setattr(onnx_backend, "onnxruntime_available", lambda: False)
    assert VOSession(random_model, PipelineConfig(inference_backend="auto")).inference_backend == "torch"
    with pytest.raises(InputError, match=r"needs the onnxruntime and onnx packages: pip install 'tartanvo_ros\[onnx\]'"):
        VOSession(random_model, PipelineConfig(inference_backend="onnxruntime"))


def test_an_unusable_onnx_runtime_falls_back_to_torch_under_auto_and_is_a_specific_error_when_asked_for(
    random_model, monkeypatch, caplog
):
    """Installed but broken (the shared library fails to load, an export fails): never a bare exception at start-up."""
    def broken(*args, **kwargs):
        raise ImportError("libonnxruntime.so: cannot open shared object file")

    monkeypatch.setattr(onnx_backend, "onnxruntime_available", lambda: True)
    monkeypatch.setattr("tartanvo_ros.pipeline.OnnxPoseNet", broken)
    with caplog.at_level("WARNING", logger="tartanvo_ros.pipeline"):
        assert VOSession(random_model).inference_backend == "torch"
    assert "ONNX Runtime is installed but unusable (ImportError: libonnxruntime.so" in caplog.text
    with pytest.raises(InputError, match=r"inference_backend 'onnxruntime' failed to start \(ImportError: libonnxruntime"):
        VOSession(random_model, PipelineConfig(inference_backend="onnxruntime"))


def test_unknown_backend_is_refused():
    with pytest.raises(InputError, match=r"inference_backend must be one of \('auto', 'torch', 'onnxruntime'\), got 'tensorrt'"):
        PipelineConfig(inference_backend="tensorrt")


@needs_ort
def test_session_with_onnx_runtime_rejects_a_non_finite_flow_like_torch(random_model):
    """The backend changes nothing of the stage's checks: a NaN flow is still an InputError."""
    session = VOSession(random_model, PipelineConfig(inference_backend="onnxruntime", motion="network"))
    img = textured(1)
    session.process(img, 0, K752)
    pair = session.match(np.roll(img, 2, axis=1), 50_000_000, K752)
    assert pair is not None
    pair.flow_px[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="non-finite flow"):
        session.estimate(pair)


@needs_ort
def test_encoder_on_onnx_runtime_gives_the_torch_pyramid(golden_model):
    image = torch.rand(1, 3, 448, 640, generator=torch.Generator().manual_seed(2))
    with torch.inference_mode():
        expected = golden_model.flowNet.encode(image)
    got = OnnxEncoder(golden_model.flowNet, 448, 640, threads=1)(image)
    assert [tuple(g.shape) for g in got] == [tuple(e.shape) for e in expected]
    for g, e in zip(got, expected):
        assert g.dtype == torch.float32
        assert float((g - e).abs().max() / e.abs().max()) < 1e-4


@needs_ort
def test_encoder_follows_a_weight_change_made_while_it_runs_under_inference_mode():
    """As a session encodes (under inference mode): the re-export happens there too and gives the new pyramid."""
    from tartanvo_ros.network import VONet

    torch.manual_seed(0)
    matcher = VONet().eval().flowNet
    image = torch.rand(1, 3, 448, 640, generator=torch.Generator().manual_seed(3))
    with torch.inference_mode():
        encoder = OnnxEncoder(matcher, 448, 640, threads=1)
        before = encoder(image)[0]
        with torch.inference_mode(False), torch.no_grad():
            matcher.conv1a[0].weight.mul_(2.0)
        after, expected = encoder(image)[0], matcher.encode(image)[0]
    assert float((after - before).abs().max()) > 1e-2
    assert float((after - expected).abs().max() / expected.abs().max()) < 1e-4


@needs_ort
def test_network_matcher_session_uses_onnx_runtime_for_encoder_and_pose_with_the_torch_results(golden_model):
    """PWC-Net through VOSession: the ONNX Runtime encoder and pose network against torch, flow and motion alike."""
    golden_model.metadata = ModelMetadata(matcher="network", pose_width=1.0)
    try:
        k = Intrinsics(320.0, 320.0, 319.5, 223.5, 640, 448)
        images = [np.ascontiguousarray(np.roll(cv2_texture(5), 4 * i, axis=1)) for i in range(2)]
        results = {}
        for backend in ("onnxruntime", "torch"):
            session = VOSession(golden_model, PipelineConfig(motion="network", inference_backend=backend))
            assert session.inference_backend == backend
            assert (session._onnx_encoder is not None) == (backend == "onnxruntime")
            session.process(images[0], 0, k)
            pair = session.match(images[1], 50_000_000, k)
            results[backend] = (pair.flow_px, session.network_pose(pair.flow, pair.layer))
    finally:
        del golden_model.metadata
    (flow_ort, pose_ort), (flow_torch, pose_torch) = results["onnxruntime"], results["torch"]
    assert np.abs(flow_torch).max() > 0.1 and np.abs(pose_torch).max() > 0.1
    assert np.abs(flow_ort - flow_torch).max() < 1e-4 * np.abs(flow_torch).max()
    assert np.abs(pose_ort - pose_torch).max() < 1e-4 * np.abs(pose_torch).max()


def test_bf16_keeps_the_encoder_in_torch(golden_model):
    """bf16 autocast is torch's: the encoder stays there (the pose network, fp32 in every mode, may move)."""
    golden_model.metadata = ModelMetadata(matcher="network", pose_width=1.0)
    try:
        session = VOSession(golden_model, PipelineConfig(precision="bf16"))
    finally:
        del golden_model.metadata
    assert session._onnx_encoder is None
    assert session.inference_backend == ("onnxruntime" if onnxruntime_available() else "torch")


def cv2_texture(seed: int) -> np.ndarray:
    """A smooth random 640x448 BGR texture."""
    return np.repeat(textured(seed)[:448, :640, None], 3, axis=2)
