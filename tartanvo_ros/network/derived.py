"""Tensors derived from a module's weights for fast inference, recomputed whenever the weights change.

PWC-Net keeps its Winograd-transformed kernels here, VOFlowRes its channels-last kernels. A derived tensor is
keyed by the weight's storage and version counter, so an in-place update through autograd-visible ops (a
single-tensor optimiser step, ``p.copy_``) recomputes it. The cache is also cleared on ``load_state_dict``, on
device/dtype moves (``_apply``) and on every ``train()``/``eval()`` switch: updates that bypass the version counter
(``p.data.copy_``, foreach/fused optimiser steps, weights changed in inference mode, whose tensors have no version
counter) are picked up there, as in the usual train -> eval loop.
"""
from __future__ import annotations

from typing import Callable, Dict, Hashable, Tuple

import torch
import torch.nn as nn


def weight_version(weight: torch.Tensor) -> Tuple[int, int]:
    """``(storage address, version counter)`` of a weight: changes with every autograd-visible update (an inference
    tensor has no version counter: -1)."""
    return weight.data_ptr(), (weight._version if not weight.is_inference() else -1)


def _clear_derived(module: "DerivedWeights", *_: object) -> None:
    module._derived.clear()


class DerivedWeights(nn.Module):
    """Base class: ``self.derived(key, weight, fn)`` returns ``fn(weight)``, cached while ``weight`` is unchanged."""

    def __init__(self) -> None:
        super().__init__()
        self._derived: Dict[Hashable, Tuple[int, int, torch.Tensor]] = {}
        self._register_load_state_dict_pre_hook(_clear_derived, with_module=True)

    def _apply(self, fn, recurse=True):  # type: ignore[no-untyped-def]
        self._derived.clear()
        return super()._apply(fn, recurse)

    def train(self, mode: bool = True) -> "DerivedWeights":
        self._derived.clear()
        return super().train(mode)

    def derived(self, key: Hashable, weight: torch.Tensor, fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """``fn(weight)`` (computed without autograd), cached under ``key`` (a layer name or the layer) while the
        weight is unchanged."""
        version = weight_version(weight)
        cached = self._derived.get(key)
        if cached is None or cached[:2] != version:
            with torch.no_grad():
                cached = (*version, fn(weight))
            self._derived[key] = cached
        return cached[2]
