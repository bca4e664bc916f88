"""How robust are the candidates of a run's last selection? (issue 10 §5, a probe)

The selection (:mod:`jaxgait.selection`) re-simulates the archive's best genomes over 30 s and
keeps the one of lowest cost. Where several candidates walk the 30 s, the choice among them may
also ask which of them survive the robustness test's perturbations (``experiments/robustness_runs.txt``:
initial speed ± 10 %, initial pitch ± 0.05 rad, a ± 50 N push of 0.2 s at 5 s), as the
robustness round (``[selection] robustness``) does for the first round's walkers. This script
rebuilds a run's candidates as ``train`` did (the last stage's archive, its best-ever individual
and the start genome, the previous stage's result) and simulates every one of them, walker or
not, under the seven runs, in one batch (params.ROBUSTNESS_TEST):

    python experiments/selection_robustness.py RUN_DIR [RUN_DIR ...] [--seconds 30] [--json OUT]

It prints, per run, each candidate's fall time (s, "-" for none) under each condition, and
which candidate the selection chose.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def run_candidates(run: Path):
    """(X (K, D), search costs (K,), generations (K,), the chosen index, cfg) of a saved run:
    the candidates of its last selection, rebuilt from its checkpoint as ``train`` built them
    (:func:`jaxgait.train.selection_candidates`)."""
    from jaxgait import io as jio
    from jaxgait import train as jtrain
    from jaxgait.evaluate import read_run

    _, _, cfg = read_run("selection_robustness", str(run))
    a = jio.load_checkpoint(run / "checkpoint.npz").arrays
    X, f, g = jtrain.selection_candidates(cfg, jtrain._archive_from_arrays(a), np.asarray(a["ga_best_x"], np.float64),
                                          float(a["ga_best_fitness"]), int(a["ga_generation"]))
    sel = json.loads((run / "result.json").read_text())["selection"]
    rows = sel["candidates"]
    if len(X) != len(rows) or any(int(a) != r["generation"] for a, r in zip(g, rows)):
        raise SystemExit(f"{run}: the rebuilt candidates are not the selection's")
    return X, f, g, int(sel["chosen"]), cfg


def fall_times(cfg, X, seconds: float) -> dict:
    """{run name: fall times (K,), NaN where the candidate walks the horizon}: the candidates
    in one batch under params.ROBUSTNESS_TEST, as the selection's robustness round simulates
    them (:func:`jaxgait.selection.validate_robust`)."""
    from jaxgait import selection
    from jaxgait.evaluate import build_simulator
    from jaxgait.params import ROBUSTNESS_TEST, ROBUSTNESS_TEST_SAMPLES
    r = selection.validate_robust(build_simulator(cfg, t_final=seconds, sim_overrides=ROBUSTNESS_TEST), X)
    return {name: np.where(r["fallen"][:, j], r["fall_time_s"][:, j], np.nan)
            for j, name in enumerate(ROBUSTNESS_TEST_SAMPLES)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    report = []
    for run in a.runs:
        t0 = time.perf_counter()
        X, f, g, k, cfg = run_candidates(run)
        ft = fall_times(cfg, X, a.seconds)
        print(f"\n{run} ({len(X)} candidates, chosen {k}, {time.perf_counter() - t0:.0f} s)")
        print("| cand | gen | " + " | ".join(ft) + " | walks |")
        for i in range(len(X)):
            cells = ["-" if np.isnan(v[i]) else f"{v[i]:.2f}" for v in ft.values()]
            n = sum(np.isnan(v[i]) for v in ft.values())
            print(f"| {i}{'*' if i == k else ''} | {g[i]} | " + " | ".join(cells) + f" | {n} |")
        report.append({"run": str(run), "chosen": k, "generation": [int(x) for x in g],
                       "search_cost": [float(x) for x in f],
                       "fall_time_s": {c: [None if np.isnan(x) else float(x) for x in v] for c, v in ft.items()}})
        sys.stdout.flush()
    if a.json:
        from jaxgait.io import atomic_write_json
        atomic_write_json(a.json, {"seconds": a.seconds, "runs": report})


if __name__ == "__main__":
    main()
