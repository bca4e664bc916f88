"""Static-optimization throughput: jaxgait.qp (jit + vmap) vs a Python loop of scipy lsq_linear.

Problem per leg and frame (see jaxgait/qp.py):
    min_x ½‖τ − A x‖² + γ‖x‖²,  0 ≤ x ≤ u,   A = Mᵀ(θ) diag(F_max) (3×9),  u = x_upper_bound(l_MTC(θ)).

Frames are synthetic and deterministic: joint angles uniform in the walking range (hip −0.4..0.6,
knee 0..1.2, ankle −0.35..0.3 rad), torques ~ N(0, (40, 30, 50) N·m). The benchmark does not use
the gait-data loader on purpose.

Cases
  cycle:  one gait cycle, 101 frames × 2 legs = 202 problems.
  large:  10,000 frames (problems).
jaxgait: ``qp.solve_batch(..., check=False)`` after compilation, ``block_until_ready``, best of
``--repeats``. scipy: ``lsq_linear(method='trf')`` (default tolerances) on the stacked problem
[A; √(2γ) I] x ≈ [τ; 0] in a Python loop; for the large case only a subset of frames is timed
(``--scipy-frames``, default 1000) and per-frame throughput is reported (stated in the output).

    python experiments/benchmark_qp.py            # both cases, human-readable
    python experiments/benchmark_qp.py --json     # one JSON object per case
    python experiments/benchmark_qp.py --quick    # small sizes, for a smoke test
    python experiments/benchmark_qp.py --x64      # float64 instead of float32

Device-agnostic: runs on whatever ``jax.devices()`` gives (CPU or GPU).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

LO = np.array([-0.4, 0.0, -0.35])
HI = np.array([0.6, 1.2, 0.3])
TAU_SD = np.array([40.0, 30.0, 50.0])


def make_frames(n: int, seed: int = 0):
    """(A (n,3,9), tau (n,3), upper (n,9)) as float64 numpy arrays."""
    import jax
    import jax.numpy as jnp

    from jaxgait import muscles
    from jaxgait.params import MuscleParams

    rng = np.random.default_rng(seed)
    theta = rng.uniform(LO, HI, size=(n, 3))
    tau = rng.normal(size=(n, 3)) * TAU_SD
    th = jnp.asarray(theta)
    M = np.asarray(jax.vmap(muscles.moment_arms)(th), np.float64)          # (n, 9, 3)
    A = np.swapaxes(M, -1, -2) * np.asarray(MuscleParams().f_max)[None, None, :]
    upper = np.asarray(muscles.x_upper_bound(muscles.mtc_length(th)), np.float64)
    return A, tau, upper


def scipy_solve_loop(A, tau, upper, gamma):
    from scipy.optimize import lsq_linear

    n, nj, nm = A.shape
    X = np.zeros((n, nm))
    for i in range(n):
        keep = upper[i] > 0
        k = int(keep.sum())
        if k == 0:
            continue
        As = np.vstack([A[i][:, keep], np.sqrt(2.0 * gamma) * np.eye(k)])
        bs = np.concatenate([tau[i], np.zeros(k)])
        X[i, keep] = lsq_linear(As, bs, bounds=(np.zeros(k), upper[i][keep]), method="trf").x
    return X


def objective(A, tau, gamma, X):
    r = tau - np.einsum("njm,nm->nj", A, X)
    return 0.5 * np.sum(r * r, -1) + gamma * np.sum(X * X, -1)


def time_best(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run_case(name, n_frames, n_legs, gamma, repeats, scipy_frames, dtype, seed=0):
    import jax
    import jax.numpy as jnp

    from jaxgait import qp

    n = n_frames * n_legs
    A, tau, upper = make_frames(n, seed)
    shape = (n_frames, n_legs) if n_legs > 1 else (n_frames,)
    Aj = jnp.asarray(A.reshape(*shape, 3, 9), dtype)
    tj = jnp.asarray(tau.reshape(*shape, 3), dtype)
    uj = jnp.asarray(upper.reshape(*shape, 9), dtype)
    gj = jnp.asarray(gamma, dtype)

    def run():
        return qp.solve_batch(Aj, tj, uj, gj, check=False).block_until_ready()

    t0 = time.perf_counter()
    X = run()
    t_compile = time.perf_counter() - t0
    t_jax = time_best(run, repeats)
    X = np.asarray(X, np.float64).reshape(n, 9)

    ns = min(n, scipy_frames) if scipy_frames else n
    sub = slice(0, ns)
    # scipy gets the same data as jaxgait (rounded to the benchmark dtype), in float64.
    A64, t64, u64 = (np.asarray(v[sub], dtype).astype(np.float64) for v in (A, tau, upper))
    g64 = float(np.asarray(gamma, dtype))
    t_sp = time_best(lambda: scipy_solve_loop(A64, t64, u64, g64),
                     max(1, min(repeats, 3 if ns <= 500 else 1)))
    Xs = scipy_solve_loop(A64, t64, u64, g64)

    # Agreement on the scipy subset: objective difference relative to max(f_scipy, floor·f(0)),
    # floor 1e-6 (float64) / 1e-2 (float32), as in tests/test_qp.py; and the KKT residual.
    floor = 1e-6 if np.dtype(dtype) == np.float64 else 1e-2
    f_j = objective(A64, t64, g64, X[sub])
    f_s = objective(A64, t64, g64, Xs)
    f_0 = 0.5 * np.sum(t64 * t64, -1)
    rel = (f_j - f_s) / np.maximum(f_s, floor * f_0)
    kkt = np.asarray(qp.kkt_residual(jnp.asarray(A64, dtype), jnp.asarray(t64, dtype),
                                     jnp.asarray(u64, dtype), gj, jnp.asarray(X[sub], dtype)))
    kkt_rel = kkt / np.max(np.abs(np.einsum("njm,nj->nm", A64, t64)), -1)

    fps_jax = n / t_jax
    fps_sp = ns / t_sp
    return {
        "case": name,
        "problems": n,
        "frames": n_frames,
        "legs": n_legs,
        "gamma": gamma,
        "dtype": np.dtype(dtype).name,
        "device": str(jax.devices()[0]),
        "jax_compile_s": round(t_compile, 3),
        "jax_best_s": t_jax,
        "jax_problems_per_s": fps_jax,
        "scipy_problems_timed": ns,
        "scipy_best_s": t_sp,
        "scipy_problems_per_s": fps_sp,
        "speedup": fps_jax / fps_sp,
        "max_rel_objective_vs_scipy": float(np.max(rel)),
        "min_rel_objective_vs_scipy": float(np.min(rel)),
        "max_abs_objective_diff_over_f0": float(np.max(np.abs(f_j - f_s) / f_0)),
        "rel_objective_floor": floor,
        "max_kkt_rel": float(np.max(kkt_rel)),
        "repeats": repeats,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object per case")
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--gamma", type=float, default=1e-3)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--frames", type=int, default=10_000, help="frames of the large case")
    ap.add_argument("--scipy-frames", type=int, default=1000,
                    help="frames of the large case timed with scipy (0 = all)")
    args = ap.parse_args(argv)

    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    dtype = jnp.float64 if args.x64 else jnp.float32
    if args.quick:
        cases = [("cycle", 101, 2), ("large", 1000, 1)]
        repeats, scipy_frames = 3, 200
    else:
        cases = [("cycle", 101, 2), ("large", args.frames, 1)]
        repeats, scipy_frames = args.repeats, args.scipy_frames

    if not args.json:
        print(f"jax {jax.__version__}, devices {jax.devices()}, {platform.processor() or platform.machine()}, "
              f"dtype {np.dtype(dtype).name}, gamma {args.gamma}")
    for name, nf, nl in cases:
        r = run_case(name, nf, nl, args.gamma, repeats, scipy_frames if name == "large" else 0, dtype)
        if args.json:
            print(json.dumps(r))
        else:
            sub = ("" if r["scipy_problems_timed"] == r["problems"]
                   else f" (scipy timed on the first {r['scipy_problems_timed']} problems)")
            print(f"[{name}] {r['problems']} problems ({nf} frames x {nl} legs){sub}\n"
                  f"  jaxgait : {r['jax_problems_per_s']:12.0f} problems/s  "
                  f"(best {r['jax_best_s'] * 1e3:.2f} ms of {repeats}, compile {r['jax_compile_s']:.2f} s)\n"
                  f"  scipy   : {r['scipy_problems_per_s']:12.0f} problems/s  "
                  f"(best {r['scipy_best_s'] * 1e3:.1f} ms)\n"
                  f"  speedup : {r['speedup']:.0f}x   objective vs scipy: rel diff in "
                  f"[{r['min_rel_objective_vs_scipy']:.1e}, {r['max_rel_objective_vs_scipy']:.1e}] "
                  f"(negative: jaxgait lower), max |df|/f(0) {r['max_abs_objective_diff_over_f0']:.1e}, "
                  f"max KKT (rel) {r['max_kkt_rel']:.1e}")


if __name__ == "__main__":
    main()
