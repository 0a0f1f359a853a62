"""The pose network (VOFlowRes) run by ONNX Runtime for CPU inference (optional: ``pip install tartanvo_ros[onnx]``).

ONNX Runtime's CPU kernels run this ResNet-style network on small maps about 2x faster than PyTorch on these
2-core machines (README "Speed": width 0.25 ~2 against ~4.7 ms on one thread, the published width ~22 against
~33 ms), with the same outputs to ~1e-7 relative (pinned by ``test/test_onnx_pose.py`` at 1e-4).

The network is exported in memory when the runner is built, from the weights it has at that moment: a runner
does not follow later changes of the module's weights (build a new one after training or loading).
"""
from __future__ import annotations

import importlib.util
import io
import warnings
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from ..errors import TartanVOError
from .voflowres import INPUT_HEIGHT, INPUT_WIDTH, VOFlowRes

POSE_BACKENDS = ("auto", "torch", "onnxruntime")
"""How a session runs the pose network: ``onnxruntime`` (CPU only, optional package), ``torch``, or ``auto``: ONNX
Runtime on the CPU when it is installed, else torch."""
OPSET = 17
"""ONNX opset of the export (Conv, Relu, Add, Gemm, Concat: all far older)."""


class PoseBackendError(TartanVOError, ValueError):
    """The requested pose-network backend cannot run here (not installed, or not for this device)."""


def onnxruntime_available() -> bool:
    """Whether ONNX Runtime and the ``onnx`` package (which the exporter needs) are importable."""
    return importlib.util.find_spec("onnxruntime") is not None and importlib.util.find_spec("onnx") is not None


class OnnxPoseNet:
    """``pose = runner(x)``: (B, 4, 112, 160) float32 flow + intrinsics layer -> (B, 6) float32, as ``VOFlowRes``.

    ``threads`` is ONNX Runtime's intra-op thread count (its pool does not spin between calls, so an idle pose
    stage leaves the cores to the matcher).
    """

    def __init__(self, net: VOFlowRes, threads: int = 1) -> None:
        if not onnxruntime_available():
            raise PoseBackendError(
                "pose_backend 'onnxruntime' needs the onnxruntime and onnx packages: pip install 'tartanvo_ros[onnx]'"
            )
        if threads < 1:
            raise PoseBackendError(f"ONNX Runtime needs at least one thread, got {threads}")
        import onnxruntime as ort

        in_channels = net.firstconv[0][0].in_channels
        self.input_shape = (in_channels, INPUT_HEIGHT, INPUT_WIDTH)
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3  # errors only: its warnings are not the node's to show
        self._session = ort.InferenceSession(_export(net, in_channels), options, providers=["CPUExecutionProvider"])
        self._input = self._session.get_inputs()[0].name

    def __call__(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        if x.dtype != np.float32 or x.ndim != 4 or x.shape[1:] != self.input_shape:
            raise ValueError(f"the pose network needs (B, {', '.join(map(str, self.input_shape))}) float32, "
                             f"got {x.dtype} {x.shape}")
        out: Any = self._session.run(None, {self._input: np.ascontiguousarray(x)})[0]
        return np.asarray(out, dtype=np.float32)


def _export(net: VOFlowRes, in_channels: int) -> bytes:
    """The network as an ONNX model (bytes), with a dynamic batch dimension, exported on the CPU in fp32."""
    if next(net.parameters()).device.type != "cpu":
        raise PoseBackendError("the ONNX Runtime pose backend runs on the CPU; the pose network is on another device")
    buffer = io.BytesIO()
    example = torch.zeros(1, in_channels, INPUT_HEIGHT, INPUT_WIDTH)
    with warnings.catch_warnings(), torch.no_grad():
        # The shape check in VOFlowRes.forward is constant for the traced shape (TracerWarning), and torch 2.13
        # announces the TorchScript-based exporter's deprecation: neither concerns the exported graph.
        warnings.simplefilter("ignore")
        torch.onnx.export(net, (example,), buffer, dynamo=False, opset_version=OPSET, input_names=["x"],
                          output_names=["pose"], dynamic_axes={"x": {0: "batch"}, "pose": {0: "batch"}})
    return buffer.getvalue()
