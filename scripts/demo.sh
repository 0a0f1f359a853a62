#!/usr/bin/env bash
# The main job on the bundled defaults: set up the pinned environment, generate the bundled sample
# recording (a synthetic EuRoC-format sequence with exact ground truth, a few seconds), replay it offline
# through the same pipeline the node runs with the bundled default model, and print the scores.
# Results land in out/demo/ (metrics.json, summary.md, TUM trajectories, plots, an MCAP bag).
set -euo pipefail
OUT="$(realpath -m "${OUT:-$(dirname "$0")/../out}")"  # a relative OUT= is the caller's, not the repository's
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
VENV="${VENV:-.venv}"
"$VENV/bin/tartanvo-synth" sample --out "$OUT/sample" --frames "${FRAMES:-200}"
"$VENV/bin/tartanvo-replay" "$OUT/sample" --out "$OUT/demo"
echo
cat "$OUT/demo/summary.md"
echo
echo "results: $OUT/demo (plot: $OUT/demo/trajectory.png, Foxglove-ready bag: $OUT/demo/bag/bag.mcap)"
