"""Memory and time of one gradient of the cost through the rollout (issue 12 §3, "Gradients"),
with and without checkpointing (``SimParams.remat_chunk``), side by side in one process.

For each (population P, horizon T, remat_chunk R) it compiles
``jax.value_and_grad(lambda S: sim.cost_fn()(S).sum())`` for the run's controller and reports
XLA's buffer assignment of the compiled program (``compiled.memory_analysis()``: the temporary
bytes, which hold reverse mode's residuals, plus arguments and outputs), the compile time and,
unless ``--no-run``, the seconds of one gradient (best of ``--repeats``) and the gradient's
largest entry and whether every entry is finite. The genome is the run's best (its committed
``result.json``), so the rollout is a walking one.

    python experiments/gradient_memory.py [--run DIR] [--pops 1] [--horizons 1 5] \\
        [--remat 0 400] [--no-run] [--out FILE]

The memory figure is the compiled program's own (no allocation is made for ``--no-run``), so a
CPU compile also says how much a GPU needs to within XLA's backend differences; a GPU run of the
same command says it exactly.
"""
from __future__ import annotations

import argparse
import functools
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxgait import evaluate as ev  # noqa: E402
from jaxgait import io as jio  # noqa: E402


@functools.lru_cache(maxsize=None)
def simulator(run: Path, horizon: float, remat: int):
    """The run's Simulator at ``horizon`` s with ``remat_chunk = remat``, and its best genome
    (built once per combination: the populations of one horizon share it)."""
    _, genome, cfg = ev.read_result(run)
    sim = ev.build_simulator(cfg, ev.load_gait_data(cfg.run.data), t_final=horizon,
                             sim_overrides={"remat_chunk": int(remat)})
    return sim, np.asarray(genome, np.float32)


def measure(run: Path, pop: int, horizon: float, remat: int, do_run: bool, repeats: int) -> dict:
    sim, genome = simulator(run, horizon, remat)
    f = sim.cost_fn()
    vg = jax.jit(jax.value_and_grad(lambda S: f(S).sum()))
    rng = np.random.default_rng(0)
    S = jnp.asarray(genome[None] * (1.0 + 1e-3 * rng.standard_normal((pop, genome.size))), jnp.float32)
    t0 = time.perf_counter()
    compiled = vg.lower(S).compile()
    t_compile = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    row = {"population": pop, "horizon_s": horizon, "steps": sim.n_steps, "remat_chunk": remat,
           "compile_s": round(t_compile, 1),
           "temp_bytes": int(mem.temp_size_in_bytes), "argument_bytes": int(mem.argument_size_in_bytes),
           "output_bytes": int(mem.output_size_in_bytes)}
    if do_run:
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            c, g = jax.block_until_ready(compiled(S))
            best = min(best, time.perf_counter() - t0)
        g = np.asarray(g)
        row.update(seconds_per_gradient=round(best, 3), cost_sum=float(c),
                   grad_abs_max=float(np.abs(g).max()), grad_finite=bool(np.isfinite(g).all()))
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", default="experiments/results/cpu_reflex_default")
    ap.add_argument("--pops", type=int, nargs="+", default=[1])
    ap.add_argument("--horizons", type=float, nargs="+", default=[1.0, 5.0])
    ap.add_argument("--remat", type=int, nargs="+", default=[0, 400])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-run", action="store_true", help="compile only (memory figures)")
    ap.add_argument("--out", help="write the JSON here as well (atomically)")
    a = ap.parse_args(argv)
    run = Path(a.run) if Path(a.run).exists() else ROOT / a.run
    ev.read_run("gradient_memory", run)                            # exit 2 on a bad run
    rows = [measure(run, p, h, r, not a.no_run, a.repeats)
            for p in a.pops for h in a.horizons for r in a.remat]
    out = {"run": a.run, "device": str(jax.devices()[0]), "machine": platform.processor() or platform.machine(),
           "jax": jax.__version__, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": rows}
    if a.out:
        jio.atomic_write_json(Path(a.out), out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
