#!/usr/bin/env bash
# Run every benchmark once, writing tables to the terminal and JSON to OUT (default runs/bench).
# Usage: scripts/bench_all.sh [OUT]
set -uo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/bench}
mkdir -p "$out"
run() {
  local name=$1; shift
  echo "=== simval bench $name $*"
  local t0=$SECONDS
  .venv/bin/simval bench "$name" --json "$out/$name.json" "$@" || echo "!!! simval bench $name failed"
  echo "=== $name took $((SECONDS - t0)) s"
}
run sim
run sensors
run metrics
run tracker
run tracking-kitti
run detector --configs wheelchair_cpu wheelchair --threads 1 2
run predictor
run prediction-ethucy
run prediction-sim
run generate
run pipeline
