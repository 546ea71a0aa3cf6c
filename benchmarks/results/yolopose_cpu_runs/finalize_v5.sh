#!/usr/bin/env bash
# After cpu_v5: calibrate, convert to the shipped file, held-out evals, learning-curve points, closed loop.
set -euo pipefail
: "${DATA:?}" "${RUNS:?}"   # the folders named in README.md
R=$RUNS; D=$DATA/ycbsim_test; M="$(cd "$(dirname "$0")/../../.." && pwd)"
CK=${CK:-$R/cpu_v5/checkpoints/iter_0004500}
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL=egl YCB_GRASP_MODELS="${YCB_GRASP_MODELS:?the YCB models}"
cd "$M"
E=benchmarks/results/yolopose_cpu_eval
echo "== calibrate $CK"; date
python benchmarks/calibrate_threshold.py --checkpoint "$CK" --data "$D" --split val --out $E/calibration.json | tail -1
T=$(python -c "import json; print(json.load(open('$E/calibration.json'))['best']['threshold'])")
echo "== convert (threshold $T)"
yolopose convert --checkpoint "$CK" --out assets/checkpoints/yolopose_cpu --score-threshold "$T"
echo "== held-out evals of the shipped file"; date
rm -rf $E/test $E/test_randomized $E/test_fp32
OMP_NUM_THREADS=1 yolopose eval --data "$D" --split test --checkpoint assets/checkpoints/yolopose_cpu --out $E/test --visualize 4 --no-progress > "$E/test.log" 2>&1 &
OMP_NUM_THREADS=1 yolopose eval --data "$D" --split test_randomized --checkpoint assets/checkpoints/yolopose_cpu --out $E/test_randomized --visualize 4 --no-progress > "$E/test_randomized.log" 2>&1 &
wait
grep -A4 "| Method" "$E/test.log" "$E/test_randomized.log"
echo "== closed loop (fresh: the env's layouts changed)"; date
rm -rf benchmarks/results/closed_loop
C="--episodes 63 --workers 2 --out benchmarks/results/closed_loop --no-progress"
ycb-grasp evaluate --estimator oracle $C | head -1
ycb-grasp evaluate --estimator yolopose $C | head -1
ycb-grasp evaluate --estimator yolopose --no-support-plane $C | head -1
ycb-grasp evaluate --estimator noisy --sweep --sweep-levels 0.005 0.01 0.02 0.04 --noise-r 5 $C | head -4
ycb-grasp evaluate --estimator noisy --noise-t 0.01 --noise-r 5 --miss 0.1 $C | tail -2
date; echo done
