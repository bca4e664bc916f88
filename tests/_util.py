"""Helpers shared by the test files (imported as ``from _util import ...``).

``initial`` / ``stepper`` / ``with_slack_tendons`` are the one place where the tests reach
inside :mod:`jaxgait.simulation` (``initial_state`` and ``step``, which are not public API):
if their signatures change, only this file needs to follow.
"""
from __future__ import annotations

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp


#: The tiny train run of test_train_cli.py and test_outputs.py (the paper's quick preset,
#: 4 individuals x 2 generations x 0.3 s): the same flags in both, so that the second of the two
#: runs finds its programs in the session's compilation cache.
TINY_TRAIN = ["--preset", "quick", "--population", "4", "--generations", "2", "--t-final", "0.3",
              "--seed", "3", "--no-progress"]


def snapshot(root):
    """{relative path: (size, mtime_ns)} of everything under root (dirs included)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.stat(p)
            out[os.path.relpath(p, root)] = (st.st_size if name in filenames else -1, st.st_mtime_ns)
    return out


def params_of(sim, genome):
    """The controller's parameter dict of one genome (dtype of the simulator)."""
    return sim.statics.spec.param_dict(jnp.asarray(genome, sim.dtype))


def initial(sim, genome, speed=None):
    """The simulator's initial state (right heel strike) for one genome, jitted (run op by op,
    MJX's kinematics take seconds; the rollouts jit it too)."""
    v0 = jnp.asarray(sim.gait.speed if speed is None else speed, sim.dtype)
    return _initial_fn(sim)(jnp.asarray(genome, sim.dtype), v0)


@functools.lru_cache(maxsize=None)
def _initial_fn(sim):
    """One compiled initial_state per simulator (a Simulator hashes by identity)."""
    from jaxgait import simulation as S
    return jax.jit(lambda g, v: S.initial_state(sim.statics, params_of(sim, g), sim.tables,
                                                sim._q0, sim._qd0, v))


def stepper(sim, genome):
    """A jitted ``state -> (state, grf (4, 2))``: one step of ``jaxgait.simulation.step``."""
    from jaxgait import simulation as S

    p = params_of(sim, genome)
    return jax.jit(lambda state: S.step(sim.statics, sim.mx, sim.data0, p, sim.tables, state))


def leg_mtc_lengths(sim, qpos):
    """(2, 9) l_MTC of both legs at the generalized coordinates qpos (9,)."""
    from jaxgait import body, muscles

    th = jnp.stack([qpos[jnp.array(d)] for d in body.LEG_DOFS])
    return jax.vmap(lambda t: muscles.mtc_length(t, sim.statics.mp))(th)


def with_slack_tendons(sim, state, qpos, qvel, extra=1e-3, anchor_offset=0.0):
    """``state`` moved to (qpos, qvel) with every tendon slack by ``extra`` m (F_SE = 0 exactly:
    no muscle torque) and the stiction anchors ``anchor_offset`` behind the contact points."""
    from jaxgait import body

    qpos, qvel = jnp.asarray(qpos, sim.dtype), jnp.asarray(qvel, sim.dtype)
    l_slack = jnp.asarray(sim.statics.mp.l_slack, sim.dtype)
    st = sim.statics
    pts = body.contact_points(st.geom, qpos, st.hip_height)
    return dataclasses.replace(state, qpos=qpos, qvel=qvel,
                               l_ce=leg_mtc_lengths(sim, qpos) - l_slack + extra,
                               anchor=pts[:, 0] - jnp.asarray(anchor_offset, sim.dtype))


@functools.lru_cache(maxsize=None)
def simulator(t_final: float, dt: float | None = None, float64: bool = False,
              remat_chunk: int | None = None):
    """A default-configured Simulator, shared by every test file that asks for the same one
    (each build costs seconds: the gait's activation estimation and the MJX model). A float64
    simulator must be built and used inside ``jax.enable_x64(True)``. ``remat_chunk``: that
    SimParams field instead of its default."""
    from jaxgait import simulation as S
    from jaxgait.params import SimParams

    kw = {} if dt is None else {"dt": dt}
    if remat_chunk is not None:
        kw["remat_chunk"] = remat_chunk
    sp = SimParams(t_final=t_final, **kw)
    return S.Simulator(sim_params=sp, dtype=jnp.float64 if float64 else jnp.float32)
