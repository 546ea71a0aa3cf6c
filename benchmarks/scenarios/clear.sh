#!/usr/bin/env bash
# Clear the table (YCBClear-v0): the stored 20 scenes in both orderings, for the oracle and the
# shipped YOLOPose estimator, then a fresh set of 20 scenes (--scene-seed) for both.
# Resumable: rerun the same command. Usage: benchmarks/scenarios/clear.sh OUT [WORKERS]
set -euo pipefail
out=${1:?usage: clear.sh OUT [WORKERS]}
workers=${2:-2}
common=(--scenario clear --ordering nearest_first random --workers "$workers" --resume --no-progress)
for estimator in oracle yolopose; do
  ycb-grasp evaluate --estimator "$estimator" --out "$out" "${common[@]}"
done
ycb-grasp evaluate --estimator yolopose --target-score-threshold 0.15 --out "$out" "${common[@]}"
for estimator in oracle yolopose; do
  ycb-grasp evaluate --estimator "$estimator" --scene-seed 7 --out "$out/fresh_scenes" "${common[@]}"
done
