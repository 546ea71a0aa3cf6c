#!/usr/bin/env bash
# Probe j: phase 6c's settings with the cross-ratio term back on (paper weight 1), from 6c iteration 2400,
# lr 2e-5 (6c's final lr), 300 iterations of 2 x 16: does the paper's term hurt once the keypoints have spread?
# First start: add --init-from $RUNS/cpu_v7/checkpoints/iter_0002400; afterwards: --resume.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec torchrun --standalone --nproc_per_node 2 -m yolopose.cli train \
  --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1 keypoint_anchor=box keypoint_box_features=true \
  --device cpu --out $RUNS/probe_j --iters 300 --adam-eps 1e-12 --batch 16 --lr 2e-5 --lr-drop 1.0 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 40 --log-every 25 --workers 0 --no-progress "$@"
