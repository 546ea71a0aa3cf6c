#!/usr/bin/env bash
# Phase 3 of the yolopose_cpu run: from runs/cpu_v2 iteration 500 (detection-trained: 200 + 500 iterations with the
# pose terms off), all paper terms at full weight, the pose terms training the keypoint/translation heads and
# RotEst only (loss.pose_grad_to_decoder=false). Rerun with --resume after an interruption.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=false \
  --out $RUNS/cpu_v3 --iters 1300 --batch 32 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 30 --log-every 25 --workers 1 --no-progress "$@"
