"""What the CPU is, from ``/proc/cpuinfo`` (no ROS, no torch import).

Its vendor, model, SIMD flags and clock decide which kernels MKL, oneDNN and OpenCV run: the Winograd products'
library (``network.winograd``), the benchmark's theoretical peak and its machine line.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, FrozenSet, Optional


@dataclass(frozen=True)
class CpuInfo:
    """What ``/proc/cpuinfo`` says of the CPU: the first processor's ``vendor_id``, ``model name`` and ``flags``, and
    the last ``cpu MHz`` (None where absent). Empty where the file cannot be read (not Linux)."""

    vendor: str = ""
    model: str = ""
    flags: FrozenSet[str] = field(default_factory=frozenset)
    mhz: Optional[float] = None


def cpu_info(path: str = "/proc/cpuinfo") -> CpuInfo:
    """Parse ``path`` (a ``/proc/cpuinfo``); an empty ``CpuInfo`` if it cannot be read."""
    try:
        with open(path) as fh:
            lines = fh.read().splitlines()
    except OSError:
        return CpuInfo()
    values: Dict[str, str] = {}
    mhz: Optional[float] = None
    for line in lines:
        key, sep, value = line.partition(":")
        if not sep:
            continue
        key = key.strip()
        if key == "cpu MHz":
            try:
                mhz = float(value)
            except ValueError:
                pass
        else:
            values.setdefault(key, value.strip())
    return CpuInfo(values.get("vendor_id", ""), values.get("model name", ""), frozenset(values.get("flags", "").split()), mhz)
