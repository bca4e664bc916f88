#!/usr/bin/env bash
# The GPU figures of issue 12 (and issue 9 §5) in one device call, each step under its own time
# limit so that one slow step cannot lose the others' results:
#   1. bare mjx.step at batch 1024 / 4096 / 16384 (experiments/gpu_bare_step.py);
#   2. a search generation (Simulator.cost, 10 s) at population:substeps 4096:1, 4096:4, 4096:8,
#      1024:4, 16384:4 beside bare mjx.step (experiments/gpu_multirate.py);
#   3. the paper-scale search, 4096 x 10 s x 30 generations, the paper's controller on the default
#      gh10 muscles with multi-rate stepping (experiments/configs/paper_multirate.toml);
#   4. the per-stage profile at batch 4096 and 65536 (experiments/profile_step.py).
# Usage: bash experiments/gpu_issue12.sh OUT [LIMIT_1 LIMIT_2 LIMIT_3 LIMIT_4 (s)]
# OUT gets at most 8 files (the device tool's limit): gpu.txt, bare.json, multirate.json,
# paper_result.json, paper_metrics.json, profile_gpu.json, log.txt.
set -u
out=$1
l1=${2:-60}; l2=${3:-200}; l3=${4:-220}; l4=${5:-110}
. "$(dirname "$0")/gpu_steps.sh"             # gpu.txt, $log, step()
step bare "$l1" python experiments/gpu_bare_step.py 1024 4096 16384
grep -h '^{' "$log" > "$out/bare.json" 2>/dev/null
step multirate "$l2" python experiments/gpu_multirate.py --pairs 4096:1 4096:4 4096:8 1024:4 16384:4 \
  --t-final 10 --out "$out/multirate.json"
step paper_mr "$l3" python -m jaxgait.train --config experiments/configs/paper_multirate.toml \
  --out /tmp/paper_mr --no-progress
cp /tmp/paper_mr/result.json "$out/paper_result.json" 2>/dev/null
cp /tmp/paper_mr/metrics.json "$out/paper_metrics.json" 2>/dev/null
step profile "$l4" python experiments/profile_step.py --batches 4096 65536 --device gpu \
  --out "$out/profile_gpu.json"
grep -v -i warp "$log" | grep "==\|per generation\|best cost\|Error" | tail -20
