"""Process-wide inference settings: the allocator keeps freed memory (checked in fresh processes)."""
from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

_PROBE = """
import json, resource, sys
import torch
from tartanvo_ros.runtime import keep_freed_memory
applied = keep_freed_memory() if sys.argv[1] == "keep" else False
faults = []
for _ in range(8):  # one "pair": activations of 40, 9, 9, 20, 3 and 12 MiB, written, then freed
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    xs = [torch.ones(n << 18) for n in (40, 9, 9, 20, 3, 12)]
    del xs
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"applied": applied, "faults": faults}))
"""


def _faults(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], check=True, capture_output=True, text=True, timeout=120)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc mallopt")
def test_keep_freed_memory_stops_page_faults_on_reallocation():
    default = _faults("default")
    kept = _faults("keep")
    assert kept["applied"] is True
    # 93 MiB = 23808 pages per round. The default allocator maps fresh pages for blocks above its (adaptive, at most
    # 32 MiB) mmap threshold, so it keeps faulting for a while (how long varies); the tuned one reuses its heap once
    # it has grown (rounds 5-8 fault-free on the development machine).
    assert sum(default["faults"][1:]) > 2 * sum(kept["faults"][1:])
    assert max(kept["faults"][4:]) < 500
