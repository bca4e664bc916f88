"""Positive force feedback of chosen muscles in stance, a :class:`~jaxgait.control.base.Part`.

[GH10]'s stance laws feed back the force of SOL, GAS and VAS only; TA gets length feedback
(a stretch reflex beyond ``ta_loff``) inhibited by the soleus' force. SCONE's later two-state
reflex controller for the same planar models (Geijtenbeek, ``GaitStateController`` with
``signature_postfix = "RS2"``: ``MuscleReflex { target = tib_ant ... KF = ~0.5<-10,10> }`` in
every gait state, ankle delay) adds a force term to TA as well. This part adds such terms, in
stance, for the muscles of its static option ``muscles``::

    u_m += kf_stance_m · F̃_m(t − Δt)      while leg i is loaded (sensors.contact[i]),

F̃_m = F_SE,m / F_max,m, Δt the static option ``delay`` (default 20 ms, [GH10]'s ankle delay;
one delay for all of the part's muscles). Composed with ``reflex`` the term adds before the
simulator clips u to [0, 1]; for TA that is before the reflex's SOL→TA inhibition acts on the
sum. Defaults 0: the composition then behaves exactly as without the part.

Why (issue 10, docs/results.md §0.9, §0.24): at heel strike the body's load on the heel, 5 cm
behind the ankle, plantarflexes the foot and stretches the loaded TA; the force feedback
recruits TA exactly then (an eccentric brake of the forefoot's fall, the human loading
response), and lets it go as the foot flattens and the heel's moment vanishes. A constant TA
(:mod:`jaxgait.control.prestim`) acts all stance long instead.

State: one delay line of F̃ (2, k) for the k muscles (n = round(Δt / dt) samples).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from . import delay as dl
from .base import Drive, Param
from .prestim import ABBREV, muscle_indices

#: Upper bound of every gain (per F_max; SCONE's RS2 starts TA's KF at 0.5).
KF_MAX = 2.0


@dataclass(frozen=True)
class ForceFeedback:
    """Stance force feedback on chosen muscles (module docstring).

    Static configuration: ``muscles`` (default TA), ``delay`` Δt (s, default 0.020).
    """

    name: str = "force"
    muscles: tuple = ("TA",)
    delay: float = 0.020

    def __post_init__(self):
        muscle_indices(self.muscles, self.name)
        if not 0.0 <= float(self.delay) <= 0.1:
            raise ValueError(f"force.delay must be in [0, 0.1] s, got {self.delay!r}")

    def _index(self) -> tuple[int, ...]:
        return muscle_indices(self.muscles, self.name)

    @property
    def params(self) -> tuple[Param, ...]:
        return tuple(Param(f"kf_stance_{ABBREV[j]}", 0.0, 0.0, KF_MAX,
                           f"stance force feedback gain of {ABBREV[j]} (per F_max)")
                     for j in self._index())

    def _force(self, sensors, env):
        """F̃ (2, k) of the part's muscles."""
        j = jnp.asarray(self._index())
        return sensors.f_se[:, j] / jnp.asarray(env.mp.f_max, sensors.f_se.dtype)[j]

    def init(self, p, sensors, env, tables=None):
        """A delay line filled with the initial posture's F̃."""
        return dl.init(self._force(sensors, env), dl.n_steps(self.delay, env.dt))

    def step(self, p, state, sensors, env, tables=None):
        """Drive u (2, 9): kf_m F̃_m(t − Δt) on the loaded legs; τ = 0."""
        dt, idx = sensors.f_se.dtype, self._index()
        state, f_del = dl.step(state, self._force(sensors, env))
        gain = jnp.stack([jnp.reshape(p[f"kf_stance_{ABBREV[j]}"], ()) for j in idx])
        add = jnp.where(jnp.asarray(sensors.contact, bool)[:, None], gain.astype(dt) * f_del, 0.0)
        u = jnp.zeros((2, 9), dt).at[:, jnp.asarray(idx)].add(add.astype(dt))
        return state, Drive(u=u, tau=jnp.zeros((2, 3), dt))
