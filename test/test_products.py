"""The optimised path's matrix products (``products``): oneDNN's where enabled equal torch's, and torch's stay where
oneDNN's op cannot serve (gradients, autocast, other dtypes)."""
from __future__ import annotations

import pytest
import torch

from tartanvo_ros.network import products, winograd


def _rel(actual: torch.Tensor, expected: torch.Tensor) -> float:
    return float((actual - expected).abs().max() / expected.abs().max())


needs_onednn = pytest.mark.skipif(products.ONEDNN_LINEAR is None, reason="this torch build has no oneDNN linear op")


@needs_onednn
@pytest.mark.parametrize(
    "case", ["transform-by-wide", "wide-by-transposed-weights", "strided-rows"],
)
def test_matmul_equals_torch_mm_in_each_layout_the_network_uses(case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The Winograd transforms (36x36 by a contiguous 36xN), the few-output layers (a contiguous buffer by the
    transposed view of a contiguous weight matrix) and a left operand whose rows are strided."""
    monkeypatch.setattr(products, "use_onednn_products", True)
    gen = torch.Generator().manual_seed(11)
    if case == "transform-by-wide":
        a, b = winograd._INPUT_TRANSFORM.float(), torch.randn(36, 1000, generator=gen)
    elif case == "wide-by-transposed-weights":
        a, b = torch.randn(700, 37, generator=gen), torch.randn(18, 37, generator=gen).t()
    else:
        a, b = torch.randn(60, 50, generator=gen)[:, 5:40], torch.randn(35, 9, generator=gen)
    actual = products.matmul(a, b)
    assert actual.shape == (a.shape[0], b.shape[1]) and actual.dtype == torch.float32 and actual.is_contiguous()
    assert _rel(actual.double(), a.double() @ b.double()) < 1e-6


@needs_onednn
def test_matmul_leaves_gradients_autocast_and_other_dtypes_to_torch(monkeypatch: pytest.MonkeyPatch) -> None:
    """oneDNN's op has no autograd and ignores autocast: gradients flow and bf16 autocast still computes in bf16."""
    monkeypatch.setattr(products, "use_onednn_products", True)
    gen = torch.Generator().manual_seed(12)
    a = torch.randn(5, 4, generator=gen, requires_grad=True)
    b = torch.randn(4, 3, generator=gen)
    products.matmul(a, b).sum().backward()
    torch.testing.assert_close(a.grad, b.sum(dim=1).expand(5, 4))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        assert products.matmul(a, b).dtype == torch.bfloat16
    a64, b64 = a.detach().double(), b.double()
    torch.testing.assert_close(products.matmul(a64, b64), a64 @ b64, rtol=0, atol=0)


def test_torch_products_switches_the_setting_off_and_restores_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(products, "use_onednn_products", True)
    with products.torch_products():
        assert products.use_onednn_products is False
    assert products.use_onednn_products is True


@pytest.mark.parametrize("layout", ["contiguous", "transform_weight"])
def test_batched_product_equals_bmm_on_column_slices(layout: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The dense blocks multiply a column slice of the transformed map (rows strided) by kernels laid out as
    ``transform_weight`` returns them: oneDNN's products match bmm's."""
    if products.ONEDNN_LINEAR is None:
        pytest.skip("this torch build has no oneDNN linear op")
    monkeypatch.setattr(products, "use_onednn_products", True)
    gen = torch.Generator().manual_seed(9)
    wide = torch.randn(36, 50, 23, generator=gen)
    transformed = wide[..., 7:]  # (36, 50, 16), row stride 23
    if layout == "contiguous":
        kernels = torch.randn(36, 16, 5, generator=gen)
    else:
        kernels = winograd.transform_weight(torch.randn(5, 16, 3, 3, generator=gen))
        assert not kernels.is_contiguous() and kernels[0].t().is_contiguous()
    expected = torch.bmm(transformed.double(), kernels.double())
    actual = products.batched_product(transformed, kernels)
    assert actual.shape == (36, 50, 5) and actual.dtype == torch.float32
    assert _rel(actual.double(), expected) < 1e-6
    # float64 (and any non-fp32 input) takes torch.bmm
    torch.testing.assert_close(products.batched_product(transformed.double(), kernels.double()), expected, rtol=0, atol=0)


def test_batched_product_keeps_gradients(monkeypatch: pytest.MonkeyPatch) -> None:
    """oneDNN's op has no autograd: with gradients wanted the products go through bmm and gradients flow."""
    monkeypatch.setattr(products, "use_onednn_products", True)
    gen = torch.Generator().manual_seed(10)
    transformed = torch.randn(36, 7, 4, generator=gen, requires_grad=True)
    kernels = torch.randn(36, 4, 3, generator=gen, requires_grad=True)
    products.batched_product(transformed, kernels).sum().backward()
    assert transformed.grad is not None and kernels.grad is not None
    torch.testing.assert_close(transformed.grad, kernels.sum(dim=2).unsqueeze(1).expand(36, 7, 4))


def test_onednn_products_are_chosen_for_amd_cpus_with_avx512_only(tmp_path):
    """MKL's GEMM runs AVX2 code on AMD CPUs, oneDNN AVX-512: the vendor and the flags decide, and an unreadable
    cpuinfo means no."""
    cpus = {
        "amd-avx512": ("AuthenticAMD", "fpu sse avx2 avx512f avx512bw", True),
        "amd-avx2": ("AuthenticAMD", "fpu sse avx2 fma", False),
        "intel-avx512": ("GenuineIntel", "fpu sse avx2 avx512f amx_tile", False),
    }
    for name, (vendor, flags, expected) in cpus.items():
        path = tmp_path / name
        path.write_text(f"processor\t: 0\nvendor_id\t: {vendor}\nflags\t\t: {flags}\n\nprocessor\t: 1\n")
        assert products._amd_avx512_cpu(str(path)) is expected, name
    assert not products._amd_avx512_cpu(str(tmp_path / "missing"))
