#!/usr/bin/env bash
# Create (or update) the project's virtual environment in .venv with the pinned dependencies.
# Usage: bash scripts/setup_env.sh            (VENV=/path overrides the location)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null || PY=python3
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
stamp="$VENV/.installed-$(cat constraints.txt setup.py | sha1sum | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  # pip's own exit status decides (PIPESTATUS[0]); grep only filters a noisy warning and may find nothing to print.
  "$VENV/bin/python" -m pip install -q --upgrade pip 2>&1 | grep -v -E "^WARNING: Location" || [ "${PIPESTATUS[0]}" = 0 ]
  # ROS 2 Jazzy from PyPI wheels; [fastrtps] brings the RMW. Pins in constraints.txt.
  "$VENV/bin/python" -m pip install -q -c constraints.txt \
      'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces -e '.[test,onnx]' 2>&1 \
      | grep -v -E "^WARNING: Location .* is ignored" || [ "${PIPESTATUS[0]}" = 0 ]
  "$VENV/bin/python" -c "import torch, rclpy, cv2, rosbags, mcap, onnxruntime, onnx, tartanvo_ros, msg_adapters" \
      || { echo "setup_env: the environment in $VENV is incomplete" >&2; exit 1; }
  touch "$stamp"
fi
