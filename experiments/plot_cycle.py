"""One steady gait cycle of a run against the data (issue 10 §4): joint angles, vertical GRF,
activations, and the muscles' joint moments Mᵀ F_SE against the data's moments.

Usage: python experiments/plot_cycle.py RUN_DIR [--seconds T] [--out FILE.png]

The run is re-simulated for T s (default 12); the right leg's strides between heel strikes over
the last half of the run are time-normalised to 0-100 % and averaged (jaxgait.gaitmetrics), then
drawn with the data's cycle (the embedded Winter 2009 data) with the one common phase shift
that evaluate uses for the joint-angle correlation.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxgait import gaitmetrics, muscles
    from jaxgait.evaluate import build_simulator, load_gait_data, read_run
    from jaxgait.params import MUSCLE_SHORT

    _, genome, cfg = read_run("plot_cycle", args.run)          # exit 2 on a bad run
    sim = build_simulator(cfg, load_gait_data(cfg.run.data), t_final=args.seconds)
    s = sim.evaluate(jnp.asarray(genome, jnp.float32)[None], record=True)
    tr = {k: np.asarray(v[0]) for k, v in s.trajectory.items()}
    t = tr["time"]
    load_r = tr["grf"][:, 0, 1] + tr["grf"][:, 1, 1]
    ev, bw = sim.statics.ev, sim.statics.body_weight
    strikes = np.asarray(gaitmetrics.heel_strike_times(
        t, load_r, on=ev.on_bw * bw, off=ev.off_bw * bw, min_swing=ev.min_swing * sim.statics.stride_time))
    strikes = strikes[strikes > t[-1] / 2]
    if len(strikes) < 2:
        print(f"{args.run}: fewer than 2 strides in the last half", file=sys.stderr)
        return 2
    mp = sim.muscle_params
    th = tr["qpos"][:, 3:6]
    lmtc = jax.vmap(lambda q: muscles.mtc_length(q, mp))(jnp.asarray(th))
    fse = muscles.tendon_force(lmtc - jnp.asarray(tr["l_ce"][:, 0]), mp)
    M = jax.vmap(lambda q: muscles.moment_arms(q, mp))(jnp.asarray(th))
    tau = np.asarray(jnp.einsum("tmj,tm->tj", M, fse))
    sig = {"angle": np.degrees(th), "grf": load_r[:, None] / sim.statics.body_weight,
           "act": tr["act"][:, 0], "moment": tau / float(sim.gait.body_mass)}
    pct = np.linspace(0, 100, 101)
    cyc = {}
    for k, v in sig.items():
        rows = []
        for a, b in zip(strikes[:-1], strikes[1:]):
            m = (t >= a) & (t <= b)
            tt = (t[m] - a) / (b - a) * 100
            rows.append(np.stack([np.interp(pct, tt, v[m, j]) for j in range(v.shape[1])], axis=1))
        cyc[k] = np.mean(rows, axis=0)
    legs = sim.gait.both_legs()
    data_ang = np.degrees(legs.angles[0])
    data_mom = legs.torques[0] / float(sim.gait.body_mass)
    dpct = np.linspace(0, 100, data_ang.shape[0])
    fig, ax = plt.subplots(3, 3, figsize=(12, 9), dpi=110)
    for j, name in enumerate(("hip", "knee", "ankle")):
        ax[0, j].plot(dpct, data_ang[:, j], "k--", label="data (Winter 2009)")
        ax[0, j].plot(pct, cyc["angle"][:, j], "r", label="simulated, right leg")
        ax[0, j].set_title(f"{name} angle (deg, flexion +)")
        ax[1, j].plot(dpct, data_mom[:, j], "k--", label="data")
        ax[1, j].plot(pct, cyc["moment"][:, j], "r", label="muscles Mᵀ F_SE")
        ax[1, j].set_title(f"{name} moment (N·m/kg)")
    ax[0, 0].legend(fontsize=7)
    ax[1, 0].legend(fontsize=7)
    ax[2, 0].plot(pct, cyc["grf"][:, 0], "r")
    ax[2, 0].set_title("vertical GRF, right foot (BW)")
    for i in range(9):
        ax[2, 1 + i // 5].plot(pct, cyc["act"][:, i], label=MUSCLE_SHORT[i])
    for a in (ax[2, 1], ax[2, 2]):
        a.set_title("activations, right leg")
        a.legend(fontsize=7, ncol=2)
    for a in ax.flat:
        a.set_xlabel("% gait cycle")
    fig.suptitle(f"{args.run}: mean of {len(strikes) - 1} strides (last half of {args.seconds:g} s)")
    fig.tight_layout()
    out = Path(args.out or Path(args.run) / "cycle.png")
    fig.savefig(out)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
