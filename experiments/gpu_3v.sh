#!/usr/bin/env bash
# Stage 3v of docs/results.md (§0.32) on one GPU: two searches from the Hunt-Crossley walker
# experiments/results/reflex_gpu_h100_3o_hc at once, as two processes sharing the card
# (S: reflex_gpu_3v_stride.toml, G: reflex_gpu_3v_stride_grf.toml), each under LIMIT; a run
# cut off leaves its checkpoint in runs/3v_NAME, and a second call resumes it (--resume, up
# to GENERATIONS). A finished run is then re-simulated on the host's CPU cores (JAX on the
# CPU): the seven runs of issue 10 §5 (experiments/robustness_runs.txt), each --replicas 8, all
# fourteen at once, one core each.
# Usage: bash experiments/gpu_3v.sh OUT [LIMIT (s)] [GENERATIONS]
# OUT gets gpu.txt, log.txt and runs.tgz (runs/3v_S, runs/3v_G: checkpoint, cost history,
# metrics, result.json once done, evaluate_*.json once evaluated). Unpack runs.tgz in the
# repository root before a call on a fresh machine.
set -u
out=$1
limit=${2:-520}; gens=${3:-60}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step(), keep()
python experiments/gpu_bare_step.py 1024 >> "$log" 2>&1     # the card's bare rate at the batch
search() {  # search NAME CONFIG
  local d=runs/3v_$1 args
  [ -f "$d/result.json" ] && return 0
  if [ -f "$d/checkpoint.npz" ]; then args="--resume --generations $gens --out $d"
  else args="--config experiments/configs/$2 --generations $gens --out $d \
             --init-from experiments/results/reflex_gpu_h100_3o_hc"; fi
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.4 step "$1" "$limit" python -m jaxgait.train $args --no-progress
}
evaluate() {  # evaluate NAME CORE0: the seven 30 s runs, one core each from CORE0
  local d=runs/3v_$1 c=$2 k=0
  [ -f "$d/result.json" ] && [ ! -s "$d/evaluate_30s.json" ] || return 0
  while read -r name args; do
    JAX_PLATFORMS=cpu taskset -c "$((c + k))" \
      python -m jaxgait.evaluate "$d" --seconds 30 --replicas 8 $args \
      < /dev/null > "$d/evaluate_$name.json" 2> "$d/evaluate_$name.err" &
    k=$((k + 1))
  done < "$(dirname "$0")/robustness_runs.txt"
  wait
  echo "== evaluate $1 done in $SECONDS s" >> "$log"
}
search S reflex_gpu_3v_stride.toml &
search G reflex_gpu_3v_stride_grf.toml &
wait
evaluate S 2 &
evaluate G 9 &
wait
tar czf "$out/runs.tgz" --exclude='*.sto' --exclude='*.mot' --exclude='*.gif' --exclude='*.png' runs/3v_S runs/3v_G 2>/dev/null
grep -v -i warp "$log" | grep "==\|per generation\|best\|Error\|steps/s" | cut -c1-300 | tail -30
