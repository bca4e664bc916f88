#!/usr/bin/env bash
# Draws of the default run (or of CONFIG) on the device host's CPU, side by side: seed N on cores
# [C0, C0+K), each `train` then `evaluate --seconds 30 --replicas 8`, under one wall limit; bare
# mjx.step at batch 64 on K cores first. A seed whose OUTDIR/sN has a checkpoint but no result is
# resumed (`train --resume`), one with a result only evaluated, so a draw cut off by the limit goes
# on in the next call from the same OUTDIR. Usage:
#   [CONFIG=experiments/configs/X.toml] [C0=FIRST_CORE] bash experiments/xeon_draws.sh OUTDIR K LIMIT_S SEED...
# docs/results.md §0.46 and §0.47 made their device draws with it.
set -u
out=$1 k=$2 limit=$3; shift 3
mkdir -p "$out"
cfg=()
[ -n "${CONFIG:-}" ] && cfg=(--config "$CONFIG")
JAX_PLATFORMS=cpu taskset -c ${C0:-0}-$((${C0:-0} + k - 1)) python experiments/gpu_bare_step.py 64 >> "$out/bare.txt" 2>&1
c0=${C0:-0}                                   # the first core of the first seed
for s in "$@"; do
  (cores=$c0-$((c0 + k - 1)); d=$out/s$s; t0=$SECONDS; rc=done
   if [ ! -s "$d/result.json" ]; then
     how=("${cfg[@]}" --seed "$s")          # a resume takes the checkpoint's config
     compgen -G "$d/*checkpoint.npz" > /dev/null || compgen -G "$d/stage*/checkpoint.npz" > /dev/null && how=(--resume)
     JAX_PLATFORMS=cpu JAXGAIT_COMPILE_CACHE=off timeout "$limit" taskset -c "$cores" \
       python -m jaxgait.train "${how[@]}" --out "$d" --no-progress >> "$out/s$s.log" 2>&1
     rc=$?
   fi
   echo "seed $s rc=$rc wall=$((SECONDS - t0))s cores=$cores" >> "$out/log.txt"
   [ -s "$d/result.json" ] && JAX_PLATFORMS=cpu taskset -c "$cores" timeout 240 python -m jaxgait.evaluate "$d" \
     --seconds 30 --replicas 8 2>/dev/null | sed -n '/^{/,$p' > "$d/eval30.json") &
  c0=$((c0 + k))
done
wait
