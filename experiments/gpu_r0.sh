#!/usr/bin/env bash
# The gh10_r0 reflex search of experiments/configs/reflex_gpu_r0.toml on one GPU, under a time
# limit (a run cut off leaves its checkpoint; write its result.json with `train --resume`), with
# bare mjx.step at the search's batch in the same call.
# Usage: bash experiments/gpu_r0.sh OUT [LIMIT (s)] [GENERATIONS] [INIT_FROM (a run directory)]
# OUT gets gpu.txt, log.txt (bare mjx.step steps/s first) and checkpoint.npz, metrics.json, cost_history.csv
# (result.json when the run ended).
set -u
out=$1
limit=${2:-480}; gens=${3:-80}; init=${4:-}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step(), keep()
step bare 90 python experiments/gpu_bare_step.py 4096
step r0 "$limit" python -m jaxgait.train --config experiments/configs/reflex_gpu_r0.toml \
  --generations "$gens" --out /tmp/r0 --no-progress ${init:+--init-from "$init"}
keep /tmp/r0 "$out"
grep -v -i warp "$log" | grep "==\|per generation\|best\|Error\|population\|steps/s" | cut -c1-300 | tail -30
