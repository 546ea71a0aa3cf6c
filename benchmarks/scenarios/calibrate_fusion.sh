#!/usr/bin/env bash
# The second look's covariance fusion for a yolopose checkpoint: render the protocol's val_wrist split into DATA
# (what is missing of it; val is the recipe's), score the checkpoint on val and val_wrist with `yolopose eval`, and
# calibrate the per-camera pose errors (estimates above the checkpoint's calibrated score threshold) into
# OUT/fusion_calibration.json (+ .md). Resumable: finished steps are skipped.
# Usage: benchmarks/scenarios/calibrate_fusion.sh CHECKPOINT DATA OUT   (DATA: a recipe's DIR/data)
set -euo pipefail
ckpt=${1:?usage: calibrate_fusion.sh CHECKPOINT DATA OUT}
data=${2:?usage: calibrate_fusion.sh CHECKPOINT DATA OUT}
out=${3:?usage: calibrate_fusion.sh CHECKPOINT DATA OUT}
mkdir -p "$out"
# the split's seed, randomisation and camera come from the data protocol (yolopose/recipe/protocol.py)
read -r seed randomize camera < <(python -c "from yolopose.recipe.protocol import split; s = split('val_wrist'); print(s.seed, s.randomize, s.camera)")
ycb-grasp render-dataset --out "$data" --split val_wrist --images 100 --seed "$seed" --randomize "$randomize" \
  --camera "$camera" --format jpg --no-progress  # renders only what is missing
for split in val val_wrist; do
  [ -f "$out/eval_$split/results.json" ] || \
    yolopose eval --data "$data" --split "$split" --checkpoint "$ckpt" --out "$out/eval_$split" --no-progress
done
threshold=$(python -c "from yolopose.engine.checkpoint import load; print(load('$ckpt').score_threshold)")
csv() { ls "$out/eval_$1"/*.csv | head -1; }
ycb-grasp calibrate-fusion --data "$data" --camera scene val "$(csv val)" --camera wrist val_wrist "$(csv val_wrist)" \
  --score-threshold "$threshold" --out "$out/fusion_calibration.json"
