"""(μ/μ_W, λ)-CMA-ES over the genome (the scales s, [KJ] §2.4, and any tuned gains), as pure JAX.

After N. Hansen, "The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772 ([H16]; its
Appendix A algorithm summary), with the default strategy parameters of [H16] Table 1, full
covariance matrix and an eigendecomposition ``C = B diag(D²) Bᵀ`` every generation
(``jnp.linalg.eigh``; the genome has 9 to ~60 entries). This is the optimiser SCONE uses for the
same kind of problem (Geijtenbeek 2019, SCONE, JOSS 4(38):1421), where λ = 4 + ⌊3 ln n⌋ and
μ = ⌊λ/2⌋, as here.

The surface is that of :mod:`jaxgait.ga`: a frozen, hashable :class:`CMAParams` (static
configuration) and a :class:`CMAState` pytree, with :func:`init`, :func:`ask`, :func:`tell`,
:func:`generation_step` (ask -> evaluate -> tell, one jitted function), :func:`run` (one
``lax.scan``), :func:`state_to_arrays` / :func:`state_from_arrays` (exact round trip, for
checkpoints) and :func:`history_row`. It minimises.

Search space and bounds
    The distribution lives in a normalised genotype space ``y`` in which the box
    ``[lo, hi]`` is ``[0, 1]^n``; a genotype is evaluated at the phenotype
    ``x = lo + (hi - lo) * T(y)`` with ``T`` the piecewise linear/quadratic periodic map of pycma's
    ``BoundTransform`` (``cma.transformations.BoxConstraintsLinQuadTransformation``,
    Hansen's reference implementation): ``T`` is the identity on ``[a, 1 - a]``, quadratic on
    ``[-a, a]`` and ``[1 - a, 1 + a]`` (``T(-a) = 0``, ``T(1 + a) = 1``, slope 0 there, C¹
    everywhere), mirrored outside ``[-a, 1 + a]`` with period ``2 (1 + 2a)``; ``a = 0.05`` (pycma's
    margin ``0.05 max(|b|, 1)`` for bounds 0 and 1). Every asked point is therefore inside the
    bounds, the update uses the (unbounded) genotype samples exactly as [H16] does, and an optimum
    on a bound is approached smoothly. The mean is shifted by whole periods back near the box
    (which changes no phenotype), as pycma's ``shift_or_mirror_into_invertible_domain`` does.
    ``σ`` is in units of the box width: with ``σ0 = 0.3`` the box centre ± 2σ0 covers the whole
    box (Hansen's practical hints, cma-es.github.io: the desirable location should not lie far
    outside x0 ± 2σ0 in each coordinate). ``std0`` gives per-coordinate initial standard
    deviations instead (e.g. SCONE's ``max(0.1 |mean|, 0.01)``, :func:`scone_std0`), by a diagonal
    initial ``C`` ([H16] allows any ``C0``; the algorithm is invariant under
    ``(σ, C) -> (σ/√c, c C)``).

Failures
    Non-finite fitness ranks worst; individuals marked ``valid=False`` (e.g. padding) rank worst
    too, and neither kind ever becomes the best nor carries recombination weight (positive weights
    are renormalised over the finite, valid individuals; negative weights of excluded ones are 0).
    A generation with no finite valid fitness leaves the distribution unchanged, as does an update
    that would turn it non-finite.

Every random draw comes from ``state.key`` (raw ``uint32[2]``), so a run is a pure function of
(seed, params, evaluate_fn) and a run resumed from a saved state equals an uninterrupted one.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .ga import _as_key, arrays_to_fields, fields_to_arrays

#: Fitness given to non-finite or invalid individuals for ranking.
WORST = float("inf")
#: Margin ``a`` of the linear/quadratic bound transform in normalised units (pycma margin_width2).
MARGIN = 0.05
#: Largest condition number of C kept (eigenvalues floored at max/1e14; pycma's tolconditioncov).
MAX_COND = 1e14
#: Largest |Δ ln σ| per generation (pycma CMAAdaptSigmaCSA.max_delta_log_sigma).
MAX_DELTA_LOG_SIGMA = 1.0


def default_population(dim: int) -> int:
    """λ = 4 + ⌊3 ln n⌋ ([H16] Table 1)."""
    return 4 + int(math.floor(3.0 * math.log(int(dim))))


def scone_std0(mean) -> tuple:
    """SCONE's initial per-parameter standard deviation ``max(0.1 |mean|, 0.01)`` (x units)."""
    return tuple(float(max(0.1 * abs(float(m)), 0.01)) for m in np.ravel(mean))


@dataclass(frozen=True)
class CMAParams:
    """Static CMA-ES configuration (hashable: a static argument of the jitted functions).

    population: λ (``None``: 4 + ⌊3 ln dim⌋); lo, hi: bounds (scalars or ``dim`` values, x units);
    sigma0: initial step size σ0 in units of ``hi - lo``; mean0: initial mean (x units, ``None``:
    the box centre; :func:`init`'s ``x0`` overrides it); std0: optional per-coordinate initial
    standard deviation (x units) replacing ``sigma0 (hi - lo)``; active: negative recombination
    weights for the covariance update ([H16] Table 1, the default there and in pycma; ``False``
    gives the classic update with positive weights only); dtype: "float32" or "float64"
    (the latter needs jax x64 enabled, e.g. inside ``with jax.enable_x64(True):``).
    """

    population: int | None = None
    lo: tuple = (0.5,) * 9
    hi: tuple = (8.0,) * 9
    dim: int = 9
    sigma0: float = 0.3
    mean0: tuple | None = None
    std0: tuple | None = None
    active: bool = True
    dtype: str = "float32"

    def __post_init__(self):
        def _vec(v, name):
            a = np.asarray(v, dtype=np.float64)
            a = np.broadcast_to(a, (self.dim,)) if a.ndim == 0 else a
            if a.shape != (self.dim,):
                raise ValueError(f"CMAParams.{name} must have {self.dim} elements, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"CMAParams.{name} must be finite")
            return tuple(float(x) for x in a)

        if int(self.dim) < 1:
            raise ValueError(f"CMAParams.dim must be >= 1, got {self.dim}")
        object.__setattr__(self, "dim", int(self.dim))
        object.__setattr__(self, "lo", _vec(self.lo, "lo"))
        object.__setattr__(self, "hi", _vec(self.hi, "hi"))
        bad = [i for i, (a, b) in enumerate(zip(self.lo, self.hi)) if not a < b]
        if bad:
            raise ValueError(f"CMAParams bounds inverted or empty (lo >= hi) at index {bad[0]}")
        lam = default_population(self.dim) if self.population is None else int(self.population)
        if lam < 2:
            raise ValueError(f"CMAParams.population must be >= 2, got {self.population}")
        object.__setattr__(self, "population", lam)
        if not (np.isfinite(self.sigma0) and float(self.sigma0) > 0):
            raise ValueError(f"CMAParams.sigma0 must be > 0, got {self.sigma0}")
        if self.mean0 is not None:
            object.__setattr__(self, "mean0", _vec(self.mean0, "mean0"))
        if self.std0 is not None:
            s = _vec(self.std0, "std0")
            if min(s) <= 0:
                raise ValueError("CMAParams.std0 must be > 0")
            object.__setattr__(self, "std0", s)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"CMAParams.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    @property
    def jdtype(self):
        return jnp.float32 if self.dtype == "float32" else jnp.float64

    @property
    def lo_array(self) -> jnp.ndarray:
        return jnp.asarray(self.lo, dtype=self.jdtype)

    @property
    def hi_array(self) -> jnp.ndarray:
        return jnp.asarray(self.hi, dtype=self.jdtype)


class Strategy(NamedTuple):
    """Default strategy parameters of [H16] Table 1 (host floats / float64 numpy)."""

    weights: np.ndarray     # (λ,) w_i, rank order; Σ positive = 1, negative scaled as in [H16]
    mu: int                 # number of positive weights
    mueff: float            # μ_eff = (Σ w_i⁺)² / Σ (w_i⁺)²
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float            # E||N(0, I)||


@functools.lru_cache(maxsize=None)
def strategy(params: CMAParams) -> Strategy:
    """[H16] Table 1 for n = dim, λ = population (c_μ with pycma 4.x's 1/4 offset)."""
    n, lam = float(params.dim), params.population
    mu = lam // 2
    wp = math.log((lam + 1) / 2.0) - np.log(np.arange(1, lam + 1, dtype=np.float64))   # w'_i
    pos, neg = wp[:mu], wp[mu:]
    mueff = pos.sum() ** 2 / np.sum(pos ** 2)
    neg_nz = neg[neg < 0]
    mueff_neg = neg_nz.sum() ** 2 / np.sum(neg_nz ** 2) if neg_nz.size else 0.0
    alpha_cov = 2.0
    c_sigma = (mueff + 2.0) / (n + mueff + 5.0)
    d_sigma = 1.0 + 2.0 * max(0.0, math.sqrt((mueff - 1.0) / (n + 1.0)) - 1.0) + c_sigma
    c_c = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n)
    c_1 = alpha_cov / ((n + 1.3) ** 2 + mueff)
    c_mu = min(1.0 - c_1, alpha_cov * (0.25 + mueff + 1.0 / mueff - 2.0)
               / ((n + 2.0) ** 2 + alpha_cov * mueff / 2.0))
    w = np.zeros(lam)
    w[:mu] = pos / pos.sum()
    if params.active and neg_nz.size:
        a_mu = 1.0 + c_1 / c_mu
        a_mueff = 1.0 + 2.0 * mueff_neg / (mueff + 2.0)
        a_posdef = (1.0 - c_1 - c_mu) / (n * c_mu)
        w[mu:] = min(a_mu, a_mueff, a_posdef) * neg / (-neg_nz.sum())
    chi_n = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
    return Strategy(w, mu, float(mueff), c_sigma, d_sigma, c_c, c_1, c_mu, chi_n)


# --------------------------------------------------------------------------------------------
# Bound transform (pycma BoxConstraintsLinQuadTransformation on [0, 1])
# --------------------------------------------------------------------------------------------

def bound_transform(y, a: float = MARGIN):
    """T(y) in [0, 1] for genotype y (any shape), periodic with period 2 (1 + 2a)."""
    period = 2.0 * (1.0 + 2.0 * a)
    r = jnp.mod(y + a, period)                 # 0 .. period, 0 at y = -a
    r = jnp.where(r > 1.0 + 2.0 * a, period - r, r)
    u = r - a                                  # in [-a, 1 + a], the invertible domain
    t = jnp.where(u < a, (u + a) ** 2 / (4.0 * a), u)
    t = jnp.where(u > 1.0 - a, 1.0 - (u - 1.0 - a) ** 2 / (4.0 * a), t)
    return jnp.clip(t, 0.0, 1.0)


def bound_transform_inverse(t, a: float = MARGIN):
    """The genotype in [-a, 1 + a] that :func:`bound_transform` maps to t (clipped to [0, 1])."""
    t = jnp.clip(t, 0.0, 1.0)
    y = jnp.where(t < a, -a + jnp.sqrt(4.0 * a * t), t)
    return jnp.where(t > 1.0 - a, 1.0 + a - jnp.sqrt(4.0 * a * (1.0 - t)), y)


def _shift_into_window(m, a: float = MARGIN):
    """Mean moved by whole periods into [-2a - 1/2, 1 + 2a + 1/2] (no phenotype changes)."""
    period = 2.0 * (1.0 + 2.0 * a)
    start = -2.0 * a - 0.5
    out = (m < start) | (m > start + period)
    return jnp.where(out, start + jnp.mod(m - start, period), m)


def to_phenotype(y, params: CMAParams):
    """x = lo + (hi - lo) T(y), clipped to [lo, hi] against rounding; y: (..., D)."""
    lo, hi = params.lo_array, params.hi_array
    return jnp.clip(lo + (hi - lo) * bound_transform(y), lo, hi)


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------

@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CMAState:
    """Everything that changes during a run (a pytree of arrays); n = dim, λ = population.

    Attributes:
      key:          uint32[2] PRNG key (raw, so a checkpoint stores it exactly).
      mean:         (n,) distribution mean m in the normalised genotype space.
      sigma:        () step size σ (units of hi - lo).
      C:            (n, n) covariance matrix.
      B:            (n, n) eigenvectors of C (columns), from the last eigendecomposition.
      D:            (n,) square roots of C's eigenvalues (floored at max / MAX_COND).
      p_sigma:      (n,) conjugate evolution path p_σ.
      p_c:          (n,) evolution path p_c.
      noise:        (λ, n) the z_k ~ N(0, I) of the last ask (genotype y_k = m + σ B D z_k).
      population:   (λ, n) the last population asked for / told (phenotypes, x units).
      fitness:      (λ,) its sanitised fitness (+inf for non-finite or invalid; +inf before told).
      valid:        (λ,) bool, individuals that were ranked.
      best_x:       (n,) best-ever individual (the initial mean's phenotype until a finite fitness).
      best_fitness: () its fitness (+inf until a finite fitness is seen).
      generation:   () int32, number of generations told (g).
      gen_best:     () best fitness of the last told generation (NaN before).
      gen_mean:     () mean finite fitness of the last told generation's valid individuals.
    """

    key: jax.Array
    mean: jax.Array
    sigma: jax.Array
    C: jax.Array
    B: jax.Array
    D: jax.Array
    p_sigma: jax.Array
    p_c: jax.Array
    noise: jax.Array
    population: jax.Array
    fitness: jax.Array
    valid: jax.Array
    best_x: jax.Array
    best_fitness: jax.Array
    generation: jax.Array
    gen_best: jax.Array
    gen_mean: jax.Array


STATE_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CMAState))


def _check_dtype(params: CMAParams) -> None:
    if params.dtype == "float64" and not jax.config.jax_enable_x64:
        raise ValueError("CMAParams.dtype='float64' needs jax x64 enabled "
                         "(e.g. run inside `with jax.enable_x64(True):`)")


def _eig(C):
    """(B, D) of symmetric C = B diag(D²) Bᵀ, eigenvalues floored at max / MAX_COND."""
    e, B = jnp.linalg.eigh(0.5 * (C + C.T))
    e = jnp.maximum(e, jnp.max(e) / MAX_COND)
    return B, jnp.sqrt(e)


def init(key, params: CMAParams, x0=None) -> CMAState:
    """The initial distribution: mean at ``x0`` (or ``params.mean0``, or the box centre; x units,
    clipped to the box), σ = sigma0, C = I (or diagonal from ``params.std0``)."""
    _check_dtype(params)
    n = params.dim
    if x0 is None and params.mean0 is not None:
        x0 = params.mean0
    if x0 is not None:
        x0 = jnp.asarray(x0, params.jdtype)
        if x0.ndim == 2 and x0.shape[0] == 1:
            x0 = x0[0]
        if x0.shape != (n,):
            raise ValueError(f"x0 must have shape ({n},) (one mean), got {x0.shape}")
    return _init(_as_key(key), x0, params)


@functools.partial(jax.jit, static_argnames=("params",))
def _init(key, x0, params: CMAParams) -> CMAState:
    dt = params.jdtype
    lo, hi = params.lo_array, params.hi_array
    n, lam = params.dim, params.population
    if x0 is None:
        m = jnp.full((n,), 0.5, dt)
    else:
        m = bound_transform_inverse((x0 - lo) / (hi - lo)).astype(dt)
    if params.std0 is None:
        C = jnp.eye(n, dtype=dt)
    else:
        d = jnp.asarray(params.std0, dt) / ((hi - lo) * params.sigma0)
        C = jnp.diag(d ** 2)
    B, D = _eig(C)
    zeros = jnp.zeros((n,), dt)
    return CMAState(
        key=key, mean=m, sigma=jnp.asarray(params.sigma0, dt), C=C, B=B, D=D,
        p_sigma=zeros, p_c=zeros,
        noise=jnp.zeros((lam, n), dt),
        population=jnp.broadcast_to(to_phenotype(m, params), (lam, n)),
        fitness=jnp.full((lam,), WORST, dt),
        valid=jnp.ones((lam,), bool),
        best_x=to_phenotype(m, params),
        best_fitness=jnp.asarray(WORST, dt),
        generation=jnp.asarray(0, jnp.int32),
        gen_best=jnp.asarray(jnp.nan, dt),
        gen_mean=jnp.asarray(jnp.nan, dt),
    )


@functools.partial(jax.jit, static_argnames=("params",))
def ask(state: CMAState, params: CMAParams):
    """λ phenotypes x_k = lo + (hi - lo) T(m + σ B D z_k), z_k ~ N(0, I) ([H16] App. A, sampling);
    returns (pop (λ, n), state with key advanced and z stored for :func:`tell`)."""
    key, sub = jax.random.split(state.key)
    z = jax.random.normal(sub, (params.population, params.dim), params.jdtype)
    y = (z * state.D) @ state.B.T                     # rows y_k = B D z_k
    pop = to_phenotype(state.mean + state.sigma * y, params)
    return pop, dataclasses.replace(state, key=key, noise=z, population=pop)


def sanitize(fitness, valid=None, dtype=jnp.float32):
    """Fitness with non-finite and invalid entries set to +inf."""
    f = jnp.asarray(fitness, dtype)
    ok = jnp.isfinite(f)
    if valid is not None:
        ok = ok & jnp.asarray(valid, bool)
    return jnp.where(ok, f, WORST)


def _update(state: CMAState, f, params: CMAParams):
    """The distribution update of [H16] App. A from sanitised fitness f (λ,)."""
    sp = strategy(params)
    dt = params.jdtype
    n = params.dim
    order = jnp.argsort(f, stable=True)                # best first; +inf (excluded) last
    ok = jnp.isfinite(f)[order]
    w = jnp.asarray(sp.weights, dt)
    w_pos = jnp.where(ok & (w > 0), w, 0.0)
    s_pos = jnp.sum(w_pos)
    w_pos = w_pos / jnp.where(s_pos > 0, s_pos, 1.0)  # renormalised over finite, valid ones
    w_neg = jnp.where(ok & (w < 0), w, 0.0)
    mueff = 1.0 / jnp.maximum(jnp.sum(w_pos ** 2), jnp.finfo(dt).tiny)

    z = state.noise[order]                             # (λ, n)
    y = (z * state.D) @ state.B.T                      # y_{i:λ}
    y_w = w_pos @ y
    cinv_y_w = (w_pos @ z) @ state.B.T                 # C^{-1/2} y_w = B Σ w_i z_i
    mean = state.mean + state.sigma * y_w

    cs, ds, cc, c1, cmu = sp.c_sigma, sp.d_sigma, sp.c_c, sp.c_1, sp.c_mu
    p_sigma = (1.0 - cs) * state.p_sigma + jnp.sqrt(cs * (2.0 - cs) * mueff) * cinv_y_w
    norm_ps = jnp.linalg.norm(p_sigma)
    dlog = jnp.clip((cs / ds) * (norm_ps / sp.chi_n - 1.0), -MAX_DELTA_LOG_SIGMA, MAX_DELTA_LOG_SIGMA)
    sigma = state.sigma * jnp.exp(dlog)
    g1 = (state.generation + 1).astype(dt)
    h_sigma = (norm_ps / jnp.sqrt(1.0 - (1.0 - cs) ** (2.0 * g1))
               < (1.4 + 2.0 / (n + 1.0)) * sp.chi_n).astype(dt)
    p_c = (1.0 - cc) * state.p_c + h_sigma * jnp.sqrt(cc * (2.0 - cc) * mueff) * y_w
    znorm2 = jnp.maximum(jnp.sum(z ** 2, axis=1), jnp.finfo(dt).tiny)   # ||C^{-1/2} y_i||²
    w_circ = w_pos + w_neg * n / znorm2
    delta_h = (1.0 - h_sigma) * cc * (2.0 - cc)
    C = ((1.0 + c1 * delta_h - c1 - cmu * jnp.sum(w_pos + w_neg)) * state.C
         + c1 * jnp.outer(p_c, p_c) + cmu * (y.T * w_circ) @ y)
    C = 0.5 * (C + C.T)
    B, D = _eig(C)
    mean = _shift_into_window(mean)

    new = dict(mean=mean, sigma=sigma, C=C, B=B, D=D, p_sigma=p_sigma, p_c=p_c)
    finite = functools.reduce(jnp.logical_and, [jnp.all(jnp.isfinite(v)) for v in new.values()])
    keep = ~(finite & (s_pos > 0) & (sigma > 0))
    return {k: jnp.where(keep, getattr(state, k), v).astype(dt) for k, v in new.items()}


@functools.partial(jax.jit, static_argnames=("params",))
def tell(state: CMAState, pop, fitness, params: CMAParams, valid=None) -> CMAState:
    """Rank the last asked population by ``fitness`` (λ,), update the distribution, the best-ever
    individual and the statistics. ``pop`` must be what :func:`ask` returned (the update uses the
    stored z_k; ``pop`` gives best_x)."""
    dt = params.jdtype
    lam = params.population
    valid = jnp.ones((lam,), bool) if valid is None else jnp.asarray(valid, bool)
    pop = jnp.asarray(pop, dt)
    f = sanitize(fitness, valid, dt)
    finite = jnp.isfinite(f)
    i = jnp.argmin(f)
    better = f[i] < state.best_fitness                 # +inf never beats anything
    n_fin = jnp.sum(finite)
    mean_f = jnp.where(n_fin > 0, jnp.sum(jnp.where(finite, f, 0.0)) / jnp.maximum(n_fin, 1), jnp.nan)
    return dataclasses.replace(
        state, **_update(state, f, params),
        population=pop, fitness=f, valid=valid,
        best_x=jnp.where(better, pop[i], state.best_x).astype(dt),
        best_fitness=jnp.where(better, f[i], state.best_fitness).astype(dt),
        generation=state.generation + 1,
        gen_best=jnp.where(n_fin > 0, f[i], jnp.nan).astype(dt),
        gen_mean=mean_f.astype(dt),
    )


@functools.partial(jax.jit, static_argnames=("evaluate_fn", "params"))
def generation_step(state: CMAState, evaluate_fn: Callable, params: CMAParams, valid=None) -> CMAState:
    """ask -> evaluate_fn (one batched call, (λ, n) -> (λ,)) -> tell, jit-compiled as one function."""
    pop, state = ask(state, params)
    return tell(state, pop, evaluate_fn(pop), params, valid)


def mean_x(state: CMAState, params: CMAParams) -> jax.Array:
    """The distribution mean as a phenotype (x units), CMA-ES's 'favourite' solution."""
    return to_phenotype(state.mean, params)


def history_row(state: CMAState) -> dict:
    """This generation's statistics (host floats): best, mean, best_ever."""
    return {"best": float(state.gen_best), "mean": float(state.gen_mean),
            "best_ever": float(state.best_fitness)}


@functools.partial(jax.jit, static_argnames=("params", "evaluate_fn", "generations"))
def _scan(state, params, evaluate_fn, generations, valid):
    def body(st, _):
        pop, st = ask(st, params)
        st = tell(st, pop, evaluate_fn(pop), params, valid)
        return st, {"best": st.gen_best, "mean": st.gen_mean, "best_ever": st.best_fitness}

    return jax.lax.scan(body, state, None, length=generations)


def run(key, params: CMAParams, evaluate_fn: Callable, generations: int, x0=None, valid=None,
        state: CMAState | None = None):
    """``generations`` generations as one ``lax.scan`` from ``init(key, params, x0)`` (or from
    ``state``, to continue a run); returns (final state, history of (G,) arrays best / mean /
    best_ever)."""
    if int(generations) < 1:
        raise ValueError(f"generations must be >= 1, got {generations}")
    if state is None:
        state = init(key, params, x0)
    return _scan(state, params, evaluate_fn, int(generations), valid)


# --------------------------------------------------------------------------------------------
# (De)serialisation for checkpoints
# --------------------------------------------------------------------------------------------

def state_to_arrays(state: CMAState) -> dict[str, np.ndarray]:
    """The state as host numpy arrays (exact bits), keyed by field name."""
    return fields_to_arrays(state, STATE_FIELDS)


def state_from_arrays(arrays: dict) -> CMAState:
    """Inverse of :func:`state_to_arrays` (dtypes preserved)."""
    return arrays_to_fields(CMAState, arrays, STATE_FIELDS, "CMA-ES")
