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

1. Start: minimize f with every non-pinned variable free and clip the result to the box;
   variables that were clipped are fixed at their bound (a feasible start).
2. Iterate: z = minimizer of f over the free set F, the fixed variables B held at their bounds.
   * If z is feasible, x ← z. If every fixed variable's multiplier has the right sign (within
     its rounding error), x is optimal: stop. Otherwise free the fixed variable with the
     largest predicted decrease g_i² / H_ii.
   * If z is infeasible, step x ← x + α(z − x) with the largest α ∈ [0, 1] that stays in the
     box, and fix the variable that blocks the step at that bound.
   * Anti-cycling: if the variable freed in the previous step blocks the next one at α = 0 (its
     multiplier was rounding noise), stop at the previous x.
   The objective never increases; the method ends in finitely many steps (cap ``max_iter``,
   default 3 n, the start included; gait frames take 2-11).

Subspace problem (range-space, exact for m = n_j ≪ n). With τ' = τ − A_B x_B, the minimizer
over x_F is x_F = (A_FᵀA_F + 2γI)⁻¹A_Fᵀτ' = A_Fᵀ(A_F A_Fᵀ + 2γI)⁻¹τ': it lies in range(A_Fᵀ),
at most 3-dimensional. So A_Fᵀ = QR (Gram-Schmidt, twice; a column whose new part is below
4 n eps ‖A_F‖ is dropped: numerical rank deficiency), x_F = Q y, and y solves the 3-unknown
least-squares problem min ‖[Rᵀ; √(2γ) I] y − [τ'; 0]‖, by Givens rotations (the normal
matrix is never formed), refined twice against the residual of the true A. Consequences:

* Rank deficiency / non-uniqueness. A is 3×9: with γ = 0 the minimizer is not unique. The
  solver returns the one in range(A_Fᵀ), i.e. the minimum-norm minimizer on its free set,
  deterministically; nothing is added along null(A_F), where f is flat. Only the objective is
  unique; tests compare objectives. No Tikhonov term changes the problem (a shift of size
  (eps ‖A‖)² only keeps the 3×3 factor invertible when γ = 0 and a column was dropped).
* Accuracy. Rounding errors are those of QR on [Rᵀ; √(2γ) I] (cond(A_F), not its square).
  In float32 the residual τ − Ax is evaluated as if in twice the precision (error-free
  transformations, :func:`_residual`), so the fit is not limited to eps·‖τ‖. Still, float32
  stores x to eps only, which moves g by ~eps ‖A‖²‖x‖: the split of torque among redundant
  muscles (decided by γ‖x‖²) is resolved in float32 only while 2γ ≫ eps_f32 ‖A‖². For the
  gait A (‖A‖² ~ 1e5) float32 activations match float64 to ~1e-7 for γ ≥ 0.1, ~1e-3 at
  γ = 0.01, and single frames differ by up to ~0.1 at γ = 1e-3 (objectives agree to ~1e-6 f(0)
  or better in all cases). Use float64 for small γ when the activations themselves matter.

Differentiation (``jax.custom_jvp``, so both ``jax.jvp`` and ``jax.grad`` work). At the solution
with free set F and fixed set B (x_B at its bounds), stationarity on F reads
(Aᵀ(Ax − τ) + 2γx)_F = 0. Its differential, with the fixed part dx_B = du_B for variables at
their upper bound and 0 at the lower bound, is

    H_FF dx_F = [dAᵀ(τ − Ax) + Aᵀ(dτ − dA x) − 2 dγ x − H dx_B]_F,

solved with the same Q, R: on span(Q) with the 3×3 factor, on its complement by dividing by
2γ (for γ = 0 that part, the direction along which the minimizer is not unique, is set to 0). This is the derivative of the solution map wherever strict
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

# A column of A_Fᵀ whose part orthogonal to the previous ones is below
# _RANK_TOL · n · eps · max‖column‖ is dropped: numerical rank deficiency of the free set.
_RANK_TOL = 4.0
# Sweeps of the subspace solve: _N_REFINE with the plain residual, then one with the accurate
# (float32: compensated) residual. Each sweep is a 3×3 least-squares solve for a correction, with
# the residual of the true A (iterative refinement).
_N_REFINE = 2
# Multiplier tolerance, in units of eps × (the rounding bound of the computed gradient).
_TOL_G = 1.0


class SolveInfo(NamedTuple):
    """Diagnostics of one solve: ``x`` (n_m,), ``free`` (n_m,) bool (free set at the solution),
    ``n_iter`` () int32 (iterations, the start included), ``converged`` () bool (KKT met before
    ``max_iter``)."""

    x: jnp.ndarray
    free: jnp.ndarray
    n_iter: jnp.ndarray
    converged: jnp.ndarray


class _Problem(NamedTuple):
    A: jnp.ndarray       # (m, n)
    tau: jnp.ndarray     # (m,)
    u: jnp.ndarray       # (n,) max(upper, 0)
    gamma: jnp.ndarray   # ()
    pinned: jnp.ndarray  # (n,) bool, u_i == 0


def _setup(A, tau, upper, gamma) -> _Problem:
    u = jnp.maximum(upper, 0.0)
    return _Problem(A, tau, u, gamma, u <= 0.0)


def _compensated(dtype) -> bool:
    return np.dtype(dtype) == np.dtype(np.float32)


def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _two_prod(a, b):
    """p = fl(a b) and e with a b = p + e exactly (Dekker; float32 split 2^12 + 1)."""
    p = a * b
    ca, cb = 4097.0 * a, 4097.0 * b
    ah = ca - (ca - a)
    bh = cb - (cb - b)
    al, bl = a - ah, b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _residual(A, tau, x):
    """r = τ − A x (m,). In float32 it is computed as if in twice the precision (Ogita-Rump-
    Oishi Dot2 with error-free transformations), so that r is accurate even when it is far
    smaller than τ: the torque fit is then no longer limited to eps·‖τ‖, and the γ-term (the
    split of torque among redundant muscles) stays resolved for small γ."""
    if not _compensated(A.dtype):
        return tau - A @ x
    s = tau
    c = jnp.zeros_like(tau)
    for i in range(A.shape[1]):
        pr, e = _two_prod(-A[:, i], x[i])
        s, q = _two_sum(s, pr)
        c = c + (q + e)
    return s + c


def _residual_err(A, tau, x, r):
    """Bound of the rounding error of :func:`_residual` (elementwise, (m,))."""
    eps = jnp.finfo(A.dtype).eps
    big = jnp.abs(tau) + jnp.abs(A) @ jnp.abs(x)
    if not _compensated(A.dtype):
        return eps * big
    return eps * jnp.abs(r) + 4.0 * eps * eps * big


def _grad(p: _Problem, x):
    """∇f(x) = Aᵀ(Ax − τ) + 2γx (with the accurate residual)."""
    return -(p.A.T @ _residual(p.A, p.tau, x)) + 2.0 * p.gamma * x


# ------------------------------------------------------------------------------------------
# Range-space subspace solver. All loops run over the (static, small) sizes m = n_joints and
# n = n_muscles and are unrolled: under vmap they become vector arithmetic over the batch.
# ------------------------------------------------------------------------------------------

class _Basis(NamedTuple):
    Q: jnp.ndarray   # (n, m) orthonormal columns, A_Fᵀ ≈ Q R (rows of fixed variables are 0)
    R: jnp.ndarray   # (m, m) upper triangular
    T: list          # m rows of the upper factor T, TᵀT = R Rᵀ + (2γ + δ) I
    rots: list       # the m·m Givens rotations (cs, sn) that built T
    c: jnp.ndarray   # 2γ
    s: jnp.ndarray   # √(2γ + δ)


def _basis(p: _Problem, free) -> _Basis:
    """QR of A_Fᵀ (classical Gram-Schmidt, twice) and the factor of the reduced problem.

    On the free set, f restricted to x_F = Q y (+ x_B fixed) is ½‖τ' − Rᵀy‖² + γ‖y‖², a least-
    squares problem in m = 3 unknowns, min ‖[Rᵀ; √(2γ) I] y − [τ'; 0]‖; T is the triangular
    factor of its stacked matrix, built by Givens rotations (never forming R Rᵀ). δ, of the size
    (eps ‖A‖)², only keeps T invertible when γ = 0 and a column was dropped.
    """
    A = p.A
    m, n = A.shape
    dt = A.dtype
    eps = jnp.finfo(dt).eps
    B = jnp.where(free[:, None], A.T, 0.0)                         # A_Fᵀ, (n, m)
    bnorm = jnp.sqrt(jnp.max(jnp.sum(B * B, axis=0)))
    thr = _RANK_TOL * n * eps * bnorm
    zero = jnp.zeros((), dt)
    qs, rcols = [], []
    for j in range(m):
        v = B[:, j]
        rc = [zero] * m
        for _ in range(2):
            for i in range(j):
                h = jnp.dot(qs[i], v)
                v = v - h * qs[i]
                rc[i] = rc[i] + h
        nv = jnp.sqrt(jnp.dot(v, v))
        keep = nv > thr
        qs.append(jnp.where(keep, v / jnp.where(keep, nv, 1.0), 0.0))
        rc[j] = jnp.where(keep, nv, 0.0)
        rcols.append(jnp.stack(rc))
    Q = jnp.stack(qs, axis=1)
    R = jnp.stack(rcols, axis=1)                                    # R[i, j] = rcols[j][i]
    c = 2.0 * p.gamma
    delta = (eps * bnorm) ** 2 + 1e3 * jnp.finfo(dt).tiny
    s = jnp.sqrt(c + delta)
    eye = jnp.eye(m, dtype=dt)
    rows = [eye[k] * s for k in range(m)]
    rots = []
    for j in range(m):                                             # fold row j of Rᵀ into T
        w = R[:, j]
        for k in range(m):
            a, b = rows[k][k], w[k]
            r = jnp.sqrt(a * a + b * b)
            cs, sn = a / r, b / r
            rows[k], w = cs * rows[k] + sn * w, cs * w - sn * rows[k]
            rots.append((cs, sn))
    return _Basis(Q, R, rows, rots, c, s)


def _ls_solve(bs: _Basis, t, sv):
    """argmin_y ‖[Rᵀ; s I] y − [t; sv]‖ with the stored rotations (t, sv: (m,))."""
    m = len(bs.T)
    d = [sv[k] for k in range(m)]
    it = iter(bs.rots)
    for j in range(m):
        beta = t[j]
        for k in range(m):
            cs, sn = next(it)
            d[k], beta = cs * d[k] + sn * beta, cs * beta - sn * d[k]
    y = [None] * m
    for k in reversed(range(m)):                                   # T y = d
        acc = d[k]
        for l in range(k + 1, m):
            acc = acc - bs.T[k][l] * y[l]
        y[k] = acc / bs.T[k][k]
    return jnp.stack(y)


def _normal_solve(T: list, r):
    """Solve TᵀT z = r, T upper triangular given by rows. Linear in r."""
    m = len(T)
    w = [None] * m
    for k in range(m):                                             # Tᵀ w = r
        acc = r[k]
        for l in range(k):
            acc = acc - T[l][k] * w[l]
        w[k] = acc / T[k][k]
    z = [None] * m
    for k in reversed(range(m)):                                   # T z = w
        acc = w[k]
        for l in range(k + 1, m):
            acc = acc - T[k][l] * z[l]
        z[k] = acc / T[k][k]
    return jnp.stack(z)


def _subspace_min(p: _Problem, free, x, bs: _Basis):
    """Minimizer of f over the free variables, fixed ones held at x: x_B + Q y (refined).

    Each sweep solves the reduced least-squares problem for a correction of y against the true
    residual τ' − A(Q y) (iterative refinement; it also removes the tiny shift δ). The result
    lies in range(A_Fᵀ) to working precision: along null(A_F), where f has curvature 2γ only,
    nothing is added, so γ = 0 gives the minimum-norm minimizer on the free set.
    """
    xB = jnp.where(free, 0.0, x)

    def sweep(y, accurate: bool):
        z = xB + bs.Q @ y
        r = _residual(p.A, p.tau, z) if accurate else p.tau - p.A @ z
        return y + _ls_solve(bs, r, -(bs.c / bs.s) * y)

    # Plain residuals first, the (float32: compensated) accurate one in the last sweep.
    y = lax.fori_loop(0, _N_REFINE, lambda _, y: sweep(y, False),
                      jnp.zeros(p.A.shape[0], p.A.dtype))
    return xB + bs.Q @ sweep(y, True)


def _hess_solve(p: _Problem, free, bs: _Basis, rhs):
    """v with v_B = 0 and H_FF v_F = rhs_F, H = AᵀA + 2γI (the JVP system).

    H_FF = Q (R Rᵀ + 2γ) Qᵀ + 2γ (I − Q Qᵀ): solved on span(Q) with T (refined), and divided by
    2γ on its complement; for γ = 0 that part is set to zero (pseudo-inverse: the minimizer is
    not unique there).
    """
    rhs = jnp.where(free, rhs, 0.0)
    a = bs.Q.T @ rhs
    perp = rhs - bs.Q @ a

    def sweep(_, eta):
        qe = bs.Q @ eta
        res = a - (bs.Q.T @ (p.A.T @ (p.A @ qe)) + bs.c * eta)
        return eta + _normal_solve(bs.T, res)

    eta = lax.fori_loop(0, 1 + _N_REFINE, sweep, jnp.zeros_like(a))
    c = bs.c
    inv_c = jnp.where(c > 0.0, 1.0 / jnp.where(c > 0.0, c, 1.0), 0.0)
    return jnp.where(free, bs.Q @ eta + perp * inv_c, 0.0)


def _tol_grad(p: _Problem, x, r):
    """Rounding bound of the gradient computed from the residual r = τ − A x, times _TOL_G:
    smaller multipliers are noise."""
    eps = jnp.finfo(p.A.dtype).eps
    absA = jnp.abs(p.A)
    err_r = _residual_err(p.A, p.tau, x, r)
    # Only the evaluation error of g counts here, not the error of x itself (one ulp of x can move
    # g by more): a multiplier that is wrongly signed by that much is still worth a step, and a
    # spurious one is caught by the anti-cycling test of the active-set loop.
    return _TOL_G * (absA.T @ (err_r + eps * jnp.abs(r)) + eps * 2.0 * p.gamma * jnp.abs(x))


def _solve_core(A, tau, upper, gamma, max_iter: int) -> SolveInfo:
    """Pure, jittable primal active-set solver for ONE problem (see module docstring)."""
    p = _setup(A, tau, upper, gamma)
    n = A.shape[1]
    curv = jnp.sum(A * A, axis=0) + 2.0 * gamma + jnp.finfo(A.dtype).tiny   # diag(H)

    def cond(state):
        x, free, it, done, last = state
        return (~done) & (it < max_iter)

    def body(state):
        x, free, it, done, last = state
        z = _subspace_min(p, free, x, _basis(p, free))
        # Any step out of the box is blocked (no tolerance: clipping a free variable would leave
        # x off its subspace minimizer and corrupt the multiplier test below).
        low_viol = free & (z < 0.0)
        up_viol = free & (z > p.u)
        feasible = ~jnp.any(low_viol | up_viol)

        # --- feasible: x = z, check the multipliers of the fixed variables.
        xf = jnp.where(free, jnp.clip(z, 0.0, p.u), x)
        r = _residual(p.A, p.tau, xf)
        g = -(p.A.T @ r) + 2.0 * p.gamma * xf
        tol_g = _tol_grad(p, xf, r)
        at_up = xf >= p.u
        viol = jnp.where(at_up, g, -g)          # > 0: the bound's multiplier has the wrong sign
        viol = jnp.where(free | p.pinned, 0.0, viol)
        bad = viol > tol_g
        optimal = ~jnp.any(bad)
        score = jnp.where(bad, viol * viol / curv, -1.0)   # predicted decrease, one variable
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
    r = _residual(A, tau, x)
    rhs = dA.T @ r + A.T @ (dtau - dA @ x) - 2.0 * dgamma * x - (A.T @ (A @ dxB) + 2.0 * gamma * dxB)
    dx = _hess_solve(p, free, _basis(p, free), rhs)
    return x, jnp.where(free, dx, dxB)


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
      minimizer is not unique; x is then the minimum-norm one on its free set (x_F ∈ range(A_Fᵀ)).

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


def _residual_nd(A, tau, x):
    """:func:`_residual` over any broadcastable leading dims: A (..., m, n), tau (..., m), x (..., n)."""
    dt = _dtype_of(A, tau, x, 0.0)
    A, tau, x = (jnp.asarray(v, dt) for v in (A, tau, x))
    lead = jnp.broadcast_shapes(A.shape[:-2], tau.shape[:-1], x.shape[:-1])
    A = jnp.broadcast_to(A, lead + A.shape[-2:])
    tau = jnp.broadcast_to(tau, lead + tau.shape[-1:])
    x = jnp.broadcast_to(x, lead + x.shape[-1:])
    res = _residual
    for _ in lead:
        res = jax.vmap(res)
    return A, tau, x, res(A, tau, x)


@jax.jit
def objective(A, tau, gamma, x) -> jnp.ndarray:
    """f(x) = ½‖τ − A x‖² + γ‖x‖² (accurate residual in float32); one problem or batched."""
    A, tau, x, r = _residual_nd(A, tau, x)
    return 0.5 * jnp.sum(r * r, axis=-1) + jnp.asarray(gamma, x.dtype) * jnp.sum(x * x, axis=-1)


@jax.jit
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
    A, tau, x, r = _residual_nd(A, tau, x)
    gamma = jnp.asarray(gamma, x.dtype)[..., None]
    u = jnp.maximum(jnp.asarray(upper, x.dtype), 0.0)
    g = -jnp.einsum("...jm,...j->...m", A, r) + 2.0 * gamma * x
    pg = x - jnp.clip(x - g, 0.0, u)
    infeas = jnp.maximum(jnp.maximum(-x, x - u), 0.0)
    return jnp.maximum(jnp.max(jnp.abs(pg), axis=-1), jnp.max(infeas, axis=-1))
