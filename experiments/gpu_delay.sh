#!/usr/bin/env bash
# Issue 12 (GPU): the reflex controller's delay lines as one line read at three delays, behind
# an optimization_barrier, against the code before (BASE: a copy of commit deccbbb's jaxgait/ and
# experiments/, e.g. `git archive deccbbb jaxgait experiments data | tar -x -C BASE`), on a search
# generation of the default controller at population P: experiments/gpu_ab.sh with Gauss-Jordan
# on both sides and no trace (docs/benchmarks.md, "The delay lines on the GPU").
# Usage: bash experiments/gpu_delay.sh OUT BASE [P]
NEW_SOLVERS=gauss NO_TRACE=1 exec bash "$(dirname "$0")/gpu_ab.sh" "$@"
