#!/usr/bin/env bash
# Stage 3o of docs/results.md (§0.24) on one GPU, in one call: the Hunt-Crossley search of
# experiments/configs/reflex_gpu_3o_hc.toml from two walkers (the second with its
# initial-state genes, reflex_gpu_3o_hc_initial.toml), one after the other, each under its
# own time limit (a run cut off leaves its checkpoint; resume it with `train --resume`).
# Usage: bash experiments/gpu_3o.sh OUT [LIMIT_A LIMIT_B (s)] [GENERATIONS]
# OUT gets gpu.txt, log.txt and per run (A: from cpu_reflex_seed3_3k, B: from
# cpu_reflex_axes_hc) checkpoint.npz, metrics.json, cost_history.csv (result.json when the run ended); the runs' output is in log.txt.
set -u
out=$1
la=${2:-270}; lb=${3:-270}; gens=${4:-40}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step(), keep()
run() {  # run NAME LIMIT INIT_FROM CONFIG
  local name=$1 limit=$2 init=$3 config=$4
  step "$name" "$limit" python -m jaxgait.train --config "experiments/configs/$config" \
    --init-from "$init" --generations "$gens" --out "/tmp/3o_$name" --no-progress
  keep "/tmp/3o_$name" "$out/$name"
}
run A "$la" experiments/results/cpu_reflex_seed3_3k reflex_gpu_3o_hc.toml
run B "$lb" experiments/results/cpu_reflex_axes_hc reflex_gpu_3o_hc_initial.toml
grep -v -i warp "$log" | grep "==\|per generation\|best\|Error\|population" | cut -c1-300 | tail -24
