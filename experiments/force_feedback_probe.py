"""A saved walker re-simulated with the stance force-feedback part added at fixed gains (issue 10).

The run's best genome is kept; the controller gets the ``force`` part
(:mod:`jaxgait.control.force`, TA by default) with ``kf_stance_<M>`` fixed at each value of
``--kf`` (0 is the run itself), optionally on another vertical contact law (``--law``). One
rollout per value, each its own program (batch 1), so the values differ by more than round-off
only where the gain changes the gait. Per value: fall time, mean speed, stride, the GRF peak of
the whole horizon and the median of the per-step peaks after 1 s (the first landing from the
initial posture excluded), the joint-angle correlations, the EMG agreement and TA's peak
activation.

    python experiments/force_feedback_probe.py RUN_DIR [--seconds 6] [--kf 0,0.1,0.3]
        [--muscle TA] [--law gh10|hunt_crossley] [--out FILE]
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


def step_peaks(time, load_bw, t_min: float = 1.0, on: float = 0.05, window_s: float = 0.2):
    """Each touchdown's largest per-step load (BW) within ``window_s`` after it, for touchdowns
    after ``t_min`` (a touchdown: the foot's load rising through ``on`` BW)."""
    t = np.asarray(time)
    out = []
    for f in range(load_bw.shape[1]):
        up = np.flatnonzero(np.diff((load_bw[:, f] > on).astype(int)) == 1)
        for e in up:
            if t[e] >= t_min:
                out.append(float(load_bw[(t >= t[e]) & (t <= t[e] + window_s), f].max()))
    return out


def main(argv=None) -> int:
    from jaxgait import io as jio
    from jaxgait.control.prestim import ABBREV, muscle_index
    from jaxgait.controller import ControllerSpec
    from jaxgait.evaluate import build_simulator, read_run, recorded_rollout, run_metrics

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--kf", default="0,0.1,0.3")
    ap.add_argument("--muscle", default="TA")
    ap.add_argument("--law", default=None, help="vertical contact law (default: the run's)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    try:
        kfs = [float(x) for x in a.kf.split(",")]
        m = ABBREV[muscle_index(a.muscle)]
    except ValueError as e:
        print(f"force_feedback_probe: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    _, genome, cfg = read_run("force_feedback_probe", a.run)        # exit 2 on a bad run
    if "force" in cfg.controller.parts:
        print("force_feedback_probe: error: the run already has a force part", file=sys.stderr)
        return 2
    contact = dataclasses.replace(cfg.contact, **({"normal_law": a.law} if a.law else {}))
    rows = []
    for kf in kfs:
        c = cfg.controller.to_dict()
        c["parts"] = list(c["parts"]) + ["force"]
        c["options"] = {**dict(c.get("options", {})), "force": {"muscles": [m]}}
        c["values"] = {**dict(c.get("values", {})), f"kf_stance_{m}": kf}
        sim = build_simulator(dataclasses.replace(cfg, controller=ControllerSpec.from_dict(c), contact=contact),
                              t_final=a.seconds)
        summary = recorded_rollout(sim, genome[None])
        met = run_metrics(summary, sim, 0)
        tr = summary.trajectory
        load = np.asarray(tr["load_peak"])[0] / sim.statics.body_weight
        peaks = step_peaks(np.asarray(tr["time"])[0], load)
        rows.append({"kf": kf, "muscle": m, "law": contact.normal_law,
                     "fall_time_s": met.get("fall_time_s"), "mean_speed_mps": met.get("mean_speed_mps"),
                     "stride_time_s": met.get("stride_time_s"),
                     "grf_peak_bw": met.get("grf_vertical_peak_bw"),
                     "median_step_peak_bw": float(np.median(peaks)) if peaks else None,
                     "steps": len(peaks), "joint_angle_corr": met.get("joint_angle_corr"),
                     "emg_agreement": met.get("emg_agreement"),
                     "peak_activation": float(np.asarray(tr["act"])[0][:, :, ABBREV.index(m)].max())})
        print(json.dumps(rows[-1]), flush=True)
    if a.out:
        jio.atomic_write_json(Path(a.out), {"run": a.run, "seconds": a.seconds, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
