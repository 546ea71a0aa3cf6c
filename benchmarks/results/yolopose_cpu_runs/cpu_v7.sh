#!/usr/bin/env bash
# Phase 6 (restarted with AdamW eps 1e-12) of the yolopose_cpu lineage: box-anchored keypoints + box-pooled memory features for the
# keypoint head, pose gradient fraction 0.1, cross-ratio term off (its gradient explodes while the keypoints are
# collapsed at the box centre), lr 2e-4, 2400 iterations of 2 x 16 images (torchrun, one thread per rank).
# First start: add --init-from $RUNS/cpu_v6/checkpoints/iter_0000500; afterwards: --resume.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec torchrun --standalone --nproc_per_node 2 -m yolopose.cli train \
  --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1 loss.cross_ratio=0 keypoint_anchor=box keypoint_box_features=true \
  --device cpu --out $RUNS/cpu_v7 --iters 2400 --adam-eps 1e-12 --batch 16 --lr 2e-4 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 40 --log-every 25 --workers 0 --no-progress "$@"
