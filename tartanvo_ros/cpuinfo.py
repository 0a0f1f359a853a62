"""What the CPU is, from ``/proc/cpuinfo``, and how much of it a virtual machine got, from ``/proc/stat`` (no ROS,
no torch import).

Its vendor, model, SIMD flags and clock decide which kernels MKL, oneDNN and OpenCV run: the optimised path's
matrix products' library (``network.products``), the benchmark's theoretical peak and its machine line. The steal
time tells a benchmark run on a busy host from one on a quiet one: the benchmarks print it beside their timings.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, FrozenSet, Optional, Tuple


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


_BUSY_FIELDS = (0, 1, 2, 5, 6)
"""``/proc/stat`` ``cpu`` line fields counted as work: user, nice, system, irq, softirq (guest time is inside user)."""
_STEAL_FIELD = 7


@dataclass(frozen=True)
class CpuTimes:
    """All CPUs' time since boot from ``/proc/stat``'s ``cpu`` line, in clock ticks (``USER_HZ``, 1/100 s on Linux):
    ``busy`` (user, nice, system, irq, softirq) and ``steal`` (runnable, but the hypervisor ran something else)."""

    busy: int = 0
    steal: int = 0


def cpu_times(path: str = "/proc/stat") -> Optional[CpuTimes]:
    """The ``cpu`` line of ``path`` (a ``/proc/stat``); None if it cannot be read or parsed."""
    try:
        with open(path) as fh:
            fields = fh.readline().split()
    except OSError:
        return None
    if len(fields) <= _STEAL_FIELD + 1 or fields[0] != "cpu":
        return None
    try:
        values: Tuple[int, ...] = tuple(int(v) for v in fields[1:])
    except ValueError:
        return None
    return CpuTimes(sum(values[i] for i in _BUSY_FIELDS), values[_STEAL_FIELD])


def steal_percent(before: Optional[CpuTimes], after: Optional[CpuTimes]) -> Optional[float]:
    """Percent of the CPU time wanted between two ``cpu_times`` samples that the hypervisor gave to other guests:
    100 x steal / (busy + steal). None without both samples or without ticks between them (under ~10 ms)."""
    if before is None or after is None:
        return None
    steal, busy = after.steal - before.steal, after.busy - before.busy
    if steal < 0 or busy < 0 or steal + busy == 0:
        return None
    return 100.0 * steal / (steal + busy)
