#!/usr/bin/env bash
# Re-simulate a run for 30 s, nominal and perturbed (issue 10 §5), and write its animation.
# Usage: bash experiments/robustness.sh RUN_DIR      (writes RUN_DIR/evaluate_*.json, RUN_DIR/anim/)
#        RUNS=experiments/robustness_heldout_runs.txt bash experiments/robustness.sh RUN_DIR
#            other perturbation sizes than the test's (held out from the selection's
#            robustness round, docs/optimizers.md), no animation
#        REPLICAS=16 bash experiments/robustness.sh RUN_DIR
#            also 16 round-off-jittered copies per perturbation (evaluate --replicas, their fall
#            times under "replicas"; docs/results.md §0.5), into RUN_DIR/evaluate_*_r16.json,
#            no animation
set -u
d=$1
k=${REPLICAS:-0}
suffix=""; extra=()
if [ "$k" != 0 ]; then suffix="_r$k"; extra=(--replicas "$k"); fi
ev() { name=$1$suffix; shift; python -m jaxgait.evaluate "$d" --seconds 30 "${extra[@]}" "$@" > "$d/evaluate_$name.json" 2> "$d/evaluate_$name.err"; echo "$name rc=$?"; }
# the seven runs of the test, one "NAME EVALUATE_ARGS..." per line (shared with gpu_3v.sh)
runs=${RUNS:-$(dirname "$0")/robustness_runs.txt}
while read -r name args; do ev "$name" $args < /dev/null; done < "$runs"
[ "$k" != 0 ] && exit 0
[ -n "${RUNS:-}" ] && exit 0
python -m jaxgait.evaluate "$d" --seconds 6 --animate --frame 3.0 --out-dir "$d/anim" > /dev/null 2> "$d/anim.err"; echo "anim rc=$?"
