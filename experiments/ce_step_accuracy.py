"""How far the backward-Euler CE step lands from its root (issue 12 §2, the CE step's cost).

``muscles.ce_step_backward_euler`` finds the root of h(x) = x - l_CE - dt g(x) (g = l̇_CE of
:func:`jaxgait.muscles.ce_velocity`) by ``iters`` bisection steps on [l_CE - dt v_max, l_CE +
dt v_len] and polishes it by one Newton step. This script draws random gh10 states (l_CE
0.5-1.5 l_opt, tendon strain -2 % to +5 % of l_slack, a 0.01-1, dt = 0.25 ms), steps them in
float32 with several bisection counts, with and without ``clip_polish`` (the Newton step kept in
the final bracket), and prints |l_new - root| / l_opt against a float64 root of 60 bisection
steps (max, 99.9 %, 99 %, median). Fewer bisection steps would be the cheapest cut of the CE step
(docs/benchmarks.md, "Where a multi-rate body step's time goes"); this says what it costs.

    python experiments/ce_step_accuracy.py [--n 20000] [--seed 0] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxgait.muscles import ce_step_backward_euler  # noqa: E402
from jaxgait.params import muscle_set  # noqa: E402

DT = 2.5e-4


def states(n: int, seed: int, mp):
    """(l_CE, l_MTC, a), each (n, 9) float64."""
    rng = np.random.default_rng(seed)
    l_opt, l_slack = np.asarray(mp.l_opt), np.asarray(mp.l_slack)
    l_ce = l_opt * rng.uniform(0.5, 1.5, (n, 9))
    l_mtc = l_ce + l_slack * (1.0 + rng.uniform(-0.02, 0.05, (n, 9)))
    return l_ce, l_mtc, rng.uniform(0.01, 1.0, (n, 9))


def step(xs, mp, iters: int, clip_polish: bool, dtype):
    f = jax.vmap(lambda l, m, a: ce_step_backward_euler(l, m, a, DT, mp, iters=iters, clip_polish=clip_polish))
    return np.asarray(jax.jit(f)(*(jnp.asarray(x, dtype) for x in xs)), np.float64)


def root64(xs, mp):
    """The float64 root (60 bisection steps, the polish clipped)."""
    with jax.enable_x64(True):
        return step(xs, mp, 60, True, jnp.float64)


def errors(n: int = 20000, seed: int = 0, iters=(8, 12, 16, 32)) -> dict:
    mp = muscle_set("gh10")
    xs = states(n, seed, mp)
    ref, l_opt = root64(xs, mp), np.asarray(mp.l_opt)
    out = {}
    for clip in (False, True):
        for k in iters:
            d = np.abs(step(xs, mp, k, clip, jnp.float32) - ref) / l_opt
            out[f"{k} bisections{', polish clipped' if clip else ''}"] = {
                "max": float(d.max()), "p99.9": float(np.quantile(d, 0.999)),
                "p99": float(np.quantile(d, 0.99)), "median": float(np.median(d))}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="random states (each of 9 muscles)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the table as JSON here (atomically)")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    rows = errors(args.n, args.seed)
    print("| CE step | max | 99.9 % | 99 % | median |   (|l_new - root| / l_opt)")
    print("|---|---:|---:|---:|---:|")
    for k, r in rows.items():
        print(f"| {k} | {r['max']:.1e} | {r['p99.9']:.1e} | {r['p99']:.1e} | {r['median']:.1e} |")
    if args.out:
        from jaxgait.io import atomic_write_json
        atomic_write_json(args.out, {"n": args.n, "seed": args.seed, "dt": DT, "rows": rows})


if __name__ == "__main__":
    main()
