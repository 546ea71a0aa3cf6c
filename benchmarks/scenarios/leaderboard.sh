#!/usr/bin/env bash
# The scenario leaderboard: 126 seeded episodes per estimator and scenario on seeds 20000..20125,
# which nothing was tuned on (the clutter layout was checked on seeds 10000..10041).
# Resumable: rerun the same command to continue. Usage: benchmarks/scenarios/leaderboard.sh OUT [WORKERS]
set -euo pipefail
out=${1:?usage: leaderboard.sh OUT [WORKERS]}
workers=${2:-2}
common=(--episodes 126 --seed 20000 --workers "$workers" --out "$out" --resume --no-progress)
for scenario in clutter shift; do
  ycb-grasp evaluate --scenario "$scenario" --estimator oracle "${common[@]}"
  ycb-grasp evaluate --scenario "$scenario" --estimator yolopose "${common[@]}"
done
for sigma in 0.01 0.02 0.005; do
  ycb-grasp evaluate --scenario clutter --estimator noisy --noise-t "$sigma" --noise-r 5 "${common[@]}"
done
for scenario in clutter shift; do
  ycb-grasp evaluate --scenario "$scenario" --estimator yolopose --no-support-plane "${common[@]}"
  ycb-grasp evaluate --scenario "$scenario" --estimator yolopose-epnp "${common[@]}"
done
