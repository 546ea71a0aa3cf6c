#!/usr/bin/env bash
# Probe c: continuation of assets/checkpoints/yolopose_cpu (phase-3 settings), 300 iterations, the pose terms'
# gradient reaching the decoder at fraction 0.1. First start: add --init-from /work/main/assets/checkpoints/yolopose_cpu.safetensors.
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec yolopose train --data /root/.cache/yolopose/data/ycbsim/train_synt /root/.cache/yolopose/data/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1 \
  --out /root/.cache/yolopose/runs/probe_c --iters 300 --batch 32 --no-augment --cache-features \
  --backbone-weights ~/.cache/yolopose/backbones/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 10 --log-every 25 --workers 0 --no-progress "$@"
