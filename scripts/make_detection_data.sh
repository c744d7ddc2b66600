#!/usr/bin/env bash
# The detector's data: every map, crowd density and lighting preset (suites default, crowd, street, corridor, night),
# three disjoint seed sets: train (seed 101), val (202, for selection) and test (303, held out: never used for
# training or selection). Sequences are short (40 frames = 4 s) so that there are many independent scenes.
# Resumable: running it again completes what is missing.  Usage: scripts/make_detection_data.sh [DATA_DIR] [WORKERS]
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data/detection}
WORKERS=${2:-2}
SIMVAL=${SIMVAL:-.venv/bin/simval}
export MUJOCO_GL=${MUJOCO_GL:-egl}
# suite:train sequences:val sequences:test sequences
for spec in default:24:3:3 crowd:10:2:2 street:16:3:3 corridor:8:1:1 night:10:2:2; do
  IFS=: read -r suite ntrain nval ntest <<<"$spec"
  $SIMVAL generate --suite "$suite" --out "$DATA/train/$suite" --sequences "$ntrain" --frames 40 --seed 101 --workers "$WORKERS"
  $SIMVAL generate --suite "$suite" --out "$DATA/val/$suite" --sequences "$nval" --frames 40 --seed 202 --workers "$WORKERS"
  $SIMVAL generate --suite "$suite" --out "$DATA/test/$suite" --sequences "$ntest" --frames 40 --seed 303 --workers "$WORKERS"
done
