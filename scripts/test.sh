#!/usr/bin/env bash
# Set up the pinned environment and run the whole test suite (the command CI runs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
VENV="${VENV:-.venv}"
# DDS traffic stays on this machine; tests pick their own ROS_DOMAIN_IDs on top of this default.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-57}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
"$VENV/bin/python" -m mypy --strict msg_adapters
"$VENV/bin/python" -m pytest -q "$@"
