#!/usr/bin/env bash
# Issue 12 (GPU): today's code against an older copy of it (BASE: e.g. `git archive COMMIT
# jaxgait experiments data | tar -x -C BASE`) on a search generation of the default controller at
# population P (10 s, substeps 4, body-rate bookkeeping, Gauss-Jordan, unroll "all":
# experiments/gpu_multirate.py --pairs P:4:body:gauss:all), old and new alternated twice in one
# call so that drift shows, bare mjx.step first; then the per-kernel trace of today's body step
# (experiments/trace_body_step.py) at the same batch. experiments/gpu_delay.sh is this comparison
# for the delay lines (BASE at deccbbb, no trace).
# NEW_SOLVERS (default "gauss"): the solvers today's code is timed with, one case each
# (e.g. "gauss arrow"); BASE always runs Gauss-Jordan. TRACE_CONFIG (default
# default_gpu_scale_unroll.toml): the config traced; NO_TRACE=1 leaves the trace out.
# Usage: bash experiments/gpu_ab.sh OUT BASE [P]
# OUT gets bare.txt, old_I.json / new_S_I.json (I = 1, 2), times.txt and trace.json.
set -eu
out=$(realpath -m "$1"); base=$(realpath "$2"); P=${3:-4096}; mkdir -p "$out"
repo=$(cd "$(dirname "$0")/.." && pwd)
run=$repo/experiments/results/cpu_reflex_default
[ -d "$run" ] || { echo "gpu_ab.sh: $run is missing" >&2; exit 2; }
(cd "$repo" && python experiments/gpu_bare_step.py "$P") 2>/dev/null | tail -1 > "$out/bare.txt"
cases="old"; for s in ${NEW_SOLVERS:-gauss}; do cases="$cases new_$s"; done
for i in 1 2; do
  for code in $cases; do
    dir=$repo; solver=${code#new_}; [ $code = old ] && { dir=$base; solver=gauss; }
    (cd "$dir" && PYTHONPATH="$dir:${PYTHONPATH:-}" python experiments/gpu_multirate.py --run "$run" \
      --pairs "$P:4:body:$solver:all" --t-final 10 --repeats 2 --out "$out/${code}_$i.json") \
      > "$out/${code}_$i.log" 2>&1
    echo "$code $i $(python -c "import json,sys; r=json.load(open(sys.argv[1])); r=r['rows'][0] if 'rows' in r else r; print(r)" "$out/${code}_$i.json" 2>&1 | head -c 600)" | tee -a "$out/times.txt"
  done
done
[ -n "${NO_TRACE:-}" ] && exit 0
python experiments/trace_body_step.py --config "experiments/configs/${TRACE_CONFIG:-default_gpu_scale_unroll.toml}" \
  --batch "$P" --out "$out/trace.json" > "$out/trace.log" 2>&1 || echo "trace failed" >> "$out/times.txt"
