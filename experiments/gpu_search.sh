#!/usr/bin/env bash
# One search of docs/results.md on one GPU, cut at LIMIT seconds (the end-of-run re-simulation
# is slow on the GPU: finish a cut run on the CPU with
# `JAX_PLATFORMS=cpu python -m jaxgait.train --resume --generations G --out DIR`, G the
# generations in its checkpoint). A second call with the same NAME resumes the checkpoint.
# Usage: bash experiments/gpu_search.sh OUT NAME CONFIG INIT_DIR [LIMIT (s)] [GENERATIONS]
# OUT gets gpu.txt, log.txt and NAME.tgz (runs/NAME: checkpoint.npz, cost_history.csv, and
# metrics.json and result.json if it finished). Unpack NAME.tgz in the repository root before
# a resuming call on a fresh machine.
set -u
out=$1 name=$2 config=$3 init=$4
limit=${5:-540}; gens=${6:-80}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step(), keep()
python experiments/gpu_bare_step.py 1024 >> "$log" 2>&1     # the card's bare rate at the batch
d=runs/$name
if [ -f "$d/checkpoint.npz" ]; then args="--resume --generations $gens --out $d"
else args="--config experiments/configs/$config --generations $gens --out $d --init-from $init"; fi
step "$name" "$limit" python -m jaxgait.train $args --no-progress
tar czf "$out/$name.tgz" --exclude='*.sto' --exclude='*.mot' --exclude='*.gif' --exclude='*.png' "$d" 2>/dev/null
grep -v -i warp "$log" | grep "==\|per generation\|best\|Error\|steps/s" | cut -c1-300 | tail -20
