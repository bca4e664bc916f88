#!/usr/bin/env bash
# Issue 12 on one GPU: the step's inner loops unrolled (SimParams.unroll) against rolled, in one
# call:
#   1. a search generation (Simulator.cost, 10 s, the default walker jittered by 1 %) beside bare
#      mjx.step at the same batch (experiments/gpu_multirate.py), PAIRS as P:N:B:S:U;
#   2. (with SCALE=1) the paper-scale search with the default controller and unroll = "all",
#      4096 x 10 s x 30 generations (experiments/configs/default_gpu_scale_unroll.toml).
# Usage: bash experiments/gpu_unroll.sh OUT [LIMIT_1 LIMIT_2 (s)]
# OUT gets: gpu.txt, multirate.json, scale_result.json, scale_metrics.json, log.txt.
set -u
out=$1
l1=${2:-300}; l2=${3:-240}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step()
pairs=${PAIRS:-4096:4:body:gauss:none 4096:4:body:gauss:ce 4096:4:body:gauss:all}
# shellcheck disable=SC2086  # one word per case
step multirate "$l1" python experiments/gpu_multirate.py --pairs $pairs \
  --t-final 10 --out "$out/multirate.json"
if [ "${SCALE:-0}" = 1 ]; then
  step scale "$l2" python -m jaxgait.train --config experiments/configs/default_gpu_scale_unroll.toml \
    --init-from experiments/results/cpu_reflex_default --out /tmp/default_scale --no-progress
  cp /tmp/default_scale/result.json "$out/scale_result.json" 2>/dev/null
  cp /tmp/default_scale/metrics.json "$out/scale_metrics.json" 2>/dev/null
fi
grep -v -i warp "$log" | grep "==\|per generation\|best cost\|Error\|population" | cut -c1-330 | tail -20
