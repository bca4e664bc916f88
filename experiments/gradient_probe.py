"""Does the gradient help a chaotic gait? (issue 12 §3: "run --refine-steps on the default
preset's committed result ... and whether the gradient helps a chaotic gait at all")

For a run's best genome s0 (its ``result.json``) and its training horizon, one reverse-mode
gradient g of the cost (``Simulator.cost_fn``, checkpointed by ``SimParams.remat_chunk``), then
a line search in one batched forward call (``Simulator.cost``): the cost at

    s = clip(s0 - ε w ⊙ d, lo, hi),   w = hi - lo (the gene box), |d| = 1,

for the steepest-descent direction of the box-normalised genes, d = -(w ⊙ g) / |w ⊙ g|, and for
``--random`` random unit directions, over steps ε from 1e-6 to 1e-1. If the gradient carries
information at a step size, descent lowers the cost there more often (and by more) than random
directions do. Writes one JSON (``--out``) with the gradient, the costs and, per ε, the
descent cost and the random directions' costs.

    python experiments/gradient_probe.py RUN_DIR [--random 8] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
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

EPS = (1e-6, 1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--random", type=int, default=8, help="random directions for comparison")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    _, s0, cfg = ev.read_run("gradient_probe", a.run)              # exit 2 on a bad run
    sim = ev.build_simulator(cfg, ev.load_gait_data(cfg.run.data))
    lo = np.broadcast_to(np.asarray(cfg.search.lo, np.float64), s0.shape)
    hi = np.broadcast_to(np.asarray(cfg.search.hi, np.float64), s0.shape)
    w = hi - lo
    f = sim.cost_fn()
    t0 = time.perf_counter()
    c0, g = jax.jit(jax.value_and_grad(lambda s: f(s[None])[0]))(jnp.asarray(s0, jnp.float32))
    t_grad = time.perf_counter() - t0
    g = np.asarray(g, np.float64)
    if not np.all(np.isfinite(g)):
        raise SystemExit("gradient not finite")
    d_g = -(w * g) / np.linalg.norm(w * g)
    rng = np.random.default_rng(a.seed)
    r = rng.standard_normal((a.random, s0.size))
    dirs = np.concatenate([d_g[None], r / np.linalg.norm(r, axis=1, keepdims=True)])   # (1 + R, D)
    eps = np.asarray(EPS)
    S = np.clip(s0[None, None] + eps[:, None, None] * w * dirs[None], lo, hi)          # (E, 1 + R, D)
    batch = np.concatenate([s0[None], S.reshape(-1, s0.size)])
    costs = np.asarray(sim.cost(jnp.asarray(batch, jnp.float32)), np.float64)
    c_ref, grid = costs[0], costs[1:].reshape(len(eps), 1 + a.random)
    rows = []
    for e, line in zip(eps, grid):
        rows.append({"eps": float(e), "descent": float(line[0]), "random": line[1:].tolist(),
                     "random_lower": int(np.sum(line[1:] < c_ref)),
                     "descent_rank": int(np.sum(line[1:] < line[0]))})
        print(json.dumps({k: rows[-1][k] for k in ("eps", "descent", "random_lower", "descent_rank")}),
              flush=True)
    out = {"run": a.run, "t_final_s": sim.t_final, "cost_grad_path": float(c0), "cost_s0": float(c_ref),
           "seconds_gradient_incl_compile": round(t_grad, 1), "grad": g.tolist(),
           "grad_norm_box": float(np.linalg.norm(w * g)), "rows": rows, "jax": jax.__version__,
           "device": str(jax.devices()[0]), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print(json.dumps({k: out[k] for k in ("cost_grad_path", "cost_s0", "grad_norm_box",
                                          "seconds_gradient_incl_compile")}))
    if a.out:
        jio.atomic_write_json(Path(a.out), out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
