#!/usr/bin/env bash
# The scenario leaderboard: 126 seeded episodes per estimator and scenario (pick, clutter, shift) on seeds 20000..20125,
# which nothing was tuned on (the clutter layout was checked on seeds 10000..10041).
# Resumable: rerun the same command to continue. Usage: benchmarks/scenarios/leaderboard.sh OUT [WORKERS]
set -euo pipefail
out=${1:?usage: leaderboard.sh OUT [WORKERS]}
workers=${2:-2}
common=(--episodes 126 --seed 20000 --workers "$workers" --out "$out" --resume --no-progress)
run() { ycb-grasp evaluate --scenario "$@" "${common[@]}"; }
run pick --estimator oracle
run pick --estimator yolopose
run clutter --estimator oracle
run clutter --estimator noisy --noise-t 0.01 --noise-r 5
run clutter --estimator noisy --noise-t 0.02 --noise-r 5
run clutter --estimator yolopose
run shift --estimator oracle
run shift --estimator yolopose
run clutter --estimator noisy --noise-t 0.005 --noise-r 5
for scenario in clutter shift; do
  run "$scenario" --estimator yolopose --no-support-plane
  run "$scenario" --estimator yolopose-epnp
done
for scenario in pick clutter shift; do
  run "$scenario" --estimator yolopose --target-score-threshold 0.15
done
for scenario in clutter shift pick; do
  run "$scenario" --estimator yolopose --refine
done
for scenario in clutter shift pick; do
  run "$scenario" --estimator yolopose --refine --target-score-threshold 0.15
done
# the scripted policy's second look from the wrist camera, render-and-compare judging in the wrist image
run clutter --estimator yolopose --refine --target-score-threshold 0.15 --second-look --policy-arg fusion=compare
