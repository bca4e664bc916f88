"""Tests of the ADMM QP solver (jaxgait.admm) and the cycle QP's constraint operator.

Facts checked: on random strictly convex QPs with box and general inequality rows the solution
agrees with scipy's SLSQP and meets the KKT conditions (feasibility, stationarity,
complementarity); a warm start at the solution stops at the first check; the structured
operator C = [I; R_fall; R_rise] of the cycle estimate is the dense matrix of
``rate_rows`` (products, adjoint, Gram matrix).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import LinearConstraint, minimize

from jaxgait import admm, cycle_estimate
from jaxgait.params import ActivationParams


def problem(seed: int, n: int = 8, extra: int = 6):
    """P ≻ 0 (n, n), q, C = [I; G] with a box |x| ≤ 0.3 and one-sided rows G x ≤ b."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(n, n))
    P = G @ G.T / n + 0.01 * np.eye(n)
    q = rng.normal(size=n)
    C = np.vstack([np.eye(n), rng.normal(size=(extra, n))])
    lo = np.concatenate([np.full(n, -0.3), np.full(extra, -np.inf)])
    hi = np.concatenate([np.full(n, 0.3), rng.uniform(0.0, 0.5, extra)])
    return P, q, C, lo, hi


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solution_matches_scipy_and_meets_kkt(seed):
    P, q, C, lo, hi = problem(seed)
    ref = minimize(lambda x: 0.5 * x @ P @ x + q @ x, np.zeros(q.size), jac=lambda x: P @ x + q,
                   constraints=[LinearConstraint(C, lo, hi)], method="SLSQP",
                   options=dict(ftol=1e-12, maxiter=1000))
    assert ref.success
    with jax.enable_x64(True):
        args = [jnp.asarray(v) for v in (P, q, C, lo, hi)]
        r = admm.solve(*args, eps_abs=1e-11, eps_rel=1e-11, max_iter=40000)
        kkt = float(admm.kkt_residual(*args, r.x, r.y))
    x = np.asarray(r.x)
    assert np.any(np.isclose(C @ x, hi, atol=1e-8) | np.isclose(C @ x, lo, atol=1e-8))  # constrained
    np.testing.assert_allclose(x, ref.x, atol=1e-6)
    assert kkt < 1e-8


def test_kkt_residual_measures_complementarity():
    """min ½x² - x s.t. x ≤ 2: (x, y) = (0.5, 0.5) is stationary (x - 1 + y = 0) and feasible
    but y > 0 on an inactive row (2 - x = 1.5): the residual is min(y, 2 - x) = 0.5; at the
    solution (1, 0) it is 0."""
    with jax.enable_x64(True):
        P, q, C = jnp.ones((1, 1)), -jnp.ones(1), jnp.ones((1, 1))
        lo, hi = jnp.full(1, -jnp.inf), jnp.full(1, 2.0)
        assert float(admm.kkt_residual(P, q, C, lo, hi, jnp.full(1, 0.5), jnp.full(1, 0.5))) == \
            pytest.approx(0.5)
        assert float(admm.kkt_residual(P, q, C, lo, hi, jnp.ones(1), jnp.zeros(1))) == 0.0
        r = admm.solve(P, q, C, lo, hi, eps_abs=1e-12, eps_rel=1e-12)
        assert float(r.x[0]) == pytest.approx(1.0, abs=1e-9)


def test_warm_start_at_the_solution_stops_at_the_first_check():
    P, q, C, lo, hi = problem(1)
    with jax.enable_x64(True):
        args = [jnp.asarray(v) for v in (P, q, C, lo, hi)]
        cold = admm.solve(*args, eps_abs=1e-9, eps_rel=1e-9, max_iter=40000)
        warm = admm.solve(*args, x0=cold.x, y0=cold.y, eps_abs=1e-9, eps_rel=1e-9, max_iter=40000)
    assert int(cold.iterations) > 25 and int(warm.iterations) == 25


def test_bounds_and_rates_operator_is_the_dense_matrix():
    ap = ActivationParams()
    T, h = 7, 0.01
    op = cycle_estimate.BoundsAndRates.of(T, h, ap)
    fall, rise = cycle_estimate.rate_rows(T, op.c_fall, op.c_rise)
    dense = np.vstack([np.eye(9 * T), fall, rise])
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=9 * T), rng.normal(size=27 * T)
    with jax.enable_x64(True):
        np.testing.assert_allclose(np.asarray(op @ jnp.asarray(x)), dense @ x, atol=1e-12)
        np.testing.assert_allclose(np.asarray(op.T @ jnp.asarray(y)), dense.T @ y, atol=1e-12)
        cols = jax.vmap(lambda e: op.T @ (op @ e))(jnp.eye(9 * T))        # CᵀC column by column
        np.testing.assert_allclose(np.asarray(op.gram()), np.asarray(cols).T, atol=1e-12)
        np.testing.assert_allclose(np.asarray(op.gram()), dense.T @ dense, atol=1e-12)
    # a rate row is activation dynamics at the segment's end: a_{k+1} = a_k / (1 + β h/τ) is
    # the fastest fall (row = 0), a_{k+1} = (a_k + h/τ) / (1 + h/τ) the fastest rise (row = h/τ)
    a = np.full((T, 9), 0.5)
    a[1] = a[0] / (1.0 + ap.beta * h / ap.tau_act)
    assert (fall @ a.ravel())[:9] == pytest.approx(np.zeros(9), abs=1e-12)
    a[1] = (a[0] + h / ap.tau_act) / (1.0 + h / ap.tau_act)
    assert (rise @ a.ravel())[:9] == pytest.approx(np.full(9, h / ap.tau_act), abs=1e-12)


def test_cycle_qp_is_the_stated_objective_up_to_a_constant():
    """½ aᵀPa + qᵀa of ``cycle_qp`` differs from Σ_k ½‖τ_k - Mᵀ F_max (g a + p)‖² + γ‖g a + p‖²
    + ½ γ_a‖a‖² (written out per frame) by the same constant for any a."""
    from jaxgait.params import muscle_set
    mp, ap = muscle_set("gh10"), ActivationParams()
    T, gamma, effort = 5, 1.0, 0.01
    rng = np.random.default_rng(4)
    M, tau = rng.normal(0, 0.05, (T, 9, 3)), rng.normal(0, 20, (T, 3))
    g, p = rng.uniform(0.2, 1.0, (T, 9)), rng.uniform(0, 0.1, (T, 9))
    P, q, *_ = cycle_estimate.cycle_qp(M, tau, g, p, np.ones((T, 9)), 0.01, mp, ap, gamma, effort)
    f_max = np.asarray(mp.f_max)

    def stated(a):
        x = g * a + p
        return sum(0.5 * np.sum((tau[k] - M[k].T @ (f_max * x[k])) ** 2) + gamma * np.sum(x[k] ** 2)
                   + 0.5 * effort * np.sum(a[k] ** 2) for k in range(T))

    diffs = [stated(a) - (0.5 * a.ravel() @ P @ a.ravel() + q @ a.ravel())
             for a in rng.uniform(0, 1, (3, T, 9))]
    assert np.ptp(diffs) < 1e-8 * abs(diffs[0])
