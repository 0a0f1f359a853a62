"""The CUDA path on a real GPU (skipped without one; ``scripts/gpu_check.sh`` runs these where a GPU is lent).

fp32 on the GPU must give what the CPU gives: the golden outputs, and the CPU's own outputs within 1e-4 relative
(``resolve_device`` turns TF32 off); a forward pass must not synchronise with the host (CUDA's sync-debug mode turns
every synchronising call into an error); ``VOSession`` on the GPU must give the CPU session's motions.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from golden import GPU_REL_TOL, golden_outputs, rel_error

from tartanvo_ros.device import resolve_device

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")


@pytest.fixture(scope="module")
def cuda() -> torch.device:
    return resolve_device("cuda")


@pytest.mark.parametrize("fast", [True, False], ids=["optimised-decoder", "plain-decoder"])
def test_the_network_on_the_gpu_gives_the_golden_and_the_cpus_outputs(golden_model, golden_inputs, cuda, fast) -> None:
    model = copy.deepcopy(golden_model).to(cuda)
    model.flowNet.fast = fast
    with torch.inference_mode():
        flow, pose = model(*(t.to(cuda) for t in golden_inputs))
        flow_cpu, pose_cpu = golden_model(*golden_inputs)
    assert flow.device.type == pose.device.type == "cuda"
    expected = golden_outputs()
    assert rel_error(flow.cpu().numpy(), expected["flow"]) < GPU_REL_TOL
    assert rel_error(pose.cpu().numpy(), expected["pose"]) < GPU_REL_TOL
    assert rel_error(flow.cpu().numpy(), flow_cpu.numpy()) < 1e-4
    assert rel_error(pose.cpu().numpy(), pose_cpu.numpy()) < 1e-4


def test_the_streaming_forward_pass_does_not_synchronise_with_the_host(golden_model, golden_inputs, cuda) -> None:
    model = copy.deepcopy(golden_model).to(cuda)
    im1, im2, layer = (t.to(cuda) for t in golden_inputs)
    with torch.inference_mode():
        pyramid1 = model.encode(im1)  # a warm-up outside the check: cuDNN's first calls pick their algorithms
        model.forward_features(pyramid1, model.encode(im2), layer)
        torch.cuda.synchronize(cuda)
        torch.cuda.set_sync_debug_mode("error")
        try:
            flow, pose = model.forward_features(pyramid1, model.encode(im2), layer)
            with pytest.raises(RuntimeError):  # the mode is armed: a host read of the result is refused
                flow.sum().item()
        finally:
            torch.cuda.set_sync_debug_mode("default")
    assert flow.shape == (1, 2, 112, 160) and pose.shape == (1, 6)


def test_a_session_on_the_gpu_gives_the_cpu_sessions_motions(cuda) -> None:
    """The bundled model (DIS on the CPU, pose network on the GPU) over rendered frames, both sessions in torch."""
    from tartanvo_ros.bench import _rendered_frames
    from tartanvo_ros.checkpoint import default_checkpoint_path, load_checkpoint
    from tartanvo_ros.pipeline import PipelineConfig, VOSession

    frames, k = _rendered_frames(6)
    motions = {}
    for device in ("cpu", "cuda"):
        model = load_checkpoint(default_checkpoint_path(), device=device)
        session = VOSession(model, PipelineConfig(device=device, inference_backend="torch"))
        out = [session.process(frame, i * 50_000_000, k) for i, frame in enumerate(frames)]
        assert out[0] is None and all(m is not None for m in out[1:])
        motions[device] = np.stack([m.T_prev_curr for m in out[1:]])
    np.testing.assert_allclose(motions["cuda"], motions["cpu"], rtol=1e-4, atol=1e-5)
