#!/usr/bin/env bash
# Issue 12 (GPU): the reflex controller's delay lines as one line read at three delays, behind
# an optimization_barrier (today's code), against the code before (BASE: a copy of commit
# deccbbb's jaxgait/ and experiments/, e.g. `git archive deccbbb jaxgait experiments data |
# tar -x -C BASE`), on a search generation of the default controller at population P (10 s,
# substeps 4, body-rate bookkeeping, Gauss-Jordan, unroll "all": experiments/gpu_multirate.py),
# alternating old and new twice in one call so that drift shows, with bare mjx.step first.
# Usage: bash experiments/gpu_delay.sh OUT BASE [P]
set -eu
out=$(realpath -m "$1"); base=$(realpath "$2"); P=${3:-4096}; mkdir -p "$out"
repo=$(cd "$(dirname "$0")/.." && pwd)
run=$repo/experiments/results/cpu_reflex_default
[ -d "$run" ] || { echo "gpu_delay.sh: $run is missing" >&2; exit 2; }
(cd "$repo" && python experiments/gpu_bare_step.py "$P") 2>/dev/null | tail -1 > "$out/bare.txt"
for i in 1 2; do
  for code in old new; do
    dir=$repo; [ $code = old ] && dir=$base
    (cd "$dir" && PYTHONPATH="$dir:${PYTHONPATH:-}" python experiments/gpu_multirate.py --run "$run" \
      --pairs "$P:4:body:gauss:all" --t-final 10 --repeats 2 --out "$out/${code}_$i.json") \
      > "$out/${code}_$i.log" 2>&1
    echo "$code $i $(python -c "import json,sys; r=json.load(open(sys.argv[1])); r=r['rows'][0] if 'rows' in r else r; print(r)" "$out/${code}_$i.json" 2>&1 | head -c 600)" | tee -a "$out/times.txt"
  done
done
