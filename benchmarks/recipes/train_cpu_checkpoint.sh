#!/usr/bin/env bash
# Reproduce the shipped `yolopose_cpu` checkpoint end to end on a CPU (the `cpu` preset): render the
# training and held-out sets, convert the ImageNet EfficientNet-Lite0 weights, train with cached
# backbone features and bf16, evaluate on both held-out sets, and convert to fp16 for release.
#
#   benchmarks/recipes/train_cpu_checkpoint.sh OUT                   # the settings of assets/checkpoints/yolopose_cpu.md
#   DEVICE=cuda ITERS=20000 benchmarks/recipes/train_cpu_checkpoint.sh OUT   # the same recipe on a GPU
#   INIT_FROM=assets/checkpoints/yolopose_cpu.safetensors benchmarks/recipes/train_cpu_checkpoint.sh OUT
#                                                            # continue from the committed weights: the last phase
#                                                            # only (a new schedule of ITERS iterations)
#
# Environment overrides: IMAGES_A (12000, seed 0), IMAGES_B (16000, seed 1), TEST_IMAGES (300 per held-out split),
# SHARDS (2 render processes), ITERS (the last phase, 6c: 2400), BATCH (32), RANKS (2 torchrun ranks of BATCH / RANKS
# images, one thread each, for phases 5, 6b, 6c: faster than one two-thread process on 2 cores), DEVICE (cpu),
# INIT_FROM (none: all phases).
# Every step resumes: rerun the same command after an interruption. Needs the YCB models
# ($YCB_GRASP_MODELS or `ycb-grasp download-assets`) and `pip install -e ".[weights]"`.
set -euo pipefail
OUT=${1:?usage: benchmarks/recipes/train_cpu_checkpoint.sh OUT_DIR}
IMAGES_A=${IMAGES_A:-12000} IMAGES_B=${IMAGES_B:-16000} TEST_IMAGES=${TEST_IMAGES:-300} SHARDS=${SHARDS:-2}
ITERS=${ITERS:-2400} BATCH=${BATCH:-32} RANKS=${RANKS:-2} DEVICE=${DEVICE:-cpu}
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}

render_train() {  # root images seed
  local pids=()
  for ((i = 0; i < SHARDS; i++)); do
    ycb-grasp render-dataset --out "$1" --images "$2" --seed "$3" --randomize lighting,table,camera \
      --format jpg --images-per-scene 4 --shard "$i/$SHARDS" --no-progress &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
}

echo "== render $IMAGES_A + $IMAGES_B training images (640x480) and 2 x $TEST_IMAGES held-out images"
render_train "$OUT/data/ycbsim" "$IMAGES_A" 0
render_train "$OUT/data/ycbsim_b" "$IMAGES_B" 1
ycb-grasp render-dataset --out "$OUT/data/ycbsim_test" --split test --images "$TEST_IMAGES" --seed 1000 --format jpg
ycb-grasp render-dataset --out "$OUT/data/ycbsim_test" --split test_randomized --images "$TEST_IMAGES" --seed 2000 \
  --randomize lighting,table,camera --format jpg

echo "== ImageNet EfficientNet-Lite0 weights"
weights="$OUT/efficientnet_lite0_imagenet.safetensors"
[[ -f "$weights" ]] || yolopose convert-backbone --arch efficientnet_lite0 --out "$weights"

train() {  # run-folder iterations init-from lr ranks batch overrides-and-flags... (resumes a run folder that has checkpoints)
  local run=$1 iters=$2 init=$3 lr=$4 ranks=$5 batch=$6; shift 6
  local extra=() launch=(yolopose)
  if [[ -f "$OUT/$run/checkpoints/latest.txt" ]]; then extra=(--resume)
  elif [[ -n "$init" ]]; then extra=(--init-from "$init"); fi
  if ((ranks > 1)); then launch=(env OMP_NUM_THREADS=1 torchrun --standalone --nproc_per_node "$ranks" -m yolopose.cli); fi
  "${launch[@]}" train --data "$OUT/data/ycbsim/train_synt" "$OUT/data/ycbsim_b/train_synt" --config cpu --set "$@" \
    --out "$OUT/$run" --iters "$iters" --batch $((batch / ranks)) --lr "$lr" --no-augment --cache-features \
    --backbone-weights "$weights" --ckpt-every 100 --keep-checkpoints 30 --log-every 25 --workers 0 \
    --device "$DEVICE" --no-progress "${extra[@]}"
}
echo "== train YOLOPose (cpu preset), in the phases of the shipped checkpoint"
# 1: detection terms only, 200 iterations; 2: from 1, pose terms off for 500 iterations (its first 500 of 2100);
# 3: from 2, every term at the paper's weight, the pose terms training the pose heads and RotEst only (1300);
# 4: from 3, 10 % of the pose terms' gradient reaching the decoder (300); 5: from 4, the same at lr 1e-4 (4500);
# phases 1-5 use the paper's keypoint head (image-anchored, no box-pooled features).
# 6a-c: from 5, box-anchored keypoints reading box-pooled memory features (new parameters start fresh), the
# cross-ratio term off while the keypoints leave the box centre: 6a 400 iterations of 16 images, 6b 500 of 32,
# 6c ITERS (2400) of 32 with AdamW eps 1e-12 (INIT_FROM set: phase 6c only, from those weights).
PAPER_HEAD=(keypoint_anchor=image keypoint_box_features=false)
BOX_HEAD=(keypoint_anchor=box keypoint_box_features=true loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1
          loss.cross_ratio=0)
if [[ -z "${INIT_FROM:-}" ]]; then
  train phase1 200 "" 2e-4 1 32 "${PAPER_HEAD[@]}" loss.keypoint_l1=0 loss.cross_ratio=0 loss.pose=0 \
    loss.pose_grad_to_decoder=1 loss.pose_warmup_iters=0 --lr-drop 1.0
  train phase2 2100 "$OUT/phase1/checkpoints/iter_0000200" 2e-4 1 32 "${PAPER_HEAD[@]}" loss.pose_warmup_iters=500 \
    loss.pose_grad_to_decoder=1 --stop-at 500
  train phase3 1300 "$OUT/phase2/checkpoints/iter_0000500" 2e-4 1 32 "${PAPER_HEAD[@]}" loss.pose_warmup_iters=0 \
    loss.pose_grad_to_decoder=0
  train phase4 300 "$OUT/phase3/checkpoints/iter_0001300" 2e-4 1 32 "${PAPER_HEAD[@]}" loss.pose_warmup_iters=0 \
    loss.pose_grad_to_decoder=0.1
  train phase5 4500 "$OUT/phase4/checkpoints/iter_0000300" 1e-4 "$RANKS" "$BATCH" "${PAPER_HEAD[@]}" \
    loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1
  train phase6a 3000 "$OUT/phase5/checkpoints/iter_0004500" 2e-4 1 16 "${BOX_HEAD[@]}" --stop-at 400
  train phase6b 3000 "$OUT/phase6a/checkpoints/iter_0000400" 2e-4 "$RANKS" "$BATCH" "${BOX_HEAD[@]}" --stop-at 500
fi
train run "$ITERS" "${INIT_FROM:-$OUT/phase6b/checkpoints/iter_0000500}" 2e-4 "$RANKS" "$BATCH" "${BOX_HEAD[@]}" \
  --adam-eps 1e-12

echo "== evaluate on the held-out sets and convert for release"
for split in test test_randomized; do
  yolopose eval --data "$OUT/data/ycbsim_test" --split "$split" --checkpoint "$OUT/run" --out "$OUT/eval_$split" \
    --visualize 4 --device "$DEVICE" --no-progress
done
yolopose convert --checkpoint "$OUT/run" --out "$OUT/yolopose_cpu"
echo "done: $OUT/yolopose_cpu.{safetensors,json}; reports $OUT/eval_*/results.md"
