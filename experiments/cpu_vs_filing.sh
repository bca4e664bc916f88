#!/usr/bin/env bash
# Issue 12 §3 (CPU): the code of the day issue 12 was filed (8659b85, whose default run was the
# `walk` preset) against today's code on that same job, back to back on one machine, with bare
# mjx.step's rate at batch 64 before and after. Three runs, each from a cold start (no compile
# cache: the old code had none):
#   old    8659b85 `python -m jaxgait.train` (= walk)
#   plain  today's `python -m jaxgait.train --preset walk` (MJX every step of dt, LU: the preset
#          as saved runs re-simulate it)
#   fast   today's `--config experiments/configs/walk_multirate.toml` (the walk job with the
#          default run's step: substeps 4, body-rate bookkeeping, Gauss–Jordan)
#   compact today's `--config experiments/configs/walk_multirate_compact.toml` (fast with the
#          default run's compacted early exit, SimParams.compact_tile; not in the default ORDER;
#          since 2026-12-25 on one CPU device per core, as every `train`)
#   compact1 compact on one CPU device (--devices 1: as before 2026-12-25; not in the default ORDER)
# Usage: bash experiments/cpu_vs_filing.sh OUT   (OUT gets times.txt, the three runs' result.json
# and train logs; the old code is checked out in a temporary git worktree)
#        ORDER="fast plain old" bash experiments/cpu_vs_filing.sh OUT   (another order, to see
#        whether the machine's drift during the sequence favours one)
set -eu
for n in ${ORDER:-old plain fast}; do
  case $n in old|plain|fast|compact|compact1) ;; *) echo "cpu_vs_filing.sh: ORDER: unknown run $n (old, plain, fast, compact, compact1)" >&2; exit 2 ;; esac
done
out=$(realpath -m "$1"); mkdir -p "$out"
repo=$(cd "$(dirname "$0")/.." && pwd)
old=$(mktemp -d); trap 'git -C "$repo" worktree remove --force "$old" >/dev/null 2>&1 || true' EXIT
git -C "$repo" worktree add -f -q "$old" 8659b85
export JAXGAIT_COMPILE_CACHE=off JAX_PLATFORMS=cpu
bare() { (cd "$repo" && python experiments/gpu_bare_step.py 64) | tail -1 >> "$out/times.txt"; }
run() {  # name dir args...
  local name=$1 dir=$2; shift 2
  local t0=$(date +%s.%N)
  (cd "$dir" && PYTHONPATH="$dir" python -m jaxgait.train "$@" --out "$out/$name" --no-progress) \
    > "$out/$name.log" 2>&1
  echo "$name $(echo "$(date +%s.%N) - $t0" | bc) s" | tee -a "$out/times.txt"
}
{ date -u; lscpu | grep 'Model name'; nproc; } > "$out/times.txt"
bare
for n in ${ORDER:-old plain fast}; do
  case $n in
    old) run old "$old" ;;
    plain) run plain "$repo" --preset walk ;;
    fast) run fast "$repo" --config experiments/configs/walk_multirate.toml ;;
    compact) run compact "$repo" --config experiments/configs/walk_multirate_compact.toml ;;
    compact1) run compact1 "$repo" --config experiments/configs/walk_multirate_compact.toml --devices 1 ;;
  esac
done
bare
for n in old plain fast compact compact1; do rm -f "$out/$n"/*.sto "$out/$n"/*.mot "$out/$n"/*.gif; done
cat "$out/times.txt"
