"""Matrix products of the optimised CPU path: oneDNN's on AMD CPUs with AVX-512, torch's (MKL) elsewhere.

torch's ``mm`` / ``bmm`` are MKL's GEMM, which runs AVX2 code on AMD CPUs (AVX-512 on Intel ones), while oneDNN uses
AVX-512 there. On a 2-core AMD EPYC (Zen 5) oneDNN did the Winograd products 1.7-1.8x faster (session 12), and the
Winograd transforms' small-by-wide products (36x36 times 36xN) 3-5x faster than ``torch.mm``, which packs the wide
operand (session 15; docs/speed_history.md). oneDNN's op computes ``y = x @ w.T``: both products here pass the
right-hand matrix as ``w`` transposed, which oneDNN reads in place, so a contiguous ``(K, N)`` matrix costs no copy;
a left-hand matrix with strided rows is copied by oneDNN first.

Only fp32 CPU tensors without gradients to track and outside autocast go through oneDNN (its op has no autograd and
ignores autocast); everything else, and every product while ``use_onednn_products`` is off, goes through
``torch.mm`` / ``torch.bmm``. The two agree to fp32 rounding (~1e-6 relative).
"""
from __future__ import annotations

import contextlib
from typing import Callable, Iterator, Optional

import torch

from ..cpuinfo import cpu_info


def _onednn_linear() -> Optional[Callable[..., torch.Tensor]]:
    """oneDNN's matrix product (``torch.ops.mkldnn._linear_pointwise``, the op torch's own compiler emits for fp32
    linear layers on the CPU), or None where this torch build lacks it or it fails a tiny trial product (a private op:
    a torch release that changes it falls back to torch's products instead of failing at the first frame)."""
    if not torch.backends.mkldnn.is_available():
        return None
    try:
        op = torch.ops.mkldnn._linear_pointwise
        x, w = torch.arange(6.0).reshape(2, 3), torch.arange(12.0).reshape(4, 3)  # y = x @ w.T
        if not torch.equal(op(x, w, None, "none", [], ""), x @ w.T):
            return None
        if not torch.equal(op(x, w.T.contiguous().T, None, "none", [], ""), x @ w.T):  # w given transposed
            return None
    except Exception:  # noqa: BLE001 - any failure of the private op means: not usable here
        return None
    return op  # type: ignore[no-any-return]


def _amd_avx512_cpu(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether this is an AMD x86 CPU with AVX-512 (``vendor_id`` and ``flags`` of ``cpuinfo``; False where that
    file cannot be read)."""
    cpu = cpu_info(cpuinfo)
    return cpu.vendor == "AuthenticAMD" and "avx512f" in cpu.flags


ONEDNN_LINEAR = _onednn_linear()
"""oneDNN's ``y = x @ w.T`` (``x``, ``w`` 2-D fp32 CPU tensors), or None where unusable."""
use_onednn_products = ONEDNN_LINEAR is not None and _amd_avx512_cpu()
"""Whether ``matmul`` and ``batched_product`` use oneDNN: on AMD CPUs with AVX-512, when torch has the op. Elsewhere
torch's products stay (on Intel CPUs and AVX2-only AMD ones the two were not compared). A module-level switch, also for
tests and comparisons (``torch_products``)."""


@contextlib.contextmanager
def torch_products() -> Iterator[None]:
    """Within it, every product here runs ``torch.mm`` / ``torch.bmm`` whatever ``use_onednn_products`` says; the
    setting is restored on exit (the benchmark's ``official-optimised-bmm`` case and its FLOP count)."""
    global use_onednn_products
    saved, use_onednn_products = use_onednn_products, False
    try:
        yield
    finally:
        use_onednn_products = saved


def _onednn_usable(*tensors: torch.Tensor) -> bool:
    """Whether oneDNN's product may compute this one: enabled, fp32 CPU tensors, no gradient to track, no autocast."""
    return (
        ONEDNN_LINEAR is not None
        and use_onednn_products
        and all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors)
        and not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))
        and not torch.is_autocast_enabled("cpu")  # under bf16 autocast, torch's products run in bf16
    )


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` for 2-D ``a`` ``(M, K)`` and ``b`` ``(K, N)``; a new contiguous ``(M, N)`` tensor."""
    if _onednn_usable(a, b):
        return ONEDNN_LINEAR(a, b.t(), None, "none", [], "")  # type: ignore[misc]
    return torch.mm(a, b)


def batched_product(transformed: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """The 36 products ``(36, P, C) x (36, C, K) -> (36, P, K)`` of a Winograd convolution (``torch.bmm``'s result).

    ``transformed`` may be a column slice of a wider transformed map (its rows strided; oneDNN copies it before each
    product); ``kernels`` as ``winograd.transform_weight`` lays them out. oneDNN runs one window position at a time.
    """
    if not _onednn_usable(transformed, kernels):
        return torch.bmm(transformed, kernels)
    out = transformed.new_empty((transformed.shape[0], transformed.shape[1], kernels.shape[2]))
    for window in range(transformed.shape[0]):
        out[window] = matmul(transformed[window], kernels[window])
    return out
