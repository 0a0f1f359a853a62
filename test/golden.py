"""Regenerate the golden inputs and deterministic weights of ../shared/reference/README.md (test helper)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Dict

import numpy as np
import torch

DATA = Path(__file__).resolve().parent / "data"
LAYOUT_FILE = DATA / "tartanvo_state_dict_layout.json"
OUTPUTS_FILE = DATA / "tartanvo_golden_outputs.npz"
REL_TOL = 5e-5
"""Largest ``rel_error`` of our CPU outputs against the golden vectors (the authors' code ran them): every CPU path
measured 5.0e-6 to 8.3e-6 on the flow and 1.0e-6 to 1.6e-6 on the pose on the AMD host (session 16); 6x that
leaves room for other CPUs' kernels."""
GPU_REL_TOL = 1e-4
"""The same on a GPU (TF32 off; cuDNN picks its own algorithms): as close as the GPU's outputs must be to the CPU's."""


def rel_error(actual: np.ndarray, expected: np.ndarray) -> float:
    """Largest absolute difference over the largest magnitude of ``expected``."""
    return float(np.abs(actual - expected).max() / np.abs(expected).max())


def layout() -> list:
    return json.loads(LAYOUT_FILE.read_text())["tensors"]


def deterministic_state_dict() -> Dict[str, torch.Tensor]:
    """Tensor i: biases uniform(-0.05, 0.05), others N(0, 1) * sqrt(2 / fan_in), rng = default_rng(i)."""
    state = {}
    for i, entry in enumerate(layout()):
        rng = np.random.default_rng(i)
        shape = entry["shape"]
        if entry["key"].endswith("bias"):
            value = rng.uniform(-0.05, 0.05, size=shape)
        else:
            value = rng.standard_normal(shape) * np.sqrt(2.0 / np.prod(shape[1:]))
        state[entry["key"]] = torch.from_numpy(value.astype(np.float32))
    return state


def golden_image(shift_x: int, shift_y: int) -> np.ndarray:
    """(3, 448, 640) float32 test image of the reference formula, shifted by (shift_x, shift_y)."""
    c = np.arange(3, dtype=np.float64)[:, None, None]
    y = np.arange(448, dtype=np.float64)[None, :, None] - shift_y
    x = np.arange(640, dtype=np.float64)[None, None, :] - shift_x
    img = 0.5 + 0.2 * np.sin(0.045 * x * (c + 1) + 0.3 * c) * np.cos(0.061 * y) + 0.1 * np.sin(0.013 * (x + 2 * y))
    return img.astype(np.float32)


def golden_intrinsics_layer() -> np.ndarray:
    xq = np.arange(160, dtype=np.float64)
    yq = np.arange(112, dtype=np.float64)
    layer = np.empty((2, 112, 160), dtype=np.float32)
    layer[0] = ((4 * xq + 2 - 320) / 320)[None, :]
    layer[1] = ((4 * yq + 2 - 224) / 320)[:, None]
    return layer


def golden_posenet_input() -> np.ndarray:
    flow = np.random.default_rng(777).standard_normal((1, 2, 112, 160)).astype(np.float32) * np.float32(0.3)
    return np.concatenate([flow, golden_intrinsics_layer()[None]], axis=1)


def golden_corr_inputs() -> "tuple[np.ndarray, np.ndarray]":
    rng = np.random.default_rng(12345)
    first = rng.standard_normal((1, 8, 6, 7)).astype(np.float32)
    second = rng.standard_normal((1, 8, 6, 7)).astype(np.float32)
    return first, second


def golden_outputs() -> Dict[str, np.ndarray]:
    with np.load(OUTPUTS_FILE) as data:
        return {k: data[k] for k in data.files}
