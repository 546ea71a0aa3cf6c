#!/usr/bin/env bash
# train_c5_stages against the frozen backbone on dev, as a fine-tune of a recipe's release: 400 iterations of every
# loss term on the recipe's training splits (cached maps), once per arm, then `yolopose eval` of each arm and of the
# release on all of dev. Resumable per arm. Usage: benchmarks/experiments/c5_stages_probe.sh RUN OUT
#   RUN: a `yolopose recipe` folder of the cpu recipe (its data, features, backbone and release); OUT: a new folder
set -euo pipefail
run=${1:?usage: c5_stages_probe.sh RUN OUT}
out=${2:?usage: c5_stages_probe.sh RUN OUT}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} OMP_WAIT_POLICY=PASSIVE
for arm in frozen c5; do
  extra=(); [ "$arm" = c5 ] && extra=(train_c5_stages=true)
  resume=(); [ -f "$out/$arm/checkpoints/latest.txt" ] && resume=(--resume)
  yolopose train --data "$run"/data/train_synt "$run"/data/train_clutter "$run"/data/train_shift "$run"/data/train_wrist \
    --out "$out/$arm" --config cpu --batch 32 --lr 2e-5 --lr-drop 0.75 --adam-eps 1e-12 --workers 0 --no-augment \
    --seed 1 --cache-features --feature-cache-dir "$run/features" \
    --backbone-weights "$run/backbone/efficientnet_lite0_imagenet.safetensors" \
    --init-from "$run/release/yolopose.safetensors" --iters 400 --ckpt-every 100 --log-every 25 --no-progress "${resume[@]}" \
    --set query_selection=true 'translation_anchor="box"' translation_box_input=true loss.pose_warmup_iters=0 \
    loss.pose_grad_to_decoder=0.1 "${extra[@]}"
done
for arm in frozen c5; do
  [ -f "$out/eval_$arm/results.json" ] || yolopose eval --data "$run/data" --split dev --checkpoint "$out/$arm" --out "$out/eval_$arm" --no-progress
done
[ -f "$out/eval_release/results.json" ] || yolopose eval --data "$run/data" --split dev --checkpoint "$run/release/yolopose.safetensors" \
  --out "$out/eval_release" --no-progress
grep -H "^| MEAN" "$out"/eval_*/results.md
