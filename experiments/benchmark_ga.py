"""Benchmark: seconds per GA generation and evaluations/s against population size (issue 4 §9).

Each size builds a :class:`jaxgait.simulation.Simulator`, compiles one jitted generation step
(ask -> whole-population rollout -> tell, :func:`jaxgait.ga.generation_step`), then times
``--generations`` further steps (after compilation, synchronised with ``block_until_ready``).

    python experiments/benchmark_ga.py                 # CPU: P = 16, 64, 256, t_f = 0.5 s
    python experiments/benchmark_ga.py --gpu           # GPU: P = 1024, 4096, 16384, t_f = 10 s
    python experiments/benchmark_ga.py --sizes 32 128 --t-final 1 --json

The issue's target on one H100/H200: population 4096 x 10 s simulated x 30 generations in
<= 60 s after compilation, i.e. <= 2 s per generation (>= 2048 evaluations/s at t_f = 10 s).
With ``--json`` one JSON object is printed (the lead copies the figures to docs/benchmarks.md).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxgait import ga  # noqa: E402
from jaxgait.io import versions  # noqa: E402
from jaxgait.params import SimParams  # noqa: E402

CPU_SIZES = (16, 64, 256)
GPU_SIZES = (1024, 4096, 16384)


def bench_one(population: int, t_final: float, generations: int, dt: float, seed: int = 0) -> dict:
    from jaxgait.simulation import Simulator

    sim = Simulator(sim_params=SimParams(t_final=t_final, dt=dt))
    params = ga.GAParams(population=population, elite=max(1, population // 64))

    def evaluate_fn(pop):
        return sim.cost(pop)

    state = ga.init(seed, params)
    t0 = time.perf_counter()
    state = jax.block_until_ready(ga.generation_step(state, evaluate_fn, params))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(generations):
        t0 = time.perf_counter()
        state = jax.block_until_ready(ga.generation_step(state, evaluate_fn, params))
        times.append(time.perf_counter() - t0)
    sec = float(np.median(times))
    steps = sim.n_steps
    return {
        "population": population,
        "t_final_s": sim.t_final,
        "dt_s": dt,
        "generations_timed": generations,
        "first_generation_s": compile_s,
        "seconds_per_generation": sec,
        "seconds_per_generation_min": float(np.min(times)),
        "evaluations_per_s": population / sec,
        "simulated_s_per_wall_s": population * sim.t_final / sec,
        "steps_per_s": population * steps / sec,
        "best_cost": float(state.best_fitness),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gpu", action="store_true", help="GPU sizes (1024, 4096, 16384), t_f = 10 s")
    p.add_argument("--sizes", type=int, nargs="+", default=None, help="population sizes")
    p.add_argument("--t-final", dest="t_final", type=float, default=None,
                   help="horizon (s); default 0.5 on the CPU, 10 with --gpu")
    p.add_argument("--generations", type=int, default=3, help="timed generations per size")
    p.add_argument("--dt", type=float, default=SimParams().dt)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    sizes = args.sizes or (GPU_SIZES if args.gpu else CPU_SIZES)
    t_final = args.t_final if args.t_final is not None else (10.0 if args.gpu else 0.5)

    rows = []
    for n in sizes:
        row = bench_one(n, t_final, args.generations, args.dt)
        rows.append(row)
        if not args.json:
            print(f"P={n:6d}  t_f={row['t_final_s']:.3g} s  {row['seconds_per_generation']:.3f} s/gen  "
                  f"{row['evaluations_per_s']:.1f} evals/s  (first generation incl. compile "
                  f"{row['first_generation_s']:.1f} s)", flush=True)
    dev = jax.devices()[0]
    report = {"backend": jax.default_backend(), "device": getattr(dev, "device_kind", str(dev)),
              "device_count": len(jax.devices()), "versions": versions(), "results": rows}
    if args.json:
        print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
