"""The default "implicit" integrator of jaxgait.simulation.step against MuJoCo C (float64).

The step solves (M - dt ∂Q/∂q̇) q̈ = qfrc_smooth for the velocity-dependent applied forces Q
(ground contact, joint-limit damping, reserve torques), then q̇ ← q̇ + dt q̈, q ← q + dt q̇.
Three cases, each on the simulator's own MJCF model (``Simulator.mj_model``), every tendon slack
(F_SE = 0 exactly, so no muscle torque) and one step of dt = 1 ms:

* free flight (the body 1 m above the ground, joints inside their ranges, random velocities):
  Q = 0, so the step must be MuJoCo C's own Euler / implicitfast step, Coriolis terms and all;
* joint-limit damping (knees, ankles and a hip beyond their soft limits, moving further out):
  Q = -k (θ - θ_lim) - d θ̇ on those joints is MuJoCo's joint spring (as an applied force) plus
  dof damping d, which MuJoCo's implicitfast integrates implicitly: the steps must agree;
* ground contact (one foot 1.5 mm in the ground, the other just above it): no MuJoCo element
  has the [GH10] contact law, so the reference solves the linearly implicit equation itself,
  with M, the bias forces and the site Jacobians from MuJoCo C and ∂Q/∂q̇ by central
  differences of Q(q̇) = Jᵀ F(p, J q̇).

Each case also checks that the reference tells the schemes apart: the explicit step (q̈ from
mj_forward) differs from the implicit one by more than 1e4 times the tolerance.
"""
from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgait import body, contact
from jaxgait.simulation import PAPER_S, _implicit_solve, arrow_solve, contact_generalized, gauss_jordan

from _util import initial, simulator, stepper, with_slack_tendons

DT = 1e-3
#: float64 round-off of one step (measured ≤ 1e-14 for the free flight and the limits; the
#: contact case carries the O(h²) error of the central differences, measured 2e-10).
TOL = 1e-9


@pytest.fixture(scope="module")
def kit():
    """(simulator, jitted one step, a template state), float64 (used inside enable_x64)."""
    with jax.enable_x64(True):
        sim = simulator(0.1, DT, float64=True)
        s = np.asarray(PAPER_S, np.float64)
        return sim, stepper(sim, s), initial(sim, s)


def _step(kit, qpos, qvel, anchor_offset=0.0):
    sim, step, state0 = kit
    with jax.enable_x64(True):
        state = with_slack_tendons(sim, state0, qpos, qvel, anchor_offset=anchor_offset)
        new, _ = step(state)
        assert bool(new.alive)
        return np.asarray(new.qpos), np.asarray(new.qvel), state


def _mj(sim, qpos, qvel, integrator, damping=None, applied=None):
    """MuJoCo C: (qacc of mj_forward, qpos and qvel after one mj_step)."""
    m = sim.mj_model
    saved = m.opt.integrator, m.dof_damping.copy()
    try:
        m.opt.integrator = integrator
        m.dof_damping[:] = 0.0 if damping is None else damping
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = qpos, qvel
        if applied is not None:
            d.qfrc_applied[:] = applied
        mujoco.mj_forward(m, d)
        qacc = d.qacc.copy()
        mujoco.mj_step(m, d)
        return qacc, d.qpos.copy(), d.qvel.copy()
    finally:
        m.opt.integrator, m.dof_damping[:] = saved[0], saved[1]


def _limits_deg(jl):
    return (np.array([jl.hip[0], jl.knee[0], jl.ankle[0]] * 2, float),
            np.array([jl.hip[1], jl.knee[1], jl.ankle[1]] * 2, float))


def test_free_flight_equals_mujoco_c(kit):
    sim = kit[0]
    assert sim.mj_model.opt.timestep == DT
    lo, hi = _limits_deg(sim.statics.jl)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = np.zeros(9)
        q[0], q[1], q[2] = rng.uniform(-1, 1), 1.0, rng.uniform(-0.3, 0.3)
        q[3:] = np.deg2rad(rng.uniform(lo + 5, hi - 5))
        v = rng.normal(0.0, 3.0, 9)
        qpos, qvel, _ = _step(kit, q, v)
        for integ in (mujoco.mjtIntegrator.mjINT_EULER, mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
            qacc, q1, v1 = _mj(sim, q, v, integ)
            np.testing.assert_allclose(qvel, v1, rtol=0, atol=TOL * max(1.0, np.abs(v1).max()))
            np.testing.assert_allclose(qpos, q1, rtol=0, atol=TOL)
        # the acceleration is M⁻¹ (gravity + Coriolis), large enough to matter over one step
        np.testing.assert_allclose((qvel - v) / DT, qacc, rtol=0, atol=1e-8 * np.abs(qacc).max())
        assert np.abs(qacc).max() > 10.0


def test_joint_limit_damping_equals_mujoco_implicitfast(kit):
    sim = kit[0]
    jl = sim.statics.jl
    lo, hi = np.deg2rad(_limits_deg(jl))
    q = np.zeros(9)
    q[1], q[2] = 1.0, 0.1
    q[3:] = np.deg2rad([20.0, -6.0, jl.ankle[1] + 5.0, jl.hip[1] + 5.0, 60.0, jl.ankle[0] - 5.0])
    v = np.array([0.3, 0.1, 0.5, 1.0, -2.0, 3.0, 2.0, 0.5, -4.0])
    th, thd = q[3:], v[3:]
    beyond = (th < lo) | (th > hi)
    outward = ((th < lo) & (thd < 0)) | ((th > hi) & (thd > 0))
    assert beyond.sum() == 4 and outward.sum() == 4          # r knee, r ankle, l hip, l ankle
    spring = np.zeros(9)
    spring[3:] = -jl.stiffness * (np.minimum(th - lo, 0.0) + np.maximum(th - hi, 0.0))
    damping = np.zeros(9)
    damping[3:][outward] = jl.damping

    qpos, qvel, _ = _step(kit, q, v)
    qacc, q1, v1 = _mj(sim, q, v, mujoco.mjtIntegrator.mjINT_IMPLICITFAST, damping, spring)
    np.testing.assert_allclose(qvel, v1, rtol=0, atol=TOL * np.abs(v1).max())
    np.testing.assert_allclose(qpos, q1, rtol=0, atol=TOL)
    explicit = v + DT * qacc                                 # damping explicit (mj_forward's q̈)
    assert np.abs(explicit - v1).max() > 1e4 * TOL * np.abs(v1).max()


def test_contact_damping_is_linearly_implicit(kit):
    sim, _, _ = kit
    st = sim.statics
    m = sim.mj_model
    # right foot flat (pitch - hip + knee - ankle = 0) 1.5 mm in the ground, left foot above it
    q = np.array([0.0, 0.0, 0.1, 0.3, 0.4, 0.2, -0.1, 0.1, 0.3])
    with jax.enable_x64(True):
        pts = np.asarray(body.contact_points(st.geom, jnp.asarray(q), st.hip_height))
        q[1] = -pts[:2, 1].min() - 1.5e-3
        pts = np.asarray(body.contact_points(st.geom, jnp.asarray(q), st.hip_height))
    assert np.all(pts[:2, 1] < -1e-3) and np.all(pts[2:, 1] > 5e-3)
    v = np.array([1.2, -0.2, 0.3, 0.5, -0.4, 0.6, -0.3, 0.2, -0.5])
    off = np.array([1e-3, 5e-4, -2e-3, 0.0])                  # sticking: x_0 behind the points
    qpos, qvel, state = _step(kit, q, v, anchor_offset=off)
    anchor = np.asarray(state.anchor)

    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_forward(m, d)
    M = np.zeros((9, 9))
    mujoco.mj_fullM(m, d, M)
    J = np.zeros((4, 2, 9))
    for i, name in enumerate(body.CONTACT_NAMES):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        np.testing.assert_allclose(d.site_xpos[sid][[0, 2]], pts[i], atol=1e-9)  # same geometry
        jp = np.zeros((3, 9))
        mujoco.mj_jacSite(m, d, jp, None, sid)
        J[i] = jp[[0, 2]]

    def Q(qv):
        with jax.enable_x64(True):
            f, _ = contact.contact_forces(jnp.asarray(pts), jnp.asarray(np.einsum("pcq,q->pc", J, qv)),
                                          jnp.asarray(anchor), st.body_weight, st.cp)
        return np.einsum("pcq,pc->q", J, np.asarray(f))

    h = 1e-6
    D = np.stack([(Q(v + h * e) - Q(v - h * e)) / (2 * h) for e in np.eye(9)], axis=-1)
    f = Q(v) - d.qfrc_bias
    assert np.abs(Q(v)).max() > 100.0                        # the ground carries the foot
    v1 = v + DT * np.linalg.solve(M - DT * D, f)
    np.testing.assert_allclose(qvel, v1, rtol=0, atol=TOL * np.abs(v1).max())
    np.testing.assert_allclose(qpos, q + DT * v1, rtol=0, atol=TOL)
    explicit = v + DT * np.linalg.solve(M, f)
    assert np.abs(explicit - v1).max() > 1e4 * TOL * np.abs(v1).max()
    # contact_generalized in both forms (einsums: the CPU's; products and sums: the GPU's), with
    # MuJoCo C's Jacobian and the contact law's own K = dF/dv: J^T F is Q(v), and J^T K J is
    # the central differences of Q above
    with jax.enable_x64(True):
        vel = jnp.asarray(np.einsum("pcq,q->pc", J, v))
        f_c, _, K = contact.contact_forces_and_jacobian(jnp.asarray(pts), vel, jnp.asarray(anchor),
                                                        st.body_weight, st.cp)
        for elementwise in (False, True):
            q_c, D_c = contact_generalized(jnp.asarray(J), K, f_c, elementwise=elementwise)
            np.testing.assert_allclose(np.asarray(q_c), Q(v), rtol=0, atol=1e-10 * np.abs(Q(v)).max())
            np.testing.assert_allclose(np.asarray(D_c), D, rtol=0, atol=1e-6 * np.abs(D).max())
    # SimParams.solver = "gauss" (Gauss-Jordan without pivoting) on this step's own matrix
    # M - dt D (MuJoCo C's M, D by central differences): LU's solution to float64 round-off,
    # and the step's solve dispatches to it
    with jax.enable_x64(True):
        A = jnp.asarray(M - DT * D)
        x = np.asarray(gauss_jordan(A, jnp.asarray(f)))
        np.testing.assert_allclose(x, np.linalg.solve(M - DT * D, f), rtol=1e-11, atol=0)
        # SimParams.solver = "arrow" (block elimination over the uncoupled legs): the legs' blocks
        # of this step's M and D are exactly zero, and its solution is LU's to round-off
        assert not np.any(M[3:6, 6:9]) and not np.any(M[6:9, 3:6])
        assert not np.any(D[3:6, 6:9]) and not np.any(D[6:9, 3:6])
        np.testing.assert_allclose(np.asarray(arrow_solve(A, jnp.asarray(f))),
                                   np.linalg.solve(M - DT * D, f), rtol=1e-11, atol=0)
        for solver in ("lu", "gauss", "arrow"):
            st_s = SimpleNamespace(dt=DT, sp=SimpleNamespace(solver=solver))
            _, v_s = _implicit_solve(st_s, jnp.asarray(M), jnp.asarray(D), jnp.asarray(f),
                                     jnp.asarray(q), jnp.asarray(v))
            np.testing.assert_allclose(np.asarray(v_s), v1, rtol=0, atol=1e-12 * np.abs(v1).max())


def test_arrow_solve_solves_systems_whose_legs_do_not_couple():
    """arrow_solve against numpy's LU on 9 x 9 systems with zero leg-leg blocks (A[3:6, 6:9] =
    A[6:9, 3:6] = 0) and a positive definite symmetric part, up to a condition number of ~1e5
    (float64): the residual is at round-off. With a leg-leg coupling it is wrong (it ignores
    those blocks), which is why the simulator refuses it for joint-torque controller parts."""
    rng = np.random.default_rng(1)
    mask = np.ones((9, 9)); mask[3:6, 6:9] = mask[6:9, 3:6] = 0.0
    with jax.enable_x64(True):
        for k in range(20):
            B = rng.standard_normal((9, 9)) * mask
            S = B @ B.T * mask + np.diag(np.logspace(0, k * 0.25, 9))   # SPD, arrowhead
            W = rng.standard_normal((9, 9)) * mask
            A = S + 0.3 * (W - W.T)
            b = rng.standard_normal(9)
            x = np.asarray(arrow_solve(jnp.asarray(A), jnp.asarray(b)))
            assert np.linalg.norm(A @ x - b) <= 1e-11 * np.linalg.norm(A) * np.linalg.norm(x), k
            np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=0,
                                       atol=1e-12 * np.linalg.cond(A) * np.abs(x).max())
        A = np.eye(9); A[3, 7] = 0.5                                     # legs coupled
        x = np.asarray(arrow_solve(jnp.asarray(A), jnp.ones(9)))
        assert np.linalg.norm(A @ x - 1.0) > 0.4


def test_gauss_jordan_solves_matrices_with_a_positive_definite_symmetric_part():
    """gauss_jordan (no pivoting) against numpy's LU on 9 x 9 systems A = S + N, S SPD and N
    skew plus a nonsymmetric rank-one part, up to a condition number of ~1e6 (float64): the
    residual ||A x - b|| is at round-off, and a singular leading pivot gives a non-finite x (the
    step's divergence check then freezes the individual) rather than a wrong finite one."""
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for k in range(20):
            Q, _ = np.linalg.qr(rng.standard_normal((9, 9)))
            S = Q @ np.diag(np.logspace(0, k * 0.3, 9)) @ Q.T
            W = rng.standard_normal((9, 9))
            A = S + 0.5 * (W - W.T) + 0.1 * np.outer(rng.standard_normal(9), rng.standard_normal(9))
            b = rng.standard_normal(9)
            x = np.asarray(gauss_jordan(jnp.asarray(A), jnp.asarray(b)))
            x_ref = np.linalg.solve(A, b)
            assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(A) * np.linalg.norm(x), k
            np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-13 * np.linalg.cond(A) * np.abs(x_ref).max())
        A = np.eye(9); A[0, 0] = 0.0                                  # zero first pivot
        assert not np.all(np.isfinite(np.asarray(gauss_jordan(jnp.asarray(A), jnp.ones(9)))))


def test_simulator_refuses_the_arrow_solver_with_joint_torque_parts():
    """solver = "arrow" assumes uncoupled legs; a reserve part's ∂τ/∂q̇ may couple them, so the
    simulator refuses the pair with a one-line message (and takes the arrow solver otherwise)."""
    from jaxgait.controller import ControllerSpec
    from jaxgait.params import SimParams
    from jaxgait.simulation import Simulator

    reserve = ControllerSpec.from_dict({"parts": ["feedforward", "trunk", "reserve"], "genes": ["s"]})
    with pytest.raises(ValueError, match="arrow.*joint-torque"):
        Simulator(sim_params=SimParams(t_final=0.1, solver="arrow"), controller=reserve)
