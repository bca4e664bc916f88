"""Compare trained results with the paper and the gait data (issue 4, docs/results.md).

    python experiments/compare_results.py RUN_DIR [RUN_DIR ...] [--seconds T] [--json FILE]

For each ``jaxgait.train`` output directory: re-simulates best_s (and the paper's s under the
same configuration) for T seconds (default 3 × the run's t_f, the "three times as long" check),
and prints a markdown table of the walking metrics. It then compares the simulated joint angles
and vertical GRF of one cycle with the gait data: the last complete stride before the end of the
run or the fall (heel strike to heel strike of the right foot, by the foot-load rising edge), or,
if the right foot never struck twice, the first stride-time window. Per joint: RMS error (deg) and
Pearson correlation against the data resampled to the same phase; vertical GRF RMS and peak
(BW, right foot); the stride time (s; the data: 0.99 s).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxgait.config import TrainConfig
from jaxgait.evaluate import build_simulator, metrics_from_summary


def _cycle_window(t, load_r, bw, stride_time, t_end):
    """(i0, i1) indices of the last right-foot stride inside [0, t_end], else the first stride."""
    on = load_r > 0.05 * bw
    rise = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    rise = rise[t[rise] <= t_end]
    # keep strikes at least 0.5 stride apart
    keep = []
    for i in rise:
        if not keep or t[i] - t[keep[-1]] > 0.5 * stride_time:
            keep.append(i)
    if len(keep) >= 2:
        return keep[-2], keep[-1], "last complete stride"
    i1 = int(np.searchsorted(t, min(stride_time, t_end)))
    return 0, max(i1, 2), "first stride-time window (no complete stride)"


def compare(sim, traj, index, t_end):
    t = traj["time"][index]
    q = traj["qpos"][index]
    grf = traj["grf"][index]
    bw = sim.statics.body_weight
    load_r = grf[:, 0, 1] + grf[:, 1, 1]
    i0, i1, how = _cycle_window(t, load_r, bw, float(sim.gait.stride_time), t_end)
    phase = (t[i0:i1] - t[i0]) / max(t[i1 - 1] - t[i0], 1e-9) * 100.0
    data_pct = np.asarray(sim.gait.pct)
    out = {"window": how, "t0_s": float(t[i0]), "t1_s": float(t[i1 - 1]),
           "stride_s": float(t[i1 - 1] - t[i0])}
    for j, name in enumerate(("hip", "knee", "ankle")):
        sim_deg = np.rad2deg(q[i0:i1, 3 + j])
        ref = np.interp(phase, data_pct, np.rad2deg(np.asarray(sim.gait.angles)[:, j]))
        out[f"{name}_rms_deg"] = float(np.sqrt(np.mean((sim_deg - ref) ** 2)))
        out[f"{name}_corr"] = float(np.corrcoef(sim_deg, ref)[0, 1]) if len(ref) > 2 and np.std(sim_deg) > 0 else None
    if sim.gait.grf is not None:
        ref = np.interp(phase, data_pct, np.asarray(sim.gait.grf)[:, 0])
        simv = load_r[i0:i1] / bw
        out["grf_vert_rms_BW"] = float(np.sqrt(np.mean((simv - ref) ** 2)))
        out["grf_vert_peak_BW"] = float(simv.max())          # right foot, over the cycle
        out["grf_vert_corr"] = float(np.corrcoef(simv, ref)[0, 1]) if np.std(simv) > 0 else None
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write all numbers here")
    args = ap.parse_args(argv)
    rows = []
    for run in args.runs:
        res = json.loads((run / "result.json").read_text())
        cfg = TrainConfig.from_dict(res["config"])
        T = args.seconds or 3.0 * cfg.sim.t_final
        sim = build_simulator(cfg, None, t_final=T)
        genomes = np.stack([np.asarray(res["best_s"], np.float32),
                            np.asarray(cfg.paper_genome(), np.float32)])
        summary = sim.evaluate(jnp.asarray(genomes), record=True)
        traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
        for i, who in enumerate(("ours", "paper s")):
            m = metrics_from_summary(summary, sim, i)
            t_end = m["fall_time_s"] if m["fall_time_s"] is not None else T
            rows.append({"run": str(run), "who": who, "seconds": T, "genome": genomes[i].tolist(),
                         **m, **compare(sim, traj, i, t_end)})
    keys = ["run", "who", "seconds", "fall_time_s", "distance_m", "mean_speed_mps", "heel_strikes",
            "cost", "hip_rms_deg", "hip_corr", "knee_rms_deg", "knee_corr", "ankle_rms_deg",
            "ankle_corr", "grf_vert_rms_BW", "grf_vert_corr", "grf_vert_peak_BW", "stride_s", "window"]

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}"
        return "—" if v is None else str(v)
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(fmt(r.get(k)) for k in keys) + " |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
