#!/usr/bin/env bash
# Probe g: box-anchored keypoints + box-pooled memory features from the shipped file, pose gradient fraction 1, 1000 x 16 images.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec yolopose train --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1 keypoint_anchor=box keypoint_box_features=true \
  --out $RUNS/probe_g --iters 1000 --batch 16 --lr 1e-4 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 20 --log-every 25 --workers 0 --no-progress "$@"
