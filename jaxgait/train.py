"""``python -m jaxgait.train``: optimise the genome (the scale vector s, plus the gains the preset
tunes: 18 genes for the default ``walk``) with the GA ([KJ] §2.4, §3).

Each generation evaluates the whole population in one batched, jitted MJX call
(:meth:`jaxgait.simulation.Simulator.cost`) inside one jitted ask -> evaluate -> tell step
(:func:`jaxgait.ga.generation_step`). After each generation the GA state (PRNG key included),
the cost history and the config are written atomically to ``OUT/checkpoint.npz``; ``--resume``
continues from it, bit for bit as an uninterrupted run (the step is a pure function of the
state). The paper's s is evaluated beside ours. With ``--refine-steps N`` the GA best is refined
by Adam through the differentiable rollout and the better of the two is kept.

Outputs in OUT (default ``runs/latest``): ``result.json`` (written last), ``metrics.json``,
``cost_history.csv``, ``fig3_cost.png``, ``fig4_activations.png``, ``fig5_stick.png``,
``trajectory.sto`` and ``checkpoint.npz``.

Bad input (see :mod:`jaxgait.config`; a missing or malformed data file; ``--resume`` without a
checkpoint; an OUT holding a run without ``--resume``/``--overwrite``) gives a one-line error on
stderr and exit code 2, and nothing is written.
"""
from __future__ import annotations

import argparse
import csv
import io as _io
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import io as jio
from .config import PAPER_S, PRESETS, ConfigError, TrainConfig, build_config, load_config_file
from .evaluate import (DataError, UsageError, _Parser, build_simulator, load_gait_data,
                       metrics_from_summary)

PROG = "jaxgait.train"
CHECKPOINT = "checkpoint.npz"
RESULT = "result.json"
#: Files a run writes (removed by --overwrite before the new run starts).
OUTPUTS = (CHECKPOINT, RESULT, "metrics.json", "cost_history.csv", "fig3_cost.png",
           "fig4_activations.png", "fig5_stick.png", "trajectory.sto")
#: Config keys a --resume may change (they do not affect the GA trajectory already computed).
RESUME_MUTABLE = ("generations", "refine_steps", "progress", "devices", "out")
HISTORY_KEYS = ("best", "mean", "best_ever")

#: Command-line flag -> TrainConfig field.
_FLAG_FIELDS = {"population": "population", "generations": "generations", "seed": "seed",
                "t_final": "t_final", "data": "data", "out": "out",
                "refine_steps": "refine_steps", "devices": "devices"}


# --------------------------------------------------------------------------------------------
# Command line and validation (nothing is written here)
# --------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=f"python -m {PROG}", description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="parameter preset (default: 'default' = 'walk', the walking extension on the CPU)")
    p.add_argument("--config", metavar="FILE", default=None, help="TOML or JSON config file")
    p.add_argument("--population", type=int, default=None)
    p.add_argument("--generations", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--t-final", dest="t_final", type=float, default=None, help="horizon t_f (s)")
    p.add_argument("--data", metavar="FILE", default=None, help="gait data (default: embedded)")
    p.add_argument("--out", metavar="DIR", default=None, help="output directory (runs/latest)")
    p.add_argument("--refine-steps", dest="refine_steps", type=int, default=None)
    p.add_argument("--devices", type=int, default=None, help="devices to use (default: all)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in OUT")
    p.add_argument("--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar")
    return p


def _explicit(args) -> dict:
    d = {field: getattr(args, flag) for flag, field in _FLAG_FIELDS.items()
         if getattr(args, flag) is not None}
    if args.no_progress:
        d["progress"] = False
    return d


def _holds_run(out: Path) -> bool:
    return (out / CHECKPOINT).exists() or (out / RESULT).exists()


def prepare(args) -> tuple[TrainConfig, "jio.Checkpoint | None"]:
    """The validated config and the checkpoint to resume from (None for a fresh run)."""
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    flags = _explicit(args)
    out = Path(flags.get("out") or TrainConfig.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    if not args.resume:
        file_values = load_config_file(args.config) if args.config else {}
        cfg = build_config(preset=args.preset, file_values=file_values, overrides=flags)
        if _holds_run(out) and not args.overwrite:
            raise UsageError(f"--out {out} already holds a run; use --resume or --overwrite")
        return cfg, None
    if args.config or args.preset:
        raise UsageError("--resume uses the checkpoint's config; drop --config/--preset")
    ckpt = jio.load_checkpoint(out / CHECKPOINT)             # CheckpointError: missing / corrupt
    saved = TrainConfig.from_dict(ckpt.meta.get("config", {}), source=f"{out / CHECKPOINT}")
    for k, v in flags.items():
        if k not in RESUME_MUTABLE and v != getattr(saved, k):
            raise UsageError(f"--resume: {k} = {v!r} differs from the checkpoint's {getattr(saved, k)!r}")
    changes = {k: v for k, v in flags.items() if k in RESUME_MUTABLE}
    changes["out"] = str(out)                        # where the checkpoint was found
    changes["progress"] = flags.get("progress", True)
    cfg = build_config(preset=saved.preset, overrides={**saved.to_dict(), **changes},
                       layer_preset=False)
    return cfg, ckpt


def resolve_devices(cfg: TrainConfig) -> int:
    """The number of devices the run uses (all visible unless --devices limits it)."""
    import jax
    n = len(jax.devices())
    if cfg.devices is not None and cfg.devices > n:
        raise UsageError(f"--devices {cfg.devices}: only {n} device(s) visible")
    return cfg.devices or n


# --------------------------------------------------------------------------------------------
# GA loop with checkpoints
# --------------------------------------------------------------------------------------------

def initial_state(cfg: TrainConfig, params, ckpt):
    """(GA state, history dict of lists, generations done) from scratch or from the checkpoint."""
    from . import ga
    if ckpt is not None:
        arrays = ckpt.arrays
        state = ga.state_from_arrays({k[len("ga_"):]: v for k, v in arrays.items()
                                      if k.startswith("ga_")})
        hist = {k: [float(x) for x in arrays[f"hist_{k}"]] for k in HISTORY_KEYS}
        return state, hist, int(state.generation)
    x0 = np.asarray(cfg.paper_genome(), np.float32) if cfg.init_paper_s else None
    return ga.init(cfg.seed, params, x0), {k: [] for k in HISTORY_KEYS}, 0


def save_ga_checkpoint(out: Path, state, hist: dict, cfg: TrainConfig, n_devices: int) -> None:
    from . import ga
    arrays = {f"ga_{k}": v for k, v in ga.state_to_arrays(state).items()}
    arrays.update({f"hist_{k}": np.asarray(v, np.float64) for k, v in hist.items()})
    jio.save_checkpoint(out / CHECKPOINT, arrays,
                        {"config": cfg.to_dict(), "generation": int(state.generation),
                         "devices": n_devices, "versions": jio.versions()})


def _progress(cfg: TrainConfig, start: int):
    from tqdm import tqdm
    return tqdm(total=cfg.generations, initial=start, desc="GA", unit="gen", file=sys.stderr,
                disable=not cfg.progress, dynamic_ncols=True)


def run_ga(sim, cfg: TrainConfig, params, state, hist: dict, out: Path, n_devices: int):
    """Generations until cfg.generations, a checkpoint after each; returns (state, hist, timing)."""
    from . import ga

    from .sharding import shard_evaluate

    # one batched call over the whole population, its axis split over n_devices devices
    evaluate_fn = shard_evaluate(sim.cost_fn(), n_devices)

    timing = {"seconds": [], "first_generation_s": None}
    bar = _progress(cfg, int(state.generation))
    try:
        while int(state.generation) < cfg.generations:
            t0 = time.perf_counter()
            state = ga.generation_step(state, evaluate_fn, params)
            row = ga.history_row(state)          # host sync: the generation is done
            dt = time.perf_counter() - t0
            for k in HISTORY_KEYS:
                hist[k].append(row[k])
            save_ga_checkpoint(out, state, hist, cfg, n_devices)
            timing["seconds"].append(dt)
            bar.update(1)
            bar.set_postfix(ordered_dict={"best": f"{row['best']:.4g}",
                                          "mean": f"{row['mean']:.4g}",
                                          "evals/s": f"{params.population / dt:.1f}"})
    finally:
        bar.close()
    return state, hist, timing


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------

def write_history_csv(path: Path, hist: dict, population: int) -> None:
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["generation", "best_cost", "mean_cost", "best_ever_cost", "evaluations"])
    for g, (b, m, e) in enumerate(zip(*(hist[k] for k in HISTORY_KEYS)), start=1):
        w.writerow([g, repr(b), repr(m), repr(e), g * population])
    jio.atomic_write_text(path, buf.getvalue())


def plot_cost_history(path: Path, hist: dict, paper_cost: float | None = None) -> None:
    """Fig. 3: best and mean cost per generation (log scale)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = np.arange(1, len(hist["best"]) + 1)
    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=120)
    ax.plot(g, hist["mean"], "o-", ms=3, label="mean cost")
    ax.plot(g, hist["best"], "s-", ms=3, label="best cost")
    if paper_cost is not None and math.isfinite(paper_cost):
        ax.axhline(paper_cost, color="gray", ls="--", lw=1, label="paper's s")
    if all(np.isfinite(hist["mean"])) and min(hist["best"] + hist["mean"]) > 0:
        ax.set_yscale("log")
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("cost C")
    ax.set_title("GA: best and mean cost (cf. Kim & Jo Fig. 3)")
    ax.legend()
    fig.tight_layout()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    jio.atomic_write_bytes(path, buf.getvalue())


def _figure(warnings: list, name: str, fn, *a, **kw) -> None:
    """Run a plotting function; a failure is reported, not fatal (the result is kept)."""
    try:
        fn(*a, **kw)
    except Exception as e:  # noqa: BLE001 - figures must not lose a finished run
        msg = f"{name}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        warnings.append(msg)
        print(f"{PROG}: warning: {msg}", file=sys.stderr)


def _plot(name: str):
    """A plotting helper of :mod:`jaxgait.plotting` (imported lazily)."""
    from . import plotting
    return getattr(plotting, name)


def rollout_best_and_paper(sim, best_s, paper_genome):
    """One recorded rollout of [best genome, the paper's s (+ this config's tuned gains)]:
    (summary, best metrics, paper metrics)."""
    import jax.numpy as jnp
    s = jnp.asarray(np.stack([np.asarray(best_s, np.float32), np.asarray(paper_genome, np.float32)]))
    summary = sim.evaluate(s, record=True)
    return summary, metrics_from_summary(summary, sim, 0), metrics_from_summary(summary, sim, 1)


def write_outputs(out: Path, sim, cfg: TrainConfig, best_s: np.ndarray, hist: dict,
                  summary, result: dict) -> dict:
    """Metrics, history, trajectory, figures, then result.json (last: it marks a finished run)."""
    from . import opensim_io

    warnings: list[str] = []
    jio.atomic_write_json(out / "metrics.json", result["metrics"])
    write_history_csv(out / "cost_history.csv", hist, cfg.population)
    _figure(warnings, "fig3_cost.png", plot_cost_history, out / "fig3_cost.png", hist,
            result["paper_cost"])
    traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
    t, cols = opensim_io.trajectory_columns(traj, index=0)
    opensim_io.write_sto(out / "trajectory.sto", t, cols, name="jaxgait_best")
    profile = np.asarray(best_s)[None, :9] * np.asarray(sim.feedforward)
    _figure(warnings, "fig4_activations.png", lambda: _plot("plot_activations")(
        profile, out / "fig4_activations.png", toe_off_pct=float(sim.gait.toe_off_pct),
        title="feed-forward activations s * a_ff of the best s"))
    _figure(warnings, "fig5_stick.png", lambda: _plot("plot_stick_figure")(
        traj, out / "fig5_stick.png", index=0))
    result = {**result, "warnings": warnings}
    jio.atomic_write_json(out / RESULT, result)
    return result


def maybe_refine(sim, cfg: TrainConfig, best_s, best_cost) -> tuple[np.ndarray, float, dict | None]:
    """Adam refinement of the GA best (if refine_steps > 0); keeps the better of the two."""
    if cfg.refine_steps <= 0:
        return np.asarray(best_s), float(best_cost), None
    from .refine import refine
    cost_one = lambda s: sim.cost(s[None])[0]        # noqa: E731
    r = refine(cost_one, best_s, np.asarray(cfg.lo), np.asarray(cfg.hi), cfg.refine_steps,
               lr=cfg.refine_lr, clip=cfg.refine_clip)
    used = r.cost_after < r.cost_before
    info = {"steps": cfg.refine_steps, "cost_before": r.cost_before, "cost_after": r.cost_after,
            "used": bool(used), "s_refined": r.s_best.tolist(), "history": r.history.tolist()}
    return (r.s_best, r.cost_after, info) if used else (np.asarray(best_s), float(best_cost), info)


def train(cfg: TrainConfig, gait, ckpt, *, overwrite: bool, n_devices: int) -> int:
    sim = build_simulator(cfg, gait)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if overwrite:
        for name in OUTPUTS:
            (out / name).unlink(missing_ok=True)
    params = cfg.ga_params()
    state, hist, _ = initial_state(cfg, params, ckpt)
    t0 = time.perf_counter()
    state, hist, timing = run_ga(sim, cfg, params, state, hist, out, n_devices)
    ga_seconds = time.perf_counter() - t0

    ga_best_s = np.asarray(state.best_x, np.float64)
    ga_best_cost = float(state.best_fitness)
    best_s, best_cost, refine_info = maybe_refine(sim, cfg, ga_best_s, ga_best_cost)
    summary, metrics, paper_metrics = rollout_best_and_paper(sim, best_s, cfg.paper_genome())
    paper_cost = paper_metrics["cost"]
    secs = timing["seconds"]
    result = {
        "best_s": np.asarray(best_s, np.float64).tolist(),
        "best_cost": best_cost,
        "ga_best_s": ga_best_s.tolist(),
        "ga_best_cost": ga_best_cost,
        "refine": refine_info,
        "paper_s": list(PAPER_S),
        "paper_cost": paper_cost,
        "paper_metrics": paper_metrics,
        "metrics": metrics,
        "generations_done": int(state.generation),
        "evaluations": int(state.generation) * cfg.population,
        "cost_history": hist,
        "l_dist_m": sim.l_dist,
        "t_final_s": sim.t_final,
        "data_speed_mps": float(sim.gait.speed),
        "devices": n_devices,
        "config": cfg.to_dict(),
        "versions": jio.versions(),
        "timing": {
            "ga_seconds_this_session": ga_seconds,
            "generation_seconds": secs,
            "evaluations_per_s_after_first": (cfg.population * (len(secs) - 1) / sum(secs[1:])
                                              if len(secs) > 1 and sum(secs[1:]) > 0 else None),
        },
    }
    result = write_outputs(out, sim, cfg, best_s, hist, summary, result)
    paper_txt = "n/a" if paper_cost is None else f"{paper_cost:.6g}"
    print(f"best cost {best_cost:.6g} (paper's s: {paper_txt}); "
          f"s = [{' '.join(f'{x:.3g}' for x in best_s)}]; results in {out}")
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        cfg, ckpt = prepare(args)
        if cfg.data is not None:
            cfg = build_config(preset=cfg.preset,
                               overrides={**cfg.to_dict(), "data": str(Path(cfg.data).resolve())})
        gait = load_gait_data(cfg.data)
        from .sharding import maybe_initialize_distributed
        maybe_initialize_distributed()           # multi-host jobs (SLURM / JAX_COORDINATOR_ADDRESS)
        n_devices = resolve_devices(cfg)
    except SystemExit as e:                 # --help
        return int(e.code or 0)
    except (UsageError, ConfigError, DataError, jio.CheckpointError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    try:
        return train(cfg, gait, ckpt, overwrite=args.overwrite, n_devices=n_devices)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; continue with --resume --out {cfg.out}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
