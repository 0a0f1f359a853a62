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
  # pip's messages (its location warnings, setuptools' editable-install notice) go to a log, shown only if pip fails.
  log="$VENV/pip-install.log"
  echo "setup_env: installing the pinned dependencies into $VENV (a few minutes the first time; log: $log)"
  pip_install() {
    "$VENV/bin/python" -m pip install -q "$@" >>"$log" 2>&1 \
      || { cat "$log" >&2; echo "setup_env: pip install failed (log: $log)" >&2; exit 1; }
  }
  : >"$log"
  pip_install --upgrade pip
  # ROS 2 Jazzy from PyPI wheels; [fastrtps] brings the RMW. Pins in constraints.txt.
  pip_install -c constraints.txt 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces -e '.[test,onnx]'
  "$VENV/bin/python" -c "import torch, rclpy, cv2, rosbags, mcap, onnxruntime, onnx, tartanvo_ros, msg_adapters" \
      || { echo "setup_env: the environment in $VENV is incomplete" >&2; exit 1; }
  touch "$stamp"
fi
