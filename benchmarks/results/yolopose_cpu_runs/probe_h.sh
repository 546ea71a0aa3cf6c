#!/usr/bin/env bash
# Probe h: box-anchored keypoints + box-pooled memory, fraction 0.1, cross-ratio term off (its gradient explodes on collapsed keypoints), lr 2e-4, from the shipped file.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.cross_ratio=0 loss.pose_grad_to_decoder=0.1 keypoint_anchor=box keypoint_box_features=true \
  --out $RUNS/probe_h --iters 3000 --batch 16 --lr 2e-4 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 40 --log-every 25 --workers 0 --no-progress "$@"
