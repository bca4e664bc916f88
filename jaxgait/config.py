"""Training configuration: a frozen :class:`TrainConfig`, presets, TOML/JSON loading, validation.

Precedence (lowest first): the preset (``--preset``, else the file's ``preset`` key, else
``default``) < the config file (``--config FILE``, TOML or JSON) < explicit command-line flags.

A config file holds any :class:`TrainConfig` field at top level, plus optional tables
``[cost]`` (fields of :class:`jaxgait.params.CostParams`) and ``[controller]`` (fields of
:class:`jaxgait.params.ControllerParams`, except the two extension flags, which are top-level
``phase_reset`` and ``stance_weighted``). Unknown keys are an error naming the key. ``lo`` and
``hi`` are a number (every element) or a list of 9 + len(controller.tuned) numbers (18 for
``walk`` / ``default``). Example (TOML)::

    preset = "quick"
    population = 64
    generations = 20
    t_final = 5.0
    hi = 10.0
    [cost]
    alpha = 30.0

Presets (numbers easy to change; see docs):

* ``default``: what runs with no flags: the same as ``walk``, because a run with no flags must
  give a body that walks, and the paper-faithful controller does not (docs/results.md §1).
* ``walk``:    the walking extension (reserve actuators + SIMBICON balance, docs/results.md
  §2.1) on the CPU in <= 10 min on 2 cores; ``walk-gpu`` the same on a GPU with population
  1024, 30 generations and t_f = 10 s.
* ``walk-track``: ``walk`` plus joint tracking by the muscles and a cost on the reserves (a
  larger muscle share of the torque; CPU).
* ``quick``:   the paper-faithful controller (no extension), sized for a 2-core CPU.
* ``paper``:   the paper-faithful full GPU run: population 4096, 30 generations ([KJ] §3),
  t_f = 10 s.
"""
from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .params import ControllerParams, CostParams, MuscleParams, SimParams

#: The paper's optimum ([KJ] §3), evaluated beside ours in every run.
PAPER_S: tuple[float, ...] = (4.0, 8.0, 2.57, 3.0, 0.69, 0.82, 6.71, 3.29, 4.67)
N_S = 9


class ConfigError(ValueError):
    """An invalid configuration; the message is one line."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (recorded in result.json and the checkpoint)."""

    #: A label (the preset the run started from); ``TrainConfig()`` holds the ``quick`` numbers.
    preset: str = "quick"
    # GA
    population: int = 64
    generations: int = 20
    seed: int = 0
    lo: tuple = (0.5,) * N_S
    hi: tuple = (8.0,) * N_S
    elite: int = 2
    tournament: int = 3
    crossover: str = "sbx"
    crossover_rate: float = 0.9
    sbx_eta: float = 15.0
    blx_alpha: float = 0.5
    mutation_sigma: float = 0.1
    mutation_rate: float = 0.2
    #: Put the paper's s into the initial population (off: a plain uniform start).
    init_paper_s: bool = False
    # Simulation
    t_final: float = 5.0
    dt: float = 2.5e-4
    #: Rollouts per individual in the GA cost (SimParams.robust_samples): the nominal one plus
    #: perturbed initial conditions; the worst cost counts. 1 = the paper's single rollout.
    robust_samples: int = 1
    #: Gait data file (None: the embedded default data).
    data: str | None = None
    # Controller extensions (off = paper-faithful)
    phase_reset: bool = False
    stance_weighted: bool = False
    controller: dict = field(default_factory=dict)
    cost: dict = field(default_factory=dict)
    #: Overrides of :class:`jaxgait.params.MuscleParams` scalars (e.g. ``width``).
    muscle: dict = field(default_factory=dict)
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

    def controller_params(self) -> ControllerParams:
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in self.controller.items()}
        return ControllerParams(**kw, phase_reset=self.phase_reset,
                                stance_weighted=self.stance_weighted)

    def muscle_params(self) -> MuscleParams:
        return MuscleParams(**self.muscle)

    @property
    def tuned(self) -> tuple[str, ...]:
        """Controller gains the GA tunes beside s (``controller.tuned``)."""
        return tuple(self.controller.get("tuned", ()))

    @property
    def genome_dim(self) -> int:
        """9 scales s, then the tuned gains."""
        return N_S + len(self.tuned)

    def paper_genome(self) -> tuple[float, ...]:
        """The paper's s, followed by this config's values of the tuned gains."""
        cp = self.controller_params()
        return tuple(PAPER_S) + tuple(float(getattr(cp, k)) for k in self.tuned)

    def sim_params(self, t_final: float | None = None) -> SimParams:
        return SimParams(dt=self.dt, t_final=self.t_final if t_final is None else float(t_final),
                         robust_samples=self.robust_samples)

    def ga_params(self, population: int | None = None):
        from .ga import GAParams
        return GAParams(population=self.population if population is None else population,
                        lo=self.lo, hi=self.hi, dim=self.genome_dim, elite=self.elite,
                        tournament=self.tournament, crossover=self.crossover,
                        crossover_rate=self.crossover_rate, sbx_eta=self.sbx_eta,
                        blx_alpha=self.blx_alpha, mutation_sigma=self.mutation_sigma,
                        mutation_rate=self.mutation_rate)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["lo"], d["hi"] = list(self.lo), list(self.hi)
        return d

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "config") -> "TrainConfig":
        """A validated config from a saved dict (:meth:`to_dict`, as in result.json and the
        checkpoint). Missing fields take the dataclass defaults, never a preset's values: a
        saved run re-simulates the same whatever the presets are now."""
        return build_config(overrides=d, source=source, preset=d.get("preset", cls.preset),
                            layer_preset=False)


# --------------------------------------------------------------------------------------------
# Presets. Tune the numbers here (the lead times the simulator and sets `quick`).
# --------------------------------------------------------------------------------------------

PRESETS: dict[str, dict[str, Any]] = {
    # The paper-faithful controller on a 2-core CPU: 64 x 5 s x 20 generations, about 4 min
    # (docs/benchmarks.md).
    "quick": {"population": 64, "generations": 20, "t_final": 5.0},
    # The full run of [KJ] §3 on one GPU: population 4096, 30 generations, t_f = 10 s.
    "paper": {"population": 4096, "generations": 30, "t_final": 10.0, "elite": 16,
              "tournament": 4},
}

#: The walking extension (docs/results.md §2): the paper's muscles plus reserve actuators under a
#: SIMBICON balance law (ControllerParams.reserve), one contact-driven gait clock, the worst
#: cost over 3 initial conditions, and a genome of 9 scales s ∈ [0, 2]⁹, θ_des and 8 reserve
#: gains (bounds: SIMBICON's k_p = 300 N·m/rad, k_d = 30 N·m·s/rad within their ranges).
WALK_TUNED = ("theta_des", "reserve_kp", "reserve_kd", "reserve_ankle", "reserve_torso_kp",
              "reserve_torso_kd", "reserve_cd", "reserve_cv", "reserve_ff")
WALK = {
    "robust_samples": 3,
    "lo": [0.0] * N_S + [0.0, 100.0, 5.0, 0.1, 100.0, 5.0, 0.0, 0.0, 0.0],
    "hi": [2.0] * N_S + [0.2, 1500.0, 100.0, 1.5, 1500.0, 100.0, 1.5, 0.6, 1.0],
    "controller": {"reserve": True, "phase_sync": True, "tuned": list(WALK_TUNED)},
}
# CPU, <= 10 min on 2 cores (measured: GA 4 min 57 s on an AMD EPYC, 5 min 27 s on an Intel
# Xeon, 5 min 44 s wall in all; docs/benchmarks.md).
PRESETS["walk"] = {"population": 64, "generations": 12, "t_final": 4.0, **WALK}
# GPU: the paper's 30 generations and t_f = 10 s; population 1024 (× 3 rollouts each).
PRESETS["walk-gpu"] = {"population": 1024, "generations": 30, "t_final": 10.0, "elite": 16,
                       "tournament": 4, **WALK}
# The walking extension with the muscles doing more of the feedback (docs/results.md §2.1): the
# joint-tracking extension (ControllerParams.tracking: PD of the data's joint angles on the
# monoarticular muscle pairs, gains track_kp, track_kd tuned) beside the reserves, and a cost
# on the reserves λ_r = 5e-4 (as OpenSim CMC penalises reserves). 20 genes.
PRESETS["walk-track"] = {
    **PRESETS["walk"],
    "lo": WALK["lo"] + [0.0, 0.0],
    "hi": WALK["hi"] + [40.0, 3.0],
    "controller": {**WALK["controller"], "tracking": True,
                   "tuned": list(WALK_TUNED) + ["track_kp", "track_kd"]},
    "cost": {"lam_reserve": 5e-4},
}
# No flags: a body that walks (the requirement), so the extension, on the CPU.
PRESETS["default"] = dict(PRESETS["walk"])
DEFAULT_PRESET = "default"

_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}
_CTRL_FIELDS = {f.name for f in dataclasses.fields(ControllerParams)} - {"phase_reset", "stance_weighted"}
_COST_FIELDS = {f.name for f in dataclasses.fields(CostParams)}
_MUSCLE_FIELDS = {"width", "ref_strain", "c", "vmax_factor", "K", "N", "r_hip", "r_knee",
                  "r_knee_bi", "r_ta", "r_ankle"}

_INT = {"population", "generations", "seed", "elite", "tournament", "refine_steps", "robust_samples"}
_FLOAT = {"crossover_rate", "sbx_eta", "blx_alpha", "mutation_sigma", "mutation_rate", "t_final",
          "dt", "refine_lr", "refine_clip"}
_BOOL = {"init_paper_s", "phase_reset", "stance_weighted", "progress"}


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

def load_config_file(path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON (``.json``) config file into a dict (keys not yet checked)."""
    p = Path(path)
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
    file_values = dict(file_values or {})
    overrides = dict(overrides or {})
    name = preset if preset is not None else file_values.get("preset", DEFAULT_PRESET)
    if not isinstance(name, str) or (layer_preset and name not in PRESETS):
        raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(sorted(PRESETS))})")
    values: dict[str, Any] = {"preset": name, **(PRESETS[name] if layer_preset else {})}
    for src, d in ((source, file_values), ("flags", overrides)):
        _check_keys(d, src)
        for k, v in d.items():
            if k in ("cost", "controller", "muscle"):
                values[k] = {**values.get(k, {}), **v}
            else:
                values[k] = v
    values["preset"] = name
    cfg = TrainConfig(**_coerce(values))
    validate(cfg)
    return cfg


def _check_keys(d: dict, source: str) -> None:
    for k, v in d.items():
        if k not in _FIELDS:
            raise ConfigError(f"{source}: unknown key {k!r}")
        if k in ("cost", "controller", "muscle"):
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: {k!r} must be a table of parameters")
            allowed = {"cost": _COST_FIELDS, "controller": _CTRL_FIELDS, "muscle": _MUSCLE_FIELDS}[k]
            for kk in v:
                if kk not in allowed:
                    raise ConfigError(f"{source}: unknown key {k + '.' + kk!r}")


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
            tuned = values.get("controller", {}).get("tuned", ())
            out[k] = _bounds(k, v, N_S + len(tuned))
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
        elif k == "controller":
            out[k] = {kk: _controller_value(kk, vv) for kk, vv in v.items()}
        elif k == "muscle":
            out[k] = {kk: _number(f"muscle.{kk}", vv) for kk, vv in v.items()}
    return out


def _controller_value(k: str, v):
    from .controller import GAIN_NAMES
    name = f"controller.{k}"
    if k.endswith("_muscles"):
        return _int_list(name, v)
    if k == "tuned":
        if not isinstance(v, (list, tuple)) or any(x not in GAIN_NAMES for x in v) or len(set(v)) != len(v):
            raise ConfigError(f"{name} must be a list of distinct gain names from {list(GAIN_NAMES)}, got {v!r}")
        return tuple(v)
    if isinstance(ControllerParams.__dataclass_fields__[k].default, bool):
        if not isinstance(v, bool):
            raise ConfigError(f"{name} must be true or false, got {v!r}")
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


def _bounds(name: str, v, n: int = N_S) -> tuple[float, ...]:
    """A number (every element) or a list of n numbers (n = 9 + the number of tuned gains)."""
    if isinstance(v, bool):
        raise ConfigError(f"{name} must be a number or a list of {n} numbers, got {v!r}")
    if isinstance(v, (int, float)):
        v = [v] * n
    if not isinstance(v, (list, tuple)) or len(v) != n or \
            any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
        raise ConfigError(f"{name} must be a number or a list of {n} numbers, got {v!r}")
    return tuple(float(x) for x in v)


def validate(cfg: TrainConfig) -> TrainConfig:
    """Raise ConfigError (one line) for the first invalid value."""
    if cfg.population < 2:
        raise ConfigError(f"population must be >= 2, got {cfg.population}")
    if cfg.generations < 1:
        raise ConfigError(f"generations must be >= 1, got {cfg.generations}")
    if not (math.isfinite(cfg.t_final) and cfg.t_final > 0):
        raise ConfigError(f"t_final must be > 0 s, got {cfg.t_final}")
    if not (math.isfinite(cfg.dt) and 0 < cfg.dt <= 0.01):
        raise ConfigError(f"dt must be in (0, 0.01] s, got {cfg.dt}")
    if cfg.dt > cfg.t_final:
        raise ConfigError(f"dt ({cfg.dt}) must not exceed t_final ({cfg.t_final})")
    if not 1 <= cfg.robust_samples <= 64:
        raise ConfigError(f"robust_samples must be in 1..64, got {cfg.robust_samples}")
    if cfg.seed < 0:
        raise ConfigError(f"seed must be >= 0, got {cfg.seed}")
    for name in ("lo", "hi"):
        if len(getattr(cfg, name)) != cfg.genome_dim:
            raise ConfigError(f"{name} must have {cfg.genome_dim} entries (9 scales + tuned gains "
                              f"{list(cfg.tuned)}), got {len(getattr(cfg, name))}")
        if not all(math.isfinite(x) for x in getattr(cfg, name)):
            raise ConfigError(f"{name} must be finite")
    for i, (a, b) in enumerate(zip(cfg.lo, cfg.hi)):
        if not a < b:
            raise ConfigError(f"inverted bounds: lo[{i}] = {a} >= hi[{i}] = {b}")
    if min(cfg.lo) < 0:
        raise ConfigError(f"lo must be >= 0 (s scales activations), got {min(cfg.lo)}")
    if not 0 <= cfg.elite < cfg.population:
        raise ConfigError(f"elite must be in [0, population), got {cfg.elite}")
    if cfg.tournament < 1:
        raise ConfigError(f"tournament must be >= 1, got {cfg.tournament}")
    if cfg.crossover not in ("sbx", "blx"):
        raise ConfigError(f"crossover must be 'sbx' or 'blx', got {cfg.crossover!r}")
    for name in ("crossover_rate", "mutation_rate"):
        v = getattr(cfg, name)
        if not 0.0 <= v <= 1.0:
            raise ConfigError(f"{name} must be in [0, 1], got {v}")
    for name in ("mutation_sigma", "sbx_eta", "blx_alpha"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"{name} must be >= 0, got {v}")
    if cfg.refine_steps < 0:
        raise ConfigError(f"refine_steps must be >= 0, got {cfg.refine_steps}")
    if not (cfg.refine_lr > 0 and cfg.refine_clip > 0):
        raise ConfigError("refine_lr and refine_clip must be > 0")
    if cfg.devices is not None and cfg.devices < 1:
        raise ConfigError(f"devices must be >= 1, got {cfg.devices}")
    if not cfg.out:
        raise ConfigError("out must be a directory path")
    try:
        cp = cfg.cost_params()
        cfg.controller_params()
        cfg.muscle_params()
    except TypeError as e:
        raise ConfigError(f"bad cost/controller parameters: {e}") from None
    for name in ("lam1", "lam2", "lam_fall", "lam_reserve"):
        if not getattr(cp, name) >= 0:
            raise ConfigError(f"cost.{name} must be >= 0, got {getattr(cp, name)}")
    if not cp.alpha > 0:
        raise ConfigError(f"cost.alpha must be > 0, got {cp.alpha}")
    if not cp.y_down < cp.y_up:
        raise ConfigError(f"cost.y_down ({cp.y_down}) must be below cost.y_up ({cp.y_up})")
    return cfg
