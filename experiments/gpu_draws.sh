#!/usr/bin/env bash
# Independent draws of the default search's variants on one device machine in one call, each
# result re-simulated for 30 s (eval30.json):
#   - NCPU draws of `train --config CPU_CONFIG` (seeds 0..NCPU-1) at once on the machine's CPU
#     cores, 2 cores each (JAX on the CPU): how often a variant walks, on a CPU other than ours;
#   - GPU draws, one after another (seeds 0, 1, ...) until the time limit is near, of GPU_MODE:
#       robust3   train --config experiments/configs/default_robust3.toml --select-seconds 20
#       twostage  the 5 s default run (--preset reflex-5s) with --select-seconds 10, then
#                 experiments/configs/default_stage2_10s.toml --init-from it
#       staged    the default run (train with no config: the staged search, DEFAULT_STAGES)
#       same      the CPU draws' run (CPU_CONFIG), seeds NCPU, NCPU+1, ... (so no seed repeats)
#       none      no GPU draw (the GPU left to another script run beside this one)
# Usage: bash experiments/gpu_draws.sh OUT [LIMIT (s)] [NCPU] [CPU_CONFIG] [GPU_MODE]
#   (CPU_CONFIG "-": the 5 s default run of before 2026-12-22, --preset reflex-5s, with
#   --select-seconds 20; "default": the default run, the staged search)
# SEED0 (default 0) is the first CPU draw's seed, CORE0 (default 2) its first core: two calls of
# this script side by side (two configs, GPU_MODE none in one) take cores CORE0.. apart.
# Draws live in $DRAWS (default /tmp/draws). A second call with the same DRAWS (runs/draws in
# the repository, which the device machine keeps between calls) continues each draw that the
# time limit cut off (train --resume) and skips those done, so a search longer than one call's
# limit takes two.
# OUT gets gpu.txt, log.txt and draws.tgz (each draw's result.json, metrics.json,
# cost_history.csv, checkpoints, eval30.json (8 round-off replicas) and log; no figures or
# trajectories). Unpacked into DRAWS here and carried, it continues the draws on a fresh machine.
set -u
out=$1
limit=${2:-540}; ncpu=${3:-6}; cpu_config=${4:--}; gpu_mode=${5:-robust3}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step(), keep()
work=${DRAWS:-/tmp/draws}
mkdir -p "$work"
t_end=$((SECONDS + limit))
draw() {  # draw NAME SECONDS EVAL_ARGS TRAIN_ARGS...: train, then a 30 s evaluate of the result
  local name=$1 secs=$2 eargs=$3; shift 3
  local targs="$*"
  [ "$secs" -gt 0 ] || return 1                                     # no time left (timeout 0: none)
  [ -s "$work/$name/eval30.json" ] && return 0                      # done in an earlier call
  [ -f "$work/$name/checkpoint.npz" ] || [ -f "$work/$name/stage1/checkpoint.npz" ] \
    && targs="--resume"                                             # cut off in an earlier call
  [ -d "$work/$name" ] && [ "$targs" != --resume ] && rm -rf "${work:?}/$name"  # cut off at once
  [ -f "$work/$name/result.json" ] && targs=""                     # trained: evaluate only
  timeout "$secs" sh -c "{ [ -z '$targs' ] || python -m jaxgait.train $targs --out $work/$name --no-progress; } \
    && python -m jaxgait.evaluate $work/$name --seconds 30 $eargs > $work/$name/eval30.json" \
    >> "$work/$name.log" 2>&1
  echo "== $name: rc=$?" >> "$log"
}
case $cpu_config in
  -) cpu_args="--preset reflex-5s --select-seconds 20" ;;
  default) cpu_args="" ;;
  *) cpu_args="--config $cpu_config" ;;
esac
seed0=${SEED0:-0}; core0=${CORE0:-2}
python experiments/gpu_bare_step.py 64 >> "$log" 2>&1    # the GPU's bare rate at the CPU batch
echo "CPU cores $core0,$((core0 + 1)) alone (before the draws):" >> "$log"
JAX_PLATFORMS=cpu taskset -c "$core0,$((core0 + 1))" python experiments/gpu_bare_step.py 64 >> "$log" 2>&1
for k in $(seq 0 $((ncpu - 1))); do
  c0=$((core0 + 2 * k))
  JAX_PLATFORMS=cpu taskset -c "$c0,$((c0 + 1))" bash -c "$(declare -f draw); log=$log work=$work; \
    draw cpu$((seed0 + k)) $((t_end - SECONDS - 15)) '--replicas 8' $cpu_args --seed $((seed0 + k))" &
done
k=0
while [ "$gpu_mode" != none ] && [ $((t_end - SECONDS)) -gt 150 ]; do
  case $gpu_mode in
    robust3) draw gpu$k $((t_end - SECONDS)) "--replicas 8" \
               --config experiments/configs/default_robust3.toml --select-seconds 20 --seed $k ;;
    twostage) draw gpu${k}a $((t_end - SECONDS)) "" --preset reflex-5s --select-seconds 10 --seed $k
              draw gpu${k}b $((t_end - SECONDS)) "--replicas 8" \
                --config experiments/configs/default_stage2_10s.toml --init-from $work/gpu${k}a --seed $k ;;
    staged) draw gpu$k $((t_end - SECONDS)) "--replicas 8" --seed $k ;;
    same) draw gpu$k $((t_end - SECONDS)) "--replicas 8" $cpu_args --seed $((seed0 + ncpu + k)) ;;
  esac
  k=$((k + 1))
done
wait
tar czf "$out/draws.tgz" -C "$work" --exclude='*.sto' --exclude='*.mot' --exclude='*.png' \
  --exclude='model.xml' .   # checkpoints kept: a draw cut off resumes from them on a fresh machine
grep -v -i warp "$log" | tail -30
for f in "$work"/*/eval30.json; do   # fall time (None: none), speed, replicas that walk 30 s
  python -c "import json; d=json.load(open('$f')); print('$f', d.get('fall_time_s'), d.get('mean_speed_mps'), (d.get('replicas') or {}).get('walked_full_horizon'))" 2>/dev/null
done
