"""``python -m jaxgait.evaluate OUT_DIR [--seconds T]``: re-simulate a saved result.

Reads ``OUT_DIR/result.json`` (``best_s`` and ``config``), simulates the best genome for T
seconds (default: the config's t_final) and prints one JSON object (the keys of
``metrics.json``, :data:`METRIC_KEYS`):

* ``distance_m``          forward travel of the trunk COM up to t_f or the fall (m);
* ``mean_speed_mps``      its mean forward speed (m/s);
* ``heel_strikes``        [right, left] heel strikes;
* ``fall_time_s``         time of the fall (s), null when it did not fall;
* ``trunk_height_min_m``, ``trunk_height_max_m``  extremes of the trunk COM height (m);
* ``cost_nominal``        the GA cost C (:mod:`jaxgait.cost`) of the rollout shown (the nominal
  initial state unless ``--init-*`` change it);
* ``cost_robust``         the cost the optimizer minimises (:meth:`Simulator.cost`): C reduced
  (``SimParams.robust_reduce``, the worst by default) over the nominal rollout and
  ``robust_samples - 1`` perturbed initial states (``--init-*`` do not change them; ``--push``
  applies to all); result.json's ``best_cost`` is this one;
* ``t_final_s``           the simulated horizon (s);
* ``reserve_rms_nm``, ``muscle_rms_nm``  RMS (over time and the 6 leg joints) of the reserve
  actuators' torques (0 unless ControllerParams.reserve) and of the muscles' torques (N·m);
* ``stride_time_s``       mean right heel-strike interval over the last strides (s);
* ``strides_used``        how many strides (at most :data:`jaxgait.gaitmetrics.N_STRIDES`);
* ``grf_vertical_peak_bw`` the largest vertical GRF of one foot over the last 10 s (BW), at every
  simulation step (the trajectory's ``load_peak``), not only at the recorded frames;
* ``joint_angle_corr``, ``joint_angle_rms_deg``  {hip, knee, ankle}: the stride-averaged
  right-leg angles against the data's cycle after one common phase shift
  (``joint_angle_phase_shift_pct``);
* ``emg_agreement``       EMG on/off agreement of the stride-averaged right-leg activations
  (:func:`jaxgait.activations.agreement_scores`), per muscle in ``emg_agreement_per_muscle``;
* ``push``, ``init_speed_factor``, ``init_dpitch_rad``  the perturbations of this run;
* ``replicas`` (with ``--replicas K``): the fall times of K more rollouts of the same genome,
  each gene × (1 + 1e-6 z), z ~ N(0, 1) (seed 0), in one batch: the spread that float32
  round-off alone gives a marginally stable gait (docs/results.md §0.5), as
  {n, rel_jitter, fall_times_s (null: no fall), walked_full_horizon}.

The stride-based metrics (:mod:`jaxgait.gaitmetrics`) are null with fewer than 2 strides.

Options: ``--push N,T0,DURATION`` (a horizontal force of N newtons on the trunk COM from T0 s
for DURATION s), ``--init-speed-factor F`` and ``--init-dpitch RAD`` (initial forward speed × F,
initial trunk pitch + RAD), ``--animate`` (writes ``gait.gif``, a side view at real time),
``--frame T`` (writes ``gait_frame.png``, the animation's frame at T s), ``--out-dir DIR`` (also
writes ``evaluate.json``, ``trajectory.sto`` and ``grf.mot`` there). ``model.xml`` (the MJCF
simulated), ``gait.gif`` and ``gait_frame.png`` go to DIR, else to OUT_DIR.

A stderr line warns when the installed jax / mujoco / mujoco-mjx differ from the versions in
``result.json``. Bad input (a missing or corrupt OUT_DIR, a malformed option) gives a one-line
error on stderr and exit code 2, and nothing is written.
This module also holds the helpers shared with :mod:`jaxgait.train`: :func:`load_gait_data`,
:func:`build_simulator`, :func:`recorded_rollout`, :func:`run_metrics`, :func:`write_model_xml`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import compile_cache
from .config import ConfigError, TrainConfig
from .io import read_json
from .params import REPLICA_JITTER, TEST_REPLICA_SEED

PROG = "jaxgait.evaluate"

BASE_KEYS = ("distance_m", "mean_speed_mps", "heel_strikes", "fall_time_s",
             "trunk_height_min_m", "trunk_height_max_m", "cost_nominal", "cost_robust",
             "t_final_s", "reserve_rms_nm", "muscle_rms_nm")
GAIT_KEYS = ("stride_time_s", "strides_used", "grf_vertical_peak_bw", "joint_angle_corr",
             "joint_angle_rms_deg", "joint_angle_phase_shift_pct", "emg_agreement",
             "emg_agreement_per_muscle")
METRIC_KEYS = BASE_KEYS + GAIT_KEYS
#: Packages whose version change can change a re-simulation (the warning of :func:`version_warning`).
CHECKED_VERSIONS = ("jax", "mujoco", "mujoco-mjx")


class DataError(ValueError):
    """A gait data file that cannot be used (one-line message)."""


class UsageError(ValueError):
    """Bad command-line input (one-line message, exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors as one line (exit code 2 via UsageError)."""

    def error(self, message):  # noqa: D401
        raise UsageError(message.splitlines()[0])


# --------------------------------------------------------------------------------------------
# Shared helpers
# --------------------------------------------------------------------------------------------

def load_gait_data(path):
    """The GaitData of ``path`` (None: None, i.e. the simulator's embedded default).

    Raises DataError (one line) for a missing, unreadable or malformed file.
    """
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        raise DataError(f"gait data file {p}: no such file")
    from . import gaitdata
    try:
        return gaitdata.load_gait(p)
    except (gaitdata.GaitDataError, ValueError, OSError, KeyError, IndexError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise DataError(msg if str(p) in msg else f"gait data file {p}: {msg}") from None


def build_simulator(cfg: TrainConfig, gait=None, *, t_final: float | None = None,
                    sim_overrides: dict | None = None, contact_params=None):
    """The Simulator of a config (gait None: the embedded default data).

    ``sim_overrides``: :class:`jaxgait.params.SimParams` fields replaced for this simulator only
    (e.g. the push of ``--push``), never recorded in the config. ``contact_params``: another
    :class:`jaxgait.params.ContactParams` than the config's (a diagnostic, e.g.
    experiments/contact_stiffness.py).
    """
    from .simulation import Simulator
    sp = cfg.sim_params(t_final, **(sim_overrides or {}))
    return Simulator(gait, sim_params=sp, controller=cfg.controller,
                     cost_params=cfg.cost, muscle_params=cfg.muscle_params(),
                     contact_params=cfg.contact if contact_params is None else contact_params,
                     feedforward=cfg.feedforward)


def recorded_rollout(sim, genomes, *, speed_factor: float = 1.0, dpitch: float = 0.0):
    """Recorded rollouts (:class:`jaxgait.summary.Summary` with a trajectory) of (P, D) genomes.

    ``speed_factor``, ``dpitch``: initial forward speed × speed_factor and initial trunk pitch +
    dpitch (rad), the perturbations the robust cost samples (SimParams.robust_*).
    """
    import jax.numpy as jnp
    return sim.evaluate(jnp.asarray(genomes, jnp.float32), record=True,
                        speed_factor=speed_factor, dpitch=dpitch)


def strike_rule(sim) -> dict:
    """The simulator's heel-strike rule (:class:`jaxgait.params.EventParams`) in physical units:
    foot-load thresholds ``on``/``off`` (N) and the minimum swing ``min_swing`` (s)."""
    ev, bw, stride = sim.statics.ev, sim.statics.body_weight, sim.statics.stride_time
    return {"on": ev.on_bw * bw, "off": ev.off_bw * bw, "min_swing": ev.min_swing * stride}


def _item(x, index: int):
    a = np.asarray(x)
    return a[index] if a.ndim > 0 else a


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def metrics_from_summary(summary, sim, index: int = 0, *, cost_robust=None) -> dict:
    """The :data:`BASE_KEYS` metrics of individual ``index`` of a (batched) Summary, as plain
    JSON-able values. ``cost_robust``: :meth:`Simulator.cost` of that genome, if computed."""
    from .cost import cost as cost_of

    t_f = float(_item(summary.t_final, index))
    fell = bool(_item(summary.fallen, index)) or bool(_item(summary.diverged, index))
    t_end = float(_item(summary.fall_time, index))
    speed = float(_item(summary.mean_speed, index))
    distance = float(_item(summary.x_final, index)) - float(_item(summary.x_init, index))
    costs = cost_of(summary, sim.l_dist, sim.cost_params)
    strikes = np.asarray(_item(summary.heel_strikes, index)).astype(int).tolist()
    return {
        "distance_m": _finite(distance),
        "mean_speed_mps": _finite(speed),
        "heel_strikes": strikes,
        "fall_time_s": _finite(t_end) if fell else None,
        "trunk_height_min_m": _finite(_item(summary.y_min, index)),
        "trunk_height_max_m": _finite(_item(summary.y_max, index)),
        "cost_nominal": _finite(_item(costs, index)),
        "cost_robust": None if cost_robust is None else _finite(cost_robust),
        "t_final_s": _finite(t_f),
        "reserve_rms_nm": _finite(_item(summary.reserve_rms, index)),
        "muscle_rms_nm": _finite(_item(summary.muscle_rms, index)),
    }


def trajectory_metrics(summary, sim, index: int = 0) -> dict:
    """The :data:`GAIT_KEYS` metrics (:func:`jaxgait.gaitmetrics.gait_metrics`) of individual
    ``index`` of a recorded Summary, against the simulator's gait data and Perry's EMG timing."""
    from . import gaitmetrics
    from .gaitdata import load_emg_timing

    traj = summary.trajectory
    pick = lambda k: np.asarray(traj[k])[index]                  # noqa: E731
    return gaitmetrics.gait_metrics(
        pick("time"), pick("qpos"), pick("act"), pick("grf"), pick("alive"),
        body_weight=sim.statics.body_weight, ref_angles=np.asarray(sim.gait.angles),
        emg_timing=load_emg_timing(), load_peak=pick("load_peak"), **strike_rule(sim))


def run_metrics(summary, sim, index: int = 0, *, cost_robust=None) -> dict:
    """All :data:`METRIC_KEYS` of individual ``index`` of a recorded Summary."""
    return {**metrics_from_summary(summary, sim, index, cost_robust=cost_robust),
            **trajectory_metrics(summary, sim, index)}


def lateral_offsets(sim) -> tuple[float, float]:
    """OpenSim z (to the right, m) of the right and left leg in the simulated MJCF."""
    m = sim.mj_model
    return (-float(m.body("thigh_r").pos[1]), -float(m.body("thigh_l").pos[1]))


def write_model_xml(path, sim) -> Path:
    """The MJCF of the simulated body (:func:`jaxgait.body.build_mjcf`), atomically."""
    from . import body
    from .io import atomic_write_text
    return atomic_write_text(path, body.build_mjcf(sim.body_params, sim.sim_params.dt))


def write_opensim(directory, sim, summary, index: int = 0, name: str = "jaxgait"):
    """``trajectory.sto`` and ``grf.mot`` of individual ``index`` of a recorded Summary."""
    from . import opensim_io
    traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
    return opensim_io.write_run_files(directory, traj, index=index, geometry=sim.geom,
                                      hip_height=sim.statics.hip_height,
                                      lateral=lateral_offsets(sim), name=name)


def write_frame_png(path, sim, summary, t: float, index: int = 0) -> Path:
    """``gait_frame.png``: the frame of :func:`write_gif` nearest to ``t`` s."""
    from . import plotting
    traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
    return plotting.plot_gait_frame(traj, path, t, body_weight=sim.statics.body_weight,
                                    index=index, geometry=sim.geom,
                                    hip_height=sim.statics.hip_height)


def write_gif(path, sim, summary, index: int = 0) -> Path:
    """``gait.gif``: the side-view animation of individual ``index`` at real time."""
    from . import plotting
    traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
    return plotting.write_gait_gif(traj, path, body_weight=sim.statics.body_weight, index=index,
                                   geometry=sim.geom, hip_height=sim.statics.hip_height)


# --------------------------------------------------------------------------------------------
# Reading a saved result
# --------------------------------------------------------------------------------------------

def read_result(out_dir) -> tuple[dict, np.ndarray, TrainConfig]:
    """(result dict, best genome (9 + tuned,), config) of a run directory; ValueError (one line)."""
    d = Path(out_dir)
    if not d.is_dir():
        raise ValueError(f"{d}: no such directory")
    result = read_json(d / "result.json")
    if not isinstance(result, dict) or "best_s" not in result or "config" not in result:
        raise ValueError(f"{d / 'result.json'}: not a jaxgait result (needs best_s and config)")
    try:
        s = np.asarray(result["best_s"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{d / 'result.json'}: best_s is not a list of numbers") from None
    if not isinstance(result["config"], dict):
        raise ValueError(f"{d / 'result.json'}: config must be an object")
    cfg = TrainConfig.from_dict(result["config"], source=f"{d / 'result.json'} config")
    if s.shape != (cfg.genome_dim,) or not np.all(np.isfinite(s)):
        raise ValueError(f"{d / 'result.json'}: best_s must be {cfg.genome_dim} finite numbers "
                         f"(the genes {list(cfg.genes)})")
    return result, s, cfg


def read_run(prog: str, out_dir) -> tuple[dict, np.ndarray, TrainConfig]:
    """:func:`read_result` for a command-line tool (``experiments/*.py``): on a missing or
    malformed run, one line ``PROG: error: ...`` on stderr, then ``SystemExit(2)``."""
    try:
        return read_result(out_dir)
    except Exception as e:                  # noqa: BLE001 - any unreadable run: one line, exit 2
        print(f"{prog}: error: {str(e).splitlines()[0] if str(e) else type(e).__name__}", file=sys.stderr)
        raise SystemExit(2) from None


def cycle_params_warning(result: dict) -> str | None:
    """One line when result.json's ``cycle_estimation`` (the CycleEstimationParams a run with
    ``feedforward = "cycle"`` was trained with) differs from the installed defaults, which
    re-simulation uses; None otherwise."""
    import dataclasses

    from .params import CycleEstimationParams
    saved = result.get("cycle_estimation")
    now = dataclasses.asdict(CycleEstimationParams())
    if not isinstance(saved, dict) or saved == now:
        return None
    diff = [f"{k} {now.get(k)} (result: {v})" for k, v in saved.items() if now.get(k) != v]
    return (f"{PROG}: warning: the cycle estimate's parameters differ from those that made the "
            f"result: {', '.join(diff)}; its feed-forward, and the numbers, may differ")


def version_warning(result: dict, installed: dict | None = None) -> str | None:
    """One line naming the :data:`CHECKED_VERSIONS` that differ from result.json's ``versions``
    (None when they agree or the result records none)."""
    from .io import versions
    saved = result.get("versions")
    if not isinstance(saved, dict):
        return None
    now = versions() if installed is None else installed
    diff = [f"{k} {now.get(k)} (result: {saved[k]})" for k in CHECKED_VERSIONS
            if k in saved and saved[k] != now.get(k)]
    if not diff:
        return None
    return (f"{PROG}: warning: installed versions differ from those that made the result: "
            f"{', '.join(diff)}; the numbers may differ")


def parse_push(text: str) -> dict:
    """``"N,T0,DURATION"`` -> SimParams overrides {push_force, push_t0, push_duration}."""
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"--push must be three numbers N,T0,DURATION (e.g. 50,5,0.2), got {text!r}")
    force, t0, dur = vals
    if t0 < 0 or dur <= 0:
        raise UsageError(f"--push: T0 must be >= 0 s and DURATION > 0 s, got T0 = {t0:g}, DURATION = {dur:g}")
    return {"push_force": force, "push_t0": t0, "push_duration": dur}


def replica_fall_times(sim, genome, n: int, *, rel_jitter: float = REPLICA_JITTER,
                       seed: int = TEST_REPLICA_SEED, speed_factor: float = 1.0, dpitch: float = 0.0) -> dict:
    """Fall times of ``n`` rollouts of ``genome`` (each gene × (1 + rel_jitter z), z ~ N(0, 1))
    in one batch: how far round-off-sized differences move the fall of this gait."""
    import jax.numpy as jnp

    z = np.random.default_rng(seed).standard_normal((n, genome.size))
    out = sim.evaluate(jnp.asarray(genome[None] * (1.0 + rel_jitter * z), jnp.float32),
                       speed_factor=speed_factor, dpitch=dpitch)
    fallen = np.asarray(out.fallen)
    times = [float(t) if f else None for t, f in zip(np.asarray(out.fall_time), fallen)]
    return {"n": n, "rel_jitter": rel_jitter, "fall_times_s": times,
            "walked_full_horizon": int((~fallen).sum())}


def evaluate_result(out_dir, seconds: float | None = None, *, push: dict | None = None,
                    speed_factor: float = 1.0, dpitch: float = 0.0, replicas: int = 0):
    """Re-simulate the best genome of a run directory: (metrics, simulator, recorded Summary).
    ``replicas``: also :func:`replica_fall_times` of that many jittered copies."""
    import jax.numpy as jnp

    _, s, cfg = read_result(out_dir)
    t = cfg.sim.t_final if seconds is None else float(seconds)
    sim = build_simulator(cfg, load_gait_data(cfg.run.data), t_final=t, sim_overrides=push)
    summary = recorded_rollout(sim, s[None], speed_factor=speed_factor, dpitch=dpitch)
    if sim.cost_is_one_rollout and speed_factor == 1.0 and dpitch == 0.0:
        robust = None                                 # one sample: the robust cost is this rollout's
    else:
        robust = float(np.asarray(sim.cost(jnp.asarray(s, jnp.float32)[None]))[0])
    metrics = run_metrics(summary, sim, 0, cost_robust=robust)
    if robust is None:
        metrics["cost_robust"] = metrics["cost_nominal"]
    metrics.update({"push": None if not push else {"force_n": push["push_force"],
                                                   "t0_s": push["push_t0"],
                                                   "duration_s": push["push_duration"]},
                    "init_speed_factor": speed_factor, "init_dpitch_rad": dpitch})
    if replicas:
        metrics["replicas"] = replica_fall_times(sim, s, replicas, speed_factor=speed_factor, dpitch=dpitch)
    return metrics, sim, summary


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=f"python -m {PROG}", description=__doc__.splitlines()[0],
                epilog=compile_cache.EPILOG)
    p.add_argument("out_dir", metavar="OUT_DIR", help="a directory written by jaxgait.train")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated time (s); default: the run's t_final")
    p.add_argument("--push", metavar="N,T0,DURATION", default=None,
                   help="horizontal force (N, + forward) on the trunk COM from T0 (s) for DURATION (s)")
    p.add_argument("--init-speed-factor", dest="speed_factor", type=float, default=1.0,
                   metavar="F", help="initial forward speed x F (default 1)")
    p.add_argument("--init-dpitch", dest="dpitch", type=float, default=0.0, metavar="RAD",
                   help="initial trunk pitch + RAD (default 0)")
    p.add_argument("--replicas", type=int, default=0, metavar="K",
                   help="also simulate K copies with genes x (1 + 1e-6 z) and report their fall times")
    p.add_argument("--animate", action="store_true", help="write gait.gif (side view, real time)")
    p.add_argument("--frame", type=float, default=None, metavar="T",
                   help="write gait_frame.png, the side view at T s")
    p.add_argument("--out-dir", dest="write_dir", metavar="DIR", default=None,
                   help="write evaluate.json, trajectory.sto, grf.mot, model.xml (and gait.gif) here")
    return p


def _validate(args) -> tuple[dict | None, Path]:
    """Checks that need no simulation; returns (push overrides, directory to write to)."""
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise UsageError(f"--seconds must be > 0, got {args.seconds}")
    if not (math.isfinite(args.speed_factor) and args.speed_factor > 0):
        raise UsageError(f"--init-speed-factor must be > 0, got {args.speed_factor}")
    if not math.isfinite(args.dpitch):
        raise UsageError(f"--init-dpitch must be a finite angle (rad), got {args.dpitch}")
    if not 0 <= args.replicas <= 4096:
        raise UsageError(f"--replicas must be in 0..4096, got {args.replicas}")
    push = parse_push(args.push) if args.push is not None else None
    _, _, cfg = read_result(args.out_dir)                # ValueError (one line)
    t = cfg.sim.t_final if args.seconds is None else args.seconds
    try:
        cfg.sim_params(t).check()
    except ValueError as e:
        raise UsageError(f"--seconds {t:g}: {e}") from None
    if args.frame is not None and not (math.isfinite(args.frame) and 0 <= args.frame <= t):
        raise UsageError(f"--frame must be a time in [0, {t:g}] s, got {args.frame}")
    if push and push["push_t0"] >= t:
        raise UsageError(f"--push starts at T0 = {push['push_t0']:g} s, not before the end of "
                         f"the run ({t:g} s)")
    run_dir = Path(args.out_dir)
    if args.write_dir is None:
        return push, run_dir
    w = Path(args.write_dir)
    if w.exists() and not w.is_dir():
        raise UsageError(f"--out-dir {w}: exists and is not a directory")
    if w.resolve() == run_dir.resolve():
        raise UsageError(f"--out-dir {w} is OUT_DIR itself: its trajectory.sto is the training "
                         "run's; choose another directory")
    return push, w


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        push, write_dir = _validate(args)
        compile_cache.enable(PROG)
        result = read_json(Path(args.out_dir) / "result.json")
    except SystemExit as e:                                  # --help
        return int(e.code or 0)
    except (UsageError, ConfigError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    for warning in (version_warning(result), cycle_params_warning(result)):
        if warning:
            print(warning, file=sys.stderr)
    try:
        metrics, sim, summary = evaluate_result(args.out_dir, args.seconds, push=push,
                                                speed_factor=args.speed_factor, dpitch=args.dpitch,
                                                replicas=args.replicas)
    except DataError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    from . import io as jio
    write_dir.mkdir(parents=True, exist_ok=True)
    write_model_xml(write_dir / "model.xml", sim)
    if args.write_dir is not None:
        write_opensim(write_dir, sim, summary, 0, name="jaxgait_evaluate")
        jio.atomic_write_json(write_dir / "evaluate.json", metrics)
    if args.animate:
        write_gif(write_dir / "gait.gif", sim, summary, 0)
    if args.frame is not None:
        write_frame_png(write_dir / "gait_frame.png", sim, summary, args.frame, 0)
    print(json.dumps(jio.to_jsonable(metrics)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
