# Shared by the experiments/gpu_*.sh device scripts (source it after setting $out): writes
# $out/gpu.txt (the card, the driver, jax and mujoco versions) and defines
#   step NAME LIMIT CMD...   run CMD under `timeout LIMIT`, its output appended to $log
#                            ($out/log.txt), then a line "== NAME: rc=RC in S s".
#   keep RUN_DIR DEST        copy a train run's checkpoint.npz, metrics.json, cost_history.csv
#                            and result.json (those it has: a run cut off has no result.json)
#                            into DEST.
mkdir -p "$out"
log="$out/log.txt"
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  python -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())"
} > "$out/gpu.txt" 2>&1
step() {  # step NAME LIMIT CMD...
  local name=$1 limit=$2; shift 2
  local t0=$SECONDS
  timeout "$limit" "$@" >> "$log" 2>&1
  echo "== $name: rc=$? in $((SECONDS - t0)) s" >> "$log"
}
keep() {  # keep RUN_DIR DEST
  mkdir -p "$2"
  for f in checkpoint.npz metrics.json cost_history.csv result.json; do
    cp "$1/$f" "$2/" 2>/dev/null
  done
}
