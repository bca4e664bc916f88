"""A small real-coded genetic algorithm over the scale vector s ([KJ] §2.4), as pure JAX functions.

The surface follows evosax / Brax: a frozen, hashable :class:`GAParams` (static configuration)
and a :class:`GAState` pytree (everything that changes), with

* :func:`init`  ``(key, params, x0=None) -> state``  uniform population in the bounds, optionally
  seeded with one or more given vectors (e.g. the paper's s);
* :func:`ask`   ``(state, params) -> (pop, state)``  the population to evaluate next (the initial
  population first, then offspring: elites + tournament selection + crossover + mutation);
* :func:`tell`  ``(state, pop, fitness, params, valid=None) -> state``  stores the evaluated
  population, the best-ever individual and the generation's best / mean cost;
* :func:`generation_step` ``(state, evaluate_fn, params, valid=None) -> state``  ask -> evaluate
  -> tell as one jit-compiled function (``evaluate_fn``: ``(P, D) -> (P,)`` in ONE batched call);
* :func:`run` ``(key, params, evaluate_fn, generations) -> (state, history)``  the whole run as a
  single ``lax.scan`` (no host I/O per generation).

The GA minimises. Non-finite fitness counts as the worst value (+inf) and never becomes the best
or an elite. Individuals marked invalid (``valid=False``, e.g. padding to a multiple of the device
count) are never selected as parents or elites and never become the best, whatever their fitness.

Every random draw comes from ``state.key`` (a raw ``uint32[2]`` key, which a checkpoint stores
exactly), so a run is a pure function of (seed, params, evaluate_fn): the same seed gives the same
history bit for bit, and a run resumed from a saved state equals an uninterrupted one.

Algorithm (generational, elitist):

1. elites: the ``elite`` best valid individuals are copied unchanged;
2. the other ``P - elite`` children each take two parents by tournaments of size ``tournament``
   (candidates drawn among the valid individuals), crossed with probability ``crossover_rate`` by
   SBX (simulated binary crossover, distribution index ``sbx_eta``) or BLX-α (``blx_alpha``);
3. each gene of a child mutates with probability ``mutation_rate`` by a Gaussian step of standard
   deviation ``mutation_sigma * (hi - lo)``; children are clipped to [lo, hi].
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

#: Fitness given to non-finite or invalid individuals for selection.
WORST = float("inf")


@dataclass(frozen=True)
class GAOperators:
    """The GA's operator settings: every field of :class:`GAParams` but the population and the
    genome's box (``lo``, ``hi``, ``dim``). ``elite`` is a count of individuals. The training
    config's search (:class:`jaxgait.config.SearchConfig`) holds these, checked by :meth:`check`."""

    elite: int = 2
    tournament: int = 3
    crossover: str = "sbx"          # "sbx" or "blx"
    crossover_rate: float = 0.9
    sbx_eta: float = 15.0
    blx_alpha: float = 0.5
    mutation_sigma: float = 0.1     # fraction of (hi - lo)
    mutation_rate: float = 0.2      # per gene

    def check(self, population: int, prefix: str = "GAParams") -> None:
        """ValueError (one line, naming ``prefix.FIELD``) for the first setting out of range for
        a population of ``population`` (which must be >= 2)."""
        if int(population) < 2:
            raise ValueError(f"{prefix}.population must be >= 2, got {population}")
        if not 0 <= int(self.elite) < int(population):
            raise ValueError(f"{prefix}.elite must be in [0, population), got {self.elite}")
        if int(self.tournament) < 1:
            raise ValueError(f"{prefix}.tournament must be >= 1, got {self.tournament}")
        if self.crossover not in ("sbx", "blx"):
            raise ValueError(f"{prefix}.crossover must be 'sbx' or 'blx', got {self.crossover!r}")
        for name in ("crossover_rate", "mutation_rate"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise ValueError(f"{prefix}.{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("mutation_sigma", "sbx_eta", "blx_alpha"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{prefix}.{name} must be finite and >= 0, got {v}")

    def operators(self) -> dict:
        """The :class:`GAOperators` fields of self (also of a subclass) by name."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(GAOperators)}


@dataclass(frozen=True, kw_only=True)
class GAParams(GAOperators):
    """Static GA configuration (hashable: it is a static argument of the jitted functions): the
    operator settings (:class:`GAOperators`) plus the population and the genome's box.

    ``lo`` and ``hi`` may be given as scalars or sequences; they are stored as tuples of ``dim``
    floats.
    """

    population: int
    lo: tuple = (0.5,) * 9
    hi: tuple = (8.0,) * 9
    dim: int = 9

    def __post_init__(self):
        def _vec(v, name):
            a = np.broadcast_to(np.asarray(v, dtype=np.float64), (self.dim,)) if np.ndim(v) == 0 \
                else np.asarray(v, dtype=np.float64)
            if a.shape != (self.dim,):
                raise ValueError(f"GAParams.{name} must have {self.dim} elements, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"GAParams.{name} must be finite")
            return tuple(float(x) for x in a)

        object.__setattr__(self, "lo", _vec(self.lo, "lo"))
        object.__setattr__(self, "hi", _vec(self.hi, "hi"))
        bad = [i for i, (a, b) in enumerate(zip(self.lo, self.hi)) if not a < b]
        if bad:
            raise ValueError(f"GAParams bounds inverted or empty (lo >= hi) at index {bad[0]}")
        self.check(self.population)

    @property
    def lo_array(self) -> jnp.ndarray:
        return jnp.asarray(self.lo, dtype=jnp.float32)

    @property
    def hi_array(self) -> jnp.ndarray:
        return jnp.asarray(self.hi, dtype=jnp.float32)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GAState:
    """Everything that changes during a run (a pytree of arrays).

    Attributes:
      key:          uint32[2] PRNG key (raw, so a checkpoint stores it exactly).
      population:   (P, D) the last population asked for (the initial one before the first tell).
      fitness:      (P,) its sanitised fitness (+inf for non-finite or invalid; +inf before told).
      valid:        (P,) bool, individuals that may be selected.
      best_x:       (D,) best-ever individual (bounds midpoint until a finite fitness is seen).
      best_fitness: () its fitness (+inf until a finite fitness is seen).
      generation:   () int32, number of generations told.
      gen_best:     () best fitness of the last told generation (NaN before).
      gen_mean:     () mean finite fitness of the last told generation's valid individuals.
    """

    key: jax.Array
    population: jax.Array
    fitness: jax.Array
    valid: jax.Array
    best_x: jax.Array
    best_fitness: jax.Array
    generation: jax.Array
    gen_best: jax.Array
    gen_mean: jax.Array


STATE_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(GAState))


def _as_key(key) -> jax.Array:
    """Accept an int seed, a raw uint32[2] key or a typed key; return a raw uint32[2] key."""
    if isinstance(key, (int, np.integer)):
        return jax.random.PRNGKey(int(key))
    if jnp.issubdtype(getattr(key, "dtype", np.uint32), jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return jnp.asarray(key).astype(jnp.uint32)


def init(key, params: GAParams, x0=None) -> GAState:
    """A population uniform in [lo, hi]; rows of ``x0`` ((D,) or (k, D)) replace the first ones."""
    key = _as_key(key)
    key, sub = jax.random.split(key)
    lo, hi = params.lo_array, params.hi_array
    pop = jax.random.uniform(sub, (params.population, params.dim), jnp.float32, lo, hi)
    if x0 is not None:
        x0 = jnp.atleast_2d(jnp.asarray(x0, jnp.float32))
        if x0.shape[-1] != params.dim or x0.shape[0] > params.population:
            raise ValueError(f"x0 must be (D,) or (k, D) with k <= population, got {x0.shape}")
        pop = pop.at[: x0.shape[0]].set(jnp.clip(x0, lo, hi))
    P = params.population
    return GAState(
        key=key,
        population=pop,
        fitness=jnp.full((P,), WORST, jnp.float32),
        valid=jnp.ones((P,), bool),
        best_x=0.5 * (lo + hi),
        best_fitness=jnp.asarray(WORST, jnp.float32),
        generation=jnp.asarray(0, jnp.int32),
        gen_best=jnp.asarray(jnp.nan, jnp.float32),
        gen_mean=jnp.asarray(jnp.nan, jnp.float32),
    )


def _tournament(key, fitness, valid, n, k):
    """Indices of ``n`` tournament winners of size ``k``; candidates are drawn among valid ones."""
    order = jnp.argsort(~valid, stable=True)           # valid individuals first
    n_valid = jnp.maximum(jnp.sum(valid), 1)
    cand = order[jax.random.randint(key, (n, k), 0, n_valid)]
    win = jnp.argmin(fitness[cand], axis=1)              # ties: the first candidate
    return cand[jnp.arange(n), win]


def _sbx(key, p1, p2, eta):
    """One child per pair of simulated binary crossover (Deb & Agrawal 1995), gene-wise."""
    ku, ks = jax.random.split(key)
    u = jax.random.uniform(ku, p1.shape, jnp.float32)
    e = 1.0 / (eta + 1.0)
    beta = jnp.where(u <= 0.5, (2.0 * u) ** e, (1.0 / (2.0 * (1.0 - u) + 1e-12)) ** e)
    sign = jnp.where(jax.random.bernoulli(ks, 0.5, p1.shape), 1.0, -1.0)
    return 0.5 * ((p1 + p2) + sign * beta * (p1 - p2))


def _blx(key, p1, p2, alpha):
    """BLX-α (Eshelman & Schaffer 1993): uniform in the parents' interval widened by α each side."""
    g = jax.random.uniform(key, p1.shape, jnp.float32, -alpha, 1.0 + alpha)
    return p1 + g * (p2 - p1)


def _offspring(key, state: GAState, params: GAParams):
    """The next population: elites first, then children; shape (P, D)."""
    P, E = params.population, params.elite
    k_sel1, k_sel2, k_cx, k_do, k_mut, k_mask = jax.random.split(key, 6)
    lo, hi = params.lo_array, params.hi_array
    fit = state.fitness

    order = jnp.lexsort((fit, ~state.valid))             # valid first, then by fitness
    elites = state.population[order[:E]]

    n = P - E
    i1 = _tournament(k_sel1, fit, state.valid, n, params.tournament)
    i2 = _tournament(k_sel2, fit, state.valid, n, params.tournament)
    p1, p2 = state.population[i1], state.population[i2]
    if params.crossover == "sbx":
        child = _sbx(k_cx, p1, p2, params.sbx_eta)
    else:
        child = _blx(k_cx, p1, p2, params.blx_alpha)
    do_cx = jax.random.bernoulli(k_do, params.crossover_rate, (n, 1))
    child = jnp.where(do_cx, child, p1)

    step = params.mutation_sigma * (hi - lo) * jax.random.normal(k_mut, child.shape, jnp.float32)
    mutate = jax.random.bernoulli(k_mask, params.mutation_rate, child.shape)
    child = jnp.clip(jnp.where(mutate, child + step, child), lo, hi)
    return jnp.concatenate([elites, child], axis=0)


@functools.partial(jax.jit, static_argnames=("params",))
def ask(state: GAState, params: GAParams):
    """The population to evaluate next and the state with its key advanced.

    Before the first :func:`tell` this is the initial population; afterwards the offspring of the
    last told one.
    """
    key, sub = jax.random.split(state.key)
    pop = jnp.where(state.generation == 0, state.population, _offspring(sub, state, params))
    return pop, dataclasses.replace(state, key=key)


def sanitize(fitness, valid=None):
    """Fitness as float32 with non-finite and invalid entries set to +inf."""
    f = jnp.asarray(fitness, jnp.float32)
    ok = jnp.isfinite(f)
    if valid is not None:
        ok = ok & jnp.asarray(valid, bool)
    return jnp.where(ok, f, WORST)


@functools.partial(jax.jit, static_argnames=("params",))
def tell(state: GAState, pop, fitness, params: GAParams, valid=None) -> GAState:
    """Store an evaluated population and update the best-ever individual and the statistics."""
    P = params.population
    valid = jnp.ones((P,), bool) if valid is None else jnp.asarray(valid, bool)
    f = sanitize(fitness, valid)
    finite = jnp.isfinite(f)
    i = jnp.argmin(f)
    better = f[i] < state.best_fitness                   # +inf never beats anything
    n_fin = jnp.sum(finite)
    mean = jnp.where(n_fin > 0, jnp.sum(jnp.where(finite, f, 0.0)) / jnp.maximum(n_fin, 1), jnp.nan)
    return dataclasses.replace(
        state,
        population=jnp.asarray(pop, jnp.float32),
        fitness=f,
        valid=valid,
        best_x=jnp.where(better, pop[i], state.best_x).astype(jnp.float32),
        best_fitness=jnp.where(better, f[i], state.best_fitness),
        generation=state.generation + 1,
        gen_best=jnp.where(n_fin > 0, f[i], jnp.nan).astype(jnp.float32),
        gen_mean=mean.astype(jnp.float32),
    )


@functools.partial(jax.jit, static_argnames=("evaluate_fn", "params"))
def generation_step(state: GAState, evaluate_fn: Callable, params: GAParams, valid=None) -> GAState:
    """ask -> evaluate_fn (one batched call, (P, D) -> (P,)) -> tell, jit-compiled as one function.

    ``evaluate_fn`` and ``params`` are static (hashable): pass the same objects each generation
    to reuse the compiled program.
    """
    pop, state = ask(state, params)
    return tell(state, pop, evaluate_fn(pop), params, valid)


def history_row(state: GAState) -> dict:
    """This generation's statistics (host floats): best, mean, best_ever."""
    return {"best": float(state.gen_best), "mean": float(state.gen_mean),
            "best_ever": float(state.best_fitness)}


@functools.partial(jax.jit, static_argnames=("params", "evaluate_fn", "generations"))
def _run(key, x0, params, evaluate_fn, generations, valid):
    state = init(key, params, x0)

    def body(st, _):
        pop, st = ask(st, params)
        st = tell(st, pop, evaluate_fn(pop), params, valid)
        return st, {"best": st.gen_best, "mean": st.gen_mean, "best_ever": st.best_fitness}

    return jax.lax.scan(body, state, None, length=generations)


def run(key, params: GAParams, evaluate_fn: Callable, generations: int, x0=None, valid=None):
    """A whole run as one ``lax.scan``; returns (final state, history of (G,) arrays).

    ``history`` has ``best`` and ``mean`` (per generation, the paper's Fig. 3) and ``best_ever``.
    """
    if int(generations) < 1:
        raise ValueError(f"generations must be >= 1, got {generations}")
    x0 = None if x0 is None else jnp.asarray(x0, jnp.float32)
    return _run(_as_key(key), x0, params, evaluate_fn, int(generations), valid)


# --------------------------------------------------------------------------------------------
# (De)serialisation for checkpoints
# --------------------------------------------------------------------------------------------

def fields_to_arrays(state, fields) -> dict[str, np.ndarray]:
    """A state dataclass's ``fields`` as host numpy arrays (exact bits), keyed by field name."""
    return {name: np.asarray(jax.device_get(getattr(state, name))) for name in fields}


def arrays_to_fields(cls, arrays: dict, fields, label: str):
    """Inverse of :func:`fields_to_arrays` (dtypes preserved); ValueError names a missing field."""
    missing = [n for n in fields if n not in arrays]
    if missing:
        raise ValueError(f"{label} state is missing field {missing[0]!r}")
    return cls(**{n: jnp.asarray(np.asarray(arrays[n])) for n in fields})


def state_to_arrays(state: GAState) -> dict[str, np.ndarray]:
    """The state as host numpy arrays (exact bits), keyed by field name."""
    return fields_to_arrays(state, STATE_FIELDS)


def state_from_arrays(arrays: dict) -> GAState:
    """Inverse of :func:`state_to_arrays` (dtypes preserved)."""
    return arrays_to_fields(GAState, arrays, STATE_FIELDS, "GA")
