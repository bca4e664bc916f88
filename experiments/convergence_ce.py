"""The CE step's options against the dt-halving reference (issue 12 §2, the CE step's cost).

Does a cheaper CE step (``[muscle] ce_bisection_steps`` fewer than 16, ``ce_clip_polish``)
change a walker's gait more than the time step itself does? A saved run's best genome (default:
the default run's committed walker) is simulated for ``--t-final`` s at the run's own step
(dt = 0.25 ms, its sub-steps) with each CE option, and at dt = 0.125 ms with the run's CE step
(the reference of ``experiments/convergence_substeps.py``); the trajectories, every 2 ms, are
compared with the reference and with the run's own step as in ``experiments/convergence_dt.py``
(largest trunk-COM distance and joint-angle difference while both walk, and over an early window).

    python experiments/convergence_ce.py [--run DIR] [--t-final 3] [--t-early 0.5] [--json OUT]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

from convergence_dt import compare  # noqa: E402
from convergence_substeps import run  # noqa: E402

#: (label, dt, sub-steps (None: the run's), [muscle] overrides)
CASES = [("reference: dt 0.125 ms, the run's CE step", 1.25e-4, 1, {}),
         ("the run's step", 2.5e-4, None, {}),
         ("16 bisections, polish clipped", 2.5e-4, None, {"ce_clip_polish": True}),
         ("12 bisections, polish clipped", 2.5e-4, None, {"ce_bisection_steps": 12, "ce_clip_polish": True}),
         ("8 bisections, polish clipped", 2.5e-4, None, {"ce_bisection_steps": 8, "ce_clip_polish": True})]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", default=str(ROOT / "experiments/results/cpu_reflex_staged_fast"))
    ap.add_argument("--t-final", type=float, default=3.0)
    ap.add_argument("--t-early", type=float, default=0.5)
    ap.add_argument("--json", help="write the table's numbers here (atomically)")
    args = ap.parse_args(argv)
    if not args.t_final > args.t_early > 0:
        ap.error("need --t-final > --t-early > 0")

    from jaxgait.evaluate import read_run
    from jaxgait.io import atomic_write_json

    _, genome, cfg = read_run("convergence_ce", args.run)               # exit 2 on a bad run
    n_run = int(cfg.sim_params(args.t_final).substeps)
    runs = [run(dataclasses.replace(cfg, muscle={**cfg.muscle, **mus}), genome, dt,
                n_run if n is None else n, args.t_final) for _, dt, n, mus in CASES]
    ref, base = runs[0], runs[1]
    print(f"Run {Path(args.run).name}, {args.t_final:g} s, the run's sub-steps {n_run}; early window "
          f"t ≤ {args.t_early:g} s.\n")
    print("| CE step | vs reference: max Δ COM (mm) | max Δ angle (deg) | early Δ COM (mm) | early Δ angle (deg) "
          "| vs the run's step: max Δ COM (mm) | max Δ angle (deg) | fall | x_final (m) | s |")
    print("|---|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    rows = []
    for (label, dt, n, mus), r in zip(CASES, runs):
        c, e, b = compare(r, ref, 0), compare(r, ref, 0, args.t_early), compare(r, base, 0)
        fall = "diverged" if r["diverged"][0] else (f"{r['fall_time'][0]:.2f} s" if r["fallen"][0] else "none")
        rows.append({"case": label, "dt": dt, "muscle": mus, "vs_ref": c, "early": e, "vs_run": b,
                     "fallen": bool(r["fallen"][0]), "fall_time": float(r["fall_time"][0]),
                     "x_final": float(r["x_final"][0]), "seconds": r["seconds"]})
        print(f"| {label} | {c['com_mm']:.2f} | {c['ang_deg']:.2f} | {e['com_mm']:.2f} | {e['ang_deg']:.2f} | "
              f"{b['com_mm']:.2f} | {b['ang_deg']:.2f} | {fall} | {float(r['x_final'][0]):.3f} | {r['seconds']:.1f} |")
    if args.json:
        atomic_write_json(args.json, {"run": args.run, "t_final": args.t_final, "t_early": args.t_early,
                                      "rows": rows})
    return rows


if __name__ == "__main__":
    main()
