"""Multi-rate stepping against the dt-halving reference (issue 12 §2): does holding M and the
bias forces over ``substeps`` sub-steps change the gait more than the time step itself does?

A saved run's best genome (default: the default preset's committed walker) is simulated for
``--t-final`` seconds with the implicit integrator at dt = 0.125 ms (the reference), at 0.25 ms
(the default) with 1, 2, 4 and 8 sub-steps per MJX evaluation, and single-rate at 0.5 and 1 ms
(which cost about as many MJX evaluations per simulated second as 2 and 4 sub-steps). The
trajectories, recorded every 2 ms, are compared with the reference as in
``experiments/convergence_dt.py``: the largest trunk-COM distance (mm) and joint-angle
difference (deg) up to the earlier fall, and over an early window.

    python experiments/convergence_substeps.py [--run DIR] [--t-final 2] [--t-early 0.5] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from convergence_dt import REC, compare  # noqa: E402

CASES = [(1.25e-4, 1), (2.5e-4, 1), (2.5e-4, 2), (2.5e-4, 4), (2.5e-4, 8), (5e-4, 1), (1e-3, 1)]


def run(cfg, genome, dt: float, substeps: int, t_final: float) -> dict:
    from jaxgait.evaluate import build_simulator

    dec = int(round(REC / dt))
    sim = build_simulator(cfg, t_final=t_final,
                          sim_overrides={"dt": dt, "substeps": substeps, "decimation": dec, "chunk": 400})
    t0 = time.perf_counter()
    out = sim.evaluate(jnp.asarray(genome[None], jnp.float32), record=True)
    tr = out.trajectory
    return {"dt": dt, "substeps": substeps, "time": np.asarray(tr["time"]),
            "com": np.asarray(tr["trunk_com"], np.float64), "q": np.asarray(tr["qpos"], np.float64)[..., 2:],
            "alive": np.asarray(tr["alive"]), "fall_time": np.asarray(out.fall_time),
            "fallen": np.asarray(out.fallen), "diverged": np.asarray(out.diverged),
            "strikes": np.asarray(out.heel_strikes), "x_final": np.asarray(out.x_final),
            "seconds": time.perf_counter() - t0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", default=str(ROOT / "experiments/results/cpu_reflex_default"))
    ap.add_argument("--t-final", type=float, default=2.0)
    ap.add_argument("--t-early", type=float, default=0.5)
    ap.add_argument("--json", help="write the table's numbers here")
    ap.add_argument("--cases", nargs="+", metavar="DT_MS:N",
                    help="the runs, dt in ms and sub-steps (default: the table's seven); the first is the "
                         "reference, the second the base of the last columns")
    args = ap.parse_args(argv)

    from jaxgait.evaluate import read_run

    _, genome, cfg = read_run("convergence_substeps", args.run)          # exit 2 on a bad run
    cases = CASES if not args.cases else [(float(c.split(":")[0]) * 1e-3, int(c.split(":")[1])) for c in args.cases]
    runs = [run(cfg, genome, dt, n, args.t_final) for dt, n in cases]
    ref = runs[0]
    lines = [f"Run {Path(args.run).name}, {args.t_final:g} s; reference implicit dt = {cases[0][0] * 1e3:g} ms × "
             f"{cases[0][1]}; early window "
             f"t ≤ {args.t_early:g} s.", "",
             "| dt (ms) | substeps | MJX calls / s | t_cmp (s) | max Δ COM (mm) | max Δ angle (deg) "
             "| early Δ COM (mm) | early Δ angle (deg) | vs the second run: max Δ COM (mm) | max Δ angle (deg) "
             "| fall time (s) | heel strikes R/L | x_final (m) |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    base = runs[1]
    rows = []
    for r in runs:
        c, e, b = compare(r, ref, 0), compare(r, ref, 0, args.t_early), compare(r, base, 0)
        fall = "diverged" if r["diverged"][0] else (f"{r['fall_time'][0]:.3f}" if r["fallen"][0] else "—")
        is_ref = r is ref
        rows.append({"dt": r["dt"], "substeps": r["substeps"], "full": c, "early": e, "vs_base": b,
                     "fall_time": float(r["fall_time"][0]), "fallen": bool(r["fallen"][0]),
                     "x_final": float(r["x_final"][0]), "strikes": r["strikes"][0].tolist()})
        f = (lambda x: "ref" if is_ref else f"{x:.2f}")
        g = (lambda x: "base" if r is base else f"{x:.2f}")
        lines.append(f"| {r['dt'] * 1e3:g} | {r['substeps']} | {1 / (r['dt'] * r['substeps']):.0f} | {c['t_cmp']:.3f} "
                     f"| {f(c['com_mm'])} | {f(c['ang_deg'])} | {f(e['com_mm'])} | {f(e['ang_deg'])} "
                     f"| {g(b['com_mm'])} | {g(b['ang_deg'])} | {fall} "
                     f"| {r['strikes'][0][0]}/{r['strikes'][0][1]} | {r['x_final'][0]:.3f} |")
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps({"run": args.run, "t_final": args.t_final, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
