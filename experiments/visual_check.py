"""Visual check of a rollout (issue 3 §8): Fig. 5-style stick figures, joint angles vs the data, GRF.

    python experiments/visual_check.py [--s S1 ... S9 | --result OUT_DIR] [--seconds T]
                                       [--out experiments/results] [--name paper_s] [--video]

Default: the paper's s = [4 8 2.57 3 0.69 0.82 6.71 3.29 4.67] with the paper-faithful
controller. ``--result`` takes best_s and the config of a ``jaxgait.train`` output directory.
``--video`` also writes an MP4 through MuJoCo's offscreen renderer, skipped with a message
when no OpenGL context can be made (headless machines without EGL/OSMesa).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxgait import plotting
from jaxgait.config import TrainConfig
from jaxgait.evaluate import build_simulator, metrics_from_summary
from jaxgait.simulation import PAPER_S


def _video(sim, traj, path: Path) -> str:
    try:
        import mujoco
        model = sim.mj_model
        data = mujoco.MjData(model)
        renderer = mujoco.Renderer(model, 240, 320)
    except Exception as e:  # no GL context: skip cleanly
        return f"video skipped: no offscreen GL ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
    import imageio  # noqa: F401  (optional dependency)
    frames = []
    for q in np.asarray(traj["qpos"][0]):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        renderer.update_scene(data)
        frames.append(renderer.render())
    imageio.mimsave(path, frames, fps=int(round(1.0 / float(traj["time"][0, 1] - traj["time"][0, 0]))))
    return f"video written: {path}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--s", type=float, nargs="+", help="the genome (9 scales [+ tuned gains])")
    g.add_argument("--result", type=Path, help="a jaxgait.train output directory")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=Path("experiments/results"))
    ap.add_argument("--name", default=None)
    ap.add_argument("--video", action="store_true")
    args = ap.parse_args(argv)

    if args.result:
        res = json.loads((args.result / "result.json").read_text())
        cfg = TrainConfig.from_dict(res["config"])
        genome = res["best_s"]
        name = args.name or args.result.name
    else:
        cfg = TrainConfig()
        genome = args.s or list(PAPER_S)
        name = args.name or ("paper_s" if args.s is None else "custom_s")
    sim = build_simulator(cfg, None, t_final=args.seconds)
    summary = sim.evaluate(jnp.asarray([genome], jnp.float32), record=True)
    traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    p1 = plotting.plot_stick_figure(traj, args.out / f"fig5_stick_{name}.png", index=0,
                                    geometry=sim.geom, hip_height=sim.statics.hip_height)
    p2 = plotting.plot_joint_angles(traj["time"], traj["qpos"], sim.gait,
                                    args.out / f"joint_angles_{name}.png", grf=traj["grf"])
    m = metrics_from_summary(summary, sim, 0)
    print(json.dumps({"genome": list(map(float, genome)), **m}))
    print(f"wrote {p1} and {p2}", file=sys.stderr)
    if args.video:
        print(_video(sim, traj, args.out / f"rollout_{name}.mp4"), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
