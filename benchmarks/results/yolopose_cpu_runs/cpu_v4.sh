#!/usr/bin/env bash
# Phase 4 (continuation of assets/checkpoints/yolopose_cpu, phase-3 settings, a new 3000-iteration schedule).
# First start: add --init-from assets/checkpoints/yolopose_cpu.safetensors; afterwards: --resume.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=false \
  --out $RUNS/cpu_v4 --iters 3000 --batch 32 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 40 --log-every 25 --workers 1 --no-progress "$@"
