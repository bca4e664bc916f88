"""Does the reverse-mode gradient of the rollout cost agree with central differences at a given
dt? (issue 12 §3, "the finite-difference check of the gradient at the default dt")

float64, the paper's controller at the paper's s (the setting of
``tests/test_simulation.py::test_gradient_matches_central_differences_float64``), a rollout of
``--t-final`` s. For each step h it prints max_i |∇_AD,i - ∇_FD,i| / max_i |∇_FD,i|; where the
cost is smooth this gap falls like h² until round-off (≈ 1e-16 / h) takes over, where it is not,
it does not fall.

    python experiments/fd_gradient.py [--dt 0.00025] [--t-final 0.1] [--hs 1e-3 1e-4 1e-5 1e-6] \
        [--muscles gh10|kimjo|gh10_r0] [--ce-solver backward_euler|linear_implicit] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxgait import io as jio  # noqa: E402
from jaxgait import simulation as S  # noqa: E402
from jaxgait.params import SimParams, muscle_set  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dt", type=float, default=2.5e-4)
    ap.add_argument("--t-final", type=float, default=0.1)
    ap.add_argument("--hs", type=float, nargs="+", default=[1e-3, 1e-4, 1e-5, 1e-6])
    ap.add_argument("--muscles", default="gh10", help="muscle set (jaxgait.params.MUSCLE_SETS)")
    ap.add_argument("--ce-solver", help="override the set's MuscleParams.ce_solver")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    with jax.enable_x64(True):
        mp = muscle_set(a.muscles, **({"ce_solver": a.ce_solver} if a.ce_solver else {}))
        sim = S.Simulator(sim_params=SimParams(t_final=a.t_final, dt=a.dt), muscle_params=mp,
                          dtype=jnp.float64)
        f = sim.cost_fn()
        vg = jax.jit(jax.value_and_grad(lambda s: f(s).sum()))
        val = jax.jit(lambda s: f(s).sum())
        s0 = jnp.asarray(np.asarray(S.PAPER_S)[None], jnp.float64)
        c0, g = vg(s0)
        g = np.asarray(g)[0]
        rows = []
        for h in a.hs:
            fd = np.array([(float(val(s0.at[0, i].add(h))) - float(val(s0.at[0, i].add(-h)))) / (2 * h)
                           for i in range(g.size)])
            gap = float(np.abs(g - fd).max() / np.abs(fd).max())
            worst = int(np.argmax(np.abs(g - fd)))
            rows.append({"h": h, "rel_gap": gap, "worst_gene": worst, "ad": float(g[worst]),
                         "fd": float(fd[worst])})
            print(json.dumps(rows[-1]), flush=True)
    out = {"dt": a.dt, "t_final": a.t_final, "muscles": a.muscles, "ce_solver": mp.ce_solver, "cost": float(c0), "grad": g.tolist(), "rows": rows,
           "jax": jax.__version__}
    if a.out:
        jio.atomic_write_json(Path(a.out), out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
