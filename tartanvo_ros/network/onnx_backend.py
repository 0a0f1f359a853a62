"""ONNX Runtime for the networks' plain convolution stacks in CPU inference (optional: ``pip install tartanvo_ros[onnx]``).

Two parts of the model are exported: the pose network (VOFlowRes) and PWC-Net's per-frame feature encoder (its
decoder, with the correlation, the warps and the Winograd dense blocks, stays in torch). ONNX Runtime's CPU kernels
run them faster than PyTorch on these 2-core machines (docs/speed_history.md: the bundled width-0.25 pose network ~2 against
~4.7 ms on one thread, the published width 11.4 against 13.5 ms on two, the encoder ~26 against ~33 ms a frame), with
the same outputs to ~1e-6 relative (pinned at 1e-4 by ``test/test_onnx_backend.py``).

A runner is exported in memory when it is built, and again on the first call after the module's weights changed
(``load_state_dict``, an optimiser step, any in-place update: each parameter's storage and version counter are
compared on every call, ~0.1 ms); a re-export takes ~1-2 s. Writes through ``.data`` bypass the version counter and
are not seen (as for ``network.derived``'s caches outside ``load_state_dict``, ``train``/``eval`` and ``to``).
"""
from __future__ import annotations

import importlib.util
import inspect
import io
import warnings
from typing import Any, List, Tuple

import numpy as np
import numpy.typing as npt
import torch
import torch.nn as nn

from ..errors import TartanVOError
from .derived import weight_version
from .voflowres import INPUT_HEIGHT, INPUT_WIDTH, VOFlowRes

BACKENDS = ("auto", "torch", "onnxruntime")
"""How a session runs those parts: ``onnxruntime`` (CPU only, optional package), ``torch``, or ``auto``: ONNX Runtime
on the CPU when it is installed, else torch."""
OPSET = 17
"""ONNX opset of the exports (their operators: Conv, Relu, LeakyRelu, Add, Flatten, Gemm, Concat; all far older)."""


class BackendError(TartanVOError, ValueError):
    """The requested inference backend cannot run here (not installed, or not for this device)."""


def onnxruntime_available() -> bool:
    """Whether ONNX Runtime and the ``onnx`` package (which the exporter needs) are importable."""
    return importlib.util.find_spec("onnxruntime") is not None and importlib.util.find_spec("onnx") is not None


def wants_onnxruntime(backend: str, device_type: str) -> bool:
    """Whether ``backend`` (one of ``BACKENDS``) asks for ONNX Runtime on a ``device_type`` device: ``onnxruntime``
    always (its runners then refuse any device but the CPU), ``auto`` on the CPU when the packages are installed."""
    return backend == "onnxruntime" or (backend == "auto" and device_type == "cpu" and onnxruntime_available())


class _Runner:
    """An ONNX Runtime session of ``module`` exported with the example input's shape (batch axis dynamic).

    ``threads`` is ONNX Runtime's intra-op thread count; its pool does not spin between calls, so an idle stage
    leaves the cores to the other one.
    """

    def __init__(self, module: nn.Module, example: torch.Tensor, threads: int) -> None:
        if not onnxruntime_available():
            raise BackendError(
                "inference_backend 'onnxruntime' needs the onnxruntime and onnx packages: pip install 'tartanvo_ros[onnx]'"
            )
        if threads < 1:
            raise BackendError(f"ONNX Runtime needs at least one thread, got {threads}")
        if any(p.device.type != "cpu" for p in module.parameters()):
            raise BackendError("ONNX Runtime runs on the CPU here; the network's weights are on another device")
        self.input_shape = tuple(example.shape[1:])
        self._module, self._example, self._threads = module, example, threads
        self._build()

    def _build(self) -> None:
        """Export the module's current weights and start an ONNX Runtime session on them."""
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = self._threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3  # errors only: its warnings are not the node's to show
        model = _export(self._module, self._example)
        self._session = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])
        self._input = self._session.get_inputs()[0].name
        self._weights = _weights_key(self._module)

    def _run(self, x: npt.NDArray[np.float32]) -> List[Any]:
        if x.dtype != np.float32 or x.ndim != len(self.input_shape) + 1 or tuple(x.shape[1:]) != self.input_shape:
            raise ValueError(f"the exported network needs (B, {', '.join(map(str, self.input_shape))}) float32, "
                             f"got {x.dtype} {x.shape}")
        if _weights_key(self._module) != self._weights:  # trained or loaded since the export
            self._build()
        return list(self._session.run(None, {self._input: np.ascontiguousarray(x)}))


def _weights_key(module: nn.Module) -> Tuple[Tuple[int, int], ...]:
    """``derived.weight_version`` of every parameter and buffer: changes with any update of the weights."""
    return tuple(weight_version(t) for t in (*module.parameters(), *module.buffers()))


class OnnxPoseNet(_Runner):
    """``pose = runner(x)``: (B, 4, 112, 160) float32 flow + intrinsics layer -> (B, 6) float32, as ``VOFlowRes``."""

    def __init__(self, net: VOFlowRes, threads: int = 1) -> None:
        super().__init__(net, torch.zeros(1, net.firstconv[0][0].in_channels, INPUT_HEIGHT, INPUT_WIDTH), threads)

    def __call__(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        return np.asarray(self._run(x)[0], dtype=np.float32)


class _PyramidOf(nn.Module):
    """A module whose output is the encoder's pyramid as a tuple (what the exporter traces)."""

    def __init__(self, matcher: nn.Module) -> None:
        super().__init__()
        self.matcher = matcher

    def forward(self, image: torch.Tensor) -> Tuple[torch.Tensor, ...]:
        return tuple(self.matcher.encode(image))


class OnnxEncoder(_Runner):
    """``pyramid = runner(image)``: PWC-Net's ``encode`` of (B, 3, H, W) BGR in [0, 1] (the size it was built for),
    the six feature maps as CPU tensors."""

    def __init__(self, matcher: nn.Module, height: int, width: int, threads: int = 1) -> None:
        super().__init__(_PyramidOf(matcher), torch.zeros(1, 3, height, width), threads)

    def __call__(self, image: torch.Tensor) -> List[torch.Tensor]:
        return [torch.from_numpy(level) for level in self._run(image.numpy())]


def _export(module: nn.Module, example: torch.Tensor) -> bytes:
    """``module`` as an ONNX model (bytes) in fp32, its first axis dynamic."""
    buffer = io.BytesIO()
    with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():  # a re-export may come under inference mode
        # Shape checks in the forward passes are constants for the traced shape (TracerWarning), and torch 2.13
        # announces the TorchScript-based exporter's deprecation: neither concerns the exported graph.
        warnings.simplefilter("ignore")
        # torch >= 2.5 has two exporters (dynamo=True needs onnxscript); older ones only the TorchScript-based one.
        legacy = {"dynamo": False} if "dynamo" in inspect.signature(torch.onnx.export).parameters else {}
        torch.onnx.export(module, (example,), buffer, opset_version=OPSET, input_names=["x"],
                          dynamic_axes={"x": {0: "batch"}}, **legacy)
    return buffer.getvalue()
