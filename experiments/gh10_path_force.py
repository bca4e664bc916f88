"""Issue 9 diagnostic: the gh10 set with [GH10]'s joint torques, kept energy-consistent.

[GH10] applies a muscle's force with the arm r0 cos(φ - φ_max) while its MTC excursion is
ρ r0 Δ(sin): not virtual work (the joint does 1/ρ times the muscle's work). Our gh10 keeps one arm,
M = -∂l_MTC/∂θ = ρ r0 cos(φ - φ_max), so its SOL is half as strong at the joint as GH10's. The
same torques come out energy-consistently if the force along the unit is F_max / ρ: normalised to
its own F_max the CE-SE dynamics are identical and ρ r0 (F_max/ρ) F̃ = r0 F_max F̃. Exact where a
muscle's ρ is the same at every joint it crosses (all but RF: hip 0.3, knee 0.5, where the knee's
is used). Reports what issue 9 §2-§4 measure, for gh10 and this variant; writes nothing into the
committed figures. The variant is the muscle set "gh10_r0" (jaxgait.params.muscle_set).

    python experiments/gh10_path_force.py [--out DIR]   # DIR/{gh10,pf}/activations.json, figures
                                                        # (default /tmp/gh10_path_force); JSON on stdout
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from jaxgait import activations, consistency
from jaxgait.params import gh10_rho_per_muscle, muscle_set


def path_force_set():
    """gh10 with F_max / ρ per muscle (ρ of the last joint it crosses): the "gh10_r0" set."""
    return muscle_set("gh10_r0"), np.asarray(gh10_rho_per_muscle())


def report(mp, out):
    """Issue 9's numbers for one muscle set: a > 1 shares, fibre-range failures, EMG, §3 errors."""
    rec = activations.run(mp=mp, out=out)
    inv = {v: consistency.run(mp=mp, variant=v) for v in consistency.VARIANTS}
    return {"a_above_one_pct": {m: round(100 * v, 1) for m, v in rec["clip"]["above_one"].items()},
            "range_targets": rec["range_targets"],
            "emg_mean_agreement": rec["mean_agreement"],
            "inverse_forward_pct_hip_knee_ankle": {v: np.round(100 * c.rel[0], 1).tolist() for v, c in inv.items()}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="/tmp/gh10_path_force")
    a = p.parse_args(argv)
    mp, rho_m = path_force_set()
    res = {"rho_used": rho_m.tolist(), "f_max": list(mp.f_max),
           "gh10": report(muscle_set("gh10"), a.out + "/gh10"), "gh10_path_force": report(mp, a.out + "/pf")}
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
