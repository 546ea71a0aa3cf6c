#!/usr/bin/env bash
# After phase 6c (cpu_v7): calibrate, convert to the shipped file, held-out evals, closed loop (as launched).
set -euo pipefail
: "${DATA:?}" "${RUNS:?}"   # the folders named in README.md
R=$RUNS; D=$DATA/ycbsim_test; M="$(cd "$(dirname "$0")/../../.." && pwd)"
CK=${CK:-$R/cpu_v7/checkpoints/iter_0002400}
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL=egl YCB_GRASP_MODELS="${YCB_GRASP_MODELS:?the YCB models}"
cd "$M"
E=benchmarks/results/yolopose_cpu_eval
echo "== calibrate $CK"; date
python benchmarks/experiments/calibrate_threshold.py --checkpoint "$CK" --data "$D" --split val --out $E/calibration.json | tail -1
T=$(python -c "import json; print(json.load(open('$E/calibration.json'))['best']['threshold'])")
echo "== convert (threshold $T)"
yolopose convert --checkpoint "$CK" --out assets/checkpoints/yolopose_cpu --score-threshold "$T"
echo "== held-out evals of the shipped file"; date
rm -rf $E/test $E/test_randomized
OMP_NUM_THREADS=1 yolopose eval --data "$D" --split test --checkpoint assets/checkpoints/yolopose_cpu --out $E/test --visualize 4 --no-progress > "$E/test.log" 2>&1 &
OMP_NUM_THREADS=1 yolopose eval --data "$D" --split test_randomized --checkpoint assets/checkpoints/yolopose_cpu --out $E/test_randomized --visualize 4 --no-progress > "$E/test_randomized.log" 2>&1 &
wait
grep -A5 "| Method" $E/test/results.md $E/test_randomized/results.md
echo "== closed loop"; date
rm -rf benchmarks/results/closed_loop
C="--episodes 63 --workers 2 --out benchmarks/results/closed_loop --no-progress"
ycb-grasp evaluate --estimator oracle $C
# (as launched, these lines ended in `| head -1`: the oracle run's second output line (the summary) hit the pipe
#  head had closed, and set -e stopped the script there; the oracle records were complete; the runs below were
#  then launched as written here)
ycb-grasp evaluate --estimator yolopose $C
ycb-grasp evaluate --estimator yolopose --no-support-plane $C
ycb-grasp evaluate --estimator noisy --sweep --sweep-levels 0.005 0.01 0.02 0.04 --noise-r 5 $C
ycb-grasp evaluate --estimator noisy --noise-t 0.01 --noise-r 5 --miss 0.1 $C
date; echo done
