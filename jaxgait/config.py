"""Training configuration: a frozen :class:`TrainConfig`, presets, TOML/JSON loading, validation.

Precedence (lowest first): the TrainConfig defaults < the preset (``--preset``, else the file's ``preset`` key, else
``default``) < the config file (``--config FILE``, TOML or JSON) < explicit command-line flags.

A config file holds any :class:`TrainConfig` field at top level, plus the tables
``[controller]`` (a :class:`jaxgait.controller.ControllerSpec`: ``parts``, ``clock``,
``genes``, ``[controller.options.PART]``, ``[controller.values]``, ``[controller.bounds]``),
``[cost]`` (:class:`jaxgait.params.CostParams`), ``[muscle]`` (scalar overrides of the muscle
set), ``[contact]`` (:class:`jaxgait.params.ContactParams` fields), ``[sim]``
(:class:`jaxgait.params.SimParams` fields, ``dt``, ``t_final`` and ``robust_samples`` included)
and ``[ga]`` (the search: optimizer, population, generations, seed, the GA's and CMA-ES's
settings, lo/hi; the same keys are accepted at top level, but not both).
A file may name another as its ``base`` (:func:`load_config_file`): the base is loaded first and
the file's values are laid over it, tables merged key by key.
There is one default: the :class:`TrainConfig` field defaults are the default run, and a
preset states only how it differs from them. Unknown keys are an error naming
the key. ``lo`` and ``hi`` (optional) are a number or a list of ``genome_dim`` numbers; by
default the bounds are those the controller's genes declare (with ``[controller.bounds]``).
Example (TOML)::

    preset = "quick"
    population = 64
    muscles = "kimjo"
    [controller]
    parts = ["feedforward", "trunk"]
    genes = ["s"]
    [controller.bounds]
    s = [0.5, 10.0]
    [cost]
    alpha = 30.0

Presets (numbers easy to change; see docs/results.md):

* ``default``: what runs with no flags: ``reflex``, the muscles alone (no torque motors), a
  staged search (DEFAULT_STAGES) with multi-rate stepping (DEFAULT_SIM).
* ``reflex-5s``: the default run of before 2026-12-22: its first stage alone, with the plain step.
* ``reflex``: the [GH10] reflex controller, CMA-ES from the published gains (= ``default``).
* ``reflex-gpu``: the robust search (5 initial conditions, the worst counts; initial-state genes),
  meant to start from a walker with ``--init-from`` (docs/results.md §0.1).
* ``hybrid``: the paper's feed-forward diag(s) a_ff plus the reflexes (CPU).
* ``quick`` / ``paper``: the paper-faithful controller ([KJ] §2.4; CPU-sized / the full GPU run
  of [KJ] §3, population 4096, 30 generations, t_f = 10 s).
* ``walk`` / ``walk-gpu`` / ``walk-track``: the reserve-actuator fallback (ideal joint torques
  under a SIMBICON law beside the muscles, docs/results.md §2.1). A gait they make is not a
  muscle-driven gait and never counts towards a walking target.

A saved config (result.json, checkpoint) is rebuilt with :meth:`TrainConfig.from_dict`, never
with a preset's values, so a saved run re-simulates the same whatever the presets are now; the
configs of runs made before the controller parts (2026-12-16) are translated exactly
(:func:`jaxgait.controller.spec_from_legacy`, muscle set ``kimjo``).
"""
from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controller import ControllerSpec, is_legacy, spec_from_legacy
from .params import (FEEDFORWARDS, LEGACY_CONTACT, LEGACY_SIM, MUSCLE_SETS, NORMAL_LAWS,  # noqa: F401
                     PAPER_S, RECORDED_SIM, ContactParams, CostParams, MuscleParams, SimParams, muscle_set)

N_S = 9
OPTIMIZERS = ("ga", "cmaes")


def _recorded_sim() -> dict:
    """Today's SimParams defaults of the choices every config records (params.RECORDED_SIM)."""
    return {k: getattr(SimParams, k) for k in RECORDED_SIM}


#: The default run's step (TrainConfig.sim), since 2026-12-22: multi-rate stepping (MJX's M and
#: bias forces once per body step of 4 × dt, everything stiff at every dt), the bookkeeping once
#: per body step and the 9 × 9 solve by unrolled Gauss–Jordan elimination (docs/simulation.md,
#: "Multi-rate stepping"; decimation 20 so that a recorded frame ends a body step, 5 ms). A search
#: generation at population 32 runs 1.9 × the plain step on the 2-core EPYC, and 15 draws of the
#: default search with it walked 30 s in 12 (7 of 7 on the EPYC), against 3 of 6 with the plain step
#: (docs/results.md §0.29). Every other preset keeps the plain step (PLAIN_SIM).
DEFAULT_SIM = {"substeps": 4, "bookkeeping": "body", "solver": "gauss", "decimation": 20}
#: A preset's ``sim`` table that keeps SimParams' own defaults: MJX at every step of dt, LU.
PLAIN_SIM: dict = {}


def _default_sim() -> dict:
    return {**_recorded_sim(), **DEFAULT_SIM}


class ConfigError(ValueError):
    """An invalid configuration; the message is one line."""


#: The muscle-reflex controller of [GH10] (muscles alone), the default run's controller.
REFLEX_CONTROLLER = {"parts": ["reflex"], "genes": "ALL"}
#: The default run's cost: after SCONE's gait objective (MeasureGait10Grf.scone: gait measure
#: with a minimum speed of 1 m/s, effort, vertical GRF above 1.4 BW) on top of the paper's terms.
REFLEX_COST = {"lam_speed": 100.0, "v_min": 1.0, "lam_effort": 1.0, "lam_grf": 10.0,
               "lam_limit": 1.0}


#: The default run's later stages (TrainConfig.stages): after the 5 s search from the published
#: gains, 20 generations over 10 s and 12 over 20 s, each from the result before it and chosen
#: by a 30 s rollout (jaxgait.selection). Every search here walks about its horizon and falls
#: soon after it (docs/results.md §0.26, §0.28); the stages move the horizon out to 20 s.
DEFAULT_STAGES = ({"t_final": 10.0, "generations": 20, "select_seconds": 30.0},
                  {"t_final": 20.0, "generations": 12, "select_seconds": 30.0})


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (recorded in result.json and the checkpoint)."""

    #: A label (the preset the run started from). The field defaults are the default run (what
    #: ``python -m jaxgait.train`` does with no flags): the preset ``default`` adds nothing.
    preset: str = "default"
    # Search (a config file may group these under ``[ga]``)
    optimizer: str = "cmaes"
    population: int = 32
    generations: int = 40
    seed: int = 0
    #: Bounds of the genome (None: the controller's declared gene bounds).
    lo: tuple | None = None
    hi: tuple | None = None
    elite: int = 2
    tournament: int = 3
    crossover: str = "sbx"
    crossover_rate: float = 0.9
    sbx_eta: float = 15.0
    blx_alpha: float = 0.5
    mutation_sigma: float = 0.1
    mutation_rate: float = 0.2
    #: CMA-ES: initial step size in the normalised [0, 1]^D box of the bounds.
    cma_sigma: float = 0.05
    #: Start the search from the controller's default genome (the paper's s for the paper's
    #: controller, the published gains for the reflexes): GA seeds it, CMA-ES centres on it.
    init_default: bool = True
    #: Put the paper's s into the initial population (kept for old configs).
    init_paper_s: bool = False
    # Simulation
    t_final: float = 5.0
    dt: float = 2.5e-4
    #: Rollouts per individual in the cost (SimParams.robust_samples): the nominal one plus
    #: perturbed initial conditions; the worst cost counts. 1 = the paper's single rollout.
    robust_samples: int = 1
    #: Further SimParams fields (``[sim]`` table). Always holds the step's numerical choices
    #: (params.RECORDED_SIM), so that a saved run keeps them whatever the defaults become. The
    #: default run's are DEFAULT_SIM (multi-rate stepping); a preset's ``sim`` table replaces it.
    sim: dict = field(default_factory=_default_sim)
    #: Gait data file (None: the embedded default data).
    data: str | None = None
    #: The muscle set ("gh10" physiological, the default; "kimjo" = [KJ] Table 2 as printed).
    muscles: str = "gh10"
    #: The paper controller's feed-forward profile (params.FEEDFORWARDS): "frame" ([KJ], the frame
    #: estimate's a) or "cycle" (the cycle estimate's excitation, not in the paper).
    feedforward: str = "frame"
    controller: dict = field(default_factory=lambda: dict(REFLEX_CONTROLLER))
    cost: dict = field(default_factory=lambda: dict(REFLEX_COST))
    #: Overrides of :class:`jaxgait.params.MuscleParams` scalars (e.g. ``width``).
    muscle: dict = field(default_factory=dict)
    #: :class:`jaxgait.params.ContactParams` fields (``[contact]`` table; by default every field at
    #: [GC06]'s value, and :func:`build_config` fills in every field it is not given, so a saved
    #: run keeps them all). Saved runs without the table get params.LEGACY_CONTACT.
    contact: dict = field(default_factory=lambda: dataclasses.asdict(ContactParams()))
    # Selection of the result (jaxgait.selection): the select_candidates best of the archive of
    # each generation's best individual, re-simulated over select_seconds (0: off, the search's
    # best-ever individual is the result)
    select_seconds: float = 0.0
    select_candidates: int = 16
    #: Later stages of a staged search (a curriculum): each a table of STAGE_FIELDS laid over
    #: this config, run after it from its result (``--init-from``), in OUT/stage1, OUT/stage2,
    #: ..., the last one in OUT (``train.run_stages``). A stage's saved config holds the stages
    #: still to come and its index (``stage``, 0 for the first).
    stages: tuple = field(default_factory=lambda: tuple(dict(t) for t in DEFAULT_STAGES))
    stage: int = 0
    # Refinement
    refine_steps: int = 0
    refine_lr: float = 0.05
    refine_clip: float = 1.0
    # Run
    out: str = "runs/latest"
    progress: bool = True
    #: Devices to use (None: all visible).
    devices: int | None = None

    # ---- derived parameter objects -----------------------------------------------------
    def cost_params(self) -> CostParams:
        return CostParams(**self.cost)

    def controller_spec(self) -> ControllerSpec:
        return ControllerSpec.from_dict(self.controller)

    def muscle_params(self) -> MuscleParams:
        return muscle_set(self.muscles, **self.muscle)

    def contact_params(self) -> ContactParams:
        return ContactParams(**self.contact).check()

    @property
    def genome_dim(self) -> int:
        return self.controller_spec().genome_dim

    @property
    def genes(self) -> tuple[str, ...]:
        return tuple(self.controller_spec().genes)

    def default_genome(self) -> tuple[float, ...]:
        """The controller's default genome (fixed values / defaults), clipped into lo/hi."""
        g = self.controller_spec().default_genome()
        return tuple(float(x) for x in np.clip(g, self.lo, self.hi))

    def paper_genome(self) -> tuple[float, ...] | None:
        """The paper's s with this config's values of the other genes (None without an s)."""
        spec = self.controller_spec()
        if "s" not in spec.genes:
            return None
        g = spec.default_genome()
        i = 0
        for name, n, _, _ in spec.layout():
            if name == "s":
                g[i:i + n] = PAPER_S
            i += n
        return tuple(float(x) for x in g)

    def sim_params(self, t_final: float | None = None, **changes) -> SimParams:
        return SimParams(**{**self.sim, "dt": self.dt, "robust_samples": self.robust_samples,
                            "t_final": self.t_final if t_final is None else float(t_final), **changes})

    def ga_params(self, population: int | None = None):
        from .ga import GAParams
        # every GAParams field but dim is a TrainConfig field of the same name and meaning
        shared = {f.name: getattr(self, f.name) for f in dataclasses.fields(GAParams)
                  if f.name not in ("dim", "population")}
        return GAParams(population=self.population if population is None else population,
                        dim=self.genome_dim, **shared)

    def search_params(self):
        """The static parameters of ``optimizer`` (:mod:`jaxgait.optimizers`)."""
        if self.optimizer == "ga":
            return self.ga_params()
        from . import optimizers
        return optimizers.get(self.optimizer).make_params(
            self.population, self.lo, self.hi, self.genome_dim, sigma0=self.cma_sigma)

    def start_genome(self) -> tuple[float, ...] | None:
        """Where the search starts: the default genome (``init_default``), the paper's s
        (``init_paper_s``), or None (GA: uniform population; CMA-ES: the box centre)."""
        if self.init_default:
            return self.default_genome()
        if self.init_paper_s:
            return self.paper_genome()
        return None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["lo"], d["hi"] = list(self.lo), list(self.hi)
        d["stages"] = [dict(t) for t in self.stages]
        return d

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "config") -> "TrainConfig":
        """A validated config from a saved dict (:meth:`to_dict`, as in result.json and the
        checkpoint). Missing fields take the dataclass defaults, never a preset's values: a
        saved run re-simulates the same whatever the presets are now. A config saved before
        the controller parts is translated (same rollout, muscle set "kimjo"), and one saved
        before the ``contact`` table gets the contact it was trained with (LEGACY_CONTACT), one
        saved before the step's numerical choices were recorded the ones it had (LEGACY_SIM)."""
        d = translate_legacy(d)
        d.setdefault("contact", dict(LEGACY_CONTACT))
        d.setdefault("stages", [])                 # saved before stages: a run of one stage
        d["sim"] = {**LEGACY_SIM, **d.get("sim", {})}
        return build_config(overrides=d, source=source, preset=d.get("preset", cls.preset),
                            layer_preset=False)


def translate_legacy(d: dict) -> dict:
    """A saved config of the time before the controller parts and muscle sets, translated."""
    d = dict(d)
    legacy = "phase_reset" in d or "stance_weighted" in d or is_legacy(d.get("controller", {}))
    if not legacy:
        return d
    pr, sw = bool(d.pop("phase_reset", False)), bool(d.pop("stance_weighted", False))
    try:
        spec = spec_from_legacy(d.get("controller", {}), pr, sw)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    d["controller"] = spec.to_dict()
    # fields added since, at the values those runs had (the field defaults were theirs then)
    for k, v in (("muscles", "kimjo"), ("optimizer", "ga"), ("init_default", False),
                 ("cma_sigma", 0.1), ("cost", {})):
        d.setdefault(k, v)
    return d


# --------------------------------------------------------------------------------------------
# Presets. Tune the numbers here.
# --------------------------------------------------------------------------------------------

#: The paper's controller: diag(s) a_ff + trunk PD, the GA tunes s ∈ [0.5, 8]⁹.
PAPER_CONTROLLER = {"parts": ["feedforward", "trunk"], "genes": ["s"], "bounds": {"s": [0.5, 8.0]}}

#: What every preset of the paper's GA sets where it differs from the default run: the GA from a
#: uniform population, the paper's cost (no SCONE-like terms).
GA_BASE = {"optimizer": "ga", "init_default": False, "cma_sigma": 0.1, "cost": {}, "stages": []}
#: What the GPU presets set in ``[sim]``: the 9 × 9 solve by unrolled Gauss–Jordan elimination
#: (SimParams.solver = "gauss"), 1.46 × the LU step on an H100 at batch 4096 (docs/benchmarks.md,
#: "Multi-rate stepping"); the same solution to float round-off. The CPU presets keep LU: the
#: default search is chaotic in the last bits, and the switch alone once lost its walker
#: (docs/benchmarks.md, same section). Also the step's inner loops unrolled (SimParams.unroll =
#: "all"): 1.29 × the rolled step on an H200 at batch 4096 with substeps = 4, 1.19 × over the
#: paper-scale search (docs/benchmarks.md, "Unrolled inner loops"); with the presets' substeps =
#: 1 only the CE bisection unrolls (1.04 × at substeps = 4). On the CPU the loops stay rolled.
#: Saved runs keep the choices they were trained with (params.RECORDED_SIM).
GPU_SIM = {"solver": "gauss", "unroll": "all"}

PRESETS: dict[str, dict[str, Any]] = {
    # The paper-faithful controller on a 2-core CPU: 64 x 5 s x 20 generations.
    "quick": {**GA_BASE, "population": 64, "generations": 20, "t_final": 5.0,
              "controller": PAPER_CONTROLLER, "sim": PLAIN_SIM},
    # The full run of [KJ] §3 on one GPU: population 4096, 30 generations, t_f = 10 s.
    "paper": {**GA_BASE, "population": 4096, "generations": 30, "t_final": 10.0, "elite": 16,
              "tournament": 4, "controller": PAPER_CONTROLLER, "sim": dict(GPU_SIM)},
}

#: The reserve-actuator fallback (docs/results.md §2): the paper's muscles and controller plus
#: reserve actuators under a SIMBICON balance law, one contact-driven gait clock, the worst cost
#: over 3 initial conditions; genes: s ∈ [0, 2]⁹, θ_des and 8 reserve gains.
WALK_TUNED = ("theta_des", "reserve_kp", "reserve_kd", "reserve_ankle", "reserve_torso_kp",
              "reserve_torso_kd", "reserve_cd", "reserve_cv", "reserve_ff")
WALK = {
    **GA_BASE,
    "sim": PLAIN_SIM,
    "robust_samples": 3,
    "muscles": "kimjo",
    "controller": {"parts": ["feedforward", "trunk", "reserve"], "clock": "sync",
                   "genes": ["s", *WALK_TUNED],
                   "bounds": {"s": [0.0, 2.0], "theta_des": [0.0, 0.2]}},
}
PRESETS["walk"] = {"population": 64, "generations": 12, "t_final": 4.0, **WALK}
PRESETS["walk-gpu"] = {"population": 1024, "generations": 30, "t_final": 10.0, "elite": 16,
                       "tournament": 4, **WALK, "sim": dict(GPU_SIM)}
PRESETS["walk-track"] = {
    **PRESETS["walk"],
    "controller": {**WALK["controller"], "parts": ["feedforward", "trunk", "tracking", "reserve"],
                   "genes": ["s", *WALK_TUNED, "track_kp", "track_kd"]},
    "cost": {"lam_reserve": 5e-4},
}

#: ``reflex`` is the default run (the TrainConfig defaults), named; ``reflex-5s`` its first
#: stage alone with the plain step (the default run before 2026-12-22, e.g.
#: experiments/results/cpu_reflex_default).
PRESETS["reflex"] = {}
PRESETS["reflex-5s"] = {"stages": [], "sim": PLAIN_SIM}
#: The robust search's cost: REFLEX_COST with a minimum speed inside the walking target
#: (1.2-1.65 m/s), a GRF weight that makes a heel-strike spike cost as much as the barrier, and the
#: barrier's exponent clipped at 4 (e⁴ ≈ 55 per unit of time spent fallen instead of ~3e4) so a
#: fall ranks with standing still by the time lost, as SCONE's GaitMeasure does: with the
#: paper's clip a perturbed sample's fall outweighs everything and the search stands still
#: (experiments/results/reflex_gpu_h200, 0.11 m/s).
REFLEX_ROBUST_COST = {**REFLEX_COST, "v_min": 1.25, "lam_grf": 50.0, "exp_clip": 4.0}
# GPU: population 128 × 5 rollouts (nominal and 4 initial conditions over speed ± 10 % and
# pitch ± 0.05 rad, the perturbations of the robustness test; the worst counts), 8 s, plus the
# initial-state genes. Meant to start from a walker: --init-from experiments/results/cpu_reflex_default.
PRESETS["reflex-gpu"] = {**PRESETS["reflex-5s"], "population": 128, "generations": 300,
                         "t_final": 8.0, "robust_samples": 5,
                         "sim": {"robust_dv": 0.10, "robust_dpitch": 0.05, **GPU_SIM},
                         "controller": {"parts": ["reflex", "initial"], "genes": "ALL"},
                         "cost": REFLEX_ROBUST_COST}
PRESETS["hybrid"] = {**PRESETS["reflex-5s"],
                     "controller": {"parts": ["feedforward", "reflex"], "genes": "ALL",
                                    "values": {"s": [0.0] * N_S}, "bounds": {"s": [0.0, 2.0]}}}
# No flags: the muscles alone (the TrainConfig defaults).
PRESETS["default"] = {}
DEFAULT_PRESET = "default"

_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}
_CTRL_FIELDS = {f.name for f in dataclasses.fields(ControllerSpec)}
_COST_FIELDS = {f.name for f in dataclasses.fields(CostParams)}
_SIM_FIELDS = {f.name for f in dataclasses.fields(SimParams)} - {"dt", "t_final", "robust_samples"}
_MUSCLE_FIELDS = {"width", "ref_strain", "c", "K", "N", "r_hip", "r_knee",
                  "r_knee_bi", "r_ta", "r_ankle"}
_CONTACT_FIELDS = {f.name for f in dataclasses.fields(ContactParams)}
_TABLES = {"cost": _COST_FIELDS, "controller": _CTRL_FIELDS, "muscle": _MUSCLE_FIELDS, "sim": _SIM_FIELDS,
           "contact": _CONTACT_FIELDS}

_INT = {"population", "generations", "seed", "elite", "tournament", "refine_steps", "robust_samples",
        "select_candidates", "stage"}
#: What a stage of ``stages`` may change: the search and its horizon, not the body or the controller.
STAGE_FIELDS = ("population", "generations", "seed", "t_final", "robust_samples", "cma_sigma",
                "select_seconds", "select_candidates")
_FLOAT = {"crossover_rate", "sbx_eta", "blx_alpha", "mutation_sigma", "mutation_rate", "t_final",
          "dt", "refine_lr", "refine_clip", "cma_sigma", "select_seconds"}
_BOOL = {"init_paper_s", "init_default", "progress"}


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

def load_config_file(path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON (``.json``) config file into a dict (keys not yet checked).

    A file may start from another: ``base = "other.toml"`` (a path relative to the file that
    names it) loads that file first, and this file's values are laid over it — tables (``[sim]``,
    ``[cost]``, ``[controller.values]``, ...) merged key by key at every depth, any other value
    (numbers, strings, lists) replaced. Bases chain; a cycle is an error naming the files.
    """
    return _load_with_bases(Path(path), ())


def _load_with_bases(p: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    d = _read_config_file(p)
    base = d.pop("base", None)
    if base is None:
        return d
    if not isinstance(base, str) or not base:
        raise ConfigError(f"config file {p}: 'base' must be the path of another config file, got {base!r}")
    here = p.resolve()
    seen = chain + (here,)
    bp = p.parent / base
    if bp.resolve() in seen:
        names = " -> ".join(str(x) for x in (*seen, bp.resolve()))
        raise ConfigError(f"config file {p}: its bases form a cycle ({names})")
    try:
        parent = _load_with_bases(bp, seen)
    except ConfigError as e:
        raise ConfigError(f"config file {p}: base {base!r}: {e}") from None
    # [ga] and [sim]'s top-level fields lifted in each file first, so that a file's
    # ``[sim] t_final`` replaces its base's top-level ``t_final`` (and the other way round)
    src = f"config file {p}"
    return merge_tables(_lift(parent, f"{src}: base {base!r}"), _lift(d, src))


def merge_tables(below: dict, above: dict) -> dict:
    """``above`` laid over ``below``: dicts merged key by key recursively, other values replaced."""
    out = dict(below)
    for k, v in above.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_config_file(p: Path) -> dict[str, Any]:
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise ConfigError(f"config file {p}: unknown format {suffix or '(no extension)'!r}, use .toml or .json")
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"config file {p}: no such file") from None
    except OSError as e:
        raise ConfigError(f"config file {p}: {e.strerror or e}") from None
    try:
        if suffix == ".toml":
            d = tomllib.loads(raw.decode("utf-8"))
        else:
            d = json.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"config file {p}: cannot parse ({str(e).splitlines()[0]})") from None
    if not isinstance(d, dict):
        raise ConfigError(f"config file {p}: top level must be a table/object")
    return d


def build_config(*, preset: str | None = None, file_values: dict | None = None,
                 overrides: dict | None = None, source: str = "config file",
                 layer_preset: bool = True) -> TrainConfig:
    """Preset < file values < overrides (explicit flags), checked and validated.

    ``layer_preset=False`` (a saved config) skips the preset's values and keeps its name as a
    label only."""
    file_values = _lift(file_values or {}, source)
    overrides = _lift(overrides or {}, "flags")
    name = preset if preset is not None else file_values.get("preset", DEFAULT_PRESET)
    if not isinstance(name, str) or (layer_preset and name not in PRESETS):
        raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(sorted(PRESETS))})")
    # The base layer is the TrainConfig defaults (the default run); a preset's tables replace
    # the base's, the file's and the flags' tables are merged key by key into what is below.
    # A saved config (layer_preset=False) is complete: nothing is layered under it.
    values: dict[str, Any] = {"preset": name}
    if layer_preset:
        values.update({k: dict(_FIELDS[k].default_factory()) for k in _TABLES})
        values.update(PRESETS[name])
    for src, d in ((source, file_values), ("flags", overrides)):
        _check_keys(d, src)
        for k, v in d.items():
            if k in _TABLES:
                values[k] = {**values.get(k, {}), **v}
            else:
                values[k] = v
    values["preset"] = name
    values = _coerce(values)
    try:
        spec = ControllerSpec.from_dict(values.get("controller", {}))
    except ValueError as e:
        raise ConfigError(f"controller: {e}") from None
    values["controller"] = spec.to_dict()
    # every contact constant, so that a saved run keeps them whatever the defaults become
    values["contact"] = dataclasses.asdict(ContactParams(**values.get("contact", {})))
    # and the step's numerical choices (solver, loops), for the same reason
    values["sim"] = {**_recorded_sim(), **values.get("sim", {})}
    n = spec.genome_dim
    slo, shi = spec.bounds_arrays()
    for k, default in (("lo", slo), ("hi", shi)):
        v = values.get(k)
        values[k] = tuple(float(x) for x in default) if v is None else _bounds(k, v, n, spec.genes)
    cfg = TrainConfig(**values)
    validate(cfg)
    return cfg


#: Fields a config file may also give in the ``[ga]`` table (the search) and those of
#: :class:`jaxgait.params.SimParams` that TrainConfig holds at top level (also under ``[sim]``).
GA_TABLE_FIELDS = ("optimizer", "population", "generations", "seed", "elite", "tournament",
                   "crossover", "crossover_rate", "sbx_eta", "blx_alpha", "mutation_sigma",
                   "mutation_rate", "cma_sigma", "init_default", "init_paper_s", "lo", "hi",
                   "select_seconds", "select_candidates")
SIM_TOP_FIELDS = ("dt", "t_final", "robust_samples")


def _lift(d: dict, source: str) -> dict:
    """The ``[ga]`` table's keys, and ``[sim]``'s dt / t_final / robust_samples, moved to the top
    level where TrainConfig holds them; a key given in both places is an error."""
    d = dict(d)
    moved = []
    ga = d.pop("ga", None)
    if ga is not None:
        if not isinstance(ga, dict):
            raise ConfigError(f"{source}: 'ga' must be a table of parameters")
        for k in ga:
            if k not in GA_TABLE_FIELDS:
                raise ConfigError(f"{source}: unknown key {'ga.' + k!r}")
        moved += [("ga", k, v) for k, v in ga.items()]
    if isinstance(d.get("sim"), dict):
        sim = dict(d["sim"])
        moved += [("sim", k, sim.pop(k)) for k in SIM_TOP_FIELDS if k in sim]
        d["sim"] = sim
    for table, k, v in moved:
        if k in d:
            raise ConfigError(f"{source}: {k!r} given both at top level and in [{table}]")
        d[k] = v
    return d


def _check_keys(d: dict, source: str) -> None:
    for k, v in d.items():
        if k not in _FIELDS:
            raise ConfigError(f"{source}: unknown key {k!r}")
        if k in _TABLES:
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: {k!r} must be a table of parameters")
            for kk in v:
                if kk not in _TABLES[k]:
                    hint = (" (the controller is configured by parts since 2026-12-16: see "
                            "docs/controllers.md)") if k == "controller" else ""
                    raise ConfigError(f"{source}: unknown key {k + '.' + kk!r}{hint}")


def _stages(v) -> tuple:
    """``stages``: a list of tables of STAGE_FIELDS (``[[stages]]`` in TOML), each coerced."""
    if not isinstance(v, (list, tuple)) or not all(isinstance(t, dict) for t in v):
        raise ConfigError("stages must be a list of tables ([[stages]] in TOML)")
    for i, t in enumerate(v):
        bad = sorted(set(t) - set(STAGE_FIELDS))
        if bad:
            raise ConfigError(f"stages[{i}]: {bad[0]!r} cannot change between stages "
                              f"(allowed: {', '.join(STAGE_FIELDS)})")
    return tuple(_coerce(dict(t)) for t in v)


def stage_config(cfg: "TrainConfig") -> "TrainConfig":
    """The config of the stage after ``cfg``: cfg.stages[0] laid over cfg, with the stages after
    it still to come (ConfigError if cfg has none, or the stage's values are invalid)."""
    if not cfg.stages:
        raise ConfigError("no stage follows this one")
    d = {**cfg.to_dict(), **cfg.stages[0], "stages": list(cfg.stages[1:]), "stage": cfg.stage + 1}
    try:
        return build_config(preset=cfg.preset, overrides=d, layer_preset=False,
                            source=f"stages[{cfg.stage}]")
    except ConfigError as e:
        raise ConfigError(f"stages[{cfg.stage}]: {e}") from None


def _coerce(values: dict) -> dict:
    out = dict(values)
    for k, v in values.items():
        if k in _INT:
            if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
                raise ConfigError(f"{k} must be an integer, got {v!r}")
            out[k] = int(v)
        elif k in _FLOAT:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{k} must be a number, got {v!r}")
            out[k] = float(v)
        elif k in _BOOL:
            if not isinstance(v, bool):
                raise ConfigError(f"{k} must be true or false, got {v!r}")
        elif k in ("lo", "hi"):
            pass                                   # checked against the genome in build_config
        elif k in ("optimizer", "muscles", "feedforward"):
            choices = {"optimizer": OPTIMIZERS, "muscles": MUSCLE_SETS, "feedforward": FEEDFORWARDS}[k]
            if v not in choices:
                raise ConfigError(f"unknown {k} {v!r} (choose from {', '.join(choices)})")
        elif k == "sim":
            out[k] = {kk: _sim_value(kk, vv) for kk, vv in v.items()}
        elif k == "devices" and v is not None:
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"devices must be an integer, got {v!r}")
        elif k in ("data", "out") and v is not None:
            if not isinstance(v, (str, Path)):
                raise ConfigError(f"{k} must be a path string, got {v!r}")
            out[k] = str(v)
        elif k == "crossover" and not isinstance(v, str):
            raise ConfigError(f"crossover must be 'sbx' or 'blx', got {v!r}")
        elif k == "cost":
            out[k] = {kk: _number(f"cost.{kk}", vv) for kk, vv in v.items()}
        elif k == "stages":
            out[k] = _stages(v)
        elif k == "muscle":
            out[k] = {kk: _number(f"{k}.{kk}", vv) for kk, vv in v.items()}
        elif k == "contact":
            out[k] = {kk: (_choice("contact.normal_law", vv, NORMAL_LAWS) if kk == "normal_law"
                           else _number(f"{k}.{kk}", vv)) for kk, vv in v.items()}
    return out


def _choice(name: str, v, choices) -> str:
    if not isinstance(v, str) or v not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}, got {v!r}")
    return v


def _sim_value(k: str, v):
    default = SimParams.__dataclass_fields__[k].default
    name = f"sim.{k}"
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise ConfigError(f"{name} must be true or false, got {v!r}")
        return v
    if isinstance(default, str):
        if not isinstance(v, str):
            raise ConfigError(f"{name} must be a string, got {v!r}")
        return v
    if isinstance(default, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{name} must be an integer, got {v!r}")
        return v
    return _number(name, v)


def _number(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{name} must be a number, got {v!r}")
    return float(v)


def _int_list(name: str, v) -> tuple[int, ...]:
    if not isinstance(v, (list, tuple)) or any(isinstance(x, bool) or not isinstance(x, int) or
                                               not 0 <= x < N_S for x in v):
        raise ConfigError(f"{name} must be a list of muscle indices 0..{N_S - 1}, got {v!r}")
    return tuple(v)


def _bounds(name: str, v, n: int, genes=()) -> tuple[float, ...]:
    """A number (every element) or a list of n numbers (n = the genome's length)."""
    what = f"a number or a list of {n} numbers (the genes {list(genes)})"
    if isinstance(v, bool):
        raise ConfigError(f"{name} must be {what}, got {v!r}")
    if isinstance(v, (int, float)):
        v = [v] * n
    if not isinstance(v, (list, tuple)) or len(v) != n or \
            any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
        raise ConfigError(f"{name} must be {what}, got {v!r}")
    return tuple(float(x) for x in v)


def validate(cfg: TrainConfig) -> TrainConfig:
    """Raise ConfigError (one line) for the first invalid value."""
    if cfg.generations < 1:
        raise ConfigError(f"generations must be >= 1, got {cfg.generations}")
    try:                                          # SimParams.check: t_final, dt, substeps, ...
        cfg.sim_params().check()
    except (TypeError, ValueError) as e:
        raise ConfigError(str(e)) from None
    if not 1 <= cfg.robust_samples <= 64:
        raise ConfigError(f"robust_samples must be in 1..64, got {cfg.robust_samples}")
    if cfg.seed < 0:
        raise ConfigError(f"seed must be >= 0, got {cfg.seed}")
    spec = cfg.controller_spec()
    if cfg.feedforward != "frame" and "feedforward" not in spec.parts:
        raise ConfigError(f"feedforward = {cfg.feedforward!r} needs a controller with the "
                          f"'feedforward' part (this one has {list(spec.parts)})")
    if spec.genome_dim < 1:
        raise ConfigError("controller.genes must name at least one parameter to optimise")
    for name in ("lo", "hi"):
        if len(getattr(cfg, name)) != cfg.genome_dim:
            raise ConfigError(f"{name} must have {cfg.genome_dim} entries (the genes "
                              f"{list(spec.genes)}), got {len(getattr(cfg, name))}")
        if not all(math.isfinite(x) for x in getattr(cfg, name)):
            raise ConfigError(f"{name} must be finite")
    labels = spec.gene_names()
    for i, (a, b) in enumerate(zip(cfg.lo, cfg.hi)):
        if not a < b:
            raise ConfigError(f"inverted bounds: lo[{i}] = {a} >= hi[{i}] = {b} ({labels[i]})")
    if "s" in spec.genes:
        i0 = sum(n for g, n, _, _ in spec.layout()[:list(spec.genes).index("s")])
        if min(cfg.lo[i0:i0 + N_S]) < 0:
            raise ConfigError(f"lo of s must be >= 0 (s scales activations), got {min(cfg.lo[i0:i0 + N_S])}")
    if not cfg.cma_sigma > 0:
        raise ConfigError(f"cma_sigma must be > 0, got {cfg.cma_sigma}")
    try:                      # population and the GA's settings: checked where they live (ga.GAParams)
        cfg.ga_params()
    except (TypeError, ValueError) as e:
        raise ConfigError(str(e).replace("GAParams.", "ga.")) from None
    if not (math.isfinite(cfg.select_seconds) and cfg.select_seconds >= 0):
        raise ConfigError(f"select_seconds must be >= 0 (0: no selection), got {cfg.select_seconds}")
    if cfg.select_seconds > 0:                    # a horizon the simulator can run, checked now
        try:
            cfg.sim_params(cfg.select_seconds).check()
        except (TypeError, ValueError) as e:
            raise ConfigError(f"select_seconds: {e}") from None
    if not 1 <= cfg.select_candidates <= 4096:
        raise ConfigError(f"select_candidates must be in 1..4096, got {cfg.select_candidates}")
    if cfg.stage < 0:
        raise ConfigError(f"stage must be >= 0, got {cfg.stage}")
    if cfg.stages:
        stage_config(cfg)                         # each later stage valid (recursively)
    if cfg.refine_steps < 0:
        raise ConfigError(f"refine_steps must be >= 0, got {cfg.refine_steps}")
    if not (cfg.refine_lr > 0 and cfg.refine_clip > 0):
        raise ConfigError("refine_lr and refine_clip must be > 0")
    if cfg.devices is not None and cfg.devices < 1:
        raise ConfigError(f"devices must be >= 1, got {cfg.devices}")
    if not cfg.out:
        raise ConfigError("out must be a directory path")
    try:
        cfg.muscle_params()
        cfg.contact_params()
    except (TypeError, ValueError) as e:
        raise ConfigError(f"bad cost/muscle/contact parameters: {e}") from None
    try:                                          # CostParams.check: weights, α, bands
        cfg.cost_params().check()
    except TypeError as e:
        raise ConfigError(f"bad cost/muscle/contact parameters: {e}") from None
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return cfg
