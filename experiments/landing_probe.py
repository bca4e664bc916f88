"""How a saved walker's first landings change under added constant excitations (issue 10 §4).

The default walkers' GRF spike is the forefoot slapping down ~15-25 ms after heel strike
(experiments/touchdown.py). This re-simulates a run's best genome for ``--seconds`` (default
1.2 s: the first landing of each foot, before round-off makes rollouts of different batches
diverge, docs/results.md §0.5) with the ``prestim`` controller part added
(:mod:`jaxgait.control.prestim`, constants per muscle and phase; the baseline case adds 0, which
is the run itself) and reports, per case and landing after ``--skip`` s:

* the point (heel or ball), its time and vertical approach speed (m/s), and the foot's largest
  per-step vertical load until its other point lands (BW), as experiments/touchdown.py;
* the ankle and knee angles at the touchdown (deg; dorsiflexion, flexion +);
* the other foot's load at the touchdown (BW) and how long it stays loaded after it (ms): the
  double support that shares the landing.

A case is ``--case NAME=M:PHASE:VALUE[,M:PHASE:VALUE...]`` with M a [GH10] muscle name (TA,
VAS, ...) and PHASE ``stance`` or ``swing``, e.g. ``--case ta_full=TA:stance:1,TA:swing:1``.

    python experiments/landing_probe.py RUN_DIR [--case ...] [--seconds 1.2] [--skip 0.2] [--out FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

import numpy as np  # noqa: E402

from touchdown import trajectory_touchdowns  # noqa: E402

DEFAULT_CASES = ("ta_half=TA:stance:0.5,TA:swing:0.5", "ta_full=TA:stance:1,TA:swing:1",
                 "ta_stance_full=TA:stance:1", "vas_stance=VAS:stance:0.4")
FRAME_MS = 1.0
PHASES = ("stance", "swing")


def parse_case(text: str) -> tuple[str, dict]:
    """'name=M:PHASE:V,...' -> (name, {(M, PHASE): V}); ValueError (one line) if malformed."""
    from jaxgait.control.prestim import ABBREV, muscle_index
    name, sep, body = text.partition("=")
    if not sep or not name or not body:
        raise ValueError(f"--case {text!r}: expected NAME=M:PHASE:VALUE[,...]")
    out = {}
    for item in body.split(","):
        parts = item.split(":")
        if len(parts) != 3 or parts[1] not in PHASES:
            raise ValueError(f"--case {text!r}: {item!r} is not M:stance|swing:VALUE")
        try:
            v = float(parts[2])
        except ValueError:
            raise ValueError(f"--case {text!r}: {parts[2]!r} is not a number") from None
        out[(ABBREV[muscle_index(parts[0])], parts[1])] = v
    return name, out


def landing_rows(tr: dict, st, skip: float) -> list[dict]:
    """Touchdown rows of one recorded trajectory (numpy dict, touchdown.trajectory_touchdowns)
    with the knee angle and the double support added."""
    alive = tr["alive"].astype(bool)
    t, load = tr["time"][alive], tr["load_peak"][alive]
    knee = np.degrees(tr["qpos"][alive][:, [4, 7]])
    rows = trajectory_touchdowns(tr, st, skip)
    dt = float(t[1] - t[0])
    for r in rows:
        k = int(np.argmin(np.abs(t - r["t_s"])))
        foot = 0 if r["point"].endswith("_r") else 1
        other = load[k:, 1 - foot] > 0.0
        r["knee_deg"] = float(knee[k, foot])
        r["other_load_bw"] = float(load[k, 1 - foot] / st.body_weight)
        r["other_loaded_ms"] = float((np.argmin(other) if not other.all() else other.size) * dt * 1e3)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--case", action="append", default=None)
    p.add_argument("--seconds", type=float, default=1.2)
    p.add_argument("--skip", type=float, default=0.2)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    from jaxgait import evaluate, io as jio
    from jaxgait.controller import ControllerSpec
    try:
        cases = [("baseline", {})] + [parse_case(c) for c in (a.case or DEFAULT_CASES)]
        if not a.seconds > a.skip >= 0:
            raise ValueError(f"need --seconds > --skip >= 0, got {a.seconds} and {a.skip}")
    except Exception as e:          # a bad case or bad times: one line, exit 2
        print(f"landing_probe: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    _, genome, cfg = evaluate.read_run("landing_probe", a.run)     # exit 2 on a bad run
    spec = cfg.controller
    if "prestim" in spec.parts:
        print("landing_probe: error: the run already has a prestim part", file=sys.stderr)
        return 2
    muscles = sorted({m for _, c in cases for m, _ in c})
    extra = [(m, ph) for m in muscles for ph in PHASES]
    d = spec.to_dict()
    ctrl = {**d, "parts": list(spec.parts) + ["prestim"],
            "genes": list(spec.genes) + [f"c0_{ph}_{m}" for m, ph in extra],
            "options": {**(d.get("options") or {}), "prestim": {"muscles": muscles}}}
    cfg2 = dataclasses.replace(cfg, controller=ControllerSpec.from_dict(ctrl))
    sp = cfg2.sim_params()
    dec = int(round(FRAME_MS * 1e-3 / sp.dt))
    dec += (-dec) % sp.substeps
    try:
        sim = evaluate.build_simulator(cfg2, evaluate.load_gait_data(cfg.run.data), t_final=a.seconds,
                                       sim_overrides={"decimation": dec})
    except ValueError as e:
        print(f"landing_probe: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    G = np.array([np.concatenate([genome, [c.get(k, 0.0) for k in extra]]) for _, c in cases], np.float32)
    s = evaluate.recorded_rollout(sim, G)
    traj = {k: np.asarray(v) for k, v in s.trajectory.items()}
    out = []
    for i, (name, c) in enumerate(cases):
        tr = {k: v[i] for k, v in traj.items()}
        rows = landing_rows(tr, sim.statics, a.skip)
        fell = None if tr["alive"].all() else float(tr["time"][~tr["alive"].astype(bool)][0])
        out.append({"case": name, "constants": {f"{m}:{ph}": v for (m, ph), v in c.items()},
                    "fell_at_s": fell, "landings": rows})
        print(f"{name}: " + ("" if fell is None else f"falls at {fell:.2f} s; ") + "; ".join(
            f"{r['point']} {r['t_s']:.3f} s {r['vy_mps']:+.2f} m/s {r['peak_bw']:.1f} BW ankle "
            f"{r['ankle_deg']:+.0f} knee {r['knee_deg']:.0f} other {r['other_load_bw']:.2f} BW "
            f"for {r['other_loaded_ms']:.0f} ms" for r in rows[:4]))
    if a.out:
        jio.atomic_write_json(Path(a.out), {
            "run": str(a.run), "seconds": a.seconds, "skip_s": a.skip, "frame_ms": dec * sp.dt * 1e3,
            "cases": out, "command": "python experiments/landing_probe.py " + " ".join(
                argv if argv is not None else sys.argv[1:])})
    return 0


if __name__ == "__main__":
    sys.exit(main())
