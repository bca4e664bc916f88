"""Seconds per search generation with multi-rate stepping (issue 12 §2-3), side by side with
bare ``mjx.step`` in one process.

A generation's evaluation is :meth:`Simulator.cost` of a population (ask and tell are
negligible beside it): the population is the default preset's committed walker
(``experiments/results/cpu_reflex_default``, or ``--run``) with every gene × (1 + 0.01 N(0, 1)),
so that, as in a converged search, most individuals walk the whole horizon and the early exit
does not shorten the generation (the median and largest cost show it: a fall costs far more
than a walk). For each (population, ``SimParams.substeps``) the script reports the
compile-and-first-run time, the best of ``--repeats`` timed generations and the bare
``mjx.step`` rate at the same batch (steps of dt).

    python experiments/gpu_multirate.py --sizes 1024 4096 16384 --substeps 1 4 [--t-final 10] [--out FILE]

``--pairs P:N[:B[:S[:U]]] ...`` times only the listed (population, substeps[, bookkeeping[,
solver[, loops]]]); B = ``body`` runs the bookkeeping once per body step
(``SimParams.bookkeeping``), ``substep`` (default) after every step of dt; S = ``gauss`` solves
(M - dt D) q̈ = Q by the unrolled Gauss–Jordan elimination, ``lu`` (default) by
``jnp.linalg.solve`` (``SimParams.solver``); U = ``SimParams.unroll``: ``none`` (default), ``ce``
(the CE bisection unrolled) or ``all`` (also the sub-step scan), optionally followed by ``+K``:
``SimParams.unroll_body`` = K body steps per iteration of the rollout's loop (``all+2``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402


def bare_rate(batch: int, dt: float, steps: int = 2000) -> float:
    from gpu_bare_step import rate
    return rate(batch, steps, dt)


def generation(cfg, genome, P: int, substeps: int, t_final: float, repeats: int, seed: int = 0,
               bookkeeping: str = "substep", solver: str = "lu", loops: str = "none") -> dict:
    from jaxgait.evaluate import build_simulator

    sim = build_simulator(cfg, t_final=t_final, sim_overrides=overrides(substeps, bookkeeping, solver, loops))
    rng = np.random.default_rng(seed)
    pop = jnp.asarray(genome[None] * (1 + 0.01 * rng.standard_normal((P, genome.size))), jnp.float32)
    t0 = time.perf_counter()
    c = np.asarray(jax.block_until_ready(sim.cost(pop)))
    first = time.perf_counter() - t0
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(sim.cost(pop))
        best = min(best, time.perf_counter() - t0)
    return {"population": P, "substeps": substeps, "bookkeeping": bookkeeping, "solver": solver, "loops": loops,
            "t_final": t_final, "dt": sim.sim_params.dt,
            "first_s": first, "generation_s": best, "steps_per_s": P * sim.n_steps / best,
            "cost_median": float(np.median(c)), "cost_max": float(np.max(c))}


def overrides(substeps: int, bookkeeping: str, solver: str, loops: str = "none") -> dict:
    """The SimParams fields of one timed case."""
    from benchmark_rollout import substep_overrides
    return {**substep_overrides(substeps), "bookkeeping": bookkeeping, "solver": solver,
            "unroll": loops.split("+")[0], "unroll_body": int(loops.split("+")[1]) if "+" in loops else 1}


def _case(text: str):
    """"P:N[:B[:S[:U]]]" -> (P, N, B, S, U), B, S and U by default "substep", "lu" and "none"
    (their values are checked by SimParams.check in :func:`main`); exit 2 on a malformed one."""
    parts = text.split(":")
    try:
        if not 2 <= len(parts) <= 5:
            raise ValueError
        book, solver, loops = (parts[2:] + ["substep", "lu", "none"][len(parts) - 2:])
        return int(parts[0]), int(parts[1]), book, solver, loops
    except ValueError:
        print(f"gpu_multirate: --pairs wants P:N[:B[:S[:U]]], got {text!r}", file=sys.stderr)
        sys.exit(2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", default=str(ROOT / "experiments/results/cpu_reflex_default"))
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--substeps", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--pairs", nargs="*", help="P:N[:B[:S[:U]]] instead of sizes × substeps")
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", help="write the JSON here as well")
    args = ap.parse_args(argv)

    from jaxgait.evaluate import read_run
    from jaxgait.io import atomic_write_json

    _, genome, cfg = read_run("gpu_multirate", args.run)          # exit 2 on a bad run
    pairs = ([_case(p) for p in args.pairs] if args.pairs
             else [(P, n, "substep", "lu", "none") for P in args.sizes for n in args.substeps])
    for P, n, book, solver, loops in pairs:      # every case checked before any is timed
        try:
            cfg.sim_params(args.t_final, **overrides(n, book, solver, loops)).check()
        except (TypeError, ValueError) as e:
            print(f"gpu_multirate: --pairs {P}:{n}:{book}:{solver}:{loops}: {e}", file=sys.stderr)
            sys.exit(2)
    out = {"device": str(jax.devices()[0]), "jax": jax.__version__, "run": args.run, "rows": [], "bare": {}}
    for P, n, book, solver, loops in pairs:
        if P not in out["bare"]:
            out["bare"][P] = bare_rate(P, cfg.sim.dt)
        row = generation(cfg, genome, P, n, args.t_final, args.repeats, bookkeeping=book, solver=solver,
                         loops=loops)
        row["bare_mjx_steps_per_s"] = out["bare"][P]
        row["bare_generation_s"] = P * round(args.t_final / cfg.sim.dt) / out["bare"][P]
        row["ratio_vs_bare"] = row["steps_per_s"] / out["bare"][P]
        out["rows"].append(row)
        print(json.dumps(row), flush=True)
        if args.out:
            atomic_write_json(args.out, out)


if __name__ == "__main__":
    main()
