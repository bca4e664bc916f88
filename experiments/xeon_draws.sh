#!/usr/bin/env bash
# Draws of the default run on the device host's CPU, side by side: seed N on cores [C0, C0+K),
# each `train` then `evaluate --seconds 30 --replicas 8`, under one wall limit; bare mjx.step at
# batch 64 on K cores first. Usage: bash experiments/xeon_draws.sh OUTDIR K LIMIT_S SEED...
# docs/results.md §0.46 made its device draws with it.
set -u
out=$1 k=$2 limit=$3; shift 3
mkdir -p "$out"
JAX_PLATFORMS=cpu taskset -c 0-$((k - 1)) python experiments/gpu_bare_step.py 64 > "$out/bare.txt" 2>&1
c0=0
for s in "$@"; do
  (cores=$c0-$((c0 + k - 1)); d=$out/s$s; t0=$SECONDS
   JAX_PLATFORMS=cpu JAXGAIT_COMPILE_CACHE=off timeout "$limit" taskset -c "$cores" \
     python -m jaxgait.train --seed "$s" --out "$d" --no-progress > "$out/s$s.log" 2>&1
   echo "seed $s rc=$? wall=$((SECONDS - t0))s cores=$cores" >> "$out/log.txt"
   JAX_PLATFORMS=cpu taskset -c "$cores" timeout 90 python -m jaxgait.evaluate "$d" --seconds 30 \
     --replicas 8 2>/dev/null | sed -n '/^{/,$p' > "$d/eval30.json") &
  c0=$((c0 + k))
done
wait
