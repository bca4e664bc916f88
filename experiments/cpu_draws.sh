#!/usr/bin/env bash
# Draws of one config on this machine's CPU, one after another: for each seed, bare mjx.step at
# batch 64, then `train --config CONFIG --seed N`, then `evaluate --seconds 30 --replicas 8`.
# Usage: bash experiments/cpu_draws.sh CONFIG DIR SEED...   (DIR/sN: the run; DIR/log.txt: walls)
# A seed whose DIR/sN/eval30.json exists is skipped. Run it inside the project's venv.
# docs/results.md §0.43 made its draws with it.
set -u
config=$1 dir=$2; shift 2
mkdir -p "$dir"
for s in "$@"; do
  d=$dir/s$s
  [ -s "$d/eval30.json" ] && continue
  bare=$(python experiments/gpu_bare_step.py 64 2>/dev/null | tail -1)
  t0=$SECONDS
  python -m jaxgait.train --config "$config" --seed "$s" --out "$d" --no-progress > "$dir/s$s.log" 2>&1
  rc=$?
  wall=$((SECONDS - t0))
  python -m jaxgait.evaluate "$d" --seconds 30 --replicas 8 2>/dev/null | sed -n '/^{/,$p' > "$d/eval30.json"
  echo "seed $s rc=$rc wall=${wall}s bare_before: $bare" >> "$dir/log.txt"
done
