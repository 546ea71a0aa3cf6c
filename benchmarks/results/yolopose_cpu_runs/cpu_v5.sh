#!/usr/bin/env bash
# Phase 4 of the yolopose_cpu run: from probe_b iteration 300 (the shipped file + 300 iterations with 10 % of the
# pose gradient reaching the decoder), the same fraction, lr 1e-4, 4500 iterations of 2 x 16 images (torchrun, one
# thread per rank: two single-thread processes train ~1.6x faster than one two-thread process here).
# First start: add --init-from $RUNS/probe_b/checkpoints/iter_0000300; afterwards: --resume.
: "${DATA:?}" "${RUNS:?}" "${BACKBONES:?}"   # the folders named in README.md
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
exec torchrun --standalone --nproc_per_node 2 -m yolopose.cli train \
  --data $DATA/ycbsim/train_synt $DATA/ycbsim_b/train_synt --config cpu \
  --set loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1 --device cpu \
  --out $RUNS/cpu_v5 --iters 4500 --batch 16 --lr 1e-4 --no-augment --cache-features \
  --backbone-weights $BACKBONES/efficientnet_lite0_imagenet.safetensors \
  --ckpt-every 100 --keep-checkpoints 60 --log-every 25 --workers 0 --no-progress "$@"
