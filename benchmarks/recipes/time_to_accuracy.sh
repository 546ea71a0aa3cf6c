#!/usr/bin/env bash
# Time to accuracy of `yolopose recipe` (issue: training you can reproduce in one command): run the
# recipe from an empty folder within MINUTES, then copy its model card, dev curve and held-out
# reports into benchmarks/results/recipe/<MINUTES>min/. Rerunning resumes the recipe.
#
#   benchmarks/recipes/time_to_accuracy.sh 30  [RUN_DIR]      # default RUN_DIR: <user cache>/yolopose/recipes/<MINUTES>min
#   benchmarks/recipes/time_to_accuracy.sh 120 [RUN_DIR]
#
# The clock is the machine's: run nothing else beside it (the model card states the machine).
set -euo pipefail
MINUTES=${1:?usage: benchmarks/recipes/time_to_accuracy.sh MINUTES [RUN_DIR]}
CACHE=$(python -c "from yolopose.paths import user_cache; print(user_cache())")
RUN=${2:-$CACHE/recipes/${MINUTES}min}
RESULTS=$(cd "$(dirname "$0")/../results" && pwd)/recipe/${MINUTES}min
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}

yolopose recipe --out "$RUN" --minutes "$MINUTES" --config "${CONFIG:-cpu}"
mkdir -p "$RESULTS"
cp "$RUN/model_card.md" "$RUN/model_card.json" "$RUN/curve.png" "$RUN/curve.json" "$RESULTS/"
for report in "$RUN"/eval/*/results.md; do  # every test split; the run folder's path shown as RUN_DIR
  split=$(basename "$(dirname "$report")")
  sed "s|$RUN|RUN_DIR|g" "$report" > "$RESULTS/results_$split.md"
done
echo "results: $RESULTS"
