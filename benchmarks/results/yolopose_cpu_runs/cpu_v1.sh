#!/usr/bin/env bash
# the run of assets/checkpoints/yolopose_cpu (rerun with --resume to continue after an interruption)
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu --out $RUNS/cpu_v1 \
  --iters 3000 --batch 32 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 125 --keep-checkpoints 30 --log-every 25 --workers 1 --no-progress "$@"
