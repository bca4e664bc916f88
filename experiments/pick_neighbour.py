"""Make a run directory of one genome of a ``gene_sensitivity.py --random`` table: the pick of a
local random search about a saved walker, as a result that ``evaluate``, ``robustness.sh`` and
``plot_cycle.py`` read like any other.

    python experiments/pick_neighbour.py TABLE.json ROW --out DIR

The genome is re-drawn from the table's own settings (its run, N, σ, seed and genes: the same
draws as ``gene_sensitivity.sampled``), then re-simulated for the table's seconds; it must
reproduce the table's row (the same fall, stride and GRF peak within 1 %), or nothing is
written (exit 2). ``DIR/result.json`` is the saved run's, with ``best_s`` set to the pick, its
metrics and costs re-made by a re-simulation at the run's own horizon (what ``train`` records),
and a ``derived_from`` record: the run, the table and the row. The search's own records
(``cost_history``, ``ga_best_s``, ``generations_done``) stay the saved run's: the pick was not
found by that search.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

import numpy as np  # noqa: E402

PROG = "pick_neighbour"


def fail(msg: str) -> int:
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return 2


def close(a, b, rel=0.01) -> bool:
    return (a is None) == (b is None) and (a is None or abs(a - b) <= rel * max(abs(b), 1e-9))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table", help="a gene_sensitivity.py --random --out JSON")
    ap.add_argument("row", type=int, help="the row (the sample's number, #K in its listing)")
    ap.add_argument("--out", required=True, help="the new run directory (must not exist)")
    a = ap.parse_args(argv)

    from gene_sensitivity import gene_labels, sampled
    from jaxgait import evaluate as ev
    from jaxgait import train
    from jaxgait.io import atomic_write_json, read_json

    try:
        t = read_json(a.table)
        n, rows = int(t["random"]), t["rows"]
    except Exception as e:               # noqa: BLE001 - any unreadable table: one line, exit 2
        return fail(f"{a.table}: not a gene_sensitivity --random table ({type(e).__name__}: {e})")
    if n < 2 or not 1 <= a.row < min(n, len(rows)):
        return fail(f"{a.table}: row must be 1..{min(n, len(rows)) - 1} (random samples), got {a.row}")
    out = Path(a.out)
    if out.exists():
        return fail(f"{out} exists; choose a new directory")
    result, genome, cfg = ev.read_run(PROG, t["run"])
    names = gene_labels(cfg)
    index = [i for i, name in enumerate(names) if name in set(t["genes"])]
    lo = np.broadcast_to(np.asarray(cfg.search.lo, np.float64), genome.shape)
    hi = np.broadcast_to(np.asarray(cfg.search.hi, np.float64), genome.shape)
    g = sampled(np.asarray(genome, np.float64), lo, hi, n, float(t["sigma"]), int(t["seed"]), index)[a.row]

    gait = ev.load_gait_data(cfg.run.data)
    short = ev.build_simulator(cfg, gait, t_final=float(t["seconds"]))
    check = ev.run_metrics(ev.recorded_rollout(short, g[None]), short, 0)
    want = rows[a.row]
    for key in ("fall_time_s", "stride_time_s", "grf_vertical_peak_bw"):
        if not close(check[key], want[key]):
            return fail(f"row {a.row} does not reproduce: {key} {check[key]} against the table's {want[key]}")

    sim = ev.build_simulator(cfg, gait)
    _, metrics, _ = train.rollout_best_and_paper(sim, g, None)
    new = dict(result, best_s=[float(x) for x in g], best_cost=metrics["cost_robust"],
               cost_robust=metrics["cost_robust"], cost_nominal=metrics["cost_nominal"],
               metrics=metrics, selection=None, refine=None,
               derived_from={"run": str(t["run"]), "table": str(a.table), "row": a.row,
                             "random": n, "sigma": t["sigma"], "seed": t["seed"],
                             "seconds": t["seconds"], "genes": t["genes"],
                             "note": "a pick of a local random search about the run's best_s; "
                                     "cost_history, ga_best_s and generations_done are the run's"})
    out.mkdir(parents=True)
    ev.write_model_xml(out / "model.xml", sim)
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_json(out / "result.json", new)
    shutil.copy(a.table, out / Path(a.table).name)
    print(f"{out}: row {a.row} of {a.table}: fall {metrics['fall_time_s']}, stride "
          f"{metrics['stride_time_s']:.3f} s, GRF {metrics['grf_vertical_peak_bw']:.3f} BW, "
          f"cost_robust {metrics['cost_robust']:.4g} (the run's {result.get('cost_robust')})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
