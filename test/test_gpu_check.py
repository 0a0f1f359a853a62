"""The prepared GPU run (``scripts/gpu_check.sh``) stays runnable: its CPU dry run, as a subprocess (~1 min)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "gpu_check.sh"


def test_the_gpu_check_dry_run_runs_its_tests_and_every_benchmark_case(tmp_path: Path) -> None:
    env = dict(os.environ, GPU_CHECK_DEVICE="cpu", PYTHON=sys.executable)
    out = tmp_path / "out"
    proc = subprocess.run(["bash", str(SCRIPT), str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    tests = (out / "gpu_tests.log").read_text()
    assert " passed" in tests and "failed" not in tests and "error" not in tests.lower()
    results = json.loads((out / "bench_cuda.json").read_text())["results"]
    assert [r["case"] for r in results] == ["official-plain", "official-optimised", "matching-only", "pose-only", "default-pipeline"]
    assert all(r["device"] == "cpu" and len(r["ms"]) == 2 for r in results)
