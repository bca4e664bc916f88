"""How a saved walker's feet land (issue 10 §4, the vertical GRF spike).

Re-simulates a run's best genome for ``--seconds`` with frames every ``--frame-ms`` ms (a
multiple of the run's dt × substeps), finds every touchdown of each contact point (its height
crossing the ground downwards after at least 50 ms in the air) after ``--skip`` s, and reports for
each: the point (heel or ball, right or left foot), the time, the point's vertical approach speed
(m/s, from its heights in the two frames before the crossing, both still in the air), the foot's largest
vertical load from then until its other point lands, at most 40 ms (BW, the per-step peak
``load_peak`` of the trajectory)
and the ankle angle at the crossing (deg, dorsiflexion positive). The median per point kind is
the summary. The contact law's damping multiplies the spring force by 1 + |ẏ| / v_max,y
(v_max,y = 0.03 m/s), so the vertical touchdown speed says how much of a spike is the landing.

    python experiments/touchdown.py RUN_DIR [--seconds 10] [--skip 2] [--frame-ms 1] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

POINTS = ("heel_r", "ball_r", "heel_l", "ball_l")
MIN_AIR_S = 0.05
WINDOW_S = 0.04


def touchdowns(time, heights, loads, ankle_deg, body_weight: float, skip: float) -> list[dict]:
    """Touchdown rows from (T,) times, (T, 4) point heights (m), (T, 2) per-frame foot load peaks
    (N) and (T, 2) ankle angles (deg) of the right / left leg."""
    dt = float(time[1] - time[0])
    vy = np.zeros_like(heights)
    vy[2:] = (heights[1:-1] - heights[:-2]) / dt     # vy[k]: between frames k - 2 and k - 1
    events = []                                     # (frame, point)
    for i in range(len(POINTS)):
        below = heights[:, i] <= 0.0
        air = 0
        for k in range(2, below.size):
            air = 0 if below[k - 1] else air + 1
            if below[k] and not below[k - 1] and not below[k - 2] and air * dt >= MIN_AIR_S \
                    and time[k] >= skip:
                events.append((k, i))
    events.sort()
    rows = []
    for k, i in events:
        foot = i // 2
        # the load until the foot's other point lands (or WINDOW_S): this point's own impact
        nxt = [kk for kk, ii in events if kk > k and ii // 2 == foot]
        end = min(heights.shape[0], k + int(round(WINDOW_S / dt)) + 1, nxt[0] if nxt else heights.shape[0])
        rows.append({"point": POINTS[i], "t_s": float(time[k]), "vy_mps": float(vy[k, i]),
                     "peak_bw": float(loads[k:max(end, k + 1), foot].max() / body_weight),
                     "ankle_deg": float(ankle_deg[k, foot])})
    return rows


def trajectory_touchdowns(tr: dict, st, skip: float) -> list[dict]:
    """:func:`touchdowns` of one recorded trajectory (numpy dict of ``Simulator.evaluate(...,
    record=True).trajectory`` for one individual), over its frames while alive; ``st`` the
    simulator's Statics."""
    import jax
    import jax.numpy as jnp

    from jaxgait import body
    alive = tr["alive"].astype(bool)
    pts = np.asarray(jax.vmap(lambda q: body.contact_points(st.geom, q, st.hip_height))(
        jnp.asarray(tr["qpos"][alive])))
    ankle = np.degrees(tr["qpos"][alive][:, [5, 8]])
    return touchdowns(tr["time"][alive], pts[:, :, 1], tr["load_peak"][alive], ankle,
                      st.body_weight, skip)


def summary(rows: list[dict]) -> dict:
    out = {}
    for kind in ("heel", "ball"):
        sel = [r for r in rows if r["point"].startswith(kind)]
        if sel:
            out[kind] = {"n": len(sel), **{f"median_{k}": float(np.median([r[k] for r in sel]))
                                          for k in ("vy_mps", "peak_bw", "ankle_deg")}}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--skip", type=float, default=2.0)
    p.add_argument("--frame-ms", type=float, default=1.0)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    from jaxgait import evaluate, io as jio
    _, genome, cfg = evaluate.read_run("touchdown", a.run)         # exit 2 on a bad run
    sp = cfg.sim_params()
    dec = a.frame_ms * 1e-3 / sp.dt
    if not (a.seconds > a.skip >= 0 and dec >= 1 and abs(dec - round(dec)) < 1e-6
            and round(dec) % sp.substeps == 0):
        print(f"touchdown: error: need --seconds > --skip >= 0 and --frame-ms a multiple of "
              f"dt x substeps = {sp.dt * sp.substeps * 1e3:g} ms", file=sys.stderr)
        return 2
    try:
        sim = evaluate.build_simulator(cfg, evaluate.load_gait_data(cfg.run.data), t_final=a.seconds,
                                       sim_overrides={"decimation": int(round(dec))})
    except ValueError as e:         # e.g. --seconds not a whole number of frames
        print(f"touchdown: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    s = evaluate.recorded_rollout(sim, np.asarray(genome)[None])
    tr = {k: np.asarray(v)[0] for k, v in s.trajectory.items()}
    alive = tr["alive"].astype(bool)
    if alive.sum() < 3:
        print(f"touchdown: error: {a.run} falls within {a.frame_ms * 3:g} ms", file=sys.stderr)
        return 2
    rows = trajectory_touchdowns(tr, sim.statics, a.skip)
    record = {"run": str(a.run), "seconds": a.seconds, "skip_s": a.skip, "frame_ms": a.frame_ms,
              "contact": vars(cfg.contact), "fell_at_s": None if alive.all() else
              float(tr["time"][~alive][0]), "summary": summary(rows), "touchdowns": rows,
              "command": "python experiments/touchdown.py " + " ".join(argv if argv is not None else sys.argv[1:])}
    print(json.dumps(record["summary"]))
    if a.out:
        jio.atomic_write_json(Path(a.out), record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
