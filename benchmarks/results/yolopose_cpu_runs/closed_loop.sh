#!/usr/bin/env bash
set -euo pipefail
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL=egl YCB_GRASP_MODELS="${YCB_GRASP_MODELS:?the YCB models}"
cd "$(dirname "$0")/../../.."   # the repository root
C="--episodes 63 --workers 2 --out benchmarks/results/closed_loop --no-progress"
date
ycb-grasp evaluate --estimator oracle --resume $C
ycb-grasp evaluate --estimator yolopose $C
ycb-grasp evaluate --estimator yolopose --no-support-plane $C
ycb-grasp evaluate --estimator noisy --sweep --sweep-levels 0.005 0.01 0.02 0.04 --noise-r 5 $C
ycb-grasp evaluate --estimator noisy --noise-t 0.01 --noise-r 5 --miss 0.1 $C
date; echo done
