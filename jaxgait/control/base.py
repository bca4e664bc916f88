"""The controller interface: small parts with declared parameters and state, composed.

Every controller part (optax's ``GradientTransformation`` is the model: a pair of pure
functions) is a frozen, hashable dataclass holding its static configuration, with

* ``params``: a tuple of :class:`Param` (name, default, bounds, size, doc): what the part
  reads from the parameter dict. A config picks which of them are genes (optimised) and which
  stay fixed (at their default or a configured value).
* ``init(p, sensors, env) -> state``: the part's own state (a pytree, possibly ``()``),
  initialised from the sensors at the initial posture.
* ``step(p, state, sensors, env) -> (state, Drive)``: one control step.

``p`` is a dict name -> jnp array (scalars, or (size,) vectors) of *all* parameters of the
composition, ``env`` the :class:`Env` (static, hashable) plus the traced data tables
(:class:`Tables`). Parameters are a flat namespace: two parts that declare the same name share
that parameter (they must declare it identically), so composing two parts concatenates their
parameter lists with the shared names once (:func:`compose_params`; same default, bounds and
size required, the doc string may differ).

The outputs of the parts of a composition add up (:class:`Drive`: excitations u (2, 9) and,
for the reserve extension only, joint torques τ (2, 3)); the simulator clips u to [0, 1].
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from ..params import ActivationParams, MuscleParams
from ..sensors import Sensors


@dataclass(frozen=True)
class Param:
    """A declared controller parameter.

    ``default`` is a float (size 1) or a tuple of ``size`` floats; ``lo``/``hi`` bound every
    element when the parameter is a gene.
    """

    name: str
    default: Any
    lo: float
    hi: float
    doc: str = ""
    size: int = 1

    def default_array(self) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.default, np.float64), (self.size,)).copy()


@dataclass(frozen=True)
class Env:
    """Static facts a part may need (hashable: parts and the simulator are static under jit)."""

    dt: float
    body_weight: float
    stride_time: float
    speed: float
    mp: MuscleParams = MuscleParams()
    ap: ActivationParams = ActivationParams()


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Tables:
    """Traced data tables over the gait cycle (sampled at pct 0..100, last row = first).

    profile: (T, 9) the feed-forward activation a_ff of the right leg ([KJ] §2.3).
    ref:     (T, 9) the data's right-leg joint angles (rad), velocities (rad/s), moments (N·m).
    emg_off: (101, 9) 1 - the EMG on/off mask of each muscle at 0, 1, .., 100 % of the cycle
             (Perry 1992; CostParams.lam_emg), or None where no term reads it.
    emg_on_bins: (9, B) the same mask (not inverted) at the centres of B phase bins
             (CostParams.lam_emg_agree), or None where that term is off.
    """

    profile: jax.Array
    ref: jax.Array
    emg_off: jax.Array | None = None
    emg_on_bins: jax.Array | None = None


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Drive:
    """What a controller sends to the body: u (2, 9) excitations, tau (2, 3) joint torques (N·m)."""

    u: jax.Array
    tau: jax.Array

    @staticmethod
    def zeros(dtype=jnp.float32) -> "Drive":
        return Drive(u=jnp.zeros((2, 9), dtype), tau=jnp.zeros((2, 3), dtype))

    def __add__(self, other: "Drive") -> "Drive":
        return Drive(u=self.u + other.u, tau=self.tau + other.tau)


class Part(Protocol):
    name: str
    params: tuple[Param, ...]

    def init(self, p: dict, sensors: Sensors, env: Env, tables: Tables) -> Any: ...

    def step(self, p: dict, state: Any, sensors: Sensors, env: Env,
             tables: Tables) -> tuple[Any, Drive]: ...


def compose_params(parts) -> tuple[Param, ...]:
    """The parameters of a composition: each part's in order, a shared name once.

    Raises ValueError when two parts declare the same name differently."""
    seen: dict[str, Param] = {}
    out = []
    for part in parts:
        for prm in part.params:
            if prm.name in seen:
                a, b = seen[prm.name], prm
                if (a.default, a.lo, a.hi, a.size) != (b.default, b.lo, b.hi, b.size):
                    raise ValueError(f"parameter {prm.name!r} declared differently by two parts")
                continue
            seen[prm.name] = prm
            out.append(prm)
    return tuple(out)


@dataclass(frozen=True)
class Composite:
    """Parts run in order on the same sensors; their drives add up. State: a tuple of states."""

    parts: tuple = field(default_factory=tuple)
    name: str = "composite"

    @property
    def params(self) -> tuple[Param, ...]:
        return compose_params(self.parts)

    def init(self, p, sensors, env, tables):
        return tuple(part.init(p, sensors, env, tables) for part in self.parts)

    def step(self, p, state, sensors, env, tables):
        drive = Drive.zeros(sensors.theta.dtype)
        new = []
        for part, s in zip(self.parts, state):
            s, d = part.step(p, s, sensors, env, tables)
            new.append(s)
            drive = drive + d
        return tuple(new), drive
