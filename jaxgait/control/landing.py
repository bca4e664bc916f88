"""A late-swing ("landing") state with its own constant excitations, a :class:`~jaxgait.control.base.Part`.

SCONE's ``GaitStateController`` (opensim-org/SCONE, ``GaitStateController.cpp``) splits swing
into ``Swing`` and ``Landing``: a leg in swing enters Landing once its foot is ahead of its hip
by more than ``landing_threshold`` leg lengths, and stays there until it is loaded again (early
stance). Its GH2010 controller [SC18] applies the same swing reflexes in both states, so the
split is free for constants of their own. This part adds, for the muscles of its static option
``muscles``, a constant per muscle while leg i is in Landing::

    x_i = ½ [sin ψ_i + sin(ψ_i − θ_knee,i)],   ψ_i = θ_hip,i − θ_pitch
    L_i(t) = ¬contact_i ∧ (L_i(t⁻) ∨ x_i > land_pos)            (latched until touchdown)
    u_m += c0_land_m   while L_i

x_i is the ankle's forward position relative to the hip in leg lengths, for a thigh and a shank
of equal length ([W09]: 0.245 H and 0.246 H; ψ the thigh's angle to the vertical, forward +);
SCONE measures the foot's COM against the femur's COM, in metres over the leg length. Position
and contact are undelayed, as the contact flags of :mod:`jaxgait.control.reflex` are (SCONE:
``leg_load_sensor_delay = 0``). The constants may be negative (SCONE's C0 ranges are <-10, 10>;
a negative HFL constant is a late-swing inhibition): they add to the other parts' drives before
the simulator clips u to [0, 1]. Defaults 0: the composition then behaves exactly as without
the part. State: the latch L (2,) (bool), set at the initial posture from x and the contact.

Why (issue 10 §4, docs/results.md §0.38): Perry 1992's hamstrings fire from 79 % of the cycle to
the loading response, the vasti from 87 %, the gluteus from 94 %, and the iliopsoas stops at 72 %;
[GH10]'s swing laws have no term that switches on there (its HAM swing force feedback holds the
leg back all swing long), so the walkers' hamstrings and vasti scored below a muscle that is
never active.

Sources: [SC18] SCONE, ``scenarios/Examples/data/ControllerGH2010M18.scone`` and
``src/sconelib/scone/controllers/GaitStateController.cpp`` (the state machine; default
``landing_threshold`` 0); [W09] Winter D.A. (2009) Biomechanics and Motor Control of Human
Movement, 4th ed., Table 4.1.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from .base import Drive, Param
from .prestim import ABBREV, C0_MAX, muscle_indices

#: Bounds of the landing threshold ``land_pos`` (leg lengths; SCONE's default is 0).
LAND_POS_BOUNDS = (-0.3, 0.6)


def ankle_ahead(sensors):
    """(2,) x_i = ½ [sin ψ_i + sin(ψ_i − θ_knee,i)], ψ_i = θ_hip,i − θ_pitch: each ankle's
    forward position relative to its hip, in leg lengths (thigh and shank of equal length)."""
    psi = sensors.theta[:, 0] - sensors.pitch
    return 0.5 * (jnp.sin(psi) + jnp.sin(psi - sensors.theta[:, 1]))


@dataclass(frozen=True)
class Landing:
    """Constant excitations in a latched late-swing state (module docstring).

    Static configuration: ``muscles`` (default HAM, GLU, VAS, HFL).
    """

    name: str = "landing"
    muscles: tuple = ("HAM", "GLU", "VAS", "HFL")

    def __post_init__(self):
        muscle_indices(self.muscles, self.name)

    def _index(self) -> tuple[int, ...]:
        return muscle_indices(self.muscles, self.name)

    @property
    def params(self) -> tuple[Param, ...]:
        lo, hi = LAND_POS_BOUNDS
        out = [Param("land_pos", 0.0, lo, hi, "landing threshold: ankle ahead of the hip (leg lengths)")]
        out += [Param(f"c0_land_{ABBREV[j]}", 0.0, -C0_MAX, C0_MAX,
                      f"constant {ABBREV[j]} excitation in late swing (landing)") for j in self._index()]
        return tuple(out)

    def _latch(self, p, old, sensors):
        x = ankle_ahead(sensors)
        thr = jnp.reshape(p["land_pos"], ()).astype(x.dtype)
        return ~jnp.asarray(sensors.contact, bool) & (old | (x > thr))

    def init(self, p, sensors, env, tables=None):
        """L (2,) at the initial posture: unloaded and past the threshold."""
        return self._latch(p, jnp.zeros((2,), bool), sensors)

    def step(self, p, state, sensors, env, tables=None):
        """Drive u (2, 9): c0_land_m on the legs in Landing; τ = 0."""
        dt, idx = sensors.theta.dtype, self._index()
        state = self._latch(p, state, sensors)
        c = jnp.stack([jnp.reshape(p[f"c0_land_{ABBREV[j]}"], ()) for j in idx]).astype(dt)
        add = jnp.where(state[:, None], c[None, :], jnp.zeros((), dt))
        u = jnp.zeros((2, 9), dt).at[:, jnp.asarray(idx)].add(add)
        return state, Drive(u=u, tau=jnp.zeros((2, 3), dt))
