"""Device names: checked before use, with specific errors (no CUDA on the test machines)."""
from __future__ import annotations

import pytest
import torch

from tartanvo_ros.device import DeviceError, resolve_device


def test_cpu_names():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")


@pytest.mark.parametrize("name, fragment", [("gpu", "must be 'cpu', 'cuda' or 'cuda:N'"), ("cuda:x", "must be"),
                                            ("cpu:1", "no index other than 0")])
def test_malformed_names(name, fragment):
    with pytest.raises(DeviceError, match=fragment):
        resolve_device(name)


def test_missing_cuda_device_is_a_specific_error(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(DeviceError, match="sees no CUDA device"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(DeviceError, match=r"sees 1 CUDA device\(s\) \(cuda:0 to cuda:0\)"):
        resolve_device("cuda:1")


def test_cuda_fp32_is_full_fp32(monkeypatch):
    """On CUDA, TF32 (cuDNN's default for convolutions) is switched off: fp32 must match the golden vectors."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.backends.cudnn, "allow_tf32", True)
    precision = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision("high")
    try:
        assert resolve_device("cuda:1") == torch.device("cuda", 1)
        assert torch.backends.cudnn.allow_tf32 is False and torch.get_float32_matmul_precision() == "highest"
    finally:
        torch.set_float32_matmul_precision(precision)


def test_a_trailing_newline_is_not_a_device_name():
    with pytest.raises(DeviceError, match="must be"):
        resolve_device("cpu\n")
