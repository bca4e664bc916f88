"""Newton's method for the backward-Euler CE step, safeguarded by the bisection's bracket
(issue 12 §2; measured 2026-12-24, not adopted: docs/benchmarks.md, "Where a multi-rate body
step's time goes").

``muscles.ce_step_backward_euler`` finds the root of h(x) = x - l_CE - dt g(x) by bisection on
[l_CE - dt v_max, l_CE + dt v_len]. This script tries fewer, dearer iterations on the same
bracket: from x = l_CE, each iterate is the Newton step x - h/h' when it stays in the bracket
(rule ``bracket``), or also only when it at least halves the step before it (rule ``rtsafe``,
Numerical Recipes' rtsafe), else the bracket's midpoint; the bracket shrinks with the sign of h
at every iterate. On the random gh10 states of ``ce_step_accuracy.py`` (float32) it prints
|x - root| / l_opt against that script's float64 root (max, 99.9 %, 99 %, median), and in float64
the share of muscles still > 1e-4 l_opt from the root after the most iterations.

    python experiments/ce_step_newton.py [--n 20000] [--iters 3 5 8] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import ce_step_accuracy as acc  # noqa: E402
from jaxgait import muscles  # noqa: E402
from jaxgait.params import muscle_set  # noqa: E402


def newton(l_ce, l_mtc, a, dt, mp, iters: int, rule: str):
    """The safeguarded Newton iterate after ``iters`` steps (elementwise)."""
    dt = jnp.asarray(dt, l_ce.dtype)
    v_max = jnp.asarray(mp.vmax(), l_ce.dtype)
    v_len = muscles.force_velocity_inverse(jnp.full_like(l_ce, 2.0 * muscles.force_velocity_max(mp)), mp)

    def h(x):
        return x - l_ce - dt * muscles.ce_velocity(x, l_mtc, a, mp)

    lo, hi, x = l_ce - dt * v_max, l_ce + dt * v_len, l_ce
    dx_old = hi - lo
    for _ in range(iters):
        hx, dh = jax.jvp(h, (x,), (jnp.ones_like(x),))
        lo, hi = jnp.where(hx > 0, lo, x), jnp.where(hx > 0, x, hi)
        dx = hx / jnp.where(jnp.abs(dh) > 1e-6, dh, 1.0)
        ok = (x - dx >= lo) & (x - dx <= hi)
        if rule == "rtsafe":
            ok = ok & (2.0 * jnp.abs(dx) <= jnp.abs(dx_old))
        x = jnp.where(ok, x - dx, 0.5 * (lo + hi))
        dx_old = jnp.where(ok, dx, 0.5 * (hi - lo))
    return x


def run(xs, mp, iters: int, rule: str, dtype):
    f = jax.jit(jax.vmap(lambda l, m, a: newton(l, m, a, acc.DT, mp, iters, rule)))
    return np.asarray(f(*(jnp.asarray(x, dtype) for x in xs)), np.float64)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="random states (each of 9 muscles)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iters", type=int, nargs="+", default=[3, 5, 8])
    ap.add_argument("--out", default=None, help="write the rows as JSON here (atomically)")
    args = ap.parse_args(argv)
    if args.n < 1 or min(args.iters) < 1:
        ap.error("--n and --iters must be >= 1")
    mp = muscle_set("gh10")
    xs = acc.states(args.n, args.seed, mp)
    ref, l_opt = acc.root64(xs, mp), np.asarray(mp.l_opt)
    rows = {}
    print("| rule | iterations | max | 99.9 % | 99 % | median |   (|x - root| / l_opt, float32)")
    print("|---|---:|---:|---:|---:|---:|")
    for rule in ("bracket", "rtsafe"):
        for k in args.iters:
            d = np.abs(run(xs, mp, k, rule, jnp.float32) - ref) / l_opt
            r = {"max": float(d.max()), "p99.9": float(np.quantile(d, 0.999)),
                 "p99": float(np.quantile(d, 0.99)), "median": float(np.median(d))}
            rows[f"{rule}, {k}"] = r
            print(f"| {rule} | {k} | {r['max']:.1e} | {r['p99.9']:.1e} | {r['p99']:.1e} | {r['median']:.1e} |")
    with jax.enable_x64(True):
        d64 = np.abs(run(xs, mp, max(args.iters), "bracket", jnp.float64) - ref) / l_opt
    stuck = int((d64 > 1e-4).sum())
    print(f"float64, rule bracket, {max(args.iters)} iterations: {stuck} of {d64.size} muscles > 1e-4 l_opt from the root")
    if args.out:
        from jaxgait.io import atomic_write_json
        atomic_write_json(args.out, {"n": args.n, "seed": args.seed, "dt": acc.DT, "rows": rows,
                                     "float64_stuck_gt_1e-4": stuck, "muscles": int(d64.size)})


if __name__ == "__main__":
    main()
