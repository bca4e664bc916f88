r"""Bounded least-squares QP of the static-optimization (muscle-activation) stage.

For one leg and one gait frame, with n_j joints and n_m muscles (3 and 9 in jaxgait):

.. math::

    \min_x \; f(x) = \tfrac12 \lVert \tau - A x \rVert^2 + \gamma \lVert x \rVert^2
    \quad \text{s.t.} \quad 0 \le x \le u,

* ``A``: (n_j, n_m), A = Mᵀ(θ) diag(F_max) (N·m per unit of x = F_SE / F_max),
* ``tau``: (n_j,), the joint torques to be produced (N·m),
* ``upper`` = u: (n_m,), u ≥ 0 (``x_upper_bound(l_MTC)``); u_i = 0 pins x_i = 0,
* ``gamma`` = γ ≥ 0, a scalar.

Equivalently, min ½‖[A; √(2γ) I] x − [τ; 0]‖² on the box, the form solved by
``scipy.optimize.lsq_linear``. The Hessian is H = AᵀA + 2γI, the gradient
∇f(x) = g = H x − Aᵀτ = Aᵀ(Ax − τ) + 2γx.

KKT conditions (necessary and sufficient: the problem is convex). x is a minimizer iff
0 ≤ x ≤ u and, for every i,

* g_i = 0            if 0 < x_i < u_i   (free),
* g_i ≥ 0            if x_i = 0 < u_i   (at the lower bound; multiplier λ_i = g_i),
* g_i ≤ 0            if x_i = u_i > 0   (at the upper bound; multiplier μ_i = −g_i),
* anything           if u_i = 0          (pinned),

i.e. x = Π_[0,u](x − g) (projected gradient zero); :func:`kkt_residual` measures its violation.

Algorithm (:func:`_solve_core`): a primal active-set method for box-constrained convex QPs
(the box form of Stark & Parker's BVLS, 1995), exact for small n, with a fixed iteration cap
so that it runs under ``jax.jit`` in a ``lax.while_loop``:

1. Start: solve the subspace problem with every non-pinned variable free and clip the result
   to the box; variables that were clipped are fixed at their bound (a feasible start).
2. Iterate: z = minimizer of f over the free variables, the fixed ones held at their bounds
   (an n×n masked SPD system, solved by an unrolled Cholesky factorisation).
   * If z is feasible, x ← z. If every fixed variable's multiplier has the right sign (within
     a rounding tolerance), x is optimal: stop. Otherwise free the fixed variable with the
     largest predicted decrease g_i² / H_ii.
   * If z is infeasible, step x ← x + α(z − x) with the largest α ∈ [0, 1] that stays in the
     box, and fix the variable that blocks the step at that bound.
   The objective never increases; the method terminates in finitely many steps (at most
   ``max_iter``, default 3 n).

Rank deficiency. A is 3×9, so with γ = 0 the free-set Hessian is singular and the minimizer is
not unique. The subspace systems are solved with a tiny internal Tikhonov shift δ_i (relative
to diag(AᵀA), ~1e-10 in float64 / 1e-5 in float32) followed by two proximal refinement sweeps
z ← z + (H_FF + δ)⁻¹(b_F − H_FF z) with the same factor. The refinement removes the shift's
bias along every direction with curvature ≫ δ (so f is unchanged to rounding), and along the
null space of H_FF it keeps the component of the start (zero): the solver returns, robustly,
the (near) minimum-norm minimizer on its free set. Only the objective is unique; tests compare
objectives.

Differentiation (``jax.custom_jvp``, so both ``jax.jvp`` and ``jax.grad`` work). At the solution
with free set F and fixed set B (x_B at its bounds), stationarity on F reads
(Aᵀ(Ax − τ) + 2γx)_F = 0. Its differential, with the fixed part dx_B = du_B for variables at
their upper bound and 0 at the lower bound, is

    H_FF dx_F = [dAᵀ(τ − Ax) + Aᵀ(dτ − dA x) − 2 dγ x − H dx_B]_F,

solved with the same factorisation. This is the derivative of the solution map wherever strict
complementarity holds (no active bound with a zero multiplier); at degenerate points it is the
one-sided derivative of the active set found by the solver. For pinned variables (u_i = 0) the
derivative w.r.t. u_i is 1 if the variable pushes on the bound (g_i < 0), else 0, the
derivative for u_i increasing from 0.

Usage. :func:`solve` is for ONE problem; map it over frames and legs with ``jax.vmap`` (it is
pure and jit-compatible), or call :func:`solve_batch` (``jit(vmap(...))`` over any leading
batch dims). ``solve`` always checks shapes; it checks values (finite, u ≥ 0, γ ≥ 0) when the
inputs are concrete arrays, and never inside ``jit``/``vmap``/``grad`` (values are then
tracers); use :func:`solve_checked` to force the value checks. dtype follows the inputs
(float32 or float64).
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

__all__ = ["solve", "solve_checked", "solve_batch", "solve_info", "kkt_residual", "objective",
           "SolveInfo"]

# Relative Tikhonov shift of the subspace systems, by dtype (see module docstring).
# δ = ρ max_i (AᵀA)_ii; the Givens-QR factor stays accurate down to ρ ~ eps.
_RHO = {np.dtype(np.float64): 1e-13, np.dtype(np.float32): 1e-7, np.dtype(np.float16): 1e-3,
        np.dtype(jnp.bfloat16): 1e-2}
# Proximal refinement sweeps per subspace solve (each one is a pair of triangular solves).
_N_REFINE = 3
# Multiplier tolerance, in units of eps × (the rounding bound of the gradient).
_TOL_G = 1.0


class SolveInfo(NamedTuple):
    """Diagnostics of one solve: ``x`` (n_m,), ``free`` (n_m,) bool (free set at the solution),
    ``n_iter`` () int32 (active-set iterations), ``converged`` () bool (KKT met before
    ``max_iter``)."""

    x: jnp.ndarray
    free: jnp.ndarray
    n_iter: jnp.ndarray
    converged: jnp.ndarray


# ------------------------------------------------------------------------------------------
# Small dense SPD solves, unrolled over the (static, small) dimension: under vmap they become
# plain vector arithmetic over the batch, much faster on CPU than batched LAPACK calls.
# ------------------------------------------------------------------------------------------

def _cho_solve(cols: list[jnp.ndarray], r: jnp.ndarray) -> jnp.ndarray:
    """Solve L Lᵀ z = r given the columns of L (from :func:`_factor`). Linear in r."""
    n = len(cols)
    y = []
    for j in range(n):  # forward: L y = r
        yj = r[j] / cols[j][j]
        y.append(yj)
        r = r - cols[j] * yj
    y = jnp.stack(y)
    z = jnp.zeros_like(y)
    for j in reversed(range(n)):  # backward: Lᵀ z = y (z_k = 0 for k ≤ j so far)
        z = z.at[j].set((y[j] - jnp.dot(cols[j], z)) / cols[j][j])
    return z


class _Problem(NamedTuple):
    A: jnp.ndarray
    tau: jnp.ndarray
    u: jnp.ndarray
    gamma: jnp.ndarray
    H: jnp.ndarray       # AᵀA + 2γI
    delta: jnp.ndarray   # (n,) internal Tikhonov shift
    pinned: jnp.ndarray  # (n,) bool, u_i == 0


def _setup(A, tau, upper, gamma) -> _Problem:
    n = A.shape[1]
    u = jnp.maximum(upper, 0.0)
    AtA = A.T @ A
    H = AtA + 2.0 * gamma * jnp.eye(n, dtype=A.dtype)
    d = jnp.diagonal(AtA)
    rho = _RHO.get(np.dtype(A.dtype), 1e-5)
    # One uniform shift (δ I keeps the null space of A out of the solution, like γ does),
    # relative to the largest column curvature, plus an absolute floor so that K stays positive
    # definite even for A = 0, γ = 0.
    delta = rho * jnp.max(d) + 1e3 * jnp.finfo(A.dtype).tiny
    return _Problem(A, tau, u, gamma, H, jnp.full((n,), delta), u <= 0.0)


def _grad(p: _Problem, x):
    return p.A.T @ (p.A @ x - p.tau) + 2.0 * p.gamma * x


def _factor(p: _Problem, free):
    """Cholesky factor L (columns) of K = diag(f)(H + δI)diag(f) + diag(1 − f), f = free.

    Computed without forming AᵀA: K's free block is SᵀS for S = [A_F; √(2γ + δ) I], so L = Rᵀ
    with R the triangular factor of a QR of S, built by Givens rotations that fold the n_j rows
    of A_F into R₀ = √(2γ + δ) I (rows of fixed variables stay e_k). The rounding error is then
    that of QR on S (cond(S)), not of Cholesky on the normal matrix (cond(S)²), which matters
    in float32.
    """
    n = p.A.shape[1]
    dtype = p.A.dtype
    c = 2.0 * p.gamma + p.delta[0]
    eye = jnp.eye(n, dtype=dtype)
    d0 = jnp.where(free, jnp.sqrt(c), 1.0)
    rows = [eye[k] * d0[k] for k in range(n)]
    Af = jnp.where(free[None, :], p.A, 0.0)
    for j in range(p.A.shape[0]):
        w = Af[j]
        for k in range(n):
            a, b = rows[k][k], w[k]
            r = jnp.sqrt(a * a + b * b)
            cs, sn = a / r, b / r
            rows[k], w = cs * rows[k] + sn * w, cs * w - sn * rows[k]
    return rows  # row k of R = column k of L = Rᵀ


def _subspace_min(p: _Problem, free, x, cols):
    """Minimizer of f over the free variables with the fixed ones held at x (refined)."""
    def sweep(_, z):
        r = jnp.where(free, -_grad(p, z), 0.0)  # b_F − H_F· z  (= 0 at the subspace minimizer)
        return z + jnp.where(free, _cho_solve(cols, r), 0.0)

    return lax.fori_loop(0, 1 + _N_REFINE, sweep, jnp.where(free, 0.0, x))


def _tol_grad(p: _Problem, x):
    """Rounding bound of the computed gradient, times _TOL_G: smaller multipliers are noise."""
    eps = jnp.finfo(p.A.dtype).eps
    absA = jnp.abs(p.A)
    gscale = absA.T @ (jnp.abs(p.tau) + absA @ jnp.abs(x)) + 2.0 * p.gamma * jnp.abs(x)
    return _TOL_G * eps * gscale


def _solve_core(A, tau, upper, gamma, max_iter: int) -> SolveInfo:
    """Pure, jittable primal active-set solver for ONE problem (see module docstring)."""
    p = _setup(A, tau, upper, gamma)
    n = A.shape[1]
    dtype = A.dtype

    def cond(state):
        x, free, it, done, last = state
        return (~done) & (it < max_iter)

    def body(state):
        x, free, it, done, last = state
        cols = _factor(p, free)
        z = _subspace_min(p, free, x, cols)
        # Any step out of the box is blocked (no tolerance: clipping a free variable would leave
        # x off its subspace minimizer and corrupt the multiplier test below).
        low_viol = free & (z < 0.0)
        up_viol = free & (z > p.u)
        feasible = ~jnp.any(low_viol | up_viol)

        # --- feasible: x = z, check the multipliers of the fixed variables.
        xf = jnp.where(free, jnp.clip(z, 0.0, p.u), x)
        g = _grad(p, xf)
        tol_g = _tol_grad(p, xf)
        at_up = xf >= p.u
        viol = jnp.where(at_up, g, -g)          # > 0: the bound's multiplier has the wrong sign
        viol = jnp.where(free | p.pinned, 0.0, viol)
        bad = viol > tol_g
        optimal = ~jnp.any(bad)
        score = jnp.where(bad, viol * viol / (jnp.diagonal(p.H) + p.delta), -1.0)
        j_add = jnp.argmax(score)
        free_f = jnp.where(optimal, free, free.at[j_add].set(True))

        # --- infeasible: step to the first bound hit, fix the blocking variable there.
        dxz = z - x
        ratio_lo = jnp.where(low_viol, x / jnp.where(low_viol, x - z, 1.0), jnp.inf)
        ratio_up = jnp.where(up_viol, (p.u - x) / jnp.where(up_viol, dxz, 1.0), jnp.inf)
        ratio = jnp.clip(jnp.minimum(ratio_lo, ratio_up), 0.0, 1.0)
        j_blk = jnp.argmin(ratio)
        alpha = ratio[j_blk]
        xi = jnp.where(free, jnp.clip(x + alpha * dxz, 0.0, p.u), x)
        xi = xi.at[j_blk].set(jnp.where(ratio_up[j_blk] <= ratio_lo[j_blk], p.u[j_blk], 0.0))
        free_i = free.at[j_blk].set(False)

        # Anti-cycling: the variable freed last step blocks at once (α = 0). In exact arithmetic
        # it cannot (its multiplier had the wrong sign), so that multiplier was rounding noise:
        # x (the previous subspace minimizer) is optimal to working precision.
        stall = (~feasible) & (j_blk == last) & (alpha <= 0.0)

        x_new = jnp.where(feasible, xf, jnp.where(stall, x, xi))
        free_new = jnp.where(feasible, free_f, free_i)
        done_new = (feasible & optimal) | stall
        last_new = jnp.where(feasible & ~optimal, j_add, -1).astype(jnp.int32)

        # First iteration (it = 0): the feasible start. z is the all-free subspace minimizer;
        # clip it to the box and fix the clipped variables at their bounds.
        first = it == 0
        x_new = jnp.where(first, jnp.where(p.pinned, 0.0, jnp.clip(z, 0.0, p.u)), x_new)
        free_new = jnp.where(first, free & (z > 0.0) & (z < p.u), free_new)
        done_new = done_new & ~first
        last_new = jnp.where(first, -1, last_new)
        return x_new, free_new, it + 1, done_new, last_new

    n = A.shape[1]
    state = (jnp.zeros(n, A.dtype), ~p.pinned, jnp.asarray(0, jnp.int32), jnp.asarray(False),
             jnp.asarray(-1, jnp.int32))
    x, free, it, done, _ = lax.while_loop(cond, body, state)
    return SolveInfo(x, free, it, done)


# ------------------------------------------------------------------------------------------
# Differentiable core
# ------------------------------------------------------------------------------------------

@partial(jax.custom_jvp, nondiff_argnums=(4,))
def _solve_diff(A, tau, upper, gamma, max_iter):
    return _solve_core(A, tau, upper, gamma, max_iter).x


@_solve_diff.defjvp
def _solve_diff_jvp(max_iter, primals, tangents):
    A, tau, upper, gamma = primals
    dA, dtau, du, dgamma = tangents
    info = _solve_core(A, tau, upper, gamma, max_iter)
    x, free = info.x, info.free
    p = _setup(A, tau, upper, gamma)
    g = _grad(p, x)
    # Fixed variables that sit on their upper bound move with it; pinned ones (u = 0) count as
    # "upper" when they push on the bound (g < 0): the derivative for u increasing from 0.
    at_up = (~free) & (x >= p.u) & ((p.u > 0.0) | (g < 0.0))
    dxB = jnp.where(at_up, du, 0.0)
    r = tau - A @ x
    rhs = dA.T @ r + A.T @ (dtau - dA @ x) - 2.0 * dgamma * x - (A.T @ (A @ dxB) + 2.0 * gamma * dxB)
    cols = _factor(p, free)
    # Same refined shifted solve as the primal (H_FF dx_F = rhs_F, min-norm on null(H_FF)).
    rhs = jnp.where(free, rhs, 0.0)

    def sweep(_, dx):
        res = rhs - jnp.where(free, p.H @ dx, 0.0)
        return dx + jnp.where(free, _cho_solve(cols, res), 0.0)

    dx = lax.fori_loop(0, 1 + _N_REFINE, sweep, jnp.zeros_like(x))
    dx = jnp.where(free, dx, dxB)
    return x, dx


@partial(jax.jit, static_argnums=(4,))
def _solve(A, tau, upper, gamma, max_iter):
    """Jitted differentiable core (no checks): one problem, arrays of one float dtype."""
    return _solve_diff(A, tau, upper, gamma, max_iter)


# ------------------------------------------------------------------------------------------
# Public API
# ------------------------------------------------------------------------------------------

def _is_concrete(*xs) -> bool:
    return not any(isinstance(v, jax.core.Tracer) for v in xs)


def _dtype_of(A, tau, upper, gamma):
    dt = jnp.result_type(A, tau, upper, gamma)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return dt


def _check_shapes(A, tau, upper, gamma, batch: tuple = ()):
    nb = len(batch)
    sA, st, su, sg = jnp.shape(A), jnp.shape(tau), jnp.shape(upper), jnp.shape(gamma)
    if len(sA) != nb + 2:
        raise ValueError(f"qp: A must have shape {(*batch, 'n_joints', 'n_muscles')}, got {sA}")
    nj, nm = sA[-2:]
    if nm < 1 or nj < 1:
        raise ValueError(f"qp: A must be non-empty, got shape {sA}")
    if st != (*batch, nj):
        raise ValueError(f"qp: tau must have shape {(*batch, nj)} to match A {sA}, got {st}")
    if su != (*batch, nm):
        raise ValueError(f"qp: upper must have shape {(*batch, nm)} to match A {sA}, got {su}")
    if sg not in ((), batch):
        raise ValueError(f"qp: gamma must be a scalar{' or shape ' + str(batch) if nb else ''}, got shape {sg}")


def _check_values(A, tau, upper, gamma):
    for name, v in (("A", A), ("tau", tau), ("upper", upper), ("gamma", gamma)):
        a = np.asarray(v)
        if not np.all(np.isfinite(a)):
            bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
            raise ValueError(f"qp: {name} contains {bad} non-finite value(s) (NaN or inf)")
    if np.any(np.asarray(upper) < 0):
        raise ValueError(f"qp: upper must be >= 0 (min is {float(np.min(np.asarray(upper)))}); "
                         "use upper = 0 to pin a variable to 0")
    if np.any(np.asarray(gamma) < 0):
        raise ValueError(f"qp: gamma must be >= 0, got {float(np.min(np.asarray(gamma)))}")


def _cast(A, tau, upper, gamma):
    dt = _dtype_of(A, tau, upper, gamma)
    return (jnp.asarray(A, dt), jnp.asarray(tau, dt), jnp.asarray(upper, dt),
            jnp.asarray(gamma, dt))


def solve(A, tau, upper, gamma, *, max_iter: int | None = None) -> jnp.ndarray:
    r"""Solve min_x ½‖τ − A x‖² + γ‖x‖² s.t. 0 ≤ x ≤ u for ONE problem.

    Args:
      A: (n_j, n_m) float array, e.g. Mᵀ(θ) diag(F_max) with n_j = 3, n_m = 9.
      tau: (n_j,) target joint torques.
      upper: (n_m,) upper bounds u ≥ 0; u_i = 0 pins x_i = 0.
      gamma: scalar γ ≥ 0 (Tikhonov weight).
      max_iter: active-set iteration cap (static); default 3 n_m.
    Returns:
      x: (n_m,) minimizer, dtype of the (promoted) inputs. For γ = 0 and rank-deficient A the
      minimizer is not unique; x is then the near minimum-norm one on its free set.

    KKT at the returned x: 0 ≤ x ≤ u, g = Aᵀ(Ax − τ) + 2γx is 0 on free variables, ≥ 0 at
    x_i = 0, ≤ 0 at x_i = u_i (see the module docstring, :func:`kkt_residual`).

    Pure and jit-compatible; vmap it over frames and legs (or use :func:`solve_batch`);
    differentiable w.r.t. A, tau, upper and gamma (implicit differentiation of the KKT system).
    Raises ValueError for wrong shapes (always) and, when the inputs are concrete (not traced),
    for NaN/inf, negative ``upper`` or negative ``gamma``. Under tracing values are not checked:
    u < 0 is then treated as 0 and NaN inputs give NaN output.
    """
    _check_shapes(A, tau, upper, gamma)
    if _is_concrete(A, tau, upper, gamma):
        _check_values(A, tau, upper, gamma)
    A, tau, upper, gamma = _cast(A, tau, upper, gamma)
    return _solve(A, tau, upper, gamma, int(max_iter or 3 * A.shape[-1]))


def solve_checked(A, tau, upper, gamma, *, max_iter: int | None = None) -> jnp.ndarray:
    """:func:`solve` with the value checks forced: must be called outside jit/vmap/grad."""
    if not _is_concrete(A, tau, upper, gamma):
        raise ValueError("qp.solve_checked: inputs are traced; call it outside jit/vmap/grad "
                         "(or use qp.solve)")
    return solve(A, tau, upper, gamma, max_iter=max_iter)


@partial(jax.jit, static_argnums=(4, 5))
def _solve_batch(A, tau, upper, gamma, max_iter, chunk):
    batch = A.shape[:-2]
    nb = int(np.prod(batch, dtype=np.int64))
    args = (A.reshape(nb, *A.shape[-2:]), tau.reshape(nb, -1), upper.reshape(nb, -1),
            jnp.broadcast_to(gamma, batch).reshape(nb))
    if chunk and nb > chunk:
        # vmap within chunks, chunks in sequence: the while_loop of a chunk stops at the chunk's
        # own slowest problem and its working set stays in cache (faster on CPU).
        x = lax.map(lambda a: _solve_diff(*a, max_iter), args, batch_size=chunk)
    else:
        x = jax.vmap(_solve_diff, in_axes=(0, 0, 0, 0, None))(*args, max_iter)
    return x.reshape(*batch, A.shape[-1])


def _default_chunk() -> int | None:
    return 256 if jax.default_backend() == "cpu" else None


def solve_batch(A, tau, upper, gamma, *, max_iter: int | None = None, check: bool = True,
                chunk: int | None | str = "auto") -> jnp.ndarray:
    """``jit(vmap(solve))`` over any leading batch dims (frames, legs, ...).

    Args:
      A: (*B, n_j, n_m); tau: (*B, n_j); upper: (*B, n_m); gamma: scalar or (*B,).
      check: validate values (finite, u ≥ 0, γ ≥ 0) when the inputs are concrete; this reads
        the inputs back to the host, so pass ``check=False`` in throughput-critical loops.
      chunk: problems per vmapped chunk (chunks run in sequence, ``lax.map``); ``None`` = one
        vmap over the whole batch; ``"auto"`` = 256 on CPU, ``None`` on GPU/TPU.
    Returns:
      x: (*B, n_m). Differentiable like :func:`solve`.
    """
    batch = tuple(jnp.shape(A)[:-2])
    _check_shapes(A, tau, upper, gamma, batch)
    if check and _is_concrete(A, tau, upper, gamma):
        _check_values(A, tau, upper, gamma)
    A, tau, upper, gamma = _cast(A, tau, upper, gamma)
    if chunk == "auto":
        chunk = _default_chunk()
    return _solve_batch(A, tau, upper, gamma, int(max_iter or 3 * A.shape[-1]),
                        int(chunk) if chunk else None)


def solve_info(A, tau, upper, gamma, *, max_iter: int | None = None) -> SolveInfo:
    """Like :func:`solve` (one problem, not differentiable) but returns :class:`SolveInfo`
    (x, free set, iteration count, converged flag)."""
    _check_shapes(A, tau, upper, gamma)
    if _is_concrete(A, tau, upper, gamma):
        _check_values(A, tau, upper, gamma)
    A, tau, upper, gamma = _cast(A, tau, upper, gamma)
    return _solve_info_jit(A, tau, upper, gamma, int(max_iter or 3 * A.shape[-1]))


_solve_info_jit = jax.jit(_solve_core, static_argnums=(4,))


def objective(A, tau, gamma, x) -> jnp.ndarray:
    """f(x) = ½‖τ − A x‖² + γ‖x‖²; works for one problem or batched (leading dims)."""
    r = tau - jnp.einsum("...jm,...m->...j", A, x)
    return 0.5 * jnp.sum(r * r, axis=-1) + jnp.asarray(gamma) * jnp.sum(x * x, axis=-1)


def kkt_residual(A, tau, upper, gamma, x) -> jnp.ndarray:
    r"""Largest KKT violation at x: max(‖x − Π_[0,u](x − ∇f(x))‖_∞, ‖infeasibility‖_∞).

    ∇f(x) = Aᵀ(Ax − τ) + 2γx. The first term (projected-gradient residual) is zero iff x
    satisfies the KKT conditions of the module docstring; on free variables it is |g_i|, on a
    variable at a bound it is the size of the wrong-signed multiplier (capped by the distance to
    the other bound). Infeasibility is max(−x, x − u, 0). Units mix those of g and x, as usual
    for this residual; scale it by ‖Aᵀτ‖_∞ for a relative measure.

    Args: A (..., n_j, n_m), tau (..., n_j), upper (..., n_m), gamma scalar or (...), x (..., n_m).
    Returns: (...) the residual, dtype of the inputs. Jittable and batched over leading dims.
    """
    A, tau, upper, x = (jnp.asarray(v) for v in (A, tau, upper, x))
    gamma = jnp.asarray(gamma)[..., None]
    u = jnp.maximum(upper, 0.0)
    g = jnp.einsum("...jm,...j->...m", A, jnp.einsum("...jm,...m->...j", A, x) - tau) + 2.0 * gamma * x
    pg = x - jnp.clip(x - g, 0.0, u)
    infeas = jnp.maximum(jnp.maximum(-x, x - u), 0.0)
    return jnp.maximum(jnp.max(jnp.abs(pg), axis=-1), jnp.max(infeas, axis=-1))
