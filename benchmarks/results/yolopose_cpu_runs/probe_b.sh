#!/usr/bin/env bash
# Probe b: continuation of assets/checkpoints/yolopose_cpu (phase-3 settings), 300 iterations, the pose terms'
# gradient reaching the decoder at fraction 0.1. First start: add --init-from assets/checkpoints/yolopose_cpu.safetensors.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1 \
  --out $RUNS/probe_b --iters 300 --batch 32 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 10 --log-every 25 --workers 0 --no-progress "$@"
