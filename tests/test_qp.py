"""Tests of jaxgait.qp, the bounded least-squares QP of the static-optimization stage.

Reference: scipy.optimize.lsq_linear on the stacked problem
    min ½‖[A; √(2γ) I] x − [τ; 0]‖²,  0 ≤ x ≤ u   (variables with u_i = 0 removed).
trf is run with tol=1e-15 (its default 1e-10 stops ~1e-7 short on rank-deficient stacks). Even
then trf can stop short (by 6e-4 f(0) on one gait frame with γ = 1), so method='bvls' is run too
and the better of the two objectives is the reference f*. Objectives are compared, not solutions (γ = 0 with rank-deficient A has
many minimizers):

    f_ours ≤ f_trf + tol·D   and   |f_ours − f*| ≤ tol·D,   D = max(f*, floor · f(0)),

f(0) = ½‖τ‖² the objective scale. float64: tol 1e-6, floor 1e-6; float32 (inputs rounded to
float32, the reference solved in float64 on the same rounded data): tol 1e-4, floor 1e-2. The
floor makes the test meaningful when f* ≈ 0 (exactly fitted torques), where a pure relative
error is undefined.

x64 is switched on only inside ``jax.enable_x64(True)`` blocks (the context manager restores
the previous setting), so nothing leaks into other test files.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from jaxgait import muscles, qp
from jaxgait.params import MuscleParams

NJ, NM = 3, 9
LO = np.array([-0.4, 0.0, -0.35])
HI = np.array([0.6, 1.2, 0.3])
TOL = {"f64": (1e-6, 1e-6), "f32": (1e-4, 1e-2)}  # (rtol, floor)
N = 48  # one batch size everywhere: the jitted batch solver compiles once per dtype


def x64():
    return jax.enable_x64(True)


# ------------------------------------------------------------------------------------------
# Problem generators (numpy, float64)
# ------------------------------------------------------------------------------------------

def _orth(rng, n):
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return q


def make_problem(rng, kind, dt="f64"):
    """(A, tau, upper) of one category."""
    if kind == "well":
        A = rng.normal(size=(NJ, NM)) * 100.0
    elif kind == "ill":
        # Singular values 300·(1, 10^-k/2, 10^-k): cond 1e6 in float64, 1e2 in float32.
        k = 6 if dt == "f64" else 2
        s = 300.0 * np.array([1.0, 10.0 ** (-k / 2), 10.0 ** (-k)])
        A = _orth(rng, NJ) @ np.diag(s) @ _orth(rng, NM)[:NJ]
    elif kind == "rank":  # rank 2 (a 3×9 A is always rank-deficient in x; this one also in τ)
        A = 100.0 * (rng.normal(size=(NJ, 2)) @ rng.normal(size=(2, NM)))
    elif kind == "gait":
        return gait_problems(1, rng)
    else:
        raise ValueError(kind)
    tau = rng.normal(size=NJ) * 30.0
    u = rng.uniform(0.05, 1.0, size=NM)          # small bounds: often active
    u[rng.uniform(size=NM) < 0.2] = 0.0          # zero bounds: pinned variables
    return A, tau, u


def gait_problems(n, rng):
    """A = Mᵀ(θ) diag(F_max), u = x_upper_bound(l_MTC(θ)) at θ in the walking range."""
    theta = rng.uniform(LO, HI, size=(n, 3))
    with x64():
        th = jnp.asarray(theta)
        M = np.asarray(jax.vmap(muscles.moment_arms)(th))
        u = np.asarray(muscles.x_upper_bound(muscles.mtc_length(th)))
    A = np.swapaxes(M, -1, -2) * np.asarray(MuscleParams().f_max)
    tau = rng.normal(size=(n, 3)) * np.array([40.0, 30.0, 50.0])
    if n == 1:
        return A[0], tau[0], u[0]
    return A, tau, u


def f_obj(A, tau, g, x):
    r = tau - A @ x
    return 0.5 * r @ r + g * x @ x


def scipy_ref(A, tau, u, g):
    """(f_trf, f_best) of the stacked problem, variables with u = 0 removed."""
    keep = u > 0
    k = int(keep.sum())
    if k == 0:
        f = f_obj(A, tau, g, np.zeros(NM))
        return f, f
    As = np.vstack([A[:, keep], np.sqrt(2.0 * g) * np.eye(k)])
    bs = np.concatenate([tau, np.zeros(k)])
    out = []
    for method, kw in (("trf", {"tol": 1e-15}), ("bvls", {})):
        x = np.zeros(NM)
        x[keep] = lsq_linear(As, bs, bounds=(np.zeros(k), u[keep]), method=method, **kw).x
        out.append(f_obj(A, tau, g, x))
    return out[0], min(out)


def solve_many(As, taus, us, gammas, dt):
    dtype = jnp.float64 if dt == "f64" else jnp.float32
    X = qp.solve_batch(jnp.asarray(As, dtype), jnp.asarray(taus, dtype), jnp.asarray(us, dtype),
                       jnp.asarray(gammas, dtype))
    assert X.dtype == dtype
    return np.asarray(X, np.float64)


def check_against_scipy(As, taus, us, gammas, dt):
    rtol, floor = TOL[dt]
    if dt == "f32":  # same rounded data for both solvers
        As, taus, us = (v.astype(np.float32).astype(np.float64) for v in (As, taus, us))
        gammas = np.asarray(gammas, np.float32).astype(np.float64)
    X = solve_many(As, taus, us, gammas, dt)
    worst = 0.0
    for A, tau, u, g, x in zip(As, taus, us, gammas, X):
        assert np.all(x >= 0.0) and np.all(x <= u), "infeasible"
        assert np.all(x[u == 0] == 0.0)
        f_trf, f_best = scipy_ref(A, tau, u, g)
        f = f_obj(A, tau, g, x)
        D = max(f_best, floor * 0.5 * tau @ tau)
        assert f <= f_trf + rtol * D, (f, f_trf, D)
        worst = max(worst, abs(f - f_best) / D)
    assert worst <= rtol, worst
    return X


def batch_of(kind, n, gammas, seed, dt="f64"):
    rng = np.random.default_rng(seed)
    if kind == "gait":
        A, tau, u = gait_problems(n, rng)
    else:
        A, tau, u = (np.stack(v) for v in zip(*(make_problem(rng, kind, dt) for _ in range(n))))
    g = np.resize(np.asarray(gammas, np.float64), n)
    return A, tau, u, g


GAMMAS = [0.0, 1e-8, 1e-3, 1.0]


# ------------------------------------------------------------------------------------------
# Agreement with scipy
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["well", "ill", "rank", "gait"])
def test_matches_scipy_float64(kind):
    with x64():
        A, tau, u, g = batch_of(kind, N, GAMMAS, seed=1)
        check_against_scipy(A, tau, u, g, "f64")


@pytest.mark.parametrize("kind", ["well", "ill", "rank", "gait"])
def test_matches_scipy_float32(kind):
    A, tau, u, g = batch_of(kind, N, GAMMAS, seed=2, dt="f32")
    check_against_scipy(A, tau, u, g, "f32")


def test_rank_deficient_gamma_zero_and_tiny():
    with x64():
        A, tau, u, _ = batch_of("rank", N, [0.0], seed=3)
        for g in (0.0, 1e-8):
            check_against_scipy(A, tau, u, np.full(N, g), "f64")


def test_bounds_zero_and_active():
    with x64():
        A, tau, u, g = batch_of("well", N, [1e-3], seed=4)
        tau = tau * 20.0                 # large torques: many upper bounds active
        u[:, :3] = 0.0                   # three pinned muscles
        X = check_against_scipy(A, tau, u, g, "f64")
        assert np.all(X[:, :3] == 0.0)
        at_upper = np.isclose(X, u) & (u > 0)
        assert at_upper.sum() > 40       # the test does exercise active upper bounds
        # All bounds zero: x = 0.
        x = qp.solve(jnp.asarray(A[0]), jnp.asarray(tau[0]), jnp.zeros(NM), 1e-3)
        assert np.all(np.asarray(x) == 0.0)


# ------------------------------------------------------------------------------------------
# KKT, minimizer selection, edge cases
# ------------------------------------------------------------------------------------------

def _kkt_scale(A, tau, x):
    return np.max(np.abs(A).T @ (np.abs(tau) + np.abs(A) @ np.abs(x)))


@pytest.mark.parametrize("kind", ["well", "ill", "rank", "gait"])
def test_kkt_at_solution(kind):
    with x64():
        A, tau, u, g = batch_of(kind, N, GAMMAS, seed=5)
        X = solve_many(A, tau, u, g, "f64")
        r = np.asarray(qp.kkt_residual(jnp.asarray(A), jnp.asarray(tau), jnp.asarray(u),
                                       jnp.asarray(g), jnp.asarray(X)))
        for i in range(len(X)):
            assert r[i] <= 1e-12 * _kkt_scale(A[i], tau[i], X[i]), (i, r[i])
        # The residual does detect a non-optimal point.
        r0 = np.asarray(qp.kkt_residual(jnp.asarray(A), jnp.asarray(tau), jnp.asarray(u),
                                        jnp.asarray(g), jnp.asarray(0.5 * u)))
        assert np.all(r0 > 1e-6 * np.max(np.abs(np.einsum("njm,nj->nm", A, tau)), -1))


def test_kkt_float32():
    A, tau, u, g = batch_of("gait", N, [1e-3], seed=6)
    X = qp.solve_batch(jnp.asarray(A, jnp.float32), jnp.asarray(tau, jnp.float32),
                       jnp.asarray(u, jnp.float32), jnp.asarray(g, jnp.float32))
    r = np.asarray(qp.kkt_residual(jnp.asarray(A, jnp.float32), jnp.asarray(tau, jnp.float32),
                                   jnp.asarray(u, jnp.float32), jnp.asarray(g, jnp.float32), X))
    scale = np.array([_kkt_scale(A[i], tau[i], np.asarray(X[i], np.float64)) for i in range(N)])
    assert np.all(r <= 1e-5 * scale)


def test_min_norm_minimizer_when_not_unique():
    """γ = 0, rank-deficient system with exact fits inside the box: x = pinv(A) τ."""
    rng = np.random.default_rng(7)
    with x64():
        for _ in range(10):
            A = rng.uniform(10.0, 100.0, size=(NJ, NM))
            x0 = A.T @ rng.uniform(1e-3, 2e-3, size=NJ)   # in range(Aᵀ), > 0: x0 = pinv(A) A x0
            tau = A @ x0
            u = np.full(NM, 2.0 * x0.max())
            x = np.asarray(qp.solve(jnp.asarray(A), jnp.asarray(tau), jnp.asarray(u), 0.0))
            np.testing.assert_allclose(x, x0, rtol=1e-8, atol=1e-12)


def test_degenerate_inputs():
    with x64():
        z = jnp.zeros((NJ, NM))
        x = qp.solve(z, jnp.ones(NJ), jnp.ones(NM), 0.0)          # A = 0, γ = 0
        assert np.all(np.asarray(x) == 0.0)
        A = jnp.asarray(np.random.default_rng(8).normal(size=(NJ, NM)))
        x = qp.solve(A, jnp.zeros(NJ), jnp.ones(NM), 0.0)          # τ = 0
        assert np.all(np.asarray(x) == 0.0)
        x = qp.solve(A, jnp.ones(NJ), jnp.ones(NM), 1e6)           # huge γ: x ≈ Aᵀτ / 2γ
        np.testing.assert_allclose(np.asarray(x), np.clip(np.asarray(A.T @ jnp.ones(NJ)) / 2e6, 0, 1),
                                   rtol=1e-4, atol=1e-12)


def test_converges_on_gait_frames():
    with x64():
        A, tau, u, _ = batch_of("gait", N, [1e-3], seed=9)
        X = solve_many(A, tau, u, np.full(N, 1e-3), "f64")
        for i in range(N):
            info = qp.solve_info(jnp.asarray(A[i]), jnp.asarray(tau[i]), jnp.asarray(u[i]), 1e-3)
            assert bool(info.converged) and int(info.n_iter) <= 12
            np.testing.assert_allclose(np.asarray(info.x), X[i], rtol=1e-12, atol=1e-15)
            assert np.all(np.asarray(info.free) == ((X[i] > 0) & (X[i] < u[i])))


@pytest.mark.parametrize("gamma", [0.1, 1.0])
def test_float32_activations_close_to_float64(gamma):
    """Same (float32-rounded) data, float32 vs float64 solve: the activations agree.

    Not for small γ: in float32 the split of torque among redundant muscles, decided by γ‖x‖²,
    is resolved only while 2γ is well above eps_f32 ‖A‖² (‖A‖² ~ 1e5 for the gait A); at
    γ = 1e-3 single frames differ by up to ~0.1 (objectives still agree, see the tests above).
    """
    A, tau, u, _ = batch_of("gait", N, [gamma], seed=10)
    A, tau, u = (v.astype(np.float32).astype(np.float64) for v in (A, tau, u))
    g = np.full(N, np.float32(gamma), np.float64)
    X32 = solve_many(A, tau, u, g, "f32")
    with x64():
        X64 = solve_many(A, tau, u, g, "f64")
    assert np.max(np.abs(X32 - X64)) <= 1e-5 * max(1.0, np.max(np.abs(X64)))


# ------------------------------------------------------------------------------------------
# jit, vmap, batch API, dtype
# ------------------------------------------------------------------------------------------

def test_jit_vmap_and_batch_agree():
    with x64():
        A, tau, u, g = batch_of("gait", N, [0.1], seed=11)
        A, tau, u = A.reshape(24, 2, NJ, NM), tau.reshape(24, 2, NJ), u.reshape(24, 2, NM)
        Aj, tj, uj = jnp.asarray(A), jnp.asarray(tau), jnp.asarray(u)
        single = np.stack([[np.asarray(qp.solve(Aj[i, l], tj[i, l], uj[i, l], 0.1))
                            for l in range(2)] for i in range(24)])
        # jit + vmap over frames × legs, in chunks (lax.map path); vmap of the public solve itself
        # is exercised by test_jvp_and_vmap_of_grad.
        bt = qp.solve_batch(Aj, tj, uj, 0.1, chunk=20)
        assert bt.shape == (24, 2, NM)
        np.testing.assert_allclose(np.asarray(bt), single, rtol=1e-12, atol=1e-14)
        assert qp.solve(Aj[0, 0], tj[0, 0], uj[0, 0], 0.1).dtype == jnp.float64
    x = qp.solve(jnp.asarray(A[0, 0], jnp.float32), jnp.asarray(tau[0, 0], jnp.float32),
                 jnp.asarray(u[0, 0], jnp.float32), 0.1)
    assert x.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(x), single[0, 0], rtol=1e-3, atol=1e-5)


# ------------------------------------------------------------------------------------------
# Derivatives (implicit differentiation) vs central finite differences, float64
# ------------------------------------------------------------------------------------------

def _strict_instances(n, seed):
    """Gait-like problems with some upper bounds lowered so that they are active, kept only if
    strictly complementary (the active set survives the finite-difference steps)."""
    rng = np.random.default_rng(seed)
    out = []
    with x64():
        while len(out) < n:
            A, tau, u = gait_problems(1, rng)
            g = 10.0 ** rng.uniform(-3, 0)
            x = np.asarray(qp.solve(jnp.asarray(A), jnp.asarray(tau), jnp.asarray(u), g))
            u = u.copy()
            j = rng.choice(np.flatnonzero(x > 1e-3))
            u[j] = 0.7 * x[j]                      # make one upper bound active
            x = np.asarray(qp.solve(jnp.asarray(A), jnp.asarray(tau), jnp.asarray(u), g))
            gr = A.T @ (A @ x - tau) + 2 * g * x
            free = (x > 1e-6) & (x < u - 1e-6)
            margin_x = np.min(np.minimum(x[free], u[free] - x[free]), initial=np.inf)
            margin_g = np.min(np.abs(gr[~free]), initial=np.inf)
            if margin_x > 1e-4 and margin_g > 1e-2 and (~free).any() and free.sum() >= 2:
                out.append((A, tau, u, g))
    return out


def _fd(fun, v, h):
    v = np.asarray(v, np.float64)
    out = np.zeros_like(v)
    for idx in np.ndindex(v.shape):
        e = np.zeros_like(v)
        e[idx] = h
        out[idx] = (fun(v + e) - fun(v - e)) / (2 * h)
    return out


def test_grad_matches_finite_differences():
    w = np.linspace(-1.0, 1.0, NM)
    for A, tau, u, g in _strict_instances(2, seed=12):
        with x64():
            def L(A_, tau_, u_, g_):
                x = qp.solve(A_, tau_, u_, g_)
                return jnp.dot(jnp.asarray(w), x) + 0.5 * jnp.sum(x * x) * 10.0

            args = tuple(jnp.asarray(v) for v in (A, tau, u, g))
            gA, gt, gu, gg = jax.jit(jax.grad(L, argnums=(0, 1, 2, 3)))(*args)
            Lnp = lambda *a: float(L(*(jnp.asarray(v) for v in a)))
            fd_t = _fd(lambda t: Lnp(A, t, u, g), tau, 1e-4)
            fd_A = _fd(lambda a: Lnp(a, tau, u, g), A, 1e-6)
            fd_u = _fd(lambda b: Lnp(A, tau, b, g), u, 1e-7)
            fd_g = _fd(lambda s: Lnp(A, tau, u, float(s)), np.asarray(g), 1e-7 * max(g, 1e-3))
            for an, fd in ((gt, fd_t), (gA, fd_A), (gu, fd_u), (gg, fd_g)):
                np.testing.assert_allclose(np.asarray(an), fd, rtol=1e-5,
                                           atol=1e-6 * max(1.0, np.max(np.abs(fd))))
            assert np.max(np.abs(np.asarray(gu))) > 0     # the active upper bound matters


def test_jvp_and_vmap_of_grad():
    inst = _strict_instances(2, seed=13)
    with x64():
        A, tau, u = (jnp.asarray(np.stack([i[k] for i in inst])) for k in range(3))
        g = jnp.asarray(np.array([i[3] for i in inst]))
        dtau = jnp.asarray(np.random.default_rng(14).normal(size=tau.shape))
        # forward mode through the batch API vs central differences of single solves
        _, jv = jax.jvp(lambda t: qp.solve_batch(A, t, u, g), (tau,), (dtau,))
        h = 1e-4
        fd = np.stack([(np.asarray(qp.solve(A[i], tau[i] + h * dtau[i], u[i], g[i]))
                        - np.asarray(qp.solve(A[i], tau[i] - h * dtau[i], u[i], g[i]))) / (2 * h)
                       for i in range(2)])
        np.testing.assert_allclose(np.asarray(jv), fd, rtol=1e-5, atol=1e-9)
        # reverse mode, vmapped: per-problem grads agree with forward mode
        gs = jax.vmap(jax.grad(lambda a, t, b, s: jnp.sum(qp.solve(a, t, b, s) ** 2), argnums=1))(A, tau, u, g)
        # d/dτ Σx² = 2 J_τᵀ x, with J_τ from the forward-mode JVPs along unit vectors
        X = np.asarray(jax.jvp(lambda t: qp.solve_batch(A, t, u, g), (tau,), (dtau,))[0])
        J = np.stack([np.asarray(jax.jvp(lambda t: qp.solve_batch(A, t, u, g), (tau,),
                                         (jnp.zeros_like(tau).at[:, k].set(1.0),))[1]) for k in range(NJ)], -1)
        np.testing.assert_allclose(np.asarray(gs), 2 * np.einsum("nm,nmk->nk", X, J),
                                   rtol=1e-8, atol=1e-12)


# ------------------------------------------------------------------------------------------
# Input validation
# ------------------------------------------------------------------------------------------

def test_validation_errors():
    A, tau, u = np.ones((NJ, NM)), np.ones(NJ), np.ones(NM)
    with pytest.raises(ValueError, match="non-finite"):
        qp.solve(np.where(np.eye(NJ, NM) > 0, np.nan, A), tau, u, 1e-3)
    with pytest.raises(ValueError, match="tau contains"):
        qp.solve(A, np.array([1.0, np.inf, 0.0]), u, 1e-3)
    with pytest.raises(ValueError, match="gamma contains"):
        qp.solve(A, tau, u, float("nan"))
    with pytest.raises(ValueError, match="tau must have shape"):
        qp.solve(A, np.ones(4), u, 1e-3)
    with pytest.raises(ValueError, match="upper must have shape"):
        qp.solve(A, tau, np.ones(8), 1e-3)
    with pytest.raises(ValueError, match="A must have shape"):
        qp.solve(np.ones(NM), tau, u, 1e-3)
    with pytest.raises(ValueError, match="gamma must be a scalar"):
        qp.solve(A, tau, u, np.ones(2))
    with pytest.raises(ValueError, match="upper must be >= 0"):
        qp.solve(A, tau, -u, 1e-3)
    with pytest.raises(ValueError, match="gamma must be >= 0"):
        qp.solve(A, tau, u, -1.0)
    with pytest.raises(ValueError, match="tau must have shape"):
        qp.solve_batch(np.ones((5, NJ, NM)), np.ones((4, NJ)), np.ones((5, NM)), 1e-3)
    with pytest.raises(ValueError, match="non-finite"):
        qp.solve_batch(np.full((5, NJ, NM), np.nan), np.ones((5, NJ)), np.ones((5, NM)), 1e-3)
    # Shapes are checked under jit too; values are not (tracers), and solve_checked says so.
    with pytest.raises(ValueError, match="upper must have shape"):
        jax.jit(qp.solve)(A, tau, np.ones(8), 1e-3)
    with pytest.raises(ValueError, match="traced"):
        jax.jit(qp.solve_checked)(A, tau, u, 1e-3)
    x = qp.solve_checked(A, tau, u, 1e-3)
    assert x.shape == (NM,)
    # error messages are one line
    try:
        qp.solve(A, tau, -u, 1e-3)
    except ValueError as e:
        assert "\n" not in str(e)
