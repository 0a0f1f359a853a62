#!/usr/bin/env bash
# The prepared GPU run of issue #9: the CUDA tests, then the benchmark on the GPU. For a machine with a CUDA GPU
# and a Python whose torch is a CUDA build, with opencv-python-headless, numpy and pytest (onnxruntime optional;
# ROS is not needed). Installs nothing; runs from this checkout (PYTHONPATH).
#
#   bash scripts/gpu_check.sh [OUT_DIR]      # default: $OUT, else ./gpu_out
#
# Writes OUT_DIR/nvidia_smi.txt, gpu_tests.log, bench_cuda.log and bench_cuda.json (OUT_DIR relative to the caller's
# directory); exits non-zero if torch sees no GPU (3) or a step failed (1). The two steps are capped at 150 s and
# 400 s, under a 10-minute command limit. GPU_CHECK_DEVICE=cpu runs the same steps on the CPU: a dry run of this
# script where there is no GPU (the CUDA tests then skip; 2 pairs a case). Not yet run on a GPU.
set -uo pipefail
out="$(realpath -m "${1:-${OUT:-gpu_out}}")"
cd "$(dirname "$0")/.."
device="${GPU_CHECK_DEVICE:-cuda}"
py="${PYTHON:-python3}"
mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"

if [ "$device" = cuda ]; then
    nvidia-smi >"$out/nvidia_smi.txt" 2>&1 || true
    "$py" -c "import sys, torch; print('torch', torch.__version__, 'CUDA', torch.version.cuda, 'GPU', torch.cuda.is_available()); sys.exit(0 if torch.cuda.is_available() else 3)" \
        || { echo "gpu_check: torch sees no CUDA device" >&2; exit 3; }
fi

timing="--repeats 20 --rounds 2"
[ "$device" = cuda ] || timing="--repeats 2 --rounds 1"  # the dry run checks the steps, not the timings
status=0
timeout 150 "$py" -m pytest -q -p no:cacheprovider test/test_cuda.py test/test_network_device.py test/test_device.py 2>&1 \
    | tee "$out/gpu_tests.log" || status=1
timeout 400 "$py" -m tartanvo_ros.bench --device "$device" \
    --cases official-plain official-optimised matching-only pose-only default-pipeline \
    $timing --json "$out/bench_cuda.json" 2>&1 | tee "$out/bench_cuda.log" || status=1
exit "$status"
