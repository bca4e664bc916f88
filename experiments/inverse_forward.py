"""Inverse-forward consistency of the muscle model (issue 9 §3), both muscle sets.

For each muscle set (``MUSCLE_SETS``: gh10, kimjo, gh10_r0) and each excitation variant (``feed_a``: the estimated a fed
as u, as the paper's feed-forward does; ``invert``: u from a and ȧ by inverting the activation
dynamics), with the per-frame estimate of [KJ] §2.3, and ``cycle`` (the estimate over the whole
cycle with activation dynamics, :mod:`jaxgait.cycle_estimate`, u inverted),
:func:`jaxgait.consistency.run` drives the simulator's muscle dynamics along the
data's joint trajectories (prescribed, both legs, one warm-up cycle) and compares Mᵀ F_SE with
the data's torques over the next cycle.

    python experiments/inverse_forward.py [--out experiments/results]

writes ``inverse_forward_<set>.png`` per set (data torque against the
reproduced torque per joint, right leg; the left leg is the same cycle half a period later) and
``inverse_forward.json`` (RMS error / torque RMS per leg and joint; also kimjo with the
backward-Euler CE step of gh10, to separate the integrator's share), each atomically.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from jaxgait import activations, consistency, cycle_estimate, gaitdata, io as jio, plotting
from jaxgait.params import JOINT_NAMES, MUSCLE_NAMES, MUSCLE_SETS, muscle_set

STYLE = {"feed_a": dict(color="tab:orange", lw=1.1, label="frame estimate, a fed as u (paper)"),
         "invert": dict(color="tab:red", lw=1.3, label="frame estimate, u from inverted activation dynamics"),
         "cycle": dict(color="tab:blue", lw=1.3, ls="--",
                       label="cycle estimate (activation dynamics), u inverted")}


def runs(gait, mp, emg) -> tuple[dict, dict]:
    """The three reproductions (the frame estimate fed as a / inverted, the cycle estimate
    inverted) and a record of the cycle estimate (its iterations, EMG agreement, peak a)."""
    res = {v: consistency.run(gait, mp=mp, variant=v) for v in consistency.VARIANTS}
    ce = cycle_estimate.estimate_cycle(gait, mp)
    res["cycle"] = consistency.run(gait, mp=mp, variant="invert", profile=ce.a)
    scores = activations.agreement_scores(ce.a, gait.pct, emg)
    fit = ce.fit_rel_rms()
    info = {"history": ce.history, "mean_agreement": scores["mean"], "agreement": scores["per_muscle"],
            "peak_activation": dict(zip(MUSCLE_NAMES, ce.a.max(axis=0).tolist())),
            "excitation_range": [float(ce.u.min()), float(ce.u.max())],
            "qp_torque_fit_rel_rms": dict(zip(JOINT_NAMES, fit.tolist()))}
    return res, info


def figure(results: dict, gait, path, name: str):
    """3 panels (hip, knee, ankle): the data's torque and the two reproductions, right leg."""
    fig = plotting._new_figure((10.0, 3.4))
    gs = fig.add_gridspec(1, 3, wspace=0.28, left=0.07, right=0.99, top=0.80, bottom=0.15)
    any_r = next(iter(results.values()))
    pct = np.mod(any_r.t / gait.stride_time, 1.0) * 100.0
    order = np.argsort(pct)
    for j, joint in enumerate(JOINT_NAMES):
        ax = fig.add_subplot(gs[0, j])
        ax.plot(pct[order], any_r.tau_data[0, order, j], color="black", lw=1.6, label="data")
        for v, r in results.items():
            ax.plot(pct[order], r.tau_model[0, order, j], **{**STYLE[v], "label":
                    f"{STYLE[v]['label']}: {100 * r.rel[0, j]:.0f} %"})
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.axvline(gait.toe_off_pct, color="0.5", lw=0.6, ls=":")
        ax.set_xlim(0.0, 100.0)
        ax.set_title(f"{joint} (+ = flexor / dorsiflexor)", fontsize=8)
        ax.set_xlabel("% of gait cycle (right leg)", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=5.8, loc="best", frameon=False)
        if j == 0:
            ax.set_ylabel("joint torque (N·m)", fontsize=8)
    fig.suptitle(f"Inverse-forward consistency, {name} muscles: M^T F_SE of the forward muscle model "
                 "along the data's joint angles\n(second cycle after one warm-up cycle; % = RMS error / "
                 "data torque RMS; target <= 10 %)", fontsize=8.5)
    return plotting.save_figure(fig, path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results", help="output directory")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"inverse_forward: error: --out {out}: exists and is not a directory", file=sys.stderr)
        return 2
    gait = gaitdata.load_gait()
    emg = gaitdata.load_emg_timing()
    record = {
        "description": "Forward muscle model (activation dynamics, then the simulator's CE-SE "
                       "dynamics at dt) driven along the data's joint angles (prescribed, both legs); "
                       "M^T F_SE compared with the data's torques over the cycle after one warm-up "
                       "cycle. rel_rms = RMS(error) / RMS(data torque), per leg and joint.",
        "command": "python experiments/inverse_forward.py",
        "data_source": gait.source,
        "variants": {"feed_a": "u = a_ff(phase), the estimated activation fed as the excitation "
                               "(Kim & Jo 2.4, s = 1)",
                     "invert": "u = (tau_act a_dot + beta a) / (1 - (1 - beta) a), clipped to [0, 1]",
                     "cycle": "a_ff from jaxgait.cycle_estimate (the whole cycle, activation dynamics "
                              "as constraints, the forward model's force gains), u inverted as in "
                              "'invert' (in [0, 1] without clipping)"},
        "target_rel_rms": consistency.TARGET_REL_RMS,
        "results": {},
    }
    out.mkdir(parents=True, exist_ok=True)
    for name in MUSCLE_SETS:
        mp = muscle_set(name)
        res, info = runs(gait, mp, emg)
        record["results"][name] = {v: r.summary() for v, r in res.items()}
        record["results"][name]["cycle_estimate"] = info
        record["results"][name]["ce_solver"] = mp.ce_solver
        figure(res, gait, out / f"inverse_forward_{name}.png", name)
        for v, r in res.items():
            print(f"{name:6s} {v:7s} rel RMS (right leg) " + ", ".join(
                f"{j} {100 * x:.1f} %" for j, x in zip(JOINT_NAMES, r.rel[0])))
    # The integrator's share of kimjo's error: the same runs with the backward-Euler CE step.
    mp = dataclasses.replace(muscle_set("kimjo"), ce_solver="backward_euler")
    res, info = runs(gait, mp, emg)
    record["results"]["kimjo_backward_euler"] = {v: r.summary() for v, r in res.items()}
    record["results"]["kimjo_backward_euler"]["cycle_estimate"] = info
    record["results"]["kimjo_backward_euler"]["ce_solver"] = mp.ce_solver
    for v, r in res.items():
        print(f"kimjo (backward-Euler CE step) {v:7s} rel RMS (right leg) " + ", ".join(
            f"{j} {100 * x:.1f} %" for j, x in zip(JOINT_NAMES, r.rel[0])))
    jio.atomic_write_json(out / "inverse_forward.json", record)
    print("wrote " + ", ".join(f"{out}/inverse_forward_{n}.png" for n in MUSCLE_SETS)
          + f", {out}/inverse_forward.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
