"""Process-wide settings for inference on a small CPU (no ROS, no torch import).

``keep_freed_memory``: glibc's malloc returns large freed blocks to the kernel (``munmap`` / heap trim), so
the tens of megabytes of activations the published network allocates for every pair are page-faulted and
zeroed afresh each time (~150-250 MB of minor faults per pair, measured with ``getrusage``). Keeping freed
memory in the process removes those faults: the optimised official network ran 519 ms instead of 561 ms
(medians of three runs on the Intel development host, 2026-12-13). Peak RSS grows by a few percent; memory is reused, not leaked.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

LOG = logging.getLogger(__name__)

_M_TRIM_THRESHOLD = -1
"""glibc ``mallopt`` parameter: free memory at the heap top above this many bytes is returned to the kernel."""
_M_MMAP_MAX = -4
"""glibc ``mallopt`` parameter: at most this many blocks are served by ``mmap`` (0: all from the heap)."""
TRIM_THRESHOLD_BYTES = 1 << 30
"""Keep up to 1 GiB of freed memory at the heap top for reuse."""

_applied = False


def keep_freed_memory() -> bool:
    """Tell glibc's malloc to keep freed memory for reuse; returns whether it applied (False off glibc).

    Idempotent. Call it once at process start, before the model runs (the node, ``tartanvo-replay`` and the
    benchmarks do).
    """
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl or another libc without mallopt
        LOG.debug("mallopt not available: freed memory goes back to the kernel")
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _applied = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
    return _applied
