"""Record rollouts of the controller configurations that existed before the controller-parts
refactor (commit 8659b85), for tests/test_regression.py: the refactor must keep them.

Run from a checkout of the old code:  python experiments/make_regression_reference.py OUT.json
Each case: a saved config (as in result.json), a genome, a horizon; recorded: fall time,
final trunk COM x, final qpos, heel strikes, reserve / muscle torque RMS.
"""
import json
import sys

import numpy as np


def cases():
    import jaxgait
    from pathlib import Path
    root = Path(jaxgait.__file__).resolve().parents[1] / "experiments" / "results"
    out = []
    try:
        from jaxgait.params import PAPER_S
    except ImportError:     # the old code it is run from (8659b85) kept PAPER_S in jaxgait.config
        from jaxgait.config import PAPER_S
    paper_s = list(PAPER_S)
    quick = json.loads((root / "cpu_quick" / "result.json").read_text())
    out.append(("paper_s_quick", quick["config"], paper_s, 0.6))
    out.append(("quick_best", quick["config"], quick["best_s"], 0.6))
    for name in ("cpu_default", "cpu_walk_track"):
        r = json.loads((root / name / "result.json").read_text())
        out.append((name, r["config"], r["best_s"], 1.0))
    return out


def main(path):
    import jax.numpy as jnp
    from jaxgait.config import TrainConfig
    from jaxgait.evaluate import build_simulator
    rec = {}
    for name, cfg_d, genome, t in cases():
        cfg = TrainConfig.from_dict(cfg_d)
        sim = build_simulator(cfg, None, t_final=t)
        s = sim.evaluate(jnp.asarray([genome], jnp.float32), record=True)
        rec[name] = {
            "config": cfg_d, "genome": list(map(float, genome)), "t_final": t,
            "fall_time": float(s.fall_time[0]), "fallen": bool(s.fallen[0]),
            "x_final": float(s.x_final[0]), "heel_strikes": np.asarray(s.heel_strikes[0]).tolist(),
            "reserve_rms": float(s.reserve_rms[0]), "muscle_rms": float(s.muscle_rms[0]),
            "qpos_final": np.asarray(s.trajectory["qpos"][0, -1]).tolist(),
            # frames every 2.5 ms: t = 0.1 s and 0.25 s (before any fall: not yet chaotic)
            "qpos_0.1s": np.asarray(s.trajectory["qpos"][0, 39]).tolist(),
            "qpos_0.25s": np.asarray(s.trajectory["qpos"][0, 99]).tolist(),
            "t_frames": [float(s.trajectory["time"][0, 39]), float(s.trajectory["time"][0, 99])],
        }
        print(name, rec[name]["fall_time"], rec[name]["x_final"], file=sys.stderr)
    with open(path, "w") as f:
        json.dump(rec, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
