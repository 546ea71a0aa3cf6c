#!/usr/bin/env bash
# the run of assets/checkpoints/yolopose_cpu (rerun with --resume to continue after an interruption)
export OMP_WAIT_POLICY=PASSIVE
exec yolopose train --data /root/.cache/yolopose/data/ycbsim/train_synt /root/.cache/yolopose/data/ycbsim_b/train_synt --config cpu --out /root/.cache/yolopose/runs/cpu_v1 \
  --iters 3000 --batch 32 --no-augment --cache-features \
  --backbone-weights ~/.cache/yolopose/backbones/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 125 --keep-checkpoints 30 --log-every 25 --workers 1 --no-progress "$@"
