"""How the touchdown GRF spike of a saved walker depends on the ground contact (issue 10 §4).

The walkers of experiments/results land with vertical GRF peaks of 9-13 BW: a ~10 ms impact at
touchdown. This re-simulates a run's best genome with the vertical contact stiffness k_y (and the
horizontal k_x) scaled by each factor (``ContactParams.ky_per_bw``, ``kx_per_bw``: [GH10]'s law,
docs/parameters.md; the run's own constants, its config's ``contact`` table) and, separately, with the vertical relaxation speed v_max,y scaled, and
reports for each the fall time, the mean speed and the vertical GRF peak (BW, last 10 s). The
genome was trained with its own contact (the scales are relative to it), so a fall under another
contact says the walker depends on it; the peaks say how much of the spike is the contact law.

    python experiments/contact_stiffness.py RUN_DIR [--seconds 10] [--scales 0.5 1 2] [--vmax 1 3 10]
        [--out FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from jaxgait import evaluate, io as jio  # noqa: E402
from jaxgait.params import ContactParams  # noqa: E402


def one(cfg, genome, seconds: float, cp: ContactParams) -> dict:
    sim = evaluate.build_simulator(cfg, evaluate.load_gait_data(cfg.run.data), t_final=seconds,
                                   contact_params=cp)
    summary = evaluate.recorded_rollout(sim, genome[None])
    m = evaluate.run_metrics(summary, sim, 0)
    return {k: m[k] for k in ("fall_time_s", "mean_speed_mps", "distance_m", "grf_vertical_peak_bw",
                              "stride_time_s")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--scales", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    p.add_argument("--vmax", type=float, nargs="+", default=[])
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    bad = [x for x in a.scales + a.vmax if not x > 0]
    if bad or not a.seconds > 0:
        print(f"contact_stiffness: error: --seconds, --scales and --vmax must be > 0, got "
              f"{bad or a.seconds}", file=sys.stderr)
        return 2
    _, genome, cfg = evaluate.read_run("contact_stiffness", a.run)   # exit 2 on a bad run
    base = cfg.contact         # the constants the run was trained with
    rows = []
    for k in a.scales:
        cp = dataclasses.replace(base, ky_per_bw=base.ky_per_bw * k, kx_per_bw=base.kx_per_bw * k)
        rows.append({"stiffness_scale": k, "vmax_scale": 1.0, **one(cfg, np.asarray(genome), a.seconds, cp)})
        print(json.dumps(rows[-1]), flush=True)
    for v in a.vmax:
        cp = dataclasses.replace(base, vmax_y=base.vmax_y * v)
        rows.append({"stiffness_scale": 1.0, "vmax_scale": v, **one(cfg, np.asarray(genome), a.seconds, cp)})
        print(json.dumps(rows[-1]), flush=True)
    record = {"run": str(a.run), "seconds": a.seconds, "base_contact": vars(base), "command": "python experiments/contact_stiffness.py "
              + " ".join(argv if argv is not None else sys.argv[1:]), "rows": rows}
    if a.out:
        jio.atomic_write_json(Path(a.out), record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
