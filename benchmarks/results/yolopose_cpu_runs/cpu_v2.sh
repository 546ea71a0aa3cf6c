#!/usr/bin/env bash
# Phase 2 of the yolopose_cpu run: from the detection-only phase 1 (runs/cpu_v2_phase1: 200 iterations with
# --set loss.keypoint_l1=0 loss.cross_ratio=0 loss.pose=0), pose terms off for 500 more iterations, ramped in
# over the next 500, then the paper's weights. Rerun with --resume after an interruption.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu --set loss.pose_warmup_iters=500 \
  --out $RUNS/cpu_v2 --iters 2100 --batch 32 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 30 --log-every 25 --workers 1 --no-progress "$@"
