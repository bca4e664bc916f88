"""Muscle-specific pre-stimulations per phase, a :class:`~jaxgait.control.base.Part`.

[GH10] gives every muscle one pre-stimulation S_0 per phase (``s0_stance``, ``s0_swing`` of
:mod:`jaxgait.control.reflex`). SCONE's state-machine reflex controllers give each muscle its
own constant C0 in each gait state (opensim-org/SCONE, ``ReflexController`` ``C0``; the GH2010
controller [SC18] sets them for VAS, the trunk-balance muscles and the double-support ΔS). This
part adds such constants for chosen muscles, by the leg's contact state::

    u_m += c0_stance_m   (leg i loaded: sensors.contact[i])
    u_m += c0_swing_m    (otherwise)

for every m in the static option ``muscles`` (names of :data:`jaxgait.params.MUSCLE_NAMES` or
their [GH10] abbreviations: HFL GLU BFSH VAS TA SOL RF HAM GAS). Composed with ``reflex``
the constants add to the reflex's laws before the simulator clips u to [0, 1]; for TA in stance
that is *before* the reflex's SOL→TA inhibition acts on the sum, so a tonic stance TA fades as
the soleus loads (mid-stance) and is left at the loading response. No state; defaults 0 (the
composition then behaves as without the part).

Why (issue 10, docs/results.md §0.9): the default walker's forefoot slaps down 14 ms after heel
strike, faster than the TA's 20 ms length reflex plus activation can answer, while the human TA is
active from late swing through the loading response (Perry 1992, the project's EMG timing).
Measured there: a full tonic TA halves the forefoot's landing speed at best, and the searches
left the TA constants near 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from ..params import MUSCLE_NAMES
from ..params import MUSCLE_SHORT as ABBREV
from .base import Drive, Param

#: Bounds of every constant (excitation units).
C0_MAX = 0.5


def muscle_index(name: str) -> int:
    """Index of a muscle given by its name or [GH10] abbreviation (ValueError otherwise)."""
    if name in ABBREV:
        return ABBREV.index(name)
    if name in MUSCLE_NAMES:
        return MUSCLE_NAMES.index(name)
    raise ValueError(f"unknown muscle {name!r} (choose from {', '.join(ABBREV)} or "
                     f"{', '.join(MUSCLE_NAMES)})")


def muscle_indices(names, part: str) -> tuple[int, ...]:
    """Indices of a part's ``muscles`` option: at least one, all distinct (ValueError, one line,
    naming ``part``, otherwise)."""
    idx = tuple(muscle_index(m) for m in names)
    if len(set(idx)) != len(idx) or not idx:
        raise ValueError(f"{part}.muscles must name distinct muscles, got {list(names)}")
    return idx


@dataclass(frozen=True)
class PreStim:
    """Per-muscle, per-phase constant excitations (module docstring).

    Static configuration: ``muscles``, the muscles that get constants (default TA).
    """

    name: str = "prestim"
    muscles: tuple = ("TA",)

    def __post_init__(self):
        muscle_indices(self.muscles, self.name)

    def _abbrevs(self) -> tuple[str, ...]:
        return tuple(ABBREV[j] for j in muscle_indices(self.muscles, self.name))

    @property
    def params(self) -> tuple[Param, ...]:
        out = []
        for a in self._abbrevs():
            out.append(Param(f"c0_stance_{a}", 0.0, 0.0, C0_MAX, f"constant {a} excitation in stance"))
            out.append(Param(f"c0_swing_{a}", 0.0, 0.0, C0_MAX, f"constant {a} excitation in swing"))
        return tuple(out)

    def init(self, p, sensors, env, tables=None):
        return ()

    def step(self, p, state, sensors, env, tables=None):
        """Drive u (2, 9): the constants of the loaded / unloaded phase of each leg; τ = 0."""
        dt = sensors.theta.dtype
        st = jnp.asarray(sensors.contact, bool)
        u = jnp.zeros((2, 9), dt)
        for a in self._abbrevs():
            j = ABBREV.index(a)
            c = jnp.where(st, jnp.reshape(p[f"c0_stance_{a}"], ()), jnp.reshape(p[f"c0_swing_{a}"], ()))
            u = u.at[:, j].add(c.astype(dt))
        return state, Drive(u=u, tau=jnp.zeros((2, 3), dt))
