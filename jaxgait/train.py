"""``python -m jaxgait.train``: optimise the genome (the scale vector s, plus the gains the preset
tunes: 18 genes for the default ``walk``) with the GA ([KJ] §2.4, §3).

Each generation evaluates the whole population in one batched, jitted MJX call
(:meth:`jaxgait.simulation.Simulator.cost`) inside one jitted ask -> evaluate -> tell step
(:func:`jaxgait.ga.generation_step`). After each generation the GA state (PRNG key included),
the cost history and the config are written atomically to ``OUT/checkpoint.npz``; ``--resume``
continues from it, bit for bit as an uninterrupted run (the step is a pure function of the
state). The paper's s is evaluated beside ours. With ``--refine-steps N`` the GA best is refined
by Adam through the differentiable rollout and the better of the two is kept.

After the first generation one stderr line gives the measured time per generation and the
expected GA total on this machine (compilation is timed apart, ahead of time).

With ``select_seconds`` > 0 the result is chosen among the best individual of each generation by
the cost of a longer rollout (:mod:`jaxgait.selection`). A config with ``stages`` (the default
run has two, :data:`jaxgait.config.DEFAULT_STAGES`) runs a chain of searches, each started from
the result of the one before: the first in ``OUT/stage1``, ..., the last in OUT
(:func:`run_stages`); ``--resume --out OUT`` continues it in whichever stage it stopped.

Outputs in OUT (default ``runs/latest``): ``result.json`` (written last), ``metrics.json``,
``cost_history.csv``, ``fig3_cost.png``, ``fig4_activations.png``, ``fig5_stick.png``,
``trajectory.sto`` and ``grf.mot`` (OpenSim, :mod:`jaxgait.opensim_io`), ``model.xml`` (the MJCF
simulated) and ``checkpoint.npz``. ``--resume`` continues with exactly the checkpoint's config,
whatever the presets say now. In a multi-process run (``jax.distributed``) only process 0 reads
OUT's state for the "already holds a run" check and writes there; the others run the same GA.

Bad input (see :mod:`jaxgait.config`; a missing or malformed data file; ``--resume`` without a
checkpoint; an OUT holding a run without ``--resume``/``--overwrite``) gives a one-line error on
stderr and exit code 2, and nothing is written.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import io as _io
import sys
import time
from pathlib import Path

import numpy as np

from . import io as jio
from . import compile_cache, optimizers, selection
from .config import (PAPER_S, PRESETS, ConfigError, RunConfig, TrainConfig, build_config, config_value,
                     load_config_file, stage_config)
from .evaluate import (DataError, UsageError, _Parser, build_simulator, load_gait_data,
                       read_result, recorded_rollout, run_metrics, write_model_xml,
                       write_opensim)
from .params import CycleEstimationParams

PROG = "jaxgait.train"
CHECKPOINT = "checkpoint.npz"
RESULT = "result.json"
#: Files a run writes (removed by --overwrite before the new run starts).
OUTPUTS = (CHECKPOINT, RESULT, "metrics.json", "cost_history.csv", "fig3_cost.png",
           "fig4_activations.png", "fig5_stick.png", "trajectory.sto", "grf.mot", "model.xml",
           "gait.gif")
#: Config keys (flat layout, config.FLAT) a --resume may change (they do not affect the GA
#: trajectory already computed).
RESUME_MUTABLE = ("generations", "refine_steps", "progress", "devices", "out", "select_seconds",
                  "select_candidates", "select_replicas", "select_robustness")
HISTORY_KEYS = ("best", "mean", "best_ever")

#: Command-line flag -> config key (the flat layout: config.FLAT gives its table).
_FLAG_FIELDS = {"optimizer": "optimizer", "muscles": "muscles", "feedforward": "feedforward", "population": "population", "generations": "generations", "seed": "seed",
                "t_final": "t_final", "data": "data", "out": "out",
                "refine_steps": "refine_steps", "devices": "devices",
                "select_seconds": "select_seconds", "select_replicas": "select_replicas",
                "select_robustness": "select_robustness"}


# --------------------------------------------------------------------------------------------
# Command line and validation (nothing is written here)
# --------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=f"python -m {PROG}", description=__doc__.splitlines()[0],
                epilog=compile_cache.EPILOG)
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="parameter preset (default: 'default' = the reflex controller on muscles alone, CMA-ES on the CPU)")
    p.add_argument("--config", metavar="FILE", default=None, help="TOML or JSON config file")
    p.add_argument("--optimizer", default=None, metavar="ga|cmaes",
                   help="search: the paper's GA or CMA-ES (default: the preset's)")
    p.add_argument("--muscles", default=None, metavar="gh10|kimjo|gh10_r0",
                   help="muscle set (default: the preset's; gh10 physiological, kimjo = [KJ] Table 2, "
                        "gh10_r0 = gh10 with [GH10]'s joint torques)")
    p.add_argument("--feedforward", default=None, metavar="frame|cycle",
                   help="the paper controller's feed-forward: frame (the paper's estimate, a fed as u; "
                        "default) or cycle (the cycle estimate's excitation, not in the paper)")
    p.add_argument("--population", type=int, default=None)
    p.add_argument("--generations", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--t-final", dest="t_final", type=float, default=None, help="horizon t_f (s)")
    p.add_argument("--data", metavar="FILE", default=None, help="gait data (default: embedded)")
    p.add_argument("--out", metavar="DIR", default=None, help="output directory (runs/latest)")
    p.add_argument("--select-seconds", dest="select_seconds", type=float, default=None, metavar="S",
                   help="choose the result among the best of each generation by the cost of an "
                        "S-second rollout (0: off; default: the preset's; in a staged search, of "
                        "every stage whose table does not set it)")
    p.add_argument("--select-replicas", dest="select_replicas", type=int, default=None, metavar="R",
                   help="the selection's cost over R round-off replicas of each candidate "
                        "(1: the stage's sim.robust_replicas; default: the preset's)")
    p.add_argument("--select-robustness", dest="select_robustness", choices=("on", "off"), default=None,
                   help="on: among the candidates that walk the selection's horizon, keep the one "
                        "that walks the most of the robustness test's seven runs (default: the preset's; in "
                        "a staged search, of every stage whose table does not set it)")
    p.add_argument("--refine-steps", dest="refine_steps", type=int, default=None)
    p.add_argument("--devices", type=int, default=None, help="devices to use (default: all; on a CPU, one per usable core "
                        "or $JAXGAIT_CPU_DEVICES: N makes N devices of the host)")
    p.add_argument("--init-from", dest="init_from", metavar="DIR", default=None,
                   help="start the search from the best genome of the saved run in DIR")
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
    if "select_robustness" in d:
        d["select_robustness"] = d["select_robustness"] == "on"
    if d.get("data") is not None:                   # one spelling of a path: the absolute one
        d["data"] = str(Path(d["data"]).resolve())
    return d


def _holds_run(out: Path) -> bool:
    return (out / CHECKPOINT).exists() or (out / RESULT).exists()


def _clear_outputs(out: Path) -> None:
    """Remove the files a run writes (:data:`OUTPUTS`) from ``out`` (--overwrite)."""
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------
# Staged searches (TrainConfig.stages): stage i in ROOT/stage{i+1}, the last one in ROOT
# --------------------------------------------------------------------------------------------

def stage_dir(root: Path, cfg: TrainConfig) -> Path:
    """Where the stage of ``cfg`` runs: ROOT/stage{cfg.stage + 1} while stages follow it, ROOT
    for the last one."""
    return root / f"stage{cfg.stage + 1}" if cfg.stages else root


def stage_root(cfg: TrainConfig) -> Path:
    """ROOT of a stage's saved config (the parent of its directory while stages follow it)."""
    return Path(cfg.run.out).parent if cfg.stages else Path(cfg.run.out)


def _stage_dirs(root: Path) -> list[Path]:
    """ROOT/stage1, ROOT/stage2, ... that exist, in stage order."""
    found = [(int(p.name[5:]), p) for p in root.glob("stage*") if p.name[5:].isdigit()]
    return [p for _, p in sorted(found)]


def _next_stage(cfg: TrainConfig, root: Path) -> TrainConfig:
    """The stage after ``cfg`` (done, its result in cfg.run.out), started from that result."""
    nxt = stage_config(cfg)
    nxt = _with_run(nxt, out=str(stage_dir(root, nxt)))
    return seeded_from(nxt, Path(cfg.run.out))


def _resumed(saved: TrainConfig, flags: dict, out: Path) -> TrainConfig:
    """``saved`` with this invocation's flags: those of :data:`RESUME_MUTABLE` applied, any
    other that differs from the saved value refused (UsageError), ``out`` where it runs."""
    for k, v in flags.items():
        if k not in RESUME_MUTABLE and v != config_value(saved, k):
            raise UsageError(f"--resume: {k} = {v!r} differs from the checkpoint's {config_value(saved, k)!r}")
    changes = {k: v for k, v in flags.items() if k in RESUME_MUTABLE}
    changes["out"] = str(out)
    changes["progress"] = flags.get("progress", True)
    return build_config(preset=saved.preset, file_values=saved.to_dict(), overrides=changes,
                        layer_preset=False)


def _with_run(cfg: TrainConfig, **changes) -> TrainConfig:
    """``cfg`` with other values of its :class:`jaxgait.config.RunConfig` (out, data)."""
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, **changes))


def _resume_stages(root: Path, flags: dict):
    """(config, checkpoint or None) to continue a staged run whose last stage has no checkpoint
    yet, from its latest stage directory: that stage resumed, or, when it is done, the next one
    started; None when ROOT holds no stage."""
    done = [p for p in _stage_dirs(root) if _holds_run(p)]
    if not done:
        return None
    d = done[-1]
    if (d / RESULT).exists():                    # that stage done: the next one, started afresh
        _, _, saved = read_result(d)
        nxt = _next_stage(saved, root)
        return _resumed(nxt, flags, Path(nxt.run.out)), None
    ckpt = jio.load_checkpoint(d / CHECKPOINT)
    saved = TrainConfig.from_dict(ckpt.meta.get("config", {}), source=f"{d / CHECKPOINT}")
    return _resumed(saved, flags, d), ckpt


def run_stages(cfg: TrainConfig, gait, ckpt, *, overwrite: bool, n_devices: int,
               writer: bool = True) -> int:
    """:func:`train` of ``cfg``, then of each stage still to come, each started from the result
    of the one before (a stage's directory is written by it alone, as by one ``train`` run)."""
    root = stage_root(cfg)
    if overwrite and writer and cfg.stages:      # no stage of the run overwritten may survive it
        for d in [root] + _stage_dirs(root):
            _clear_outputs(d)
    while True:
        rc = train(cfg, gait, ckpt, overwrite=overwrite, n_devices=n_devices, writer=writer)
        if rc or not cfg.stages:
            return rc
        cfg, ckpt, overwrite = _next_stage(cfg, root), None, True
        print(f"{PROG}: stage {cfg.stage + 1} of {cfg.stage + 1 + len(cfg.stages)} in {cfg.run.out}",
              file=sys.stderr)


def seeded_from(cfg: TrainConfig, run_dir: Path) -> TrainConfig:
    """``cfg`` started from the saved run in ``run_dir`` (``--init-from``).

    Every controller parameter of ``cfg`` that the saved controller also has (same name and
    size) takes the saved run's value, over the preset's and the config file's: its best
    genome's genes and its fixed values. ``init_default`` is switched on, so the GA
    seeds and CMA-ES centres on that genome. The values land in ``cfg.controller``, so the new
    run's ``result.json`` holds its start without needing ``run_dir``.
    """
    try:
        _, best, saved = read_result(run_dir)
    except (ValueError, ConfigError) as e:
        raise UsageError(f"--init-from: {str(e).splitlines()[0]}") from None
    sspec, spec = saved.controller, cfg.controller
    vals = {**sspec.fixed_values(),
            **{k: np.atleast_1d(v) for k, v in sspec.gene_values(np.asarray(best, np.float64)).items()}}
    table = spec.param_table()
    shared = {k: v for k, v in vals.items() if k in table and table[k].size == v.size}
    if not set(shared) & set(spec.genes):
        raise UsageError(f"--init-from {run_dir}: its controller shares no gene with this one "
                         f"({list(spec.genes)})")
    contact = lambda c: dataclasses.asdict(c.contact)                           # noqa: E731
    for key, of in (("muscles", lambda c: c.muscles), ("feedforward", lambda c: c.feedforward),
                    ("contact", contact)):
        a, b = of(saved), of(cfg)
        if a != b:
            if isinstance(a, dict):             # only the fields that differ
                a, b = ({k: d[k] for k in a if a[k] != b[k]} for d in (a, b))
            print(f"{PROG}: warning: --init-from {run_dir} was trained with {key} "
                  f"{a!r}, this run uses {b!r}", file=sys.stderr)
    start = {k: (float(v[0]) if v.size == 1 else [float(x) for x in v]) for k, v in shared.items()}
    ctrl = cfg.controller.to_dict()
    controller = {**ctrl, "values": {**(ctrl.get("values") or {}), **start}}
    return build_config(preset=cfg.preset, file_values=cfg.to_dict(),
                        overrides={"controller": controller, "search": {"init_default": True}},
                        layer_preset=False)


def prepare(args, *, writer: bool = True) -> tuple[TrainConfig, "jio.Checkpoint | None"]:
    """The validated config and the checkpoint to resume from (None for a fresh run).

    ``writer``: this process writes OUT (process 0). The other processes of a multi-process run
    skip the "already holds a run" check, which would race with process 0's first checkpoint.
    A resumed run's config is exactly the checkpoint's (no preset is layered again), with only
    the :data:`RESUME_MUTABLE` fields changed by flags.
    """
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    flags = _explicit(args)
    out = Path(flags.get("out") or RunConfig.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    if not args.resume:
        file_values = load_config_file(args.config) if args.config else {}
        cfg = build_config(preset=args.preset, file_values=file_values, overrides=flags)
        if cfg.run.data is not None:
            cfg = _with_run(cfg, data=str(Path(cfg.run.data).resolve()))
        if args.init_from is not None:
            cfg = seeded_from(cfg, Path(args.init_from))
        if writer and not args.overwrite and (_holds_run(out) or _holds_run(out / "stage1")):
            raise UsageError(f"--out {out} already holds a run; use --resume or --overwrite")
        if cfg.stages:                            # a staged search: its first stage in OUT/stage1
            cfg = _with_run(cfg, out=str(stage_dir(out, cfg)))
        return cfg, None
    if args.config or args.preset or args.init_from:
        raise UsageError("--resume uses the checkpoint's config; drop --config/--preset/--init-from")
    if not (out / CHECKPOINT).exists():
        staged = _resume_stages(out, flags)
        if staged is not None:
            return staged
    ckpt = jio.load_checkpoint(out / CHECKPOINT)             # CheckpointError: missing / corrupt
    saved = TrainConfig.from_dict(ckpt.meta.get("config", {}), source=f"{out / CHECKPOINT}")
    name = stage_dir(Path(), saved).name                     # "stageN" while stages follow it
    if saved.stages and out.name != name:
        # its later stages run in out's parent (stage_root), written over whatever is there
        raise UsageError(f"--resume --out {out}: holds stage {saved.stage + 1} of a staged run, whose later "
                         f"stages run in the directory above it; resume it as {name} inside its run's "
                         f"directory, or resume that directory")
    return _resumed(saved, flags, out), ckpt                 # out: where the checkpoint was found


def resolve_devices(cfg: TrainConfig) -> int:
    """The number of devices the run uses (all visible unless --devices limits it)."""
    import jax
    n = len(jax.devices())
    devices = cfg.run.devices
    if devices is not None and devices > n:
        raise UsageError(f"--devices {devices}: only {n} device(s) visible")
    return devices or n


# --------------------------------------------------------------------------------------------
# GA loop with checkpoints
# --------------------------------------------------------------------------------------------

def initial_state(cfg: TrainConfig, params, ckpt):
    """(search state, history dict of lists, generations done) from scratch or from the
    checkpoint, for ``cfg.search.optimizer`` (:mod:`jaxgait.optimizers`)."""
    opt = optimizers.get(cfg.search.optimizer)
    if ckpt is not None:
        arrays = ckpt.arrays
        state = opt.state_from_arrays({k[len("ga_"):]: v for k, v in arrays.items()
                                       if k.startswith("ga_")})
        hist = {k: [float(x) for x in arrays[f"hist_{k}"]] for k in HISTORY_KEYS}
        hist["archive"] = _archive_from_arrays(arrays)
        return state, hist, int(state.generation)
    x0 = cfg.start_genome()
    x0 = None if x0 is None else np.asarray(x0, np.float32)
    hist = {k: [] for k in HISTORY_KEYS}
    hist["archive"] = selection.empty_archive()
    return opt.init(cfg.search.seed, params, x0), hist, 0


def _archive_from_arrays(arrays: dict) -> dict:
    """The archive of each generation's best (:mod:`jaxgait.selection`) from a checkpoint's
    arrays; empty for a checkpoint written before the archive existed."""
    if "archive_f" not in arrays:
        return selection.empty_archive()
    return {"x": [list(map(float, r)) for r in arrays["archive_x"]],
            "f": [float(v) for v in arrays["archive_f"]],
            "generation": [int(g) for g in arrays["archive_generation"]]}


def save_ga_checkpoint(out: Path, state, hist: dict, cfg: TrainConfig, n_devices: int) -> None:
    arrays = {f"ga_{k}": v for k, v in optimizers.get(cfg.search.optimizer).state_to_arrays(state).items()}
    arrays.update({f"hist_{k}": np.asarray(hist[k], np.float64) for k in HISTORY_KEYS})
    arch = hist["archive"]
    arrays.update({"archive_x": np.asarray(arch["x"], np.float64).reshape(len(arch["f"]), cfg.genome_dim),
                   "archive_f": np.asarray(arch["f"], np.float64),
                   "archive_generation": np.asarray(arch["generation"], np.int64)})
    jio.save_checkpoint(out / CHECKPOINT, arrays,
                        {"config": cfg.to_dict(), "generation": int(state.generation),
                         "devices": n_devices, "versions": jio.versions()})


def _progress(cfg: TrainConfig, start: int):
    from tqdm import tqdm
    return tqdm(total=cfg.search.generations, initial=start, desc="GA", unit="gen", file=sys.stderr,
                disable=not cfg.run.progress, dynamic_ncols=True)


def compiled_generation(state, evaluate_fn, params, optimizer: str = "ga"):
    """The jitted generation (ask -> evaluate -> tell, the optimizer's ``generation_step``) that
    also returns the evaluation's auxiliary output, compiled ahead of time so that its
    compilation is timed apart from the first generation: (step(state) -> (state, aux),
    seconds). ``evaluate_fn``: (P, D) -> ((P,) costs, aux)."""
    import jax
    opt = optimizers.get(optimizer)

    def generation(st):
        pop, st = opt.ask(st, params)
        cost, aux = evaluate_fn(pop)
        return opt.tell(st, pop, cost, params), aux

    t0 = time.perf_counter()
    step = jax.jit(generation).lower(state).compile()
    return step, time.perf_counter() - t0


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600} h {s % 3600 // 60:02d} min" if s >= 3600 else \
        f"{s // 60} min {s % 60:02d} s" if s >= 60 else f"{seconds:.1f} s"


def timing_line(per_generation: float, compile_s: float, start: int, total: int,
                horizon_fraction: float | None = None) -> str:
    """The one stderr line after the first generation of this session (which began at generation
    ``start`` of ``total``): measured seconds per generation, expected GA time on this machine.

    A generation's rollouts stop once all its individuals have fallen (the early exit), so
    generations slow down, up to the whole horizon each, as more individuals walk (the default
    run on a 2-core Xeon: 1.6 s for the first generation, a median of 5.6 s and up to 9.4 s
    later). ``horizon_fraction`` f (Simulator.cost_fn's ``report``: the first generation's longest
    rollout over t_f) turns the expectation into a range: at this pace, and at the pace of
    generations that run the whole horizon, t_gen / f (time taken ∝ steps run)."""
    n = total - start
    line = (f"{PROG}: {per_generation:.2f} s per generation on this machine (compilation "
            f"{compile_s:.1f} s): expected GA time {_duration(compile_s + n * per_generation)} "
            f"for {n} generation(s)")
    if horizon_fraction is None or horizon_fraction >= 0.99:
        return line + f", about {_duration((n - 1) * per_generation)} left"
    full = per_generation / max(horizon_fraction, 1e-3)
    return (line + f" at this pace, up to {_duration(compile_s + per_generation + (n - 1) * full)} "
            f"if the later ones run the whole horizon (this one stopped at "
            f"{100 * horizon_fraction:.0f} % of it, when all its individuals had fallen)")


def run_ga(sim, cfg: TrainConfig, params, state, hist: dict, out: Path, n_devices: int, *,
           writer: bool = True, warm=None):
    """Generations while ``cfg.search.goes_on`` (cfg.search.generations, and up to
    generations_max while no walker is found), a checkpoint after each (by the writer process);
    returns (state, hist, timing). ``warm``: a thread (:func:`warm_final_rollouts`) joined once
    the generation is compiled, so that no timed generation shares the machine with it."""
    from .sharding import shard_evaluate

    opt = optimizers.get(cfg.search.optimizer)
    # one batched call over the whole population, its axis split over n_devices devices; the
    # rollouts stop early once every individual has fallen (Simulator.cost_fn(early_exit=True));
    # with each generation's longest rollout / t_f
    evaluate_fn = shard_evaluate(sim.cost_fn(early_exit=True, with_horizon=True), n_devices)
    timing = {"seconds": [], "compile_s": None, "horizon_fractions": []}
    def more() -> bool:
        return cfg.search.goes_on(int(state.generation), hist["best_ever"][-1] if hist["best_ever"] else None)

    if not more():
        return state, hist, timing
    step, timing["compile_s"] = compiled_generation(state, evaluate_fn, params, cfg.search.optimizer)
    if warm is not None:
        warm.join()
    start = int(state.generation)
    bar = _progress(cfg, start)
    try:
        while more():
            if int(state.generation) >= cfg.search.generations and bar.total != cfg.search.generations_max:
                bar.write(f"{PROG}: no cost below search.walk_cost = {cfg.search.walk_cost:g} in "
                          f"{cfg.search.generations} generations: going on, up to "
                          f"search.generations_max = {cfg.search.generations_max}", file=sys.stderr)
                bar.total = cfg.search.generations_max
                bar.refresh()
            t0 = time.perf_counter()
            state, frac = step(state)
            row = opt.history_row(state)          # host sync: the generation is done
            dt = time.perf_counter() - t0
            for k in HISTORY_KEYS:
                hist[k].append(row[k])
            hist["archive"] = selection.archive_append(hist["archive"], state.population,
                                                       state.fitness, int(state.generation))
            if writer:
                save_ga_checkpoint(out, state, hist, cfg, n_devices)
            timing["seconds"].append(dt)
            frac = float(frac)
            timing["horizon_fractions"].append(frac)
            if len(timing["seconds"]) == 1:
                bar.write(timing_line(dt, timing["compile_s"], start, cfg.search.generations, frac),
                          file=sys.stderr)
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


def _figure(warnings: list, name: str, fn, *a, **kw) -> None:
    """Run a plotting function; a failure is reported, not fatal (the result is kept)."""
    try:
        fn(*a, **kw)
    except Exception as e:  # noqa: BLE001 - figures must not lose a finished run
        msg = f"{name}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        warnings.append(msg)
        print(f"{PROG}: warning: {msg}", file=sys.stderr)


def warm_final_rollouts(sim, cfg: TrainConfig):
    """Compile the programs of :func:`rollout_best_and_paper` (the recorded rollout and the
    robust cost of one genome) in a background thread while the search compiles its generation:
    XLA compiles a program on one core, so on a machine of two or more the two compilations run
    side by side instead of one after the other. Each program is jit's own, called once on the
    start genome (or the paper's, or zeros) with the final rollouts' shapes, so
    those find it compiled; the thread's results are dropped, and an error in it only leaves the
    final rollouts to compile as before. Returns the started thread (join it before them)."""
    import threading

    import jax.numpy as jnp
    size = sim.genome_size
    x = next((g for g in (cfg.start_genome(), cfg.paper_genome()) if g is not None and np.size(g) == size),
             np.zeros(size))
    s = np.asarray(x, np.float32).reshape(1, size)

    def work():
        try:
            recorded_rollout(sim, s)
            if not sim.cost_is_one_rollout:
                sim.cost(jnp.asarray(s)).block_until_ready()
        except Exception:                       # noqa: BLE001 (the final rollouts compile then)
            pass
    thread = threading.Thread(target=work, name="jaxgait-warm", daemon=True)
    thread.start()
    return thread


def rollout_best_and_paper(sim, best_s, paper_genome):
    """One recorded rollout of [best genome, the paper's s (+ this config's other genes); the
    latter only when the controller has the paper's s] and their robust costs
    (:meth:`Simulator.cost`, what the optimizer minimises), each genome alone (a batch of one,
    as ``evaluate`` re-simulates it): (summary of the best, best metrics, paper metrics or None)."""
    import jax.numpy as jnp
    out = []
    for g in [best_s] + ([] if paper_genome is None else [paper_genome]):
        s = np.asarray(g, np.float32)[None]
        summary = recorded_rollout(sim, s)
        m = run_metrics(summary, sim, 0)
        c = (m["cost_nominal"] if sim.cost_is_one_rollout               # one sample: the rollout's
             else float(np.asarray(sim.cost(jnp.asarray(s)), np.float64)[0]))
        m["cost_robust"] = None if c is None or not np.isfinite(c) else float(c)
        out.append((summary, m))
    return out[0][0], out[0][1], (out[1][1] if len(out) > 1 else None)


def scales_of(sim, genome) -> np.ndarray | None:
    """The feed-forward scale vector s (9,) of a genome (None when the controller has none)."""
    import jax.numpy as jnp
    s = sim.spec.param_dict(jnp.asarray(genome, jnp.float32)).get("s")
    return None if s is None else np.asarray(s, np.float64).reshape(-1)


def write_outputs(out: Path, sim, cfg: TrainConfig, best_s: np.ndarray, hist: dict,
                  summary, result: dict) -> dict:
    """Metrics, history, OpenSim files, model, figures, then result.json (last: it marks a
    finished run)."""
    from . import plotting

    warnings: list[str] = []
    jio.atomic_write_json(out / "metrics.json", result["metrics"])
    write_history_csv(out / "cost_history.csv", hist, cfg.search.population)
    write_model_xml(out / "model.xml", sim)
    write_opensim(out, sim, summary, 0, name="jaxgait_best")
    _figure(warnings, "fig3_cost.png", plotting.plot_cost_history, hist["best"], hist["mean"],
            out / "fig3_cost.png", reference=result["paper_cost"])
    s = scales_of(sim, best_s)
    if s is not None:
        _figure(warnings, "fig4_activations.png", plotting.plot_activations,
                s[None, :] * np.asarray(sim.feedforward), out / "fig4_activations.png",
                toe_off_pct=float(sim.gait.toe_off_pct),
                title="feed-forward s * a_ff of the best s" + (
                    " (a_ff: the cycle estimate's excitation)" if cfg.feedforward == "cycle" else ""))
    traj = {k: np.asarray(v) for k, v in summary.trajectory.items()}
    _figure(warnings, "fig5_stick.png", plotting.plot_stick_figure, traj, out / "fig5_stick.png",
            index=0)
    result = {**result, "warnings": warnings}
    jio.atomic_write_json(out / RESULT, result)
    return result


def selection_candidates(cfg: TrainConfig, archive: dict, best_s, best_cost: float,
                         generation: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The selection's candidates (X (K, D), search costs (K,), generations (K,)):
    :func:`selection.candidates` of the archive, the search's best-ever individual (best_s,
    best_cost at ``generation``) when its cost is finite, and the config's start genome."""
    x0 = cfg.start_genome()
    return selection.candidates(archive, cfg.selection.candidates,
                                extra=[(best_s, best_cost, generation)] if np.isfinite(best_cost) else [],
                                start=None if x0 is None else np.asarray(x0, np.float32))


def maybe_select(cfg: TrainConfig, gait, archive: dict, best_s, best_cost: float,
                 generation: int) -> tuple[np.ndarray, float | None, dict | None]:
    """The result chosen among the archive's best and the start genome by a ``select_seconds``
    rollout (:mod:`jaxgait.selection`; off when 0): (genome, its search cost, or None for the
    start genome, which the search did not evaluate; record or None)."""
    if cfg.selection.seconds <= 0:
        return np.asarray(best_s), float(best_cost), None
    X, f, g = selection_candidates(cfg, archive, best_s, best_cost, generation)
    if len(f) == 0:
        return np.asarray(best_s), float(best_cost), None
    R = cfg.selection.replicas
    sim_v = build_simulator(cfg, gait, t_final=cfg.selection.seconds,
                            sim_overrides={"robust_replicas": R} if R > 1 else None)
    t0 = time.perf_counter()
    k, info = selection.choose(f, g, selection.validate(sim_v, X), cfg.selection.seconds)
    info["wall_s"] = time.perf_counter() - t0
    info["replicas"] = int(sim_v.sim_params.robust_replicas)
    row = info["candidates"][k]
    what = ("the start genome (" if row["search_cost"] is None else
            f"generation {row['generation']}'s best (search cost {row['search_cost']:.6g}, ")
    print(f"{PROG}: selection over {cfg.selection.seconds:g} s of {len(f)} candidates (the archive's "
          f"best and the start genome): {what}"
          f"{'falls at ' + format(row['fall_time_s'], '.2f') + ' s' if row['fallen'] else 'no fall'}; "
          f"{len(selection.walkers(info))} of {len(f)} walk the "
          f"{cfg.selection.seconds:g} s) in {info['wall_s']:.0f} s", file=sys.stderr)
    if cfg.selection.robustness:
        k, info = select_robust(cfg, gait, X, k, info)
    return X[k], (float(f[k]) if info["candidates"][k]["search_cost"] is not None else None), info


def select_robust(cfg: TrainConfig, gait, X: np.ndarray, k: int, info: dict) -> tuple[int, dict]:
    """The selection's second round (``[selection] robustness``, :func:`selection.choose_robust`):
    the walkers of the first round under the seven runs of the robustness test; (k*, record)."""
    from .params import ROBUSTNESS_TEST, ROBUSTNESS_TEST_SAMPLES
    idx = selection.walkers(info)
    if len(idx) < 2:
        return k, dict(info, robustness=None)
    sim_r = build_simulator(cfg, gait, t_final=cfg.selection.seconds, sim_overrides=ROBUSTNESS_TEST)
    t0 = time.perf_counter()
    k2, info = selection.choose_robust(k, info, idx, selection.validate_robust(sim_r, X[idx]),
                                       list(ROBUSTNESS_TEST_SAMPLES))
    info["robustness"]["wall_s"] = time.perf_counter() - t0
    rows = info["robustness"]["candidates"]
    best = rows[info["robustness"]["chosen"]]
    which = "the first round's choice" if k2 == k else f"the first round chose {k}"
    print(f"{PROG}: robustness round over the {len(idx)} walkers (the {len(ROBUSTNESS_TEST_SAMPLES)} runs of "
          f"the robustness test, {cfg.selection.seconds:g} s each): candidate {k2} walks "
          f"{len(best['walked'])} of {len(ROBUSTNESS_TEST_SAMPLES)} ({which}); "
          f"the walkers walk {', '.join(str(len(r['walked'])) for r in rows)} in "
          f"{info['robustness']['wall_s']:.0f} s", file=sys.stderr)
    return k2, info


def maybe_refine(sim, cfg: TrainConfig, best_s, best_cost) -> tuple[np.ndarray, float | None, dict | None]:
    """Adam refinement of the GA best (if refine_steps > 0); keeps the better of the two.
    ``best_cost`` None (a genome the search did not evaluate): its cost is the refinement's
    first evaluation, or stays None without refinement."""
    if cfg.refine.steps <= 0:
        return np.asarray(best_s), best_cost, None
    from .refine import refine
    # the plain-scan cost: Simulator.cost's early-exit while_loop is not reverse-differentiable
    cost_batch = sim.cost_fn(early_exit=False)
    cost_one = lambda s: cost_batch(s[None])[0]      # noqa: E731
    r = refine(cost_one, best_s, np.asarray(cfg.search.lo), np.asarray(cfg.search.hi), cfg.refine.steps,
               lr=cfg.refine.lr, clip=cfg.refine.clip)
    used = r.cost_after < r.cost_before
    info = {"steps": cfg.refine.steps, "cost_before": r.cost_before, "cost_after": r.cost_after,
            "used": bool(used), "s_refined": r.s_best.tolist(), "history": r.history.tolist()}
    if used:
        return r.s_best, r.cost_after, info
    return np.asarray(best_s), float(r.cost_before if best_cost is None else best_cost), info


def _process_count() -> int:
    """jax.process_count() (1 in a single-process run)."""
    import jax
    return jax.process_count()


def _process_index() -> int:
    """jax.process_index() (0 in a single-process run, where it is not asked: asking starts JAX's
    backends, which must wait for :func:`jaxgait.sharding.expose_cpu_cores`)."""
    import jax
    return jax.process_index() if jax.distributed.is_initialized() else 0


def train(cfg: TrainConfig, gait, ckpt, *, overwrite: bool, n_devices: int,
          writer: bool = True) -> int:
    """The GA (checkpointed), the refinement, the final recorded rollouts and the outputs.
    ``writer`` False (processes other than 0): the GA only, nothing written."""
    sim = build_simulator(cfg, gait)
    out = Path(cfg.run.out)
    if writer:
        out.mkdir(parents=True, exist_ok=True)
        if overwrite:
            _clear_outputs(out)
    params = cfg.search_params()
    state, hist, _ = initial_state(cfg, params, ckpt)
    warm = warm_final_rollouts(sim, cfg) if writer else None
    t0 = time.perf_counter()
    state, hist, timing = run_ga(sim, cfg, params, state, hist, out, n_devices, writer=writer, warm=warm)
    ga_seconds = time.perf_counter() - t0
    if not writer:
        return 0
    warm.join()

    ga_best_s = np.asarray(state.best_x, np.float64)
    ga_best_cost = float(state.best_fitness)
    chosen_s, chosen_cost, select_info = maybe_select(cfg, gait, hist["archive"], ga_best_s,
                                                      ga_best_cost, int(state.generation))
    best_s, best_cost, refine_info = maybe_refine(sim, cfg, chosen_s, chosen_cost)
    summary, metrics, paper_metrics = rollout_best_and_paper(sim, best_s, cfg.paper_genome())
    paper_cost = None if paper_metrics is None else paper_metrics["cost_robust"]
    if best_cost is None:           # the start genome, chosen by the selection: its cost alone
        best_cost = metrics["cost_robust"]
    secs = timing["seconds"]
    result = {
        "best_s": np.asarray(best_s, np.float64).tolist(),
        # the search's cost of best_s (Simulator.cost inside its generation's batch; for the
        # start genome chosen by the selection, which the search never evaluated, its
        # cost_robust); the re-simulated costs of the same genome, alone, are "cost_robust" /
        # "cost_nominal" (what evaluate reproduces): a chaotic gait makes them differ in
        # round-off (docs/results.md §0.5)
        "best_cost": best_cost,
        "cost_robust": metrics["cost_robust"],
        "cost_nominal": metrics["cost_nominal"],
        "ga_best_s": ga_best_s.tolist(),
        "ga_best_cost": ga_best_cost,
        "selection": select_info,
        "refine": refine_info,
        "paper_s": list(PAPER_S),
        "paper_cost": paper_cost,
        "paper_cost_robust": paper_cost,
        "paper_cost_nominal": None if paper_metrics is None else paper_metrics["cost_nominal"],
        "paper_metrics": paper_metrics,
        "metrics": metrics,
        "generations_done": int(state.generation),
        "evaluations": int(state.generation) * cfg.search.population,
        "cost_history": {k: hist[k] for k in HISTORY_KEYS},
        "l_dist_m": sim.l_dist,
        "t_final_s": sim.t_final,
        "data_speed_mps": float(sim.gait.speed),
        "devices": n_devices,
        "config": cfg.to_dict(),
        "versions": jio.versions(),
        "cycle_estimation": (dataclasses.asdict(CycleEstimationParams())
                             if cfg.feedforward == "cycle" else None),
        "timing": {
            "ga_seconds_this_session": ga_seconds,
            "compile_seconds": timing["compile_s"],
            "generation_seconds": secs,
            # each generation's longest rollout / t_f: < 1 where the early exit cut it short
            "horizon_fractions": timing["horizon_fractions"],
            "evaluations_per_s": (cfg.search.population * len(secs) / sum(secs)
                                  if secs and sum(secs) > 0 else None),
        },
    }
    result = write_outputs(out, sim, cfg, best_s, hist, summary, result)
    def fmt(c):
        return "n/a" if c is None else f"{c:.6g}"
    chose_start = (select_info is not None and not (refine_info and refine_info["used"])
                   and select_info["candidates"][select_info["chosen"]]["search_cost"] is None)
    label = "the start genome (chosen by the selection), cost" if chose_start else "search's best cost"
    print(f"{label} {best_cost:.6g} (re-simulated alone: cost_robust "
          f"{fmt(metrics['cost_robust'])}, cost_nominal {fmt(metrics['cost_nominal'])}; "
          f"paper's s: {fmt(paper_cost)}; robust costs); "
          f"s = [{' '.join(f'{x:.3g}' for x in best_s)}]; results in {out}")
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        compile_cache.enable(PROG)               # before the first compile (jaxgait.compile_cache)
        from .sharding import expose_cpu_cores, maybe_initialize_distributed
        maybe_initialize_distributed()           # multi-host jobs (SLURM / JAX_COORDINATOR_ADDRESS)
        writer = _process_index() == 0
        cfg, ckpt = prepare(args, writer=writer)
        try:                                     # one CPU device per core, before JAX starts
            expose_cpu_cores(cfg.run.devices)
        except ValueError as e:
            raise UsageError(str(e)) from None
        if cfg.stages and _process_count() > 1:
            raise UsageError("a staged search runs in one process (each stage starts from the "
                             "result process 0 writes): run its stages as jobs of one stage each, "
                             "with stages = [] and --init-from the stage before")
        gait = load_gait_data(cfg.run.data)
        n_devices = resolve_devices(cfg)
    except SystemExit as e:                 # --help
        return int(e.code or 0)
    except (UsageError, ConfigError, DataError, jio.CheckpointError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    try:
        return run_stages(cfg, gait, ckpt, overwrite=args.overwrite, n_devices=n_devices,
                          writer=writer)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; continue with --resume --out {stage_root(cfg)}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
