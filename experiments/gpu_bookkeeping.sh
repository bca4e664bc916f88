#!/usr/bin/env bash
# Issue 12 on one GPU: the bookkeeping once per body step (SimParams.bookkeeping = "body")
# against after every sub-step, and the unrolled Gauss-Jordan solve (SimParams.solver = "gauss")
# against LU, in one call:
#   1. a search generation (Simulator.cost, 10 s, the default walker jittered by 1 %) beside bare
#      mjx.step at the same batch (experiments/gpu_multirate.py);
#   2. the paper-scale search with the default controller, 4096 x 10 s x 30 generations
#      (experiments/configs/default_gpu_scale.toml, from experiments/results/cpu_reflex_default).
# Usage: bash experiments/gpu_bookkeeping.sh OUT [LIMIT_1 LIMIT_2 (s)]
#   PAIRS="P:N:BOOKKEEPING:SOLVER ..." in the environment replaces the cases of step 1.
# OUT gets: gpu.txt, multirate.json, scale_result.json, scale_metrics.json, log.txt.
set -u
out=$1
l1=${2:-240}; l2=${3:-300}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step()
pairs=${PAIRS:-4096:4:substep:lu 4096:4:body:lu 4096:4:body:gauss 4096:1:substep:gauss \
  4096:8:body:gauss 16384:4:body:gauss}
# shellcheck disable=SC2086  # one word per case
step multirate "$l1" python experiments/gpu_multirate.py --pairs $pairs \
  --t-final 10 --out "$out/multirate.json"
step scale "$l2" python -m jaxgait.train --config experiments/configs/default_gpu_scale.toml \
  --init-from experiments/results/cpu_reflex_default --out /tmp/default_scale --no-progress
cp /tmp/default_scale/result.json "$out/scale_result.json" 2>/dev/null
cp /tmp/default_scale/metrics.json "$out/scale_metrics.json" 2>/dev/null
grep -v -i warp "$log" | grep "==\|per generation\|best cost\|Error" | tail -20
