#!/usr/bin/env bash
# The shipped UniMT weights and the LiDAR-only comparison, trained with the same budget on the data of
# scripts/make_detection_data.sh. Each run is resumable: run the same line again after an interruption.
#   scripts/train_unimt.sh fusion 0      # wheelchair_cpu, seed 0 -> runs/unimt/fusion_s0
#   scripts/train_unimt.sh lidar 0       # its LiDAR-only ablation, seed 0 -> runs/unimt/lidar_s0
# A warm restart from trained weights (fresh optimiser, the cyclic schedule again, here with a lower peak):
#   INIT=weights/unimt/wheelchair_cpu.pt STEPS=6000 PEAK=3 WARMUP=0.05 scripts/train_unimt.sh fusion 0
#                                        # -> runs/unimt/fusion_warm_s0
# A LiDAR-only warm-up before fusion (the fusion run starts from LiDAR-only weights; image backbone and MME fresh):
#   INIT_LIDAR=runs/unimt/lidar_warm_s0/best.pt STEPS=3500 scripts/train_unimt.sh fusion 0
#                                        # -> runs/unimt/fusion_fromlidar_s0
# Then scripts/ship_unimt.py copies the best fusion checkpoint to weights/unimt/ with its card.
set -euo pipefail
cd "$(dirname "$0")/.."
VARIANT=${1:?fusion or lidar}
SEED=${2:-0}
STEPS=${STEPS:-5000}
DATA=${DATA:-data/detection}
OUT=${OUT:-runs/unimt/${VARIANT}${REFINE:+_refine}${INIT:+_warm}${INIT_LIDAR:+_fromlidar}_s${SEED}}
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL=${MUJOCO_GL:-egl}
extra=()
[ "$VARIANT" = lidar ] && extra+=(--lidar-only)
[ -n "${REFINE:-}" ] && extra+=(--refine-references)
[ -n "${INIT:-}" ] && extra+=(--init-weights "$INIT")
[ -n "${INIT_LIDAR:-}" ] && extra+=(--init-lidar "$INIT_LIDAR")
[ -n "${PEAK:-}" ] && extra+=(--peak-mult "$PEAK")
[ -n "${WARMUP:-}" ] && extra+=(--warmup "$WARMUP")
[ -n "${EMA:-}" ] && extra+=(--ema "$EMA")
resume=()
[ -f "$OUT/checkpoint.pt" ] && resume+=(--resume)
mkdir -p "$OUT"
exec .venv/bin/simval train detector --config wheelchair_cpu "${extra[@]}" \
  --data "$DATA/train" --val "$DATA/val" --val-stride 2 --out "$OUT" \
  --steps "$STEPS" --batch-size 2 --seed "$SEED" --threads 1 --eval-every 1000 "${resume[@]}" --no-progress
