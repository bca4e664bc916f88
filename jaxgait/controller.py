"""Controller configuration: which parts run, which of their parameters are genes.

A controller is a composition (:class:`jaxgait.control.base.Composite`) of parts from
:data:`PARTS`, each a small pure object with declared parameters and state
(:mod:`jaxgait.control`):

* ``feedforward``: u = diag(s) a_ff(φ)  ([KJ] §2.4), :mod:`jaxgait.control.paper`;
* ``trunk``: the trunk-pitch PD of [KJ] on the hip muscles, :mod:`jaxgait.control.paper`;
* ``tracking``: PD of the data's joint angles on the monoarticular pairs (extension);
* ``reserve``: ideal joint torques under a SIMBICON law (extension; a fallback, never a
  walking result);
* ``reflex``: the muscle reflexes of [GH10] with neural delays, :mod:`jaxgait.control.reflex`;
* ``initial``: initial-state offsets as genes (after SCONE), :mod:`jaxgait.control.initial`;
* ``prestim``: per-muscle constant excitations in stance and swing (after SCONE's per-state
  C0), :mod:`jaxgait.control.prestim`;
* ``force``: stance force feedback on chosen muscles (TA by default; after SCONE's two-state
  controller), :mod:`jaxgait.control.force`;
* ``landing``: constant excitations in a latched late-swing state (after SCONE's
  ``GaitStateController`` Landing state), :mod:`jaxgait.control.landing`.

plus a gait clock (:mod:`jaxgait.control.clock`: ``free`` | ``reset`` | ``sync``).

:class:`ControllerSpec` is the hashable configuration: the part names, per-part options, the
clock, which parameters are genes (the GA / CMA-ES genome is their concatenation in the
composition's order), fixed values and bound overrides. The paper's controller is
``ControllerSpec(parts=("feedforward", "trunk"), genes=("s",))``; the paper's feed-forward
plus reflexes is ``parts=("feedforward", "reflex")``: one configuration, no new code path.

In a config file (``[controller]`` table)::

    parts = ["feedforward", "reflex"]
    clock = "free"
    genes = ["s", "sol_gf"]
    [controller.options.trunk]
    stance_weighted = true
    [controller.values]
    kp = 2.0
    [controller.bounds]
    s = [0.0, 2.0]
"""
from __future__ import annotations

from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from .control.base import Composite, Param
from .control.clock import CLOCK_MODES, Clock
from .params import PHASE_HOLD


def _part_classes():
    from .control.force import ForceFeedback
    from .control.initial import InitialState
    from .control.landing import Landing
    from .control.paper import FeedForward, TrunkPD
    from .control.prestim import PreStim
    from .control.reserve import Reserve
    from .control.reflex import Reflex
    from .control.tracking import Tracking
    return {"feedforward": FeedForward, "trunk": TrunkPD, "tracking": Tracking, "reserve": Reserve,
            "reflex": Reflex, "initial": InitialState, "prestim": PreStim, "force": ForceFeedback,
            "landing": Landing}


PARTS = ("feedforward", "trunk", "tracking", "reserve", "reflex", "initial", "prestim", "force",
         "landing")


def _freeze(d) -> tuple:
    """A dict (possibly nested, with lists) as a sorted tuple of pairs (hashable)."""
    if isinstance(d, dict):
        return tuple(sorted((k, _freeze(v)) for k, v in d.items()))
    if isinstance(d, list):
        return tuple(_freeze(v) for v in d)
    return d


def _thaw(t):
    if isinstance(t, tuple) and all(isinstance(x, tuple) and len(x) == 2 and isinstance(x[0], str) for x in t):
        return {k: _thaw(v) for k, v in t}
    if isinstance(t, tuple):
        return [_thaw(v) for v in t]
    return t


@dataclass(frozen=True)
class ControllerSpec:
    """A controller configuration (hashable; static under jit). See the module docstring."""

    parts: tuple = ("feedforward", "trunk")
    clock: str = "free"
    phase_hold: float = PHASE_HOLD
    genes: tuple = ("s",)
    #: per-part options: ((part, ((key, value), ...)), ...)
    options: tuple = ()
    #: fixed parameter values: ((name, value), ...), value a float or a tuple
    values: tuple = ()
    #: bound overrides of genes: ((name, (lo, hi)), ...)
    bounds: tuple = ()

    # ---- construction --------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict) -> "ControllerSpec":
        d = dict(d)
        kw = {}
        for k in ("parts", "genes"):
            if k in d:
                v = d.pop(k)
                if isinstance(v, str) and v != "ALL":
                    raise ValueError(f"{k} must be a list of names" + (' or "ALL"' if k == "genes" else ""))
                kw[k] = v if v == "ALL" else tuple(v)
        if kw.get("genes") == "ALL":   # every parameter of the parts is a gene
            kw["genes"] = tuple(p.name for p in cls(parts=kw.get("parts", cls.parts)).build().params)
        for k in ("clock", "phase_hold"):
            if k in d:
                kw[k] = d.pop(k)
        for k in ("options", "values", "bounds"):
            if k in d:
                kw[k] = _freeze(d.pop(k))
        if d:
            raise ValueError(f"unknown controller key(s) {sorted(d)}")
        spec = cls(**kw)
        spec.check()
        return spec

    def to_dict(self) -> dict:
        return {"parts": list(self.parts), "clock": self.clock, "phase_hold": self.phase_hold,
                "genes": list(self.genes), "options": _thaw(self.options) or {},
                "values": _thaw(self.values) or {}, "bounds": _thaw(self.bounds) or {}}

    def build(self) -> Composite:
        """The composition of the parts, with their options."""
        classes = _part_classes()
        opts = _thaw(self.options) or {}
        parts = []
        for name in self.parts:
            if name not in classes:
                raise ValueError(f"unknown controller part {name!r} (choose from {', '.join(sorted(classes))})")
            o = opts.get(name, {})
            o = {k: tuple(v) if isinstance(v, list) else v for k, v in o.items()}
            try:
                parts.append(classes[name](**o))
            except TypeError as e:
                raise ValueError(f"controller part {name!r}: bad option(s) {sorted(o)}: {e}") from None
        return Composite(parts=tuple(parts))

    def clock_obj(self) -> Clock:
        return Clock(mode=self.clock, hold=self.phase_hold)

    @property
    def joint_torques(self) -> bool:
        """Whether a part outputs joint torques (the reserve extension: ``torque_output``)."""
        return any(getattr(p, "torque_output", False) for p in self.build().parts)

    def check_solver(self, solver: str) -> None:
        """Raise ValueError (one line) if the step's 9 × 9 solve ``SimParams.solver`` cannot serve
        this controller: "arrow" assumes uncoupled legs, which a joint-torque part's ∂τ/∂q̇ may
        break (``simulation.arrow_solve``)."""
        if solver == "arrow" and self.joint_torques:
            raise ValueError("sim.solver 'arrow' assumes the legs do not couple, which a controller "
                             "part with joint-torque outputs (reserve) may break: use 'gauss' or 'lu'")

    def check(self) -> None:
        """Raise ValueError (one line) for an inconsistent spec."""
        if not self.parts:
            raise ValueError("controller.parts must name at least one part")
        if len(set(self.parts)) != len(self.parts):
            raise ValueError(f"controller.parts has a repeated part: {list(self.parts)}")
        if self.clock not in CLOCK_MODES:
            raise ValueError(f"unknown clock {self.clock!r} (choose from {', '.join(CLOCK_MODES)})")
        ctrl = self.build()
        names = {p.name: p for p in ctrl.params}
        for g in self.genes:
            if g not in names:
                raise ValueError(f"gene {g!r} is not a parameter of the parts {list(self.parts)}")
        if len(set(self.genes)) != len(self.genes):
            raise ValueError(f"controller.genes has a repeated name: {list(self.genes)}")
        for k, v in self.values:
            if k not in names:
                raise ValueError(f"controller.values: {k!r} is not a parameter of the parts {list(self.parts)}")
            if np.size(v) not in (1, names[k].size):
                raise ValueError(f"controller.values: {k!r} needs {names[k].size} numbers")
        for k, v in self.bounds:
            if k not in self.genes:
                raise ValueError(f"controller.bounds: {k!r} is not a gene")
            if len(v) != 2 or not v[0] < v[1]:
                raise ValueError(f"controller.bounds: {k!r} must be [lo, hi] with lo < hi, got {list(v)}")

    # ---- parameters and genome -------------------------------------------------------------
    def param_table(self) -> dict[str, Param]:
        return {p.name: p for p in self.build().params}

    def layout(self) -> list[tuple[str, int, float, float]]:
        """[(gene name, size, lo, hi)] in genome order (bound overrides applied)."""
        table = self.param_table()
        bounds = dict(self.bounds)
        out = []
        for g in self.genes:
            p = table[g]
            lo, hi = bounds.get(g, (p.lo, p.hi))
            out.append((g, p.size, float(lo), float(hi)))
        return out

    @property
    def genome_dim(self) -> int:
        return sum(n for _, n, _, _ in self.layout())

    def gene_names(self) -> list[str]:
        """One label per genome entry, e.g. ``s[0]`` … ``s[8]``, ``kp``."""
        return [f"{g}[{i}]" if n > 1 else g for g, n, _, _ in self.layout() for i in range(n)]

    def bounds_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate([np.full(n, a) for _, n, a, _ in self.layout()]) if self.genes else np.zeros(0)
        hi = np.concatenate([np.full(n, b) for _, n, _, b in self.layout()]) if self.genes else np.zeros(0)
        return lo, hi

    def fixed_values(self) -> dict[str, np.ndarray]:
        """Every parameter's value when it is not a gene: its default or ``values``."""
        table = self.param_table()
        vals = {k: p.default_array() for k, p in table.items()}
        for k, v in self.values:
            vals[k] = np.broadcast_to(np.asarray(v, np.float64), (table[k].size,)).copy()
        return vals

    def default_genome(self) -> np.ndarray:
        """The genome of the fixed values (defaults / ``values``), clipped into the bounds."""
        vals = self.fixed_values()
        lo, hi = self.bounds_arrays()
        g = np.concatenate([vals[k] for k in self.genes]) if self.genes else np.zeros(0)
        return np.clip(g, lo, hi)

    def gene_values(self, genome) -> dict:
        """gene name -> its part of ``genome`` (genome_dim,): a scalar for a size-1 gene, a
        (size,) slice otherwise (numpy or jax, as ``genome`` is)."""
        out, i = {}, 0
        for g, n, _, _ in self.layout():
            out[g] = genome[i] if n == 1 else genome[i:i + n]
            i += n
        return out

    def param_dict(self, genome) -> dict:
        """name -> jnp array: scalars for size-1 parameters, (size,) vectors otherwise; genes
        from ``genome`` (genome_dim,), the rest fixed."""
        dtype = genome.dtype
        out = {k: jnp.asarray(v if v.size > 1 else v[0], dtype) for k, v in self.fixed_values().items()}
        out.update(self.gene_values(genome))
        return out


# --------------------------------------------------------------------------------------------
# The configuration of saved runs made before the controller parts (result.json "controller"
# tables with flags such as reserve / tracking / phase_sync / tuned)
# --------------------------------------------------------------------------------------------

LEGACY_KEYS = {"kp", "bp", "theta_des", "flexor_muscles", "extensor_muscles", "stance_weighted",
               "phase_reset", "tracking", "track_kp", "track_kd", "track_world_hip", "track_cv",
               "track_cd", "swing_comp_on", "phase_sync", "phase_hold", "swing_comp",
               "swing_knee", "swing_ankle", "swing_pf_cut", "reserve", "reserve_kp",
               "reserve_kd", "reserve_ankle", "reserve_torso_kp", "reserve_torso_kd",
               "reserve_cd", "reserve_cv", "reserve_ff", "reserve_max", "tuned"}


def is_legacy(d: dict) -> bool:
    return "parts" not in d and (not d or set(d) <= LEGACY_KEYS)


def spec_from_legacy(d: dict, phase_reset: bool = False, stance_weighted: bool = False) -> ControllerSpec:
    """The ControllerSpec equivalent to an old ``ControllerParams`` table (same rollout)."""
    d = dict(d)
    if d.get("swing_pf_cut", 0.0):
        raise ValueError("controller.swing_pf_cut is not supported since the controller parts (2026-12-16)")
    parts = ["feedforward", "trunk"]
    opts: dict = {}
    sw = bool(d.get("stance_weighted", stance_weighted))
    fl = tuple(d.get("flexor_muscles", (0,)))
    ex = tuple(d.get("extensor_muscles", (1,)))
    opts["trunk"] = {"stance_weighted": sw, "flexor_muscles": list(fl), "extensor_muscles": list(ex)}
    if d.get("tracking", False):
        parts.append("tracking")
        opts["tracking"] = {"world_hip": bool(d.get("track_world_hip", True)), "stance_weighted": sw,
                            "swing_comp": bool(d.get("swing_comp_on", False)),
                            "flexor_muscles": list(fl), "extensor_muscles": list(ex)}
    if d.get("reserve", False):
        parts.append("reserve")
    clock = "sync" if d.get("phase_sync", False) else ("reset" if d.get("phase_reset", phase_reset) else "free")
    tuned = list(d.get("tuned", ()))
    flags = {"flexor_muscles", "extensor_muscles", "stance_weighted", "phase_reset", "tracking",
             "track_world_hip", "swing_comp_on", "phase_sync", "phase_hold", "reserve", "tuned",
             "swing_pf_cut"}
    spec0 = ControllerSpec(parts=tuple(parts), options=_freeze(opts))
    known = spec0.param_table()
    values = {k: float(v) for k, v in d.items() if k not in flags and k in known}
    unknown = [t for t in tuned if t not in known]
    if unknown:
        raise ValueError(f"controller.tuned names {unknown}, not parameters of the parts {parts}")
    genes = ["s"] + tuned
    return ControllerSpec(parts=tuple(parts), clock=clock, phase_hold=float(d.get("phase_hold", PHASE_HOLD)),
                          genes=tuple(genes), options=_freeze(opts), values=_freeze(values))
