"""Torch devices by name, checked before anything runs on them.

``resolve_device`` turns ``cpu``, ``cuda`` or ``cuda:N`` into a ``torch.device`` and raises ``DeviceError`` for one
this machine does not have (instead of a RuntimeError from deep inside torch). For a CUDA device it also switches
TF32 off, process-wide, for cuDNN convolutions (``torch.backends.cudnn.allow_tf32``) and matrix products (float32
matmul precision ``highest``): cuDNN uses TF32 by default, which rounds convolution inputs to 10 mantissa bits
(~1e-3 relative), so "fp32" would not match the CPU path or the golden vectors within their 1e-4. The
reduced-precision mode is ``precision: bf16``.
"""
from __future__ import annotations

import re
from typing import Union

import torch

from .errors import TartanVOError

_DEVICE_RE = re.compile(r"(cpu|cuda)(?::(\d+))?")


class DeviceError(TartanVOError, ValueError):
    """A torch device that is malformed or not present on this machine."""


def resolve_device(device: Union[str, torch.device]) -> torch.device:
    """The ``torch.device`` named ``device`` (``cpu``, ``cuda``, ``cuda:N``); ``DeviceError`` if it is not here."""
    name = str(device)
    match = _DEVICE_RE.fullmatch(name)
    if match is None:
        raise DeviceError(f"device {name!r} must be 'cpu', 'cuda' or 'cuda:N'")
    if match.group(1) == "cpu":
        if match.group(2) not in (None, "0"):
            raise DeviceError(f"device {name!r}: the CPU has no index other than 0")
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise DeviceError(f"device {name!r} requested but torch {torch.__version__} sees no CUDA device; use cpu")
    count = torch.cuda.device_count()
    index = int(match.group(2) or 0)
    if index >= count:
        raise DeviceError(f"device {name!r} requested but torch sees {count} CUDA device(s) (cuda:0 to cuda:{count - 1})")
    torch.backends.cudnn.allow_tf32 = False
    torch.set_float32_matmul_precision("highest")
    return torch.device("cuda", index)
