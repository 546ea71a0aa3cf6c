#!/usr/bin/env bash
# One look against two looks (the scripted policy's second look from the wrist camera), on dev seeds from
# 10000, one process per run: clutter (noisy 20 mm: 126 episodes, also with fusion=best; oracle and the
# shipped yolopose: 42 episodes) and clear (the 20 stored scenes, near-to-far; noisy 20 mm and yolopose),
# each without and with --second-look; then the paired table by the target's visible fraction.
# Resumable: rerun the same command. Usage: benchmarks/scenarios/second_look.sh OUT [RESULTS]
set -euo pipefail
out=${1:?usage: second_look.sh OUT [RESULTS]}
results=${2:-$out}
common=(--seed 10000 --workers 1 --resume --no-progress --out "$out")
pick=(--scenario clutter "${common[@]}")
clear=(--scenario clear --ordering nearest_first "${common[@]}")
for look in "" --second-look; do
  ycb-grasp evaluate --estimator noisy --noise-t 0.02 --episodes 126 "${pick[@]}" $look
  ycb-grasp evaluate --estimator oracle --episodes 42 "${pick[@]}" $look
  ycb-grasp evaluate --estimator yolopose --episodes 42 "${pick[@]}" $look
  ycb-grasp evaluate --estimator noisy --noise-t 0.02 "${clear[@]}" $look
  ycb-grasp evaluate --estimator yolopose "${clear[@]}" $look
done
ycb-grasp evaluate --estimator noisy --noise-t 0.02 --episodes 126 "${pick[@]}" --second-look --policy-arg fusion=best
python "$(dirname "$0")/../experiments/second_look_report.py" "$out" "$results"
