"""Training configuration: a frozen :class:`TrainConfig`, presets, TOML/JSON loading, validation.

Precedence (lowest first): the TrainConfig defaults < the preset (``--preset``, else the file's ``preset`` key, else
``default``) < the config file (``--config FILE``, TOML or JSON) < explicit command-line flags.

A :class:`TrainConfig` is one frozen object per stage of a run, each set under its own table
of a config file (and in the same layout in result.json and the checkpoint, :meth:`TrainConfig.to_dict`):

* ``[search]`` (:class:`SearchConfig`): ``optimizer``, ``population``, ``generations``, ``seed``,
  ``lo`` / ``hi``, ``cma_sigma``, ``cma_sigma_genes``, ``init_default``, ``init_paper_s`` and the GA's operator
  settings (the fields of :class:`jaxgait.ga.GAOperators`: ``elite``, ``tournament``,
  ``crossover``, ``crossover_rate``, ``sbx_eta``, ``blx_alpha``, ``mutation_sigma``,
  ``mutation_rate``);
* ``[sim]`` (:class:`jaxgait.params.SimParams`: ``dt``, ``t_final``, ``robust_samples``, the step's
  numerical choices, ...);
* ``[controller]`` (:class:`jaxgait.controller.ControllerSpec`: ``parts``, ``clock``, ``genes``,
  ``[controller.options.PART]``, ``[controller.values]``, ``[controller.bounds]``);
* ``[cost]`` (:class:`jaxgait.params.CostParams`), ``[contact]`` (:class:`jaxgait.params.ContactParams`),
  ``[muscle]`` (scalar overrides of the muscle set);
* ``[selection]`` (:class:`SelectionConfig`: ``seconds``, ``candidates``, ``replicas``), ``[refine]``
  (:class:`RefineConfig`: ``steps``, ``lr``, ``clip``), ``[run]`` (:class:`RunConfig`: ``out``,
  ``progress``, ``devices``, ``data``);
* at top level: ``preset``, ``muscles`` (the set), ``feedforward``, ``stages`` (``[[stages]]``), ``stage``.

The flat layout of older configs still loads (:func:`nest`, :data:`FLAT`): the
search's and the run's keys at top level by name (``population``, ``out``), ``dt`` / ``t_final`` /
``robust_samples``, ``select_seconds`` / ``select_candidates``, ``refine_steps`` / ``refine_lr`` /
``refine_clip``, and ``[ga]`` (the older name of ``[search]``, which also takes ``select_*``). A
key given twice (at top level and in its table) is an error; so is an unknown key. Every check
is the stage object's own (SearchConfig.check, SimParams.check, CostParams.check, ...), run by
:func:`validate`; an error names the key as the config spelled it (``ga.elite``, ``population``).
A file may name another as its ``base`` (:func:`load_config_file`): the base is loaded first and
the file's values are laid over it, tables merged key by key.
There is one default: the :class:`TrainConfig` field defaults are the default run, and a
preset states only how it differs from them (a table it names replaces the default's).
``lo`` and ``hi`` (optional) are a number or a list of ``genome_dim`` numbers; by
default the bounds are those the controller's genes declare (with ``[controller.bounds]``).
Example (TOML)::

    preset = "quick"
    muscles = "kimjo"
    [search]
    population = 64
    [sim]
    t_final = 8.0
    [controller]
    parts = ["feedforward", "trunk"]
    genes = ["s"]
    [controller.bounds]
    s = [0.5, 10.0]
    [cost]
    alpha = 30.0

Presets (numbers easy to change; see docs/results.md):

* ``default``: what runs with no flags: ``reflex``, the muscles alone (no torque motors), a
  staged search (DEFAULT_STAGES) with multi-rate stepping (DEFAULT_SIM), on SCONE's Hunt-Crossley
  contact (DEFAULT_CONTACT) with the reflexes and the late-swing part (DEFAULT_CONTROLLER).
* ``reflex-5s``: the default run of before 2026-12-22: its first stage alone, with the plain step,
  the reflexes alone on [GH10]'s contact.
* ``reflex``: the [GH10] reflex controller (+ ``landing``), CMA-ES from the published gains (=
  ``default``).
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
import fnmatch
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controller import ControllerSpec, is_legacy, spec_from_legacy
from .ga import GAOperators
from .params import (FEEDFORWARDS, LEGACY_CONTACT, LEGACY_SIM, MUSCLE_SETS, NORMAL_LAWS,  # noqa: F401
                     PAPER_S, RECORDED_SIM, ROBUSTNESS_TEST, ContactParams, CostParams, MuscleParams, SimParams, muscle_set)

N_S = 9
OPTIMIZERS = ("ga", "cmaes")


#: The default run's step (TrainConfig.sim), since 2026-12-22: multi-rate stepping (MJX's M and
#: bias forces once per body step of 4 × dt, everything stiff at every dt), the bookkeeping once
#: per body step and the 9 × 9 solve by unrolled Gauss–Jordan elimination (docs/simulation.md,
#: "Multi-rate stepping"; decimation 20 so that a recorded frame ends a body step, 5 ms). A search
#: generation at population 32 runs 1.9 × the plain step on the 2-core EPYC, and 15 draws of the
#: default search with it walked 30 s in 12 (7 of 7 on the EPYC), against 3 of 6 with the plain step
#: (docs/results.md §0.29). Every other preset keeps the plain step (PLAIN_SIM).
#: Since 2026-12-24 night also the compacted early exit (SimParams.compact_tile = 4, compact_tiles
#: = 4: once at most 16 of the 32 individuals are alive, only tiles of 4 live ones are stepped),
#: 2.04 x on the search's own populations (docs/benchmarks.md, "Compaction").
DEFAULT_SIM = {"substeps": 4, "bookkeeping": "body", "solver": "gauss", "decimation": 20,
               "compact_tile": 4, "compact_tiles": 4}
#: A preset's ``sim`` table that keeps SimParams' own defaults: MJX at every step of dt, LU.
PLAIN_SIM: dict = {}
#: What the default run sets in ``[search]`` beyond SearchConfig's own defaults: a first stage
#: that has found no 5 s walker in its 40 generations goes on, up to 80, until one generation's
#: best walks the horizon (SearchConfig.generations_max, walk_cost). In the draws of
#: docs/results.md §0.46 seeds 1 and 4 on the 2-core EPYC had none at generation 40 and found
#: their first in generations 63 and 52, seeds 3 and 4 on the device host's Xeon in 46 and 54
#: (where the default before ends on a faller in all 8 replicas); the other draws had
#: theirs by generation 40, so their first stages are unchanged by it. The later stages go on up
#: to 40 (DEFAULT_STAGES).
DEFAULT_SEARCH = {"generations_max": 80}
#: A preset's ``search`` table that keeps SearchConfig's own defaults (no extension).
PLAIN_SEARCH: dict = {}


class ConfigError(ValueError):
    """An invalid configuration; the message is one line."""


#: The muscle-reflex controller of [GH10] (muscles alone): the default run's controller until
#: 2026-12-25, and still that of the reflex presets (reflex-5s, hybrid's reflex part).
REFLEX_CONTROLLER = {"parts": ["reflex"], "genes": "ALL"}
#: The default run's controller since 2026-12-25: the reflexes plus the late-swing state
#: ``landing`` (docs/controllers.md; its five genes start at 0, where the reflex controller is
#: unchanged), the controller of the walkers that meet every target of issue 10 §4
#: (docs/results.md §0.38-§0.39) and of the default's draws of §0.47.
DEFAULT_CONTROLLER = {"parts": ["reflex", "landing"], "genes": "ALL"}
#: The default run's ground contact since 2026-12-25: SCONE's Hunt-Crossley law
#: (ContactParams.normal_law, docs/parameters.md) instead of [GH10]'s, under which the default's
#: walkers landed with 6-8 BW spikes (docs/results.md §0.9, §0.47). Every other preset keeps
#: ContactParams' own defaults ([GC06]'s law): PLAIN_CONTACT.
DEFAULT_CONTACT = {"normal_law": "hunt_crossley"}
#: A preset's ``contact`` table that keeps ContactParams' own defaults ([GH10]'s law).
PLAIN_CONTACT: dict = {}
#: The default run's cost: after SCONE's gait objective (MeasureGait10Grf.scone: gait measure
#: with a minimum speed of 1 m/s, effort, vertical GRF above 1.4 BW) on top of the paper's terms.
REFLEX_COST = {"lam_speed": 100.0, "v_min": 1.0, "lam_effort": 1.0, "lam_grf": 10.0,
               "lam_limit": 1.0}


#: The default run's later stages (TrainConfig.stages): after the 5 s search from the published
#: gains, 20 generations over 10 s and 12 over 20 s, each from the result before it and chosen
#: by a 30 s rollout (jaxgait.selection). Every search here walks about its horizon and falls
#: soon after it (docs/results.md §0.26, §0.28); the stages move the horizon out to 20 s.
#: Since 2026-12-25 the 20 s stage's cost is the worst of 2 round-off replicas
#: (SimParams.robust_replicas, its selection's too), and each later stage goes on, up to 40
#: generations, while no genome has walked its horizon (SearchConfig.generations_max, walk_cost):
#: of six draws on the 2-core EPYC the results walk 30 s in 33 of 48 round-off replicas against
#: the 20 of 48 of the default before (more in four seeds, fewer in none), alone in 2 of 6 either
#: way; in four of them the first two stages are the same as before, so the robust 20 s stage
#: alone made the difference (docs/results.md §0.46).
#: Since 2026-12-25 (§0.47, with DEFAULT_CONTACT and DEFAULT_CONTROLLER) the 20 s stage's vertical
#: GRF penalty is 300 x the first stages' (lam_grf 3000, the weight of the GPU stage 3w, §0.32),
#: and with it a walker's GRF term alone may pass the walk_cost of 100 (the 20 s walkers of §0.47's
#: draws cost 9-190), so that stage goes on only while it has no genome below 900, i.e. none that
#: stays up for the 20 s: a fall costs ≥ ~1e3, a body that stands still ≥ 918, but one that
#: shuffles on less (832 at 0.07 m/s in §0.47's seed 6), so there the rule tells staying up from
#: falling, not walking from standing; the 10 s stage before it (walk_cost 100) does that.
#: Since 2026-12-25 (§0.48) the 20 s stage's selection has the robustness round
#: (SelectionConfig.robustness): among its candidates that walk the 30 s, the one that walks the
#: most of the seven runs of issue 10 §5's test, ties to the first round's cost. On the draws of §0.47 it chose more robust
#: walkers where there were some (seed 0: 3 of the 7 runs walked instead of 2, seed 7: 7 of 7
#: instead of 4), at some cost in the joint angles' correlations (the later, cheaper genomes of
#: the stage track the data better and are less robust).
DEFAULT_STAGES = ({"sim": {"t_final": 10.0}, "search": {"generations": 20, "generations_max": 40},
                   "selection": {"seconds": 30.0}},
                  {"sim": {"t_final": 20.0, "robust_replicas": 2},
                   "search": {"generations": 12, "generations_max": 40, "walk_cost": 900.0},
                   "selection": {"seconds": 30.0, "robustness": True}, "cost": {"lam_grf": 3000.0}})


@dataclass(frozen=True)
class SearchConfig(GAOperators):
    """The search (``[search]``; ``[ga]`` is its older name): the optimizer, its population and
    generations, the seed, the genome's box and the start, plus the GA's operator settings (the
    fields of :class:`jaxgait.ga.GAOperators`, checked by its own check)."""

    optimizer: str = "cmaes"
    population: int = 32
    generations: int = 40
    seed: int = 0
    #: A search that has not found a walker yet goes on [not in paper]: with ``generations_max``
    #: G_max > ``generations`` G, after G generations it takes one more while its best-ever cost
    #: is still ≥ ``walk_cost`` C_w, until one is below C_w or G_max are done (0: off, G
    #: generations). The decision is the history's (the best-ever cost), so a resumed search
    #: makes the same one. With the default run's cost (REFLEX_COST) a rollout that falls before
    #: t_f costs λ_fall (1 − t_fall/t_f) plus the barrier over the fallen rest of the horizon
    #: (≥ ~1e3 even for a fall in its last 1 %), a body that stands the horizon
    #: λ1 (v_data t_f)² + λ_v v_min² ≥ 151 (t_f ≥ 5 s), and one that walks it at ≥ 1 m/s
    #: (1.43 − v)² t_f² + ... ≤ 74 up to t_f = 20 s: C_w = 100 stops at the first generation
    #: whose best walked the horizon at about 1 m/s or faster (docs/results.md §0.46; a body that
    #: moves at v < 1 m/s costs (v_data − v)² t_f² + λ_v (v_min − v)², 46.6 at 0.5 m/s over 5 s,
    #: docs/optimizers.md). Every stage of the default run uses it, its 20 s stage with C_w = 900
    #: (config.DEFAULT_SEARCH, DEFAULT_STAGES).
    generations_max: int = 0
    walk_cost: float = 100.0
    #: Bounds of the genome (None: the controller's declared gene bounds; build_config resolves
    #: them to tuples of ``genome_dim`` floats).
    lo: tuple | None = None
    hi: tuple | None = None
    #: CMA-ES: initial step size in the normalised [0, 1]^D box of the bounds.
    cma_sigma: float = 0.05
    #: CMA-ES: a factor per gene on that step size (None: 1 for every gene). Gene i starts with
    #: standard deviation σ0 · f_i · (hi_i − lo_i) (cmaes.CMAParams.std0: C0 = diag(f²)). A config
    #: gives a table of gene-name patterns (fnmatch) -> factor, e.g. ``{"c0_land_*" = 0.1}``,
    #: resolved against the genome's genes into a tuple of ``genome_dim`` factors (what a saved
    #: config holds). For genes that start at a value the search should leave only slowly, such
    #: as a part added to a controller at its neutral values.
    cma_sigma_genes: tuple | None = None
    #: Start the search from the controller's default genome (the paper's s for the paper's
    #: controller, the published gains for the reflexes): GA seeds it, CMA-ES centres on it.
    init_default: bool = True
    #: Put the paper's s into the initial population (kept for old configs).
    init_paper_s: bool = False

    def check(self) -> "SearchConfig":
        """Self, or a ValueError (one line) naming ``search.FIELD``; the GA's settings are checked
        by GAOperators.check (also for CMA-ES, as always)."""
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"search.optimizer must be one of {', '.join(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.generations < 1:
            raise ValueError(f"search.generations must be >= 1, got {self.generations}")
        g = self.generations_max
        if isinstance(g, bool) or not isinstance(g, int) or (g and g < self.generations):
            raise ValueError(f"search.generations_max must be 0 (off) or an integer >= search.generations "
                             f"({self.generations}), got {g!r}")
        if not (math.isfinite(self.walk_cost) and self.walk_cost > 0):
            raise ValueError(f"search.walk_cost must be > 0, got {self.walk_cost}")
        if self.seed < 0:
            raise ValueError(f"search.seed must be >= 0, got {self.seed}")
        if not self.cma_sigma > 0:
            raise ValueError(f"search.cma_sigma must be > 0, got {self.cma_sigma}")
        if self.cma_sigma_genes is not None and self.optimizer != "cmaes":
            raise ValueError(f"search.cma_sigma_genes is a setting of optimizer cmaes, not {self.optimizer!r}")
        GAOperators.check(self, self.population, "search")
        return self

    def goes_on(self, done: int, best_ever: float | None) -> bool:
        """Whether the search takes another generation after ``done``, its best-ever cost so far
        ``best_ever`` (None before the first): below ``generations``, or, with
        ``generations_max``, below it while no cost under ``walk_cost`` has been found."""
        if done < self.generations:
            return True
        return done < self.generations_max and not (best_ever is not None and best_ever < self.walk_cost)

    def params(self, dim: int):
        """The static parameters of ``optimizer`` (:mod:`jaxgait.optimizers`) for a genome of
        ``dim`` genes."""
        from . import optimizers
        settings = self.operators() if self.optimizer == "ga" else {"sigma0": self.cma_sigma}
        if self.optimizer == "cmaes" and self.cma_sigma_genes is not None:
            f, lo, hi = (np.asarray(v, float) for v in (self.cma_sigma_genes, self.lo, self.hi))
            settings["std0"] = tuple(float(x) for x in self.cma_sigma * f * (hi - lo))
        return optimizers.get(self.optimizer).make_params(self.population, self.lo, self.hi, dim,
                                                          **settings)


@dataclass(frozen=True)
class SelectionConfig:
    """Selection of the result (``[selection]``, :mod:`jaxgait.selection`): the ``candidates``
    best of the archive of each generation's best individual, re-simulated over ``seconds``
    (0: off, the search's best-ever individual is the result). ``replicas`` = R > 1: each
    candidate's selection cost is also taken over R − 1 round-off replicas, as
    ``sim.robust_replicas`` does for the search's cost (the copies s ⊙ (1 + ε z_r), reduced with
    the stage's ``sim.robust_replica_jitter`` and ``sim.robust_reduce``), so that the result is
    the candidate that walks whichever way float32's last bits fall, not the one that walked in
    the selection's batch (docs/results.md §0.46). 1 (the default): the stage's own
    ``sim.robust_replicas``. ``robustness``: a second round among the candidates that walk the
    ``seconds``, which keeps the one that walks the most of the seven runs of issue 10 §5's
    robustness test, ties to the first round's cost (params.ROBUSTNESS_TEST,
    :func:`jaxgait.selection.choose_robust`); moot without a selection (``seconds`` 0), and
    refused with a horizon that ends before the test's push does."""

    seconds: float = 0.0
    candidates: int = 16
    replicas: int = 1
    robustness: bool = False

    def check(self, sim: SimParams) -> "SelectionConfig":
        """Self, or a ValueError (one line); a horizon ``sim`` can run over ``seconds``."""
        if not (math.isfinite(self.seconds) and self.seconds >= 0):
            raise ValueError(f"selection.seconds must be >= 0 (0: no selection), got {self.seconds}")
        if self.seconds > 0:
            try:
                dataclasses.replace(sim, t_final=self.seconds).check()
            except ValueError as e:
                raise ValueError(f"selection.seconds: {e}") from None
        if not 1 <= self.candidates <= 4096:
            raise ValueError(f"selection.candidates must be in 1..4096, got {self.candidates}")
        r = self.replicas
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 64:
            raise ValueError(f"selection.replicas must be an integer in 1..64, got {r!r}")
        if not isinstance(self.robustness, bool):
            raise ValueError(f"selection.robustness must be true or false, got {self.robustness!r}")
        if self.robustness and 0 < self.seconds <= ROBUSTNESS_TEST["robust_push_t0"] + ROBUSTNESS_TEST["robust_push_duration"]:
            raise ValueError(f"selection.robustness needs selection.seconds > "
                             f"{ROBUSTNESS_TEST['robust_push_t0'] + ROBUSTNESS_TEST['robust_push_duration']:g} "
                             f"(the test's push ends there), got {self.seconds:g}")
        return self


@dataclass(frozen=True)
class RefineConfig:
    """Refinement of the search's result by Adam through the differentiable rollout
    (``[refine]``, :mod:`jaxgait.refine`; 0 steps: off)."""

    steps: int = 0
    lr: float = 0.05
    clip: float = 1.0

    def check(self) -> "RefineConfig":
        if self.steps < 0:
            raise ValueError(f"refine.steps must be >= 0, got {self.steps}")
        if not (self.lr > 0 and self.clip > 0):
            raise ValueError("refine.lr and refine.clip must be > 0")
        return self


@dataclass(frozen=True)
class RunConfig:
    """Where and how the run runs (``[run]``): nothing here changes the search but its float
    round-off (``devices``: a population split another way is vectorised another way)."""

    #: Output directory.
    out: str = "runs/latest"
    progress: bool = True
    #: Devices to use (None: all visible). On a CPU ``train`` makes this many devices of the
    #: host (None: one per usable core, or ``$JAXGAIT_CPU_DEVICES``; jaxgait.sharding.expose_cpu_cores).
    devices: int | None = None
    #: Gait data file (None: the embedded default data).
    data: str | None = None

    def check(self) -> "RunConfig":
        if self.devices is not None and self.devices < 1:
            raise ValueError(f"run.devices must be >= 1, got {self.devices}")
        if not self.out:
            raise ValueError("run.out must be a directory path")
        return self


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (recorded in result.json and the checkpoint): one
    object per stage, each under its own table in a config file (see the module docstring)."""

    #: A label (the preset the run started from). The field defaults are the default run (what
    #: ``python -m jaxgait.train`` does with no flags): the preset ``default`` adds nothing.
    preset: str = "default"
    search: SearchConfig = field(default_factory=lambda: SearchConfig(**DEFAULT_SEARCH))
    #: The rollout (``[sim]``, t_final, dt and robust_samples included). A saved config records
    #: every field, so that a saved run keeps them whatever the defaults become. The default
    #: run's step is DEFAULT_SIM (multi-rate stepping); a preset's ``sim`` table replaces it.
    sim: SimParams = field(default_factory=lambda: SimParams(**DEFAULT_SIM))
    controller: ControllerSpec = field(default_factory=lambda: ControllerSpec.from_dict(DEFAULT_CONTROLLER))
    cost: CostParams = field(default_factory=lambda: CostParams(**REFLEX_COST))
    #: Ground contact (``[contact]``; the default run's is DEFAULT_CONTACT, SCONE's Hunt-Crossley
    #: law; a preset's ``contact`` table replaces it, PLAIN_CONTACT keeping every constant at
    #: [GC06]'s value). Saved runs without the table get params.LEGACY_CONTACT.
    contact: ContactParams = field(default_factory=lambda: ContactParams(**DEFAULT_CONTACT))
    #: The muscle set ("gh10" physiological, the default; "kimjo" = [KJ] Table 2 as printed).
    muscles: str = "gh10"
    #: Overrides of the set's :class:`jaxgait.params.MuscleParams` scalars (``[muscle]``, e.g.
    #: ``width``).
    muscle: dict = field(default_factory=dict)
    #: The paper controller's feed-forward profile (params.FEEDFORWARDS): "frame" ([KJ], the frame
    #: estimate's a) or "cycle" (the cycle estimate's excitation, not in the paper).
    feedforward: str = "frame"
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    run: RunConfig = field(default_factory=RunConfig)
    #: Later stages of a staged search (a curriculum): each a table of what a stage may change
    #: (:func:`stage_may_change`; in the table layout, as :func:`nest` writes it) laid over this
    #: config, run after it from its result (``--init-from``), in OUT/stage1, OUT/stage2, ...,
    #: the last one in OUT (``train.run_stages``). A stage's saved config holds the stages still
    #: to come and its index (``stage``, 0 for the first).
    stages: tuple = field(default_factory=lambda: tuple(nest(t, "DEFAULT_STAGES") for t in DEFAULT_STAGES))
    stage: int = 0

    # ---- derived parameter objects -----------------------------------------------------
    def muscle_params(self) -> MuscleParams:
        return muscle_set(self.muscles, **self.muscle)

    @property
    def genome_dim(self) -> int:
        return self.controller.genome_dim

    @property
    def genes(self) -> tuple[str, ...]:
        return tuple(self.controller.genes)

    def default_genome(self) -> tuple[float, ...]:
        """The controller's default genome (fixed values / defaults), clipped into lo/hi."""
        g = self.controller.default_genome()
        return tuple(float(x) for x in np.clip(g, self.search.lo, self.search.hi))

    def paper_genome(self) -> tuple[float, ...] | None:
        """The paper's s with this config's values of the other genes (None without an s)."""
        spec = self.controller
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
        """``sim``, with another horizon and other SimParams fields if given."""
        if t_final is not None:
            changes["t_final"] = float(t_final)
        return dataclasses.replace(self.sim, **changes)

    def search_params(self):
        """The static parameters of the search's optimizer (:mod:`jaxgait.optimizers`)."""
        return self.search.params(self.genome_dim)

    def start_genome(self) -> tuple[float, ...] | None:
        """Where the search starts: the default genome (``init_default``), the paper's s
        (``init_paper_s``), or None (GA: uniform population; CMA-ES: the box centre)."""
        if self.search.init_default:
            return self.default_genome()
        if self.search.init_paper_s:
            return self.paper_genome()
        return None

    def to_dict(self) -> dict[str, Any]:
        """The table layout (what result.json and the checkpoint hold): one table per stage."""
        d = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, ControllerSpec):
                v = v.to_dict()
            elif dataclasses.is_dataclass(v):
                v = {k: list(x) if isinstance(x, tuple) else x for k, x in dataclasses.asdict(v).items()}
            elif isinstance(v, dict):
                v = dict(v)
            d[f.name] = v
        d["stages"] = [dict(t) for t in self.stages]
        return d

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "config") -> "TrainConfig":
        """A validated config from a saved dict (:meth:`to_dict`, as in result.json and the
        checkpoint; also the flat layout of older saved configs).
        Missing fields take the dataclass defaults, never a preset's values: a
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
GA_BASE = {"search": PLAIN_SEARCH, "optimizer": "ga", "init_default": False, "cma_sigma": 0.1,
           "cost": {}, "stages": [], "contact": PLAIN_CONTACT}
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
PRESETS["reflex-5s"] = {"stages": [], "sim": PLAIN_SIM, "search": PLAIN_SEARCH, "contact": PLAIN_CONTACT,
                        "controller": REFLEX_CONTROLLER}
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

# --------------------------------------------------------------------------------------------
# The layout: one table per stage, the flat layout of older configs, what a stage may change
# --------------------------------------------------------------------------------------------

#: Each table of a config: the TrainConfig field it sets and that field's class (``muscle``:
#: overrides of the set's MuscleParams scalars, held as a dict).
TABLES = {"search": SearchConfig, "sim": SimParams, "controller": ControllerSpec, "cost": CostParams,
          "contact": ContactParams, "muscle": MuscleParams, "selection": SelectionConfig,
          "refine": RefineConfig, "run": RunConfig}
#: The MuscleParams scalars a ``[muscle]`` table may override.
_MUSCLE_FIELDS = {"width", "ref_strain", "c", "K", "N", "r_hip", "r_knee",
                  "r_knee_bi", "r_ta", "r_ankle", "ce_bisection_steps", "ce_clip_polish"}
_TABLE_KEYS = {t: {f.name for f in dataclasses.fields(c)} for t, c in TABLES.items()} | {"muscle": _MUSCLE_FIELDS}
#: TrainConfig's fields that are not tables.
_TOP = {f.name for f in dataclasses.fields(TrainConfig)} - set(TABLES)
#: The flat layout (every config and saved run before the stage tables, and the
#: command-line flags; still accepted): a top-level key -> (table, field). The search's and the
#: run's fields by name, the selection's and the refinement's behind a prefix, and the three
#: SimParams fields that TrainConfig held itself.
_FLAT_PREFIX = {"search": "", "selection": "select_", "refine": "refine_", "run": ""}
FLAT = {p + f.name: (t, f.name) for t, p in _FLAT_PREFIX.items() for f in dataclasses.fields(TABLES[t])}
FLAT |= {k: ("sim", k) for k in ("dt", "t_final", "robust_samples")}
#: ``[ga]``, the search's table before ``[search]`` (still accepted): the search's and the
#: selection's keys of the flat layout.
_GA_KEYS = {k: v for k, v in FLAT.items() if v[0] in ("search", "selection")}
#: What a stage of ``stages`` may change: the search, its horizon, how many rollouts a genome's
#: cost takes (robust samples, round-off replicas) and its objective (any field of the ``cost``
#: table: a curriculum in the cost, e.g. a heavier GRF term once the body walks, docs/results.md
#: §0.41), not the body or the controller.
STAGE_FIELDS = ("search.population", "search.generations", "search.generations_max",
                "search.walk_cost", "search.seed", "search.cma_sigma",
                "sim.t_final", "sim.robust_samples", "sim.robust_replicas", "selection.seconds",
                "selection.candidates", "selection.replicas", "selection.robustness")
#: Tables every field of which a stage may change.
STAGE_TABLES = ("cost",)


def stage_may_change(path: str) -> bool:
    """Whether a stage may set the field ``path`` (``table.field``): :data:`STAGE_FIELDS`, or a
    field of a table of :data:`STAGE_TABLES`."""
    return path in STAGE_FIELDS or path.split(".", 1)[0] in STAGE_TABLES


_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}


def _default_tables() -> dict:
    """The default run's tables as a config file states them (the TrainConfig defaults)."""
    return {"sim": dict(DEFAULT_SIM), "search": dict(DEFAULT_SEARCH), "controller": dict(DEFAULT_CONTROLLER),
            "contact": dict(DEFAULT_CONTACT),
            "cost": dict(REFLEX_COST)}


def nest(d: dict, source: str = "config", spelled: dict | None = None) -> dict:
    """``d`` (a config file, the flags or a saved config, in either layout) in the table layout:
    every key of the flat layout (:data:`FLAT`) and of ``[ga]`` moved into its table. ``spelled``
    (if given) gets, for each key set, its path (``search.population``) -> its spelling in ``d``
    (``population``, ``ga.population``, ...). ConfigError for an unknown key or a key given
    twice (e.g. at top level and in its table)."""
    out: dict[str, Any] = {}
    written: dict[str, str] = {}

    def put(path: tuple, v, as_written: str) -> None:
        name = ".".join(path)
        if name in written:
            raise ConfigError(f"{source}: {name!r} given both {_where(written[name])} and {_where(as_written)}")
        written[name] = as_written
        if len(path) == 1:
            out[name] = v
        else:
            out.setdefault(path[0], {})[path[1]] = v

    for k, v in d.items():
        if k in _TOP or k in FLAT:
            put(FLAT.get(k, (k,)), v, k)
        elif k in TABLES or k == "ga":
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: {k!r} must be a table of parameters")
            if k in TABLES:
                out.setdefault(k, {})
            for kk, vv in v.items():
                path = _GA_KEYS.get(kk) if k == "ga" else ((k, kk) if kk in _TABLE_KEYS[k] else None)
                if path is None:
                    hint = (" (the controller is configured by parts since 2026-12-16: see "
                            "docs/controllers.md)") if k == "controller" else ""
                    raise ConfigError(f"{source}: unknown key {k + '.' + kk!r}{hint}")
                put(path, vv, f"{k}.{kk}")
        else:
            raise ConfigError(f"{source}: unknown key {k!r}")
    if spelled is not None:
        spelled.update(written)
    return out


def _where(spelling: str) -> str:
    return f"in [{spelling.split('.')[0]}]" if "." in spelling else "at top level"


def _respell(msg: str, spelled: dict) -> str:
    """``msg`` with each key path (``search.population``) as the config spelled it."""
    return re.sub(r"\b[a-z_]+\.[A-Za-z_][A-Za-z_0-9]*\b", lambda m: spelled.get(m.group(0), m.group(0)), msg)


def config_value(cfg: "TrainConfig", key: str):
    """The value of ``key`` in ``cfg``: a path (``search.population``) or a flat key (``population``)."""
    v = cfg
    for name in FLAT.get(key) or key.split("."):
        v = getattr(v, name)
    return v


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
    # each file in the table layout first, so that a file's ``[sim] t_final`` replaces its
    # base's top-level ``t_final`` (and the other way round)
    src = f"config file {p}"
    return merge_tables(nest(parent, f"{src}: base {base!r}"), nest(d, src))


#: Table-valued fields that a file replaces whole over its base (their entries' order matters:
#: in ``search.cma_sigma_genes`` a later pattern wins over an earlier one).
WHOLE_TABLES = (("search", "cma_sigma_genes"),)


def merge_tables(below: dict, above: dict, path: tuple = ()) -> dict:
    """``above`` laid over ``below``: dicts merged key by key recursively (but those of
    :data:`WHOLE_TABLES`, replaced), other values replaced."""
    out = dict(below)
    for k, v in above.items():
        merge = isinstance(v, dict) and isinstance(out.get(k), dict) and path + (k,) not in WHOLE_TABLES
        out[k] = merge_tables(out[k], v, path + (k,)) if merge else v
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
    label only: nothing is layered under it, and a table it lacks takes the TrainConfig default."""
    spelled: dict[str, str] = {}
    file_values = nest(file_values or {}, source, spelled)
    overrides = nest(overrides or {}, "flags", spelled)
    name = preset if preset is not None else file_values.get("preset", DEFAULT_PRESET)
    if not isinstance(name, str) or (layer_preset and name not in PRESETS):
        raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(sorted(PRESETS))})")
    # The base layer is the TrainConfig defaults (the default run); a table the preset states
    # replaces the base's, the file's and the flags' tables are merged key by key into what is below.
    values: dict[str, Any] = {}
    if layer_preset:
        values.update(_default_tables())
        raw = PRESETS[name]
        values.update({"search" if k == "ga" else k: {} for k, v in raw.items() if isinstance(v, dict)})
        _lay(values, nest(raw, f"preset {name!r}"))
    for layer in (file_values, overrides):
        _lay(values, layer)
    values["preset"] = name
    try:
        cfg = _make(_coerce(values))
    except ConfigError as e:
        raise ConfigError(_respell(str(e), spelled)) from None
    return validate(cfg, spelled)


def _lay(values: dict, layer: dict) -> None:
    """``layer`` laid over ``values``: tables merged key by key, other values replaced."""
    for k, v in layer.items():
        values[k] = {**values.get(k, {}), **v} if k in TABLES else v


def _make(values: dict) -> TrainConfig:
    """The TrainConfig of coerced values in the table layout (a table absent: the default);
    the bounds resolved against the controller's genes."""
    kw = {k: v for k, v in values.items() if k not in TABLES}
    try:
        spec = ControllerSpec.from_dict(values["controller"]) if "controller" in values \
            else _FIELDS["controller"].default_factory()
    except ValueError as e:
        raise ConfigError(f"controller: {e}") from None
    kw["controller"] = spec
    for t in ("sim", "cost", "contact", "selection", "refine", "run"):
        if t in values:
            kw[t] = TABLES[t](**values[t])
    if "muscle" in values:
        kw["muscle"] = dict(values["muscle"])
    search = dict(values.get("search", {}))
    slo, shi = spec.bounds_arrays()
    for k, default in (("lo", slo), ("hi", shi)):
        v = search.get(k)
        search[k] = tuple(float(x) for x in default) if v is None else \
            _bounds(f"search.{k}", v, spec.genome_dim, spec.genes)
    if search.get("cma_sigma_genes") is not None:
        search["cma_sigma_genes"] = _sigma_factors(search["cma_sigma_genes"], spec.gene_names())
    kw["search"] = SearchConfig(**search)
    return TrainConfig(**kw)


def _sigma_factors(v, names: list[str]) -> tuple[float, ...] | None:
    """``search.cma_sigma_genes``: a table of gene-name patterns (fnmatch) -> factor, each
    pattern matching at least one gene, a later pattern over an earlier one (the rest 1; a file
    replaces its base's table whole, :data:`WHOLE_TABLES`; an empty table is None); or the
    resolved list of one factor per gene (a saved config). Each factor finite and > 0."""
    name, n = "search.cma_sigma_genes", len(names)
    if isinstance(v, dict) and not v:
        return None                                # an empty table: every factor 1, C0 = I
    if isinstance(v, dict):
        out = [1.0] * n
        for pat, f in v.items():
            hit = [i for i, g in enumerate(names) if fnmatch.fnmatchcase(g, str(pat))]
            if not hit:
                raise ConfigError(f"{name}: pattern {pat!r} matches no gene (the genes: {', '.join(names)})")
            if isinstance(f, bool) or not isinstance(f, (int, float)):
                raise ConfigError(f"{name}[{pat!r}] must be a number, got {f!r}")
            for i in hit:
                out[i] = float(f)
    else:
        out = list(_bounds(name, v, n, names))
    bad = [(g, f) for g, f in zip(names, out) if not (math.isfinite(f) and f > 0)]
    if bad:
        raise ConfigError(f"{name}: the factor of {bad[0][0]} must be finite and > 0, got {bad[0][1]}")
    return tuple(out)


def _stages(v) -> tuple:
    """``stages``: a list of tables of fields a stage may change (:func:`stage_may_change`;
    ``[[stages]]`` in TOML, either layout), each in the table layout, coerced."""
    if not isinstance(v, (list, tuple)) or not all(isinstance(t, dict) for t in v):
        raise ConfigError("stages must be a list of tables ([[stages]] in TOML)")
    out = []
    for i, t in enumerate(v):
        spelled: dict[str, str] = {}
        nested = nest(t, f"stages[{i}]", spelled)
        bad = [w for path, w in spelled.items() if not stage_may_change(path)]
        if bad:
            raise ConfigError(f"stages[{i}]: {bad[0]!r} cannot change between stages "
                              f"(allowed: {', '.join(STAGE_FIELDS)}, and the fields of "
                              f"{', '.join(STAGE_TABLES)})")
        try:
            out.append(_coerce(nested))
        except ConfigError as e:
            raise ConfigError(f"stages[{i}]: {_respell(str(e), spelled)}") from None
    return tuple(out)


def stage_config(cfg: "TrainConfig") -> "TrainConfig":
    """The config of the stage after ``cfg``: cfg.stages[0] laid over cfg, with the stages after
    it still to come (ConfigError if cfg has none, or the stage's values are invalid)."""
    if not cfg.stages:
        raise ConfigError("no stage follows this one")
    nxt = {**cfg.stages[0], "stages": list(cfg.stages[1:]), "stage": cfg.stage + 1}
    try:
        return build_config(preset=cfg.preset, file_values=cfg.to_dict(), overrides=nxt,
                            layer_preset=False, source=f"stages[{cfg.stage}]")
    except ConfigError as e:
        raise ConfigError(f"stages[{cfg.stage}]: {e}") from None


def _coerce(values: dict) -> dict:
    """``values`` (table layout) with the types of their fields; ConfigError naming the key."""
    out = {}
    for k, v in values.items():
        if k in TABLES:
            out[k] = {kk: _table_value(k, kk, vv) for kk, vv in v.items()}
        elif k == "stages":
            out[k] = _stages(v)
        elif k in ("muscles", "feedforward", "preset"):
            out[k] = v                             # checked by validate (preset: by build_config)
        else:
            out[k] = _typed(k, _FIELDS[k].default, v)
    return out


def _table_value(table: str, key: str, v):
    name = f"{table}.{key}"
    if table == "controller" or name in ("search.lo", "search.hi", "search.cma_sigma_genes"):
        return v                                   # checked by ControllerSpec / against the genome
    if table == "muscle":                          # typed by the MuscleParams field it overrides
        v = _typed(name, MuscleParams.__dataclass_fields__[key].default, v)
        if key == "ce_bisection_steps" and not 1 <= v <= 64:
            raise ConfigError(f"{name} must be an integer from 1 to 64, got {v}")
        return v
    if name in ("run.out", "run.data"):
        if v is not None and not isinstance(v, (str, Path)):
            raise ConfigError(f"{name} must be a path string, got {v!r}")
        return None if v is None else str(v)
    if name == "run.devices":
        return None if v is None else _typed(name, 0, v)
    return _typed(name, TABLES[table].__dataclass_fields__[key].default, v)


def _typed(name: str, default, v):
    """``v`` with the type of the field's ``default``: a bool, an integer (also a whole float),
    a number (as float), a tuple of numbers of the default's length, or a string."""
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise ConfigError(f"{name} must be true or false, got {v!r}")
        return v
    if isinstance(default, int):
        if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
            raise ConfigError(f"{name} must be an integer, got {v!r}")
        return int(v)
    if isinstance(default, float):
        return _number(name, v)
    if isinstance(default, tuple):                 # a fixed-length vector of numbers
        if not isinstance(v, (list, tuple)) or len(v) != len(default):
            raise ConfigError(f"{name} must be a list of {len(default)} numbers, got {v!r}")
        return tuple(_number(name, x) for x in v)
    if isinstance(default, str) and not isinstance(v, str):
        raise ConfigError(f"{name} must be a string, got {v!r}")
    return v


def _choice(name: str, v, choices) -> str:
    if not isinstance(v, str) or v not in choices:
        raise ConfigError(f"unknown {name} {v!r} (choose from {', '.join(choices)})")
    return v


def _number(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{name} must be a number, got {v!r}")
    return float(v)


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


def validate(cfg: TrainConfig, spelled: dict | None = None) -> TrainConfig:
    """Raise ConfigError (one line) for the first invalid value: each stage's own check (the
    search's, SimParams.check, CostParams.check, ...), then what ties the stages together, then
    each later stage. The message names the key as the config spelled it (``spelled``: path ->
    spelling, from :func:`nest`; else the path)."""
    try:
        _check(cfg)
    except (TypeError, ValueError) as e:
        raise ConfigError(_respell(str(e), spelled or {})) from None
    if cfg.stages:
        stage_config(cfg)                         # each later stage valid (recursively)
    return cfg


def _check(cfg: TrainConfig) -> None:
    cfg.search.check()
    cfg.sim.check()                               # t_final, dt, robust_samples, substeps, ...
    cfg.selection.check(cfg.sim)
    cfg.refine.check()
    cfg.run.check()
    cfg.cost.check()                              # weights, α, bands
    cfg.contact.check()
    _choice("muscles", cfg.muscles, MUSCLE_SETS)
    _choice("feedforward", cfg.feedforward, FEEDFORWARDS)
    try:
        cfg.muscle_params()
    except (TypeError, ValueError) as e:
        raise ValueError(f"bad muscle parameters: {e}") from None
    if cfg.stage < 0:
        raise ValueError(f"stage must be >= 0, got {cfg.stage}")
    _check_genome(cfg)


def _check_genome(cfg: TrainConfig) -> None:
    """What ties the controller to the search, the step's solve and the feed-forward: its genes
    and their bounds."""
    spec, search = cfg.controller, cfg.search
    spec.check_solver(cfg.sim.solver)
    if cfg.feedforward != "frame" and "feedforward" not in spec.parts:
        raise ValueError(f"feedforward = {cfg.feedforward!r} needs a controller with the "
                         f"'feedforward' part (this one has {list(spec.parts)})")
    if spec.genome_dim < 1:
        raise ValueError("controller.genes must name at least one parameter to optimise")
    for name in ("lo", "hi"):
        v = getattr(search, name)
        if len(v) != spec.genome_dim:
            raise ValueError(f"search.{name} must have {spec.genome_dim} entries (the genes "
                             f"{list(spec.genes)}), got {len(v)}")
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"search.{name} must be finite")
    labels = spec.gene_names()
    for i, (a, b) in enumerate(zip(search.lo, search.hi)):
        if not a < b:
            raise ValueError(f"inverted bounds: lo[{i}] = {a} >= hi[{i}] = {b} ({labels[i]})")
    if "s" in spec.genes:
        i0 = sum(n for g, n, _, _ in spec.layout()[:list(spec.genes).index("s")])
        if min(search.lo[i0:i0 + N_S]) < 0:
            raise ValueError(f"lo of s must be >= 0 (s scales activations), got {min(search.lo[i0:i0 + N_S])}")
