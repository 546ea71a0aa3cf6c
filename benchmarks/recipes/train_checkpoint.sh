#!/usr/bin/env bash
# Reproduce the shipped `yolopose_small` checkpoint end to end: render the training and held-out
# sets, pretrain the backbone on object crops, train YOLOPose, evaluate, and convert to fp16.
#
#   benchmarks/recipes/train_checkpoint.sh OUT            # CPU, the settings of assets/checkpoints/yolopose_small.md
#   DEVICE=cuda SHARDS=16 IMAGES=40000 ITERS=40000 BATCH=32 benchmarks/recipes/train_checkpoint.sh OUT   # a GPU box
#
# Environment overrides (defaults = the shipped checkpoint): IMAGES (6000), TEST_IMAGES (300),
# SHARDS (2, render processes), PRETRAIN_ITERS (2000), ITERS (4500), BATCH (8), LR_BACKBONE (5e-5),
# WORKERS (1), DEVICE (cpu). Every step resumes: rerun the same command after an interruption.
# Needs the YCB models ($YCB_GRASP_MODELS or `ycb-grasp download-assets`).
set -euo pipefail
OUT=${1:?usage: benchmarks/recipes/train_checkpoint.sh OUT_DIR}
IMAGES=${IMAGES:-6000} TEST_IMAGES=${TEST_IMAGES:-300} SHARDS=${SHARDS:-2}
PRETRAIN_ITERS=${PRETRAIN_ITERS:-2000} ITERS=${ITERS:-4500} BATCH=${BATCH:-8}
LR_BACKBONE=${LR_BACKBONE:-5e-5} WORKERS=${WORKERS:-1} DEVICE=${DEVICE:-cpu}
export MUJOCO_GL=${MUJOCO_GL:-egl}

echo "== render $IMAGES training images ($SHARDS shards) and $TEST_IMAGES held-out images"
pids=()
for ((i = 0; i < SHARDS; i++)); do
  ycb-grasp render-dataset --out "$OUT/data/train" --images "$IMAGES" --seed 0 --randomize lighting,table,camera \
    --camera-size 320 240 --format jpg --images-per-scene 4 --shard "$i/$SHARDS" --no-progress &
  pids+=($!)
done
for pid in "${pids[@]}"; do wait "$pid"; done
ycb-grasp render-dataset --out "$OUT/data/test" --split test --images "$TEST_IMAGES" --seed 999 \
  --camera-size 320 240 --format jpg

echo "== pretrain the backbone on object crops"
weights="$OUT/pretrain/resnet18_crops.safetensors"
if [[ ! -f "$weights" ]]; then
  yolopose pretrain-backbone --data "$OUT/data/train/train_synt" --out "$weights" --iters "$PRETRAIN_ITERS" \
    --batch 64 --val "$OUT/data/test/test" --device "$DEVICE"
fi

echo "== train YOLOPose (small preset)"
resume=()
[[ -f "$OUT/run/checkpoints/latest.txt" ]] && resume=(--resume)
yolopose train --data "$OUT/data/train/train_synt" --config small --out "$OUT/run" --iters "$ITERS" \
  --batch "$BATCH" --workers "$WORKERS" --ckpt-every 250 --keep-checkpoints 4 --no-augment --seed 0 \
  --log-every 25 --backbone-weights "$weights" --lr-backbone "$LR_BACKBONE" --device "$DEVICE" "${resume[@]}"

echo "== evaluate on the held-out set and convert for release"
yolopose eval --data "$OUT/data/test" --split test --checkpoint "$OUT/run" --out "$OUT/eval" --visualize 4 \
  --device "$DEVICE"
yolopose convert --checkpoint "$OUT/run" --out "$OUT/yolopose_small"
echo "done: $OUT/yolopose_small.{safetensors,json}; report $OUT/eval/results.md"
