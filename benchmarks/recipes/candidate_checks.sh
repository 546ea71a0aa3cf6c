#!/usr/bin/env bash
# What a finished `yolopose recipe` run's release must show before it replaces the shipped checkpoint, in one
# resumable script: its test scores (the recipe scored them) beside the shipped file's on the same renders; the
# weight average against the trained weights on dev (ema_vs_trained.py, when the last phase kept one); the int8 IR of
# `yolopose quantize` (calibrated on val) scored on test against the release's bf16 score (ship int8 when the
# AUC drops <= 0.5); the second look's per-camera errors (calibrate_fusion.sh).
# Usage: benchmarks/recipes/candidate_checks.sh RUN OUT
set -euo pipefail
run=${1:?usage: candidate_checks.sh RUN OUT}
out=${2:?usage: candidate_checks.sh RUN OUT}
here=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$out"
release="$run/release/yolopose"
[ -f "$release.safetensors" ] || { echo "$run has no release file yet: let \`yolopose recipe\` finish" >&2; exit 2; }
last=$(ls -d "$run"/train/*/ | sort | tail -1)
if [ ! -f "$out/ema_vs_trained.md" ] && python -c "import json,sys; sys.exit(0 if json.load(open('$last/run.json')).get('ema_decay') else 1)"; then
  python "$here/experiments/ema_vs_trained.py" --run "$last" --data "$run/data" --split dev --images 100 --out "$out/ema_vs_trained.md"
fi
[ -f "$release.int8.xml" ] || yolopose quantize --checkpoint "$release" --data "$run/data" --split val --no-progress
[ -f "$out/test_int8/results.json" ] || yolopose eval --data "$run/data" --split test --checkpoint "$release" \
  --runtime openvino --precision int8 --out "$out/test_int8" --no-progress
bash "$here/scenarios/calibrate_fusion.sh" "$release" "$run/data" "$out/fusion"
shipped="$here/../assets/checkpoints/yolopose_cpu"
for report in "$run"/eval/*/; do  # the shipped file on the same renders (its model card's numbers are another render)
  split=$(basename "$report")
  [ -f "$out/shipped_$split/results.json" ] || yolopose eval --data "$run/data" --split "$split" --checkpoint "$shipped" \
    --out "$out/shipped_$split" --no-progress
  echo "$split: release, shipped"; grep -h "^| MEAN" "$report/results.md" "$out/shipped_$split/results.md"
done
echo "test_int8"; grep "^| MEAN" "$out/test_int8/results.md"
