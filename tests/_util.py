"""Helpers shared by the test files (imported as ``from _util import ...``).

``initial`` / ``stepper`` / ``with_slack_tendons`` are the one place where the tests reach
inside :mod:`jaxgait.simulation` (``initial_state`` and ``step``, which are not public API):
if their signatures change, only this file needs to follow.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import os

import jax
import jax.numpy as jnp


#: The tiny train run of test_train_cli.py and test_outputs.py (the paper's quick preset,
#: 4 individuals x 2 generations x 0.3 s): the same flags in both, so that the second of the two
#: runs finds its programs in the session's compilation cache.
TINY_TRAIN = ["--preset", "quick", "--population", "4", "--generations", "2", "--t-final", "0.3",
              "--seed", "3", "--no-progress"]


#: TrainConfig tables the simulator does not read (TrainConfig.to_dict's nested layout): the
#: search (seed, generations, population, ...), its refinement and selection, the stages still
#: to come and the run's bookkeeping (out, progress, devices; its gait data file is keyed apart).
SEARCH_ONLY = {"search", "refine", "selection", "stages", "stage", "run"}


def train_memos(jtrain):
    """Stand-ins for ``jaxgait.train``'s ``build_simulator`` and ``compiled_generation`` that let
    the train runs of one test process share what does not depend on the run:
    ``{"build_simulator": ..., "compiled_generation": ...}`` (set them as attributes of
    ``jtrain``) and the dict of the simulators built (one per simulation config).

    * ``build_simulator`` is memoised on the whole config but :data:`SEARCH_ONLY` (and on the gait
      data file), so the recorded best/paper rollout compiles once. A run whose config differs in
      anything the simulator reads (a resume that rebuilt another config, a --config that
      changes the body or the controller) still gets its own simulator; calls with keywords
      (the selection's simulators of another horizon) are not memoised.
    * ``compiled_generation`` (ask -> the simulator's batched cost -> tell, compiled ahead of
      time) is memoised per simulator of the above (on one device: ``train.run_ga``'s cost is
      then ``partial(sim._cost_impl, ...)``), cost options, GA parameters and state layout, so
      it is not traced again (3-4 s) for each run. The executable is a pure function of the GA
      state (what makes a resume bit-identical), and a later run would load the very same
      executable from the session's compilation cache; one called with a state of another
      layout raises, so a wrong reuse cannot pass silently. A sharded cost (several devices)
      is compiled by the real function every time. A run that reuses a program reports the
      first run's compile time in its timing line.
    """
    real_build, real_compiled = jtrain.build_simulator, jtrain.compiled_generation
    sims, programs = {}, {}

    def build_simulator(cfg, gait=None, **kw):
        if kw or (gait is not None and cfg.run.data is None):
            return real_build(cfg, gait, **kw)
        key = json.dumps([{k: v for k, v in cfg.to_dict().items() if k not in SEARCH_ONLY},
                          cfg.run.data], sort_keys=True, default=str)
        if key not in sims:
            sims[key] = real_build(cfg, gait)
        return sims[key]

    def compiled_generation(state, evaluate_fn, params, optimizer="ga"):
        sim = getattr(getattr(evaluate_fn, "func", None), "__self__", None)
        if not any(sim is s for s in sims.values()) or evaluate_fn.args:
            return real_compiled(state, evaluate_fn, params, optimizer)
        try:
            hash(params)
        except TypeError:
            return real_compiled(state, evaluate_fn, params, optimizer)
        layout = [str(jax.typeof(x)) for x in jax.tree_util.tree_leaves(state)]
        key = (id(sim), evaluate_fn.func.__name__, tuple(sorted(evaluate_fn.keywords.items())),
               params, optimizer, str(jax.tree_util.tree_structure(state)), tuple(layout))
        if key not in programs:
            programs[key] = real_compiled(state, evaluate_fn, params, optimizer)
        return programs[key]

    return {"build_simulator": build_simulator, "compiled_generation": compiled_generation}, sims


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
