r"""Convex QP with linear inequality constraints by ADMM (the operator splitting of OSQP).

.. math::

    \min_x \; \tfrac12 x^\top P x + q^\top x \quad \text{s.t.} \quad l \le C x \le u,

* ``P``: (n, n) symmetric positive semidefinite, ``q``: (n,),
* ``C``: (m, n), ``l``, ``u``: (m,), l ≤ u (entries may be ∓inf: a one-sided row). ``C`` is a
  dense array or any pytree operator with ``C @ x``, ``C.T @ y`` and ``C.gram()`` = CᵀC (dense),
  such as :class:`jaxgait.cycle_estimate.BoundsAndRates`, whose products cost O(m).

KKT conditions (necessary and sufficient: the problem is convex). (x, y) is optimal iff

* primal feasibility: l ≤ Cx ≤ u,
* stationarity: P x + q + Cᵀ y = 0,
* complementarity: y_i > 0 only where (Cx)_i = u_i, y_i < 0 only where (Cx)_i = l_i;

:func:`kkt_residual` measures their violation.

Algorithm (Stellato, Banjac, Goulart, Bemporad & Boyd 2020, "OSQP: an operator splitting solver
for quadratic programs", Math. Prog. Comp. 12:637-672, Algorithm 1, with the linear system
solved directly): with z the constrained copy of Cx, the step size ρ > 0, the proximal term σ > 0
and the relaxation α ∈ (0, 2),

1. x̃ = K⁻¹ (σ x - q + Cᵀ(ρ z - y)),  K = P + σ I + ρ CᵀC  (K⁻¹ formed once from a Cholesky
   factor, K ⪰ σ I, and reused);
2. z̃ = C x̃;  x ← α x̃ + (1 - α) x;  ẑ = α z̃ + (1 - α) z;
3. z ← Π_[l, u](ẑ + y / ρ);  y ← y + ρ (ẑ - z).

Stop when r_p = ‖Cx - z‖∞ ≤ ε_abs + ε_rel max(‖Cx‖∞, ‖z‖∞) and
r_d = ‖Px + q + Cᵀy‖∞ ≤ ε_abs + ε_rel max(‖Px‖∞, ‖Cᵀy‖∞, ‖q‖∞), or after ``max_iter`` steps
(rounded up to a multiple of ``check_every``).
The iteration converges for any ρ, σ > 0 on a feasible problem; ρ only sets the speed. A pure
function, ``jax.jit``-compiled, with a warm start (x, y); ``jax.vmap`` it over problems of one
shape.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve


class ADMMInfo(NamedTuple):
    """x (n,), y (m,) the dual, z (m,) = Π(Cx), iterations, r_prim, r_dual (∞-norms)."""

    x: jax.Array
    y: jax.Array
    z: jax.Array
    iterations: jax.Array
    r_prim: jax.Array
    r_dual: jax.Array


def _residuals(P, q, C, x, y, z, eps_abs, eps_rel):
    """(r_p, r_d, converged) of the stopping rule (module docstring)."""
    Cx, Px, Cty = C @ x, P @ x, C.T @ y
    r_p = jnp.max(jnp.abs(Cx - z))
    r_d = jnp.max(jnp.abs(Px + q + Cty))
    tol_p = eps_abs + eps_rel * jnp.maximum(jnp.max(jnp.abs(Cx)), jnp.max(jnp.abs(z)))
    tol_d = eps_abs + eps_rel * jnp.maximum(jnp.maximum(jnp.max(jnp.abs(Px)), jnp.max(jnp.abs(Cty))),
                                            jnp.max(jnp.abs(q)))
    return r_p, r_d, (r_p <= tol_p) & (r_d <= tol_d)


@partial(jax.jit, static_argnames=("max_iter", "check_every"))
def solve(P, q, C, l, u, x0=None, y0=None, *, rho: float = 0.1, sigma: float = 1e-6,
          alpha: float = 1.6, eps_abs: float = 1e-7, eps_rel: float = 1e-7, max_iter: int = 4000,
          check_every: int = 25) -> ADMMInfo:
    """Solve the QP of the module docstring: P (n, n), q (n,), C (m, n), l, u (m,) -> ADMMInfo.

    ``x0`` (n,), ``y0`` (m,): warm start (zeros by default). The residuals are checked every
    ``check_every`` steps (each check costs about one step), so the steps taken are a multiple of
    ``check_every``: ``max_iter`` rounded up to one.
    """
    n, m = q.shape[0], l.shape[0]
    dt = q.dtype
    x = jnp.zeros(n, dt) if x0 is None else jnp.asarray(x0, dt)
    y = jnp.zeros(m, dt) if y0 is None else jnp.asarray(y0, dt)
    z = jnp.clip(C @ x, l, u)
    gram = C.gram() if hasattr(C, "gram") else C.T @ C
    eye = jnp.eye(n, dtype=dt)
    k_inv = cho_solve(cho_factor(P + sigma * eye + rho * gram), eye)

    def step(_, s):
        x, y, z = s
        xt = k_inv @ (sigma * x - q + C.T @ (rho * z - y))
        zh = alpha * (C @ xt) + (1.0 - alpha) * z
        x = alpha * xt + (1.0 - alpha) * x
        z_new = jnp.clip(zh + y / rho, l, u)
        return x, y + rho * (zh - z_new), z_new

    def cond(s):
        it, _, _, _, done = s
        return (it < max_iter) & ~done

    def body(s):
        it, x, y, z, _ = s
        x, y, z = jax.lax.fori_loop(0, check_every, step, (x, y, z))
        return it + check_every, x, y, z, _residuals(P, q, C, x, y, z, eps_abs, eps_rel)[2]

    it, x, y, z, _ = jax.lax.while_loop(cond, body, (jnp.int32(0), x, y, z, jnp.bool_(False)))
    r_p, r_d, _ = _residuals(P, q, C, x, y, z, eps_abs, eps_rel)
    return ADMMInfo(x=x, y=y, z=z, iterations=it, r_prim=r_p, r_dual=r_d)


def kkt_residual(P, q, C, l, u, x, y) -> jax.Array:
    """The largest violation of the KKT conditions of (x, y) (module docstring), in the units of
    the rows: max of the infeasibility of Cx, ‖Px + q + Cᵀy‖∞, and per row the complementarity
    min(y⁺, u - Cx) and min(y⁻, Cx - l)."""
    Cx = C @ x
    infeas = jnp.max(jnp.maximum(jnp.maximum(l - Cx, Cx - u), 0.0))
    stat = jnp.max(jnp.abs(P @ x + q + C.T @ y))
    comp_u = jnp.max(jnp.minimum(jnp.maximum(y, 0.0), jnp.where(jnp.isfinite(u), u - Cx, jnp.inf)))
    comp_l = jnp.max(jnp.minimum(jnp.maximum(-y, 0.0), jnp.where(jnp.isfinite(l), Cx - l, jnp.inf)))
    return jnp.max(jnp.stack([infeas, stat, comp_u, comp_l]))
