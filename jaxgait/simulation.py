"""Forward simulation of the musculoskeletal body in MJX ([KJ] §2.2, §2.4).

State of one individual (:class:`SimState`): the MJX ``Data`` (qpos, qvel of the 9 DOF), the
muscle states a (activation) and l_CE (CE length) of 2 × 9 muscles, the stiction anchors of the
4 contact points, and the bookkeeping of the run (phase offsets, foot-contact flags, heel-strike
counts, min/max trunk height, the barrier integral, alive/fallen/diverged flags, time of fall).

One step of length dt (a pure function ``(model, state) -> state``):

1. contact points (x, y), their velocities J q̇ and the GRF (:mod:`jaxgait.contact`);
2. per leg: l_MTC(θ), M(θ) = -∂l_MTC/∂θ, F_SE(l_MTC - l_CE), τ = Mᵀ F_SE;
3. the controller's excitation u_d (:mod:`jaxgait.controller`);
4. qfrc_applied = Jᵀ F_GRF + τ_muscle + τ_limits (+ τ_reserve, the reserve-actuator extension),
   then the linearly implicit Euler step (or ``mjx.step``, ``SimParams.integrator``);
5. activation: exact exponential step of ȧ = (u - (β + (1 - β)u) a)/τ_act, a ∈ [δ, 1];
6. CE length: linearly implicit Euler on l̇_CE = g(l_CE) = f_v⁻¹(F_SE / (max(a f_l, ε_a) F_max)),
   l_CE ← l_CE + dt g / (1 - dt ∂g/∂l_CE); the guard ε_a handles a f_l → 0, and the implicit
   step keeps the stiff tendon-CE loop stable at the 1 ms step (docs/simulation.md has the
   dt-halving convergence test that chose dt);
7. events and safety: heel strikes (foot-load rising edge with hysteresis), fall (trunk COM
   below a fraction of its initial height, |pitch| too large, or a joint far out of range) and
   divergence (a non-finite state). A fallen or diverged individual is frozen: its state stops
   changing, so NaN never reaches the rest of the batch.

A rollout is a ``lax.scan`` over steps (an outer scan over recorded frames when a trajectory is
asked for), vmapped over the population and jitted; there is no host sync inside.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import activations, body, contact, muscles
from .control.base import Composite, Env, Tables
from .control.clock import Clock
from .control.initial import offsets as initial_offsets
from .control.paper import THETA_DES, sample_profile
from .controller import ControllerSpec, is_legacy, spec_from_legacy
from .cost import barrier, cost as cost_fn
from .muscles import ce_step, ce_velocity, equilibrium_l_ce  # noqa: F401  (re-exported)
from .params import (DEFAULT_MUSCLES, DRIFT_SCALES, GRAVITY, INITIAL_LOAD_SHARE, PAPER_S,  # noqa: F401
                     STANCE_LOAD_REG_N, ActivationParams, BodyParams, ContactParams, ControllerParams,
                     CostParams, EstimationParams, EventParams, JointLimitParams, MuscleParams,
                     SimParams, muscle_set)
from .sensors import Sensors
from .summary import Summary



@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SimState:
    """The state of one individual (see the module docstring)."""

    qpos: jax.Array        # (9,)
    qvel: jax.Array        # (9,)
    act: jax.Array         # (2, 9) a
    l_ce: jax.Array        # (2, 9) l_CE (m)
    v_ce: jax.Array        # (2, 9) l̇_CE of the last step (m/s)
    anchor: jax.Array      # (4,)  stiction anchors x_0 (m)
    t: jax.Array           # ()    time (s)
    phase0: jax.Array      # (2,)  phase offsets of the legs (the clock's state)
    ctrl: Any              # the controller's own state (a pytree)
    foot_on: jax.Array     # (2,)  bool, foot loaded
    t_off: jax.Array       # (2,)  time at which the foot was last unloaded (s)
    heel_strikes: jax.Array  # (2,) int32
    y_init: jax.Array
    x_init: jax.Array
    y_min: jax.Array
    y_max: jax.Array
    barrier_sum: jax.Array
    tau_sq: jax.Array      # (2,)  ∫ Σ_joints τ² dt of the reserve actuators and of the muscles (N²m²s)
    pen_sum: jax.Array     # (3,)  ∫ dt of: mean a³, Σ_feet GRF excess², Σ (τ_limit/100)²
    z_strike: jax.Array    # (Z,)  stride state at the last right heel strike (Z = 0: drift term off)
    drift: jax.Array       # (2,)  Σ |W Δz|² over the strides counted, and their number
    track: jax.Array       # (4,)  t_HS right, t_HS left (s), ∫ tracking error dt, ∫ EMG-off
                           #       activation dt ((0,): every phase term off; CostParams.lam_track,
                           #       lam_emg); + 54 with lam_emg_burst: per leg and muscle
                           #       (2 x 9 each), ∫ off a dt, ∫ (1 - off) a dt, ∫ off dt; then
                           #       + 20 B with lam_emg_agree: per leg, muscle and phase bin
                           #       ∫ a dt (2 x 9 x B), per leg and bin ∫ dt (2 x B)
    alive: jax.Array       # bool
    fallen: jax.Array      # bool
    diverged: jax.Array    # bool
    fall_time: jax.Array


@dataclass(frozen=True)
class Statics:
    """Everything a step needs besides the state, hashable (static under jit)."""

    geom: body.Geometry
    hip_height: float
    body_weight: float
    stride_time: float
    speed: float
    dt: float
    mp: MuscleParams
    ap: ActivationParams
    cp: ContactParams
    jl: JointLimitParams
    spec: ControllerSpec
    costp: CostParams
    sp: SimParams
    ev: EventParams = EventParams()

    @property
    def controller(self) -> Composite:
        return _build(self.spec)

    @property
    def clock(self):
        return self.spec.clock_obj()

    @property
    def env(self) -> Env:
        return Env(dt=self.dt, body_weight=self.body_weight, stride_time=self.stride_time,
                   speed=self.speed, mp=self.mp, ap=self.ap)


@functools.lru_cache(maxsize=64)
def _build(spec: ControllerSpec) -> Composite:
    return spec.build()


# ------------------------------------------------------------------------------------------
# Pieces of a step
# ------------------------------------------------------------------------------------------

#: The contact Jacobian of the step: ``jax.jacfwd`` of the contact points (True) or the closed
#: form :func:`jaxgait.body.contact_points_and_jacobian` (False; equal to float32 round-off,
#: 3-5 % faster at batch 64 on the CPU, docs/benchmarks.md). jacfwd stays the default: the
#: closed form's 1-ulp differences in J q̇ flip the paper-s regression rollout
#: (tests/test_regression.py, paper_s_quick) across a stick-slip bifurcation.
JACOBIAN_BY_JACFWD = True

#: Seed of the round-off replicas' draws (SimParams.robust_replicas, Simulator.replica_offsets):
#: not params.TEST_REPLICA_SEED (``evaluate --replicas``), so that the test draws other copies
#: than the search saw.
REPLICA_SEED = 1


def _contact_kinematics(st: Statics, qpos, qvel):
    """Contact points (4, 2), their velocities J q̇ (4, 2) and the Jacobian J (4, 2, 9)
    (:data:`JACOBIAN_BY_JACFWD`)."""
    if JACOBIAN_BY_JACFWD:
        fk = lambda q: body.contact_points(st.geom, q, st.hip_height)
        pos, J = fk(qpos), jax.jacfwd(fk)(qpos)
    else:
        pos, J = body.contact_points_and_jacobian(st.geom, qpos, st.hip_height)
    vel = jnp.einsum("pcq,q->pc", J, qvel)
    return pos, vel, J


def _contact_law(st: Statics, pos, vel, anchor):
    """GRF (4, 2), stick weights w (4,) and the per-point blocks K = ∂F/∂v (4, 2, 2) from one
    contact-law evaluation (:func:`jaxgait.contact.contact_forces_and_jacobian`)."""
    return contact.contact_forces_and_jacobian(pos, vel, anchor, st.body_weight, st.cp)


def _leg_muscles(st: Statics, theta, l_ce):
    """F_SE (9,) and τ = Mᵀ F_SE (3,) of one leg."""
    l_mtc = muscles.mtc_length(theta, st.mp)
    f_se = muscles.tendon_force(l_mtc - l_ce, st.mp)
    M = muscles.moment_arms(theta, st.mp)
    return l_mtc, f_se, M.T @ f_se


def _joint_out_of_range(st: Statics, qpos):
    m = np.deg2rad(st.sp.joint_margin_deg)
    lo, hi = (np.deg2rad(x) for x in body.joint_ranges_deg(st.jl))
    q = qpos[3:]
    return jnp.any((q < lo - m) | (q > hi + m))


def _legs(x):
    """(9,) generalized coordinates -> (2, 3) (hip, knee, ankle) of the right and left leg."""
    return jnp.stack([x[jnp.array(d)] for d in body.LEG_DOFS])


def sensors_of(st: Statics, state: SimState, qvel, f_se, load, pos) -> Sensors:
    """The :class:`~jaxgait.sensors.Sensors` of a state (with generalized velocity ``qvel``,
    a separate argument so that the implicit step can differentiate the torque outputs)."""
    qpos = state.qpos
    foot_x = 0.5 * (pos[0::2, 0] + pos[1::2, 0])
    # hip x minus the load-weighted stance-foot x (SIMBICON's d), the feet's mean weighted
    # STANCE_LOAD_REG_N (1 N) beside the loads
    d_stance = qpos[0] - ((load * foot_x).sum() + STANCE_LOAD_REG_N * foot_x.mean()) / \
        (load.sum() + STANCE_LOAD_REG_N)
    return Sensors(theta=_legs(qpos), theta_dot=_legs(qvel), pitch=qpos[2], pitch_rate=qvel[2],
                   f_se=f_se, l_ce=state.l_ce, v_ce=state.v_ce, load=load, contact=state.foot_on,
                   phase=Clock.phase(state.phase0, state.t, st.stride_time),
                   speed_error=qvel[0] - st.speed, d_stance=d_stance, t=state.t)


def _push_force(st: Statics, state: SimState, push=None):
    """(9,) generalized force of a horizontal force on the trunk COM: ``push`` = (3,) (F (N),
    t0 (s), duration (s)), traced (a robust sample's, SimParams.robust_push), or None for
    SimParams.push_*."""
    sp = st.sp
    force, t0, dur = (sp.push_force, sp.push_t0, sp.push_duration) if push is None else push
    on = (state.t >= t0) & (state.t < t0 + dur)
    f = jnp.where(on, force, 0.0)
    # the trunk COM is c_hat above the hip on the trunk axis: x = root_x + c sin(pitch)
    c = st.geom.c_hat
    return jnp.zeros(9, state.qpos.dtype).at[0].set(f).at[2].set(f * c * jnp.cos(state.qpos[2]))


def _torque_parts(ctrl: Composite, ctrl_state):
    """The controller parts with joint-torque outputs (the reserve extension) and their states."""
    keep = [getattr(p, "torque_output", False) for p in ctrl.parts]
    return (Composite(parts=tuple(p for p, k in zip(ctrl.parts, keep) if k)),
            tuple(s for s, k in zip(ctrl_state, keep) if k))


def _implicit_terms(st: Statics, params, tables: Tables, state: SimState, pos, J, f_se, load, grf, K):
    """The velocity-dependent generalized forces Q(q̇) (9,), the controller's joint torques
    (2, 3) among them, and D = ∂Q/∂q̇ (9, 9) at q̇ = state.qvel.

    Q = Jᵀ F(p, J q̇) + τ_limit(q, q̇) + τ_reserve(q̇), so D = Jᵀ K J (K = ∂F/∂v, block diagonal
    over the points) + diag(∂τ_limit/∂q̇) + ∂τ_reserve/∂q̇; only the torque parts of the
    controller (if any) are differentiated by ``jax.jacfwd``.
    """
    qpos, qvel = state.qpos, state.qvel
    q_c, D_c = contact_generalized(J, K, grf)
    q = q_c + body.joint_limit_torques(qpos, qvel, st.jl)
    D = D_c + jnp.diag(body.joint_limit_damping(qpos, qvel, st.jl))
    r = jnp.zeros((2, 3), qpos.dtype)
    parts, sub_states = _torque_parts(st.controller, state.ctrl)
    if parts.parts:
        def tau(qv):
            _, d = parts.step(params, sub_states, sensors_of(st, state, qv, f_se, load, pos), st.env, tables)
            return d.tau, d.tau
        Dr, r = jax.jacfwd(tau, has_aux=True)(qvel)           # (2, 3, 9), (2, 3)
        q = q.at[3:6].add(r[0]).at[6:9].add(r[1])
        D = D.at[3:6].add(Dr[0]).at[6:9].add(Dr[1])
    return q, r, D


#: How :func:`contact_generalized` forms Jᵀ F and Jᵀ K J: None (elementwise products and sums on
#: a GPU, ``jnp.einsum`` elsewhere), True (elementwise everywhere) or False (einsum everywhere).
#: On a GPU XLA lowers the einsums of the (4, 2, 9) Jacobian to small batched matrix products;
#: as products and sums over the points they fuse into one reduction (docs/benchmarks.md, "The
#: solve and Jᵀ K J"). The CPU keeps the einsums: the same numbers to round-off, but
#: not bit for bit, and the CPU's searches are chaotic in the last bits (docs/results.md §0).
ELEMENTWISE_JTKJ = None


def contact_generalized(J, K, grf, elementwise: bool | None = None):
    """The contact's generalized force Jᵀ F (9,) and its velocity derivative Jᵀ K J (9, 9).

    J: (P, 2, 9) the contact points' Jacobians; K: (P, 2, 2) the blocks ∂F_p/∂v_p; grf: (P, 2).
    (Jᵀ F)_i = Σ_p Σ_a J_pai F_pa and (Jᵀ K J)_ij = Σ_p Σ_a Σ_b J_pai K_pab J_pbj, either as
    einsums or (``elementwise``, default :data:`ELEMENTWISE_JTKJ`) as broadcast products
    summed over p and a.
    """
    if elementwise is None:
        elementwise = ELEMENTWISE_JTKJ
    if elementwise is None:
        elementwise = jax.default_backend() == "gpu"
    if not elementwise:
        return jnp.einsum("pcq,pc->q", J, grf), jnp.einsum("pai,pab,pbj->ij", J, K, J)
    KJ = K[:, :, 0, None] * J[:, None, 0, :] + K[:, :, 1, None] * J[:, None, 1, :]   # (P, 2, 9)
    q = jnp.sum(J * grf[:, :, None], axis=(0, 1))
    D = jnp.sum(J[:, :, :, None] * KJ[:, :, None, :], axis=(0, 1))
    return q, D


def _implicit_solve(st: Statics, M, D, qfrc_smooth, qpos, qvel):
    """Linearly implicit Euler in the velocity-dependent forces (like MuJoCo's "implicitfast"
    for its own damping): (M - dt D) q̈ = qfrc_smooth, q̇ ← q̇ + dt q̈, q ← q + dt q̇ (hinge and
    slide joints only: exact)."""
    A = M - st.dt * D
    solve = {"lu": jnp.linalg.solve, "gauss": gauss_jordan, "arrow": arrow_solve}[st.sp.solver]
    qacc = solve(A, qfrc_smooth)
    qvel_new = qvel + st.dt * qacc
    return qpos + st.dt * qvel_new, qvel_new


def gauss_jordan(A, b):
    """x (n,) with A x = b for A (n, n): Gauss–Jordan elimination unrolled over the n columns,
    without pivoting (``SimParams.solver = "gauss"``). Column k: row k ← row k / A_kk, then every
    other row i ← row i − A_ik row k. Only elementwise work on an (n, n + 1) array, which XLA
    fuses into a few kernels where ``jnp.linalg.solve``'s LU is several library calls (the GPU's
    cost at batch 4096, docs/benchmarks.md). Without pivoting it needs nonzero pivots, which a
    matrix with a positive definite symmetric part has (Golub & Van Loan, *Matrix Computations*,
    §4.2): here the SPD mass matrix M plus dt times the contact's and joint limits' damping, whose
    diagonal is dissipative; tests/test_integrator.py checks it against LU on the step's own
    matrices."""
    n = A.shape[-1]
    T = jnp.concatenate([A, b[:, None]], axis=1)
    for k in range(n):
        row = T[k] / T[k, k]
        T = (T - T[:, k:k + 1] * row[None, :]).at[k].set(row)
    return T[:, n]


def _inv3(A):
    """A⁻¹ for A (..., 3, 3) by cofactors, adj(A) / det(A): elementwise arithmetic only."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    adj = jnp.stack([jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e], -1),
                     jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f], -1),
                     jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d], -1)], -2)
    det = a * adj[..., 0, 0] + b * adj[..., 1, 0] + c * adj[..., 2, 0]
    return adj / det[..., None, None]


def arrow_solve(A, b):
    """x (9,) with A x = b for the body's A (9, 9) = M − dt D (``SimParams.solver = "arrow"``),
    using that the two legs do not couple: A_RL = A_LR = 0 for the right leg's joints 3:6 and
    the left's 6:9 (the legs are separate branches of the kinematic tree, so M has no leg–leg
    block, and each foot's contact Jacobian and the joint limits touch the root and their own
    leg only). With the root r = 0:3 and the legs k ∈ {R, L}, block elimination (the Schur
    complement of the legs):

        S = A_rr − Σ_k A_rk A_kk⁻¹ A_kr,   x_r = S⁻¹ (b_r − Σ_k A_rk A_kk⁻¹ b_k),
        x_k = A_kk⁻¹ (b_k − A_kr x_r),

    three 3 × 3 inverses by cofactors (:func:`_inv3`) and small products, no sequential
    elimination steps: on a GPU it fuses into fewer kernels than :func:`gauss_jordan`'s nine
    (docs/benchmarks.md). It needs A_kk and S nonsingular, which a positive definite symmetric
    part gives (the leg blocks and the Schur complement inherit it). A controller part with
    joint-torque outputs may couple the legs through ∂τ/∂q̇, so a config and the simulator
    refuse this solver with one (:meth:`ControllerSpec.check_solver`). tests/test_integrator.py
    checks it against LU."""
    r, legs = slice(0, 3), (slice(3, 6), slice(6, 9))
    Ainv = [_inv3(A[k, k]) for k in legs]
    X = [Ai @ A[k, r] for Ai, k in zip(Ainv, legs)]                  # A_kk⁻¹ A_kr (3, 3)
    y = [Ai @ b[k] for Ai, k in zip(Ainv, legs)]                     # A_kk⁻¹ b_k (3,)
    S = A[r, r] - sum(A[r, k] @ Xk for k, Xk in zip(legs, X))
    x_r = _inv3(S) @ (b[r] - sum(A[r, k] @ yk for k, yk in zip(legs, y)))
    return jnp.concatenate([x_r] + [yk - Xk @ x_r for Xk, yk in zip(X, y)])


def step(st: Statics, mx, data, params: dict, tables: Tables, state: SimState, push=None, rigid=None,
         account: bool = True):
    """One step of one individual; returns (new state, grf (4, 2)) (the MJX data is not carried).

    params: the controller's parameter dict (:meth:`ControllerSpec.param_dict` of the genome).
    push: None (SimParams.push_*) or a traced (3,) (F, t0, duration) of a horizontal push on the
    trunk COM (:func:`_push_force`).
    rigid: None (MJX evaluates M and the bias forces at this state) or (M (9, 9), b (9,)) held
    from the start of a multi-rate body step (:func:`body_step`).
    account: False leaves out :func:`_account` (trunk height, barrier, fall and divergence
    checks, the freeze): the sub-steps of a body step with ``SimParams.bookkeeping = "body"``.
    """
    ctrl = st.controller
    qpos, qvel = state.qpos, state.qvel
    pos, vel, J = _contact_kinematics(st, qpos, qvel)
    grf, w, K = _contact_law(st, pos, vel, state.anchor)
    load = _foot_loads(grf)

    thetas = _legs(qpos)
    l_mtc, f_se, tau_legs = jax.vmap(lambda th, lc: _leg_muscles(st, th, lc))(thetas, state.l_ce)

    sensors = sensors_of(st, state, qvel, f_se, load, pos)
    ctrl_state, drive = ctrl.step(params, state.ctrl, sensors, st.env, tables)
    u = jnp.clip(drive.u, 0.0, 1.0)

    q_ext, tau_res, D = _implicit_terms(st, params, tables, state, pos, J, f_se, load, grf, K)
    tau_lim = body.joint_limit_torques(qpos, qvel, st.jl)
    pen = jnp.stack([jnp.mean(state.act ** 3),
                     jnp.sum(jnp.maximum(load / st.body_weight - st.costp.grf_max_bw, 0.0) ** 2),
                     jnp.sum((tau_lim / st.costp.limit_scale_nm) ** 2)])
    q_mus = jnp.zeros(9, qpos.dtype).at[3:6].set(tau_legs[0]).at[6:9].set(tau_legs[1])
    tau_sq = state.tau_sq + st.dt * jnp.stack([jnp.sum(tau_res ** 2), jnp.sum(tau_legs ** 2)])
    q_push = _push_force(st, state, push) if (push is not None or st.sp.push_force) else 0.0
    qfrc = q_ext + q_mus + q_push
    if st.sp.integrator == "mjx_euler":
        data = _mjx_step(mx, data.replace(qpos=qpos, qvel=qvel, qfrc_applied=qfrc))
        qpos_new, qvel_new = data.qpos, data.qvel
    elif rigid is None:
        M, qfrc_smooth = _mjx_dynamics(mx, data, qpos, qvel, qfrc)
        qpos_new, qvel_new = _implicit_solve(st, M, D, qfrc_smooth, qpos, qvel)
    else:
        M, b = rigid
        qpos_new, qvel_new = _implicit_solve(st, M, D, qfrc - b, qpos, qvel)

    act = muscles.activation_step(state.act, u, st.dt, st.ap)
    l_ce = jax.vmap(lambda l, lm, a: ce_step(l, lm, a, st.dt, st.mp, _unroll(st) != "none"))(state.l_ce, l_mtc, act)
    anchor = contact.update_anchor(pos, vel, state.anchor, w, st.dt, st.cp)

    on, strike, t_off = foot_events(st, state, load)
    phase0 = st.clock.update(state.phase0, state.t, strike, on, st.dt, st.stride_time)

    new = dataclasses.replace(
        state, qpos=qpos_new, qvel=qvel_new, act=act, l_ce=l_ce, v_ce=(l_ce - state.l_ce) / st.dt,
        anchor=anchor, t=state.t + st.dt, phase0=phase0, ctrl=ctrl_state, foot_on=on, t_off=t_off,
        heel_strikes=state.heel_strikes + strike.astype(jnp.int32),
        tau_sq=tau_sq, pen_sum=state.pen_sum + st.dt * pen,
        **_drift_update(st, state, strike[0], qpos_new, qvel_new),
        **_track_update(st, state, strike, thetas, tables),
    )
    return _account(st, state, new, grf, st.dt) if account else (new, grf)


def stride_state(qpos, qvel):
    """z (9,): forward speed ẋ (m/s), trunk pitch θ and its rate θ̇, the six joint angles (rad):
    the state a periodic gait returns to at each heel strike (CostParams.lam_drift)."""
    return jnp.concatenate([qvel[0:1], qpos[2:3], qvel[2:3], qpos[3:9]])


def _drift_update(st: Statics, state: SimState, strike_r, qpos, qvel) -> dict:
    """z_strike, drift after a step: at a right heel strike k (counted from 1) with
    k > drift_skip + 1, drift += (|W (z_k - z_{k-1})|², 1); z_strike = z_k. Nothing (the fields
    unchanged, Z = 0) when the drift term is off."""
    if not st.costp.lam_drift:
        return {}
    z = stride_state(qpos, qvel)
    w = 1.0 / jnp.asarray(DRIFT_SCALES, z.dtype)
    counted = strike_r & (state.heel_strikes[0] > st.costp.drift_skip)
    d = jnp.sum((w * (z - state.z_strike)) ** 2)
    inc = jnp.where(counted, jnp.stack([d, jnp.ones((), z.dtype)]), 0.0)
    return {"z_strike": jnp.where(strike_r, z, state.z_strike), "drift": state.drift + inc}


def _reads_phase(cp) -> bool:
    """Whether a cost term reads each leg's phase, so that ``SimState.track`` is kept
    (CostParams.lam_track, lam_emg, lam_emg_burst, lam_emg_agree)."""
    return bool(cp.lam_track or cp.lam_emg or cp.lam_emg_burst or cp.lam_emg_agree)


def _reads_emg_mask(cp) -> bool:
    """Whether a cost term reads Perry's on/off mask (``Tables.emg_off``) at every step."""
    return bool(cp.lam_emg or cp.lam_emg_burst)


def _track_sizes(cp) -> tuple[int, int]:
    """The sizes of ``SimState.track``'s burst block (54 with lam_emg_burst) and agreement
    block (20 B with lam_emg_agree, B = emg_agree_bins), each 0 when its term is off."""
    return (54 if cp.lam_emg_burst else 0), (20 * int(cp.emg_agree_bins) if cp.lam_emg_agree else 0)


def _track_update(st: Statics, state: SimState, strike, thetas, tables: Tables) -> dict:
    """``track`` after a step (CostParams.lam_track, lam_emg, lam_emg_burst, lam_emg_agree), at
    the step's start with φ_leg = clip((t - t_HS,leg) / T_data, 0, 1):
    ∫track += dt Σ_legs Σ_j w_j (θ_j - θ̄_j(φ_leg))² and ∫emg += dt (1/18) Σ_legs Σ_m
    off_m(φ_leg) a_m (each 0 while its λ is 0); with lam_emg_burst, per leg and muscle (2, 9)
    each, ∫ off_m a_m dt, ∫ (1 - off_m) a_m dt and ∫ off_m dt += dt × the same at φ_leg; with
    lam_emg_agree, dt × :func:`phase_bins` (each leg's a and time in the bin of φ_leg); then
    each leg's t_HS becomes t + dt at its heel strike. Nothing (the field unchanged, shape (0,))
    when the four terms are off."""
    cp = st.costp
    if not _reads_phase(cp):
        return {}
    t_hs = state.track[:2]
    phase = jnp.clip((state.t - t_hs) / st.stride_time, 0.0, 1.0)          # (2,)
    zero = jnp.zeros((), thetas.dtype)
    err = zero
    if cp.lam_track:
        ref = sample_profile(tables.ref, phase)[:, :3]                       # (2, 3)
        err = jnp.sum(jnp.asarray(cp.track_weights, thetas.dtype) * (thetas - ref) ** 2)
    nb, _ = _track_sizes(cp)
    off, burst, agree = zero, state.track[4:4 + nb], state.track[4 + nb:]
    if cp.lam_emg_agree:
        agree = agree + st.dt * phase_bins(state.act, phase, int(cp.emg_agree_bins))
    if _reads_emg_mask(cp):
        mask = sample_profile(tables.emg_off, phase)                         # (2, 9)
        if cp.lam_emg:
            off = jnp.mean(mask * state.act)                                 # ()
        if cp.lam_emg_burst:
            a = state.act
            burst = burst + st.dt * jnp.concatenate([(mask * a).ravel(), ((1.0 - mask) * a).ravel(),
                                                     mask.ravel()])
    t_hs = jnp.where(strike, state.t + st.dt, t_hs)
    return {"track": jnp.concatenate([t_hs, state.track[2:4] + st.dt * jnp.stack([err, off]),
                                      burst, agree])}


def phase_bins(act, phase, n_bins: int):
    """(20 B,) the increment of the EMG agreement term's integrands per unit time
    (CostParams.lam_emg_agree): each leg's activations (2, 9) placed in the bin
    b = min(⌊φ_leg B + 10⁻³⌋, B - 1) of its phase (2,), flattened (2 x 9 x B), then each leg's
    bin indicator (2 x B). (The 10⁻³ of a bin puts a phase that lies on a bin's edge up to
    float32 round-off, as the left leg's first, 1/2, in the bin that it starts.)"""
    k = jnp.minimum(jnp.floor(phase * n_bins + 1e-3).astype(jnp.int32), n_bins - 1)
    hot = jax.nn.one_hot(k, n_bins, dtype=act.dtype)                        # (2, B)
    return jnp.concatenate([(act[:, :, None] * hot[:, None, :]).ravel(), hot.ravel()])


def _emg_on(pct, path=None) -> np.ndarray:
    """(9, N) Perry 1992's EMG on/off mask (the embedded data/emg_perry1992.csv, or ``path``) at
    the N points ``pct`` (% of the cycle), as float64."""
    from .gaitdata import emg_on_mask, load_emg_timing

    return emg_on_mask(load_emg_timing(path), np.asarray(pct, np.float64)).astype(np.float64)


def emg_on_bins(n_bins: int, path=None) -> np.ndarray:
    """(9, B) Perry 1992's EMG on/off mask at the centres 100 (b + 1/2) / B % of B phase bins
    (``Tables.emg_on_bins``, CostParams.lam_emg_agree)."""
    return _emg_on(100.0 * (np.arange(n_bins) + 0.5) / n_bins, path)


def emg_disagreement(agree, on, width: float, fraction: float = 0.2):
    """1 - the soft EMG agreement (CostParams.lam_emg_agree) from ``agree`` (..., 20 B) (the
    ∫ a dt per leg, muscle and bin, then ∫ dt per leg and bin, as :func:`phase_bins` lays them
    out) and Perry's on-mask ``on`` (9, B): with p_b = ∫ a dt / ∫ dt in each bin reached
    (∫ dt > 0), P = max_b p_b, s_b = σ((p_b - f P) / (w P)), it is
    1 - (1/18) Σ_legs Σ_m mean_{b reached} [o_b s_b + (1 - o_b)(1 - s_b)]. In [0, 1];
    shape (...)."""
    n_bins = on.shape[-1]
    a_int, t_int = jnp.split(agree, [18 * n_bins], axis=-1)
    a_int = a_int.reshape(a_int.shape[:-1] + (2, 9, n_bins))
    t_int = t_int.reshape(t_int.shape[:-1] + (2, 1, n_bins))
    reached = t_int > 0
    p = jnp.where(reached, a_int / jnp.where(reached, t_int, 1.0), 0.0)
    peak = jnp.max(p, axis=-1, keepdims=True)
    s = jax.nn.sigmoid((p - fraction * peak) / (width * peak + 1e-9))
    o = jnp.asarray(on, p.dtype)
    hit = o * s + (1.0 - o) * (1.0 - s)
    n = jnp.maximum(jnp.sum(reached, axis=-1), 1)                          # (..., 2, 1)
    per = jnp.sum(jnp.where(reached, hit, 0.0), axis=-1) / n                # (..., 2, 9)
    return 1.0 - jnp.mean(per, axis=(-2, -1))


def emg_burst_contrast(burst, t_run, eps):
    """(1/18) Σ_legs Σ_m ō_m / (ō_m + ī_m + ε) (CostParams.lam_emg_burst) from ``burst``
    (..., 54) = ∫ off a dt, ∫ (1 - off) a dt, ∫ off dt (each 2 x 9, flattened) over a rollout of
    t_run s: ō = ∫ off a dt / ∫ off dt and ī = ∫ (1 - off) a dt / ∫ (1 - off) dt, the mean
    activations outside and inside each muscle's bursts (a time in a window shorter than 1e-9 s
    counts as 1e-9 s, so a window not reached adds 0). Shape (...)."""
    a_off, a_on, t_off = jnp.split(burst, 3, axis=-1)
    t_on = jnp.expand_dims(t_run, -1) - t_off
    o = a_off / jnp.maximum(t_off, 1e-9)
    i = a_on / jnp.maximum(t_on, 1e-9)
    return jnp.mean(o / (o + i + eps), axis=-1)


def _account(st: Statics, old: SimState, new: SimState, grf, h):
    """The bookkeeping after ``h`` seconds of simulation from ``old`` to ``new``: the trunk COM
    height's extremes and the barrier ∫ B(y) dt (the cost's barrier term, [KJ] §2.4; rectangle
    rule over h), then :func:`_safety` (fall, divergence, freeze). Returns (state, grf (4, 2),
    zero if frozen)."""
    com = body.trunk_com(st.geom, new.qpos, st.hip_height)
    new = dataclasses.replace(
        new, y_min=jnp.minimum(old.y_min, com[1]), y_max=jnp.maximum(old.y_max, com[1]),
        barrier_sum=old.barrier_sum + barrier(com[1], old.y_init, st.costp) * h)
    return _safety(st, old, new, com, grf)


def rigid_terms(mx, data, qpos, qvel):
    """M(q) (9, 9) and b(q, q̇) = qfrc_bias - qfrc_passive (9,) from MJX (:func:`_mjx_dynamics`
    with no applied force), so that qfrc_smooth = qfrc_applied - b."""
    M, f = _mjx_dynamics(mx, data, qpos, qvel, jnp.zeros_like(qpos))
    return M, -f


def _unroll(st: Statics) -> str:
    """SimParams.unroll where it pays, on a GPU; "none" on the CPU, where the unrolled loops
    compile ~3x longer and run ~5x slower (docs/benchmarks.md) and change only the round-off."""
    return st.sp.unroll if jax.default_backend() == "gpu" else "none"


def body_step(st: Statics, mx, data, params: dict, tables: Tables, state: SimState, push=None):
    """``SimParams.substeps`` = N steps of dt that share M and b from one MJX evaluation at the
    start (multi-rate stepping): contact, muscles, controller, the implicit matrix D and the
    solve (M - dt D) q̈ = Q - b run at every sub-step; M and b are those of the body step's first
    state. N = 1 is :func:`step`. With ``SimParams.bookkeeping = "body"`` the sub-steps run the
    physics only and :func:`_account` (trunk height, barrier, fall, divergence, freeze) runs once,
    after the N-th: the trajectory of a live individual is the same, the barrier is sampled every
    N dt, a fall is seen up to (N - 1) dt later, and a diverging individual goes back to the body
    step's first state.

    Returns (state after N sub-steps, grf (4, 2) of the last, peak (2,): the largest vertical
    load of each foot (N) over the N sub-steps, for the recorded GRF peak)."""
    n = int(st.sp.substeps)
    if n == 1:
        state, grf = step(st, mx, data, params, tables, state, push)
        return state, grf, _foot_loads(grf)
    rigid = rigid_terms(mx, data, state.qpos, state.qvel)
    per_sub = st.sp.bookkeeping == "substep"
    new, grfs = jax.lax.scan(lambda s, _: step(st, mx, data, params, tables, s, push, rigid, per_sub),
                             state, None, length=n, unroll=n if _unroll(st) == "all" else 1)
    peak = jnp.max(jax.vmap(_foot_loads)(grfs), axis=0)
    if per_sub:
        return new, grfs[-1], peak
    new, grf = _account(st, state, new, grfs[-1], n * st.dt)
    return new, grf, jnp.where(state.alive & ~new.diverged, peak, 0.0)


def _foot_loads(grf):
    """(4, 2) contact forces -> (2,) vertical load of the right and left foot (N)."""
    return jnp.stack([grf[0, 1] + grf[1, 1], grf[2, 1] + grf[3, 1]])


def foot_events(st: Statics, state: SimState, load):
    """(foot_on, heel strike, t_off) after a step, each (2,).

    The contact flag has hysteresis (on above ``EventParams.on_bw`` body weights, off below
    ``off_bw``); a rising edge is a heel strike only after a swing of at least ``min_swing``
    stride times (a foot bouncing off the ground is not a new step).
    """
    bw, ev = st.body_weight, st.ev
    on = jnp.where(state.foot_on, load > ev.off_bw * bw, load > ev.on_bw * bw)
    strike = on & ~state.foot_on & (state.t - state.t_off > ev.min_swing * st.stride_time)
    t_off = jnp.where(state.foot_on & ~on, state.t, state.t_off)
    return on, strike, t_off


def fell_over(st: Statics, state: SimState, qpos, com):
    """The fall rule: trunk COM below ``fall_height_frac`` of its initial height, |θ_pitch|
    beyond ``EventParams.pitch_limit``, or a joint beyond its soft limit by
    ``joint_margin_deg``."""
    return ((com[1] < st.sp.fall_height_frac * state.y_init) | (jnp.abs(qpos[2]) > st.ev.pitch_limit)
            | _joint_out_of_range(st, qpos))


def _safety(st: Statics, state: SimState, new: SimState, com, grf):
    """Divergence (non-finite) keeps the old state; a fall keeps the new one. Either way the
    individual is frozen from then on (its physical state stops changing), so NaN never
    spreads."""
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in
                                (new.qpos, new.qvel, new.act, new.l_ce, new.anchor)]))
    fell = fell_over(st, state, new.qpos, com)
    alive = state.alive & finite & ~fell
    just_died = state.alive & ~alive
    keep_new = state.alive & finite
    out = _freeze(keep_new, new, state)
    out = dataclasses.replace(out, alive=alive, fallen=state.fallen | (state.alive & finite & fell),
                              diverged=state.diverged | (state.alive & ~finite),
                              fall_time=jnp.where(just_died, new.t, state.fall_time))
    return out, jnp.where(keep_new, grf, 0.0)


def _freeze(keep, new: SimState, old: SimState) -> SimState:
    """``where(keep, new, old)`` over every leaf of the state except the controller's (``ctrl``:
    its delay lines, the bulk of the state). A frozen individual's controller keeps stepping on
    its frozen sensors, but nothing reads it again: the body, the events and the cost terms are
    all frozen, so every output is the same as with ``ctrl`` frozen too, and a NaN in it stays in
    that individual's own lanes. Measured −6.5 % of the CPU step at batch 64
    (experiments/profile_step.py --levers, docs/benchmarks.md; freezing the delay lines through
    their one written slot instead was no faster)."""
    body = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b),
                                  dataclasses.replace(new, ctrl=None), dataclasses.replace(old, ctrl=None))
    return dataclasses.replace(body, ctrl=new.ctrl)


def import_mjx():
    """``mujoco.mjx``, imported with its import-time messages ("Failed to import warp", printed
    on stdout by mujoco-mjx without the optional warp backend) sent to stderr, so that stdout
    stays clean for the CLI's JSON."""
    import contextlib
    import sys

    with contextlib.redirect_stdout(sys.stderr):
        from mujoco import mjx
    return mjx


def _mjx_step(mx, data):
    return import_mjx().step(mx, data)


def _passive_is_zero(mx) -> bool:
    """True when MJX's passive forces are zero for this model whatever the state: no joint
    springs, dampers, gravity compensation, fluid forces or tendons (the project's MJCF)."""
    try:
        arrays = [np.asarray(x) for x in (mx.jnt_stiffness, mx.dof_damping)]
    except Exception:  # noqa: BLE001 - a traced model: no static answer
        return False
    return (not any(a.any() for a in arrays) and not mx.flg_gravcomp and mx.ntendon == 0
            and not mx.opt._impl.has_fluid_params)


def _mjx_dynamics(mx, data, qpos, qvel, qfrc_applied):
    """M (9, 9) and qfrc_smooth = qfrc_passive - qfrc_bias + qfrc_applied (9,) from the MJX
    stages the step needs: kinematics, com_pos, crb (M), com_vel and rne (the bias forces
    qfrc_bias: Coriolis, centrifugal and gravity), and passive when the model has passive
    forces. Not computed: the factorisation of M and qacc_smooth (mjx.forward's, unused by
    the implicit step), tendons, actuators, collisions, constraints, sensors (none in the
    model). Same values as mjx.forward + full_m: the same functions on the same inputs."""
    mjx = import_mjx()
    d = data.replace(qpos=qpos, qvel=qvel, qfrc_applied=qfrc_applied)
    d = mjx.crb(mx, mjx.com_pos(mx, mjx.kinematics(mx, d)))
    d = mjx.com_vel(mx, d)
    d = mjx.rne(mx, d)
    f = qfrc_applied - d.qfrc_bias
    if not _passive_is_zero(mx):
        d = mjx.passive(mx, d)
        f = d.qfrc_passive - d.qfrc_bias + qfrc_applied
    return mjx.full_m(mx, d), f


# ------------------------------------------------------------------------------------------
# Initial state
# ------------------------------------------------------------------------------------------

def initial_state(st: Statics, params: dict, tables: Tables, q0_legs, qd0_legs, speed,
                  dpitch=0.0) -> SimState:
    """The state at right heel strike, from the gait data (see docs/simulation.md).

    q0_legs, qd0_legs: (2, 3) joint angles / velocities of the right leg at 0 % and the left leg
    at 50 % of the cycle. The trunk is at θ_pitch,des (+ dpitch) with no pitch rate, the root
    moves forward at ``speed``, and the body is lowered until its lowest contact point touches
    y = 0. The muscles start at equilibrium: a = a_∞(u(0)), l_CE isometric (f_v = 1), found by
    two fixed-point passes (u(0) may depend on F_SE, as the reflexes' does); the controller's
    state is initialised from the sensors of that posture (both feet loaded with half the body
    weight each).
    """
    dtype = tables.profile.dtype
    if "init_speed" in params:                     # the initial-state genes (control/initial.py)
        f_v, d_pitch, dq = initial_offsets(params, dtype)
        q0_legs, speed, dpitch = q0_legs + dq, speed * f_v, dpitch + d_pitch
    qpos = jnp.zeros(9, dtype).at[3:6].set(q0_legs[0]).at[6:9].set(q0_legs[1])
    qvel = jnp.zeros(9, dtype).at[0].set(speed).at[3:6].set(qd0_legs[0]).at[6:9].set(qd0_legs[1])
    theta_des = params.get("theta_des", jnp.asarray(THETA_DES.default, dtype))
    qpos = qpos.at[2].set(theta_des + dpitch)      # dpitch: SimParams.robust_* perturbation
    pts = body.contact_points(st.geom, qpos, st.hip_height)
    qpos = qpos.at[1].set(-jnp.min(pts[:, 1]))
    pts = body.contact_points(st.geom, qpos, st.hip_height)
    com = body.trunk_com(st.geom, qpos, st.hip_height)
    zero = jnp.zeros((), dtype)
    l_mtc = jax.vmap(lambda th: muscles.mtc_length(th, st.mp))(q0_legs)
    l_opt = jnp.broadcast_to(jnp.asarray(st.mp.l_opt, dtype), (2, 9))
    state = SimState(
        qpos=qpos, qvel=qvel, act=jnp.full((2, 9), st.ap.delta, dtype), l_ce=l_opt,
        v_ce=jnp.zeros((2, 9), dtype), anchor=pts[:, 0], t=zero, phase0=st.clock.init(dtype),
        ctrl=(), foot_on=jnp.array([True, True]), t_off=jnp.zeros(2, dtype),
        heel_strikes=jnp.zeros(2, jnp.int32), y_init=com[1], x_init=com[0], y_min=com[1],
        y_max=com[1], barrier_sum=zero, tau_sq=jnp.zeros(2, dtype), pen_sum=jnp.zeros(3, dtype),
        z_strike=jnp.zeros(len(DRIFT_SCALES) if st.costp.lam_drift else 0, dtype),
        drift=jnp.zeros(2, dtype),
        track=(jnp.concatenate([jnp.array([0.0, -0.5 * st.stride_time, 0.0, 0.0], dtype),
                                jnp.zeros(sum(_track_sizes(st.costp)), dtype)])
               if _reads_phase(st.costp) else jnp.zeros(0, dtype)),
        alive=jnp.array(True), fallen=jnp.array(False), diverged=jnp.array(False),
        fall_time=jnp.asarray(st.sp.t_final, dtype),
    )
    load = jnp.full(2, INITIAL_LOAD_SHARE * st.body_weight, dtype)
    ctrl = st.controller
    f_se = jnp.zeros((2, 9), dtype)
    for _ in range(2):
        sensors = sensors_of(st, state, qvel, f_se, load, pts)
        cstate = ctrl.init(params, sensors, st.env, tables)
        _, drive = ctrl.step(params, cstate, sensors, st.env, tables)
        u0 = jnp.clip(drive.u, 0.0, 1.0)
        a0 = jnp.clip(u0 / (st.ap.beta + (1.0 - st.ap.beta) * u0), st.ap.delta, 1.0)
        l_ce = jax.vmap(lambda lm, a: equilibrium_l_ce(lm, a, st.mp))(l_mtc, a0)
        f_se = muscles.tendon_force(l_mtc - l_ce, st.mp)
        state = dataclasses.replace(state, act=a0, l_ce=l_ce)
    cstate = ctrl.init(params, sensors_of(st, state, qvel, f_se, load, pts), st.env, tables)
    return dataclasses.replace(state, ctrl=cstate)


# ------------------------------------------------------------------------------------------
# Rollout
# ------------------------------------------------------------------------------------------

def _emg_off_table(dtype, path=None):
    """Tables.emg_off (101, 9): 1 - Perry 1992's EMG on/off mask (:func:`_emg_on`) at 0, 1, ..,
    100 % of the cycle (CostParams.lam_emg)."""
    return jnp.asarray(1.0 - _emg_on(np.arange(101.0), path).T, dtype)


def _summarize(st: Statics, state: SimState, trajectory, tables: Tables | None = None) -> Summary:
    """The rollout's :class:`Summary` from its final ``state``; ``tables`` is read only by the
    EMG agreement term (``Tables.emg_on_bins``, CostParams.lam_emg_agree)."""
    com = body.trunk_com(st.geom, state.qpos, st.hip_height)
    t_end = jnp.minimum(state.fall_time, st.sp.t_final)
    t_run = jnp.maximum(state.t, st.dt)
    # After a fall the barrier counts for the rest of the horizon at the trunk height of a body
    # on the ground (at most the fall threshold), whatever criterion stopped the run (low trunk,
    # pitch, joint range): otherwise a run that ends early by pitch or joint range with the trunk
    # still high would look better than one that keeps walking and dips. Only a frozen
    # (fallen or diverged) individual has a rest of the horizon: a live one's clock ends within
    # float32 round-off of t_f (Σ dt falls 2.6 ms short of 10 s), and that residue times the
    # barrier at the fall height is not a cost.
    y_tail = jnp.minimum(com[1], st.sp.fall_height_frac * state.y_init)
    nb, _ = _track_sizes(st.costp)
    rest = jnp.where(state.fallen | state.diverged, st.sp.t_final - state.t, 0.0)
    bar_tail = barrier(y_tail, state.y_init, st.costp) * rest
    return Summary(
        x_final=com[0], y_min=state.y_min, y_max=state.y_max, y_init=state.y_init,
        x_init=state.x_init,
        barrier_mean=(state.barrier_sum + jnp.maximum(bar_tail, 0.0)) / st.sp.t_final,
        fall_time=t_end, fallen=state.fallen | state.diverged, diverged=state.diverged,
        heel_strikes=state.heel_strikes,
        reserve_rms=jnp.sqrt(state.tau_sq[0] / (6.0 * t_run)),
        muscle_rms=jnp.sqrt(state.tau_sq[1] / (6.0 * t_run)),
        mean_speed=(com[0] - state.x_init) / jnp.minimum(t_run, t_end),
        t_final=jnp.asarray(st.sp.t_final, com.dtype), effort=state.pen_sum[0] / t_run,
        grf_excess=state.pen_sum[1] / t_run, limit_sq=state.pen_sum[2] / t_run,
        drift=state.drift[0] / jnp.maximum(state.drift[1], 1.0),
        track_sq=state.track[2] / t_run if st.costp.lam_track else jnp.zeros_like(t_run),
        emg_off=state.track[3] / t_run if st.costp.lam_emg else jnp.zeros_like(t_run),
        emg_burst=(emg_burst_contrast(state.track[4:4 + nb], t_run, st.costp.emg_burst_eps)
                   if st.costp.lam_emg_burst else jnp.zeros_like(t_run)),
        emg_disagree=(emg_disagreement(state.track[4 + nb:], tables.emg_on_bins, st.costp.emg_agree_width)
                      if st.costp.lam_emg_agree else jnp.zeros_like(t_run)),
        trajectory=trajectory,
    )


def rollout_one(st: Statics, mx, data0, genome, tables: Tables, q0_legs, qd0_legs, speed,
                n_steps: int, record: bool = False, dpitch=0.0, early_exit: bool = False,
                push=None) -> Summary:
    """Simulate one individual for ``n_steps`` steps (pure; vmap it over genomes).

    genome: (genome_dim,) the controller's genes (:meth:`ControllerSpec.param_dict`).
    early_exit: run in chunks of ``SimParams.chunk`` steps inside a ``lax.while_loop`` that
    stops once the individual has fallen; under ``vmap`` the loop runs until every individual
    of the batch has fallen or t_f is reached. The result is the same as without it (a fallen
    individual is frozen), but the loop is not reverse-differentiable: the gradient path uses
    the plain scan.
    push: None (SimParams.push_*) or a (3,) (F, t0, duration) push of this rollout (the robust
    samples', SimParams.robust_push).
    """
    params = st.spec.param_dict(genome)
    state = initial_state(st, params, tables, q0_legs, qd0_legs, speed, dpitch)
    n = int(st.sp.substeps)                 # steps per body step (multi-rate; 1 = every step)

    def one(carry, _):
        state, grf, peak = body_step(st, mx, data0, params, tables, carry, push)
        return state, (grf, peak)

    if not record:
        if early_exit:
            state = _chunked(one, state, n_steps // n, st.sp.chunk // n, st.sp.unroll_body)
        elif st.sp.remat_chunk:
            state = _checkpointed(one, state, n_steps // n, st.sp.remat_chunk // n)
        else:
            state, _ = jax.lax.scan(one, state, None, length=n_steps // n, unroll=st.sp.unroll_body)
        return _summarize(st, state, None, tables)

    dec = st.sp.decimation // n
    n_rec = n_steps // (dec * n)

    def outer(state, _):
        state, (grfs, peaks) = jax.lax.scan(one, state, None, length=dec)
        frame = {"time": state.t, "qpos": state.qpos, "qvel": state.qvel, "act": state.act, "l_ce": state.l_ce,
                 "grf": grfs[-1], "load_peak": jnp.max(peaks, axis=0), "alive": state.alive,
                 "trunk_com": body.trunk_com(st.geom, state.qpos, st.hip_height)}
        return state, frame

    state, traj = jax.lax.scan(outer, state, None, length=n_rec)
    return _summarize(st, state, traj, tables)


def fall_outcome(out: Summary, t_final: float) -> tuple[np.ndarray, np.ndarray]:
    """(fallen, fall time (s)) of rollouts as host arrays of ``out``'s leading shape: fallen or
    diverged (neither walks), and the fall time, t_final where the rollout walked the horizon."""
    fallen = np.asarray(out.fallen, bool) | np.asarray(out.diverged, bool)
    return fallen, np.where(fallen, np.asarray(out.fall_time, np.float64), t_final)


def _horizon_fraction(out: Summary, t_final: float):
    """max fall_time / t_f of a batch (Simulator.cost_fn's ``with_horizon``): () float."""
    return jnp.max(out.fall_time) / t_final


def _split(n_steps: int, chunk: int) -> tuple[int, int, int]:
    """(chunk, n_chunks, rest): ``n_steps`` as whole chunks of ``chunk`` steps (clipped to
    1..n_steps) and the steps left over."""
    chunk = max(1, min(int(chunk), n_steps))
    return (chunk,) + divmod(n_steps, chunk)


def _chunked(one, state: SimState, n_steps: int, chunk: int, unroll: int = 1) -> SimState:
    """``n_steps`` steps as a while-loop over chunks that ends when the individual is frozen
    (each chunk a scan of ``unroll`` steps per iteration)."""
    chunk, n_chunks, rest = _split(n_steps, chunk)

    def cond(c):
        i, s = c
        return (i < n_chunks) & s.alive

    def body_(c):
        i, s = c
        s, _ = jax.lax.scan(one, s, None, length=chunk, unroll=unroll)
        return i + 1, s

    _, state = jax.lax.while_loop(cond, body_, (jnp.asarray(0), state))
    if rest:
        state, _ = jax.lax.scan(one, state, None, length=rest)
    return state


def rollout_compacted(st: Statics, mx, data0, genomes, tables: Tables, q0_legs, qd0_legs, speeds,
                      n_steps: int, dpitches, pushes=None) -> Summary:
    """N rollouts at once, each stopped when it falls, with the batch compacted
    (``SimParams.compact_tile`` = B > 0): the early-exit cost path of :meth:`Simulator.cost`.

    genomes: (N, genome_dim); speeds, dpitches: (N,) initial speed (m/s) and pitch offset (rad);
    pushes: None (SimParams.push_*) or (N, 3) (F, t0, duration). Returns a :class:`Summary` with
    a leading axis N, each row the one :func:`rollout_one` (``early_exit=True``) gives: the
    body steps run in chunks of ``SimParams.chunk`` steps; before each, the live rollouts are
    sorted to the front, and when n_alive <= ``compact_tiles`` · B (and ⌈n_alive / B⌉ B <= N) only
    ⌈n_alive / B⌉ tiles of B are stepped, else the whole batch; a frozen rollout stepped in a
    tile stays frozen (:func:`_freeze`). The loop ends when none is alive or at t_f."""
    sp = st.sp
    n = int(sp.substeps)
    params = jax.vmap(st.spec.param_dict)(genomes)
    state = jax.vmap(lambda p, v, dp: initial_state(st, p, tables, q0_legs, qd0_legs, v, dp))(
        params, speeds, dpitches)
    args = (params, pushes)

    def steps(length, unroll=1):
        def run(a, s):
            p, push = a
            body = lambda c, _: (body_step(st, mx, data0, p, tables, c, push)[0], None)
            return jax.lax.scan(body, s, None, length=length, unroll=unroll)[0]
        return jax.vmap(run)

    chunk, n_chunks, rest = _split(n_steps // n, int(sp.chunk) // n)
    # On a GPU a step's time hardly depends on the batch below thousands, and tiles run one after
    # another: there at most one tile (docs/benchmarks.md, "Compaction"), as _unroll is per backend.
    max_tiles = 1 if jax.default_backend() == "gpu" else int(sp.compact_tiles)
    state = _compacted(steps(chunk, sp.unroll_body), state, args, n_chunks, int(sp.compact_tile), max_tiles)
    if rest:
        state = steps(rest)(args, state)
    return jax.vmap(lambda s: _summarize(st, s, None, tables))(state)


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def _compacted(run, state: SimState, args, n_chunks: int, tile: int, max_tiles: int) -> SimState:
    """``n_chunks`` calls of ``run(args, state)`` (a vmapped chunk of steps) on a batched state,
    until no rollout is alive; a call with at most ``max_tiles`` · ``tile`` alive steps only
    ⌈n_alive / tile⌉ tiles of ``tile`` rollouts, the live ones sorted first (stable). A batch of
    at most ``tile`` rollouts is always stepped whole (one compiled batch size)."""
    N = state.alive.shape[0]
    limit = min(max_tiles, N // tile) * tile if 0 < tile < N else 0   # ⌈n/tile⌉ tiles within N

    def tiles(s):
        order = jnp.argsort(~s.alive, stable=True)
        n_tiles = (jnp.sum(s.alive) + tile - 1) // tile

        def one_tile(j, s):
            idx = jax.lax.dynamic_slice(order, (j * tile,), (tile,))
            sub = run(_take(args, idx), _take(s, idx))
            return jax.tree_util.tree_map(lambda x, y: x.at[idx].set(y), s, sub)
        return jax.lax.fori_loop(0, n_tiles, one_tile, s)

    def cond(c):
        i, s = c
        return (i < n_chunks) & jnp.any(s.alive)

    def body_(c):
        i, s = c
        if not limit:                                 # a batch no larger than a tile: whole
            return i + 1, run(args, s)
        return i + 1, jax.lax.cond(jnp.sum(s.alive) <= limit, tiles, lambda s: run(args, s), s)

    return jax.lax.while_loop(cond, body_, (jnp.asarray(0), state))[1]


def _checkpointed(one, state: SimState, n_steps: int, chunk: int) -> SimState:
    """``n_steps`` steps as a scan over segments of ``chunk`` steps, each under
    ``jax.checkpoint`` (SimParams.remat_chunk): the same steps in the same order, so the same
    value up to float round-off; reverse mode keeps each segment's first state and recomputes
    the segment's steps when it differentiates through it. The steps that do not fill a
    segment run last, plain."""
    chunk, n_chunks, rest = _split(n_steps, chunk)

    @jax.checkpoint
    def segment(s):
        return jax.lax.scan(one, s, None, length=chunk)[0]

    state, _ = jax.lax.scan(lambda s, _: (segment(s), None), state, None, length=n_chunks)
    if rest:
        state, _ = jax.lax.scan(one, state, None, length=rest)
    return state


def as_spec(controller) -> ControllerSpec:
    """A ControllerSpec from a spec, an old :class:`ControllerParams` or a config dict."""
    if isinstance(controller, ControllerSpec):
        return controller
    if isinstance(controller, ControllerParams):
        d = dataclasses.asdict(controller)
        return spec_from_legacy(d, d["phase_reset"], d["stance_weighted"])
    if isinstance(controller, dict):
        return spec_from_legacy(controller) if is_legacy(controller) else ControllerSpec.from_dict(controller)
    raise TypeError(f"controller must be a ControllerSpec, ControllerParams or dict, got {type(controller).__name__}")


class Simulator:
    """The batched, jitted, differentiable simulator (one MJX model, one gait, one controller).

    >>> sim = Simulator(sim_params=SimParams(t_final=1.0))           # the paper's controller
    >>> summary = sim.evaluate(jnp.asarray([PAPER_S]))      # (P, genome_dim) -> Summary (leading P)
    >>> c = sim.cost(jnp.asarray([PAPER_S]))                  # (P,) finite costs, differentiable

    ``feedforward`` (:data:`jaxgait.params.FEEDFORWARDS`): the profile a_ff the ``feedforward``
    part samples, "frame" (the paper's frame estimate of a, (T, 9) on the data's frames) or
    "cycle" (the excitation of :func:`jaxgait.cycle_estimate.estimate_cycle` on a 10× finer grid,
    :func:`jaxgait.cycle_estimate.dense_excitation`; ~20 s more to build).
    """

    def __init__(self, gait=None, *, sim_params: SimParams = SimParams(),
                 controller=ControllerSpec(),
                 cost_params: CostParams = CostParams(), body_params: BodyParams | None = None,
                 muscle_params: MuscleParams | None = None,
                 activation_params: ActivationParams = ActivationParams(),
                 estimation_params: EstimationParams = EstimationParams(),
                 contact_params: ContactParams = ContactParams(),
                 joint_limits: JointLimitParams = JointLimitParams(),
                 dtype=jnp.float32, feedforward: str = "frame"):
        from .gaitdata import load_gait
        from .params import FEEDFORWARDS

        mjx = import_mjx()

        sim_params.check()
        if feedforward not in FEEDFORWARDS:
            raise ValueError(f"unknown feedforward {feedforward!r} (choose from {', '.join(FEEDFORWARDS)})")
        contact_params.check()
        spec = as_spec(controller)
        spec.check()
        spec.check_solver(sim_params.solver)
        if muscle_params is None:
            muscle_params = muscle_set(DEFAULT_MUSCLES)
        self.gait = load_gait() if gait is None else gait
        bp = body_params or BodyParams(mass=float(self.gait.body_mass))
        self.body_params = bp
        self.geom = body.geometry(bp)
        self.mj_model = body.build_model(bp, sim_params.dt)
        self.mx = mjx.put_model(self.mj_model)
        self.data0 = mjx.make_data(self.mx)
        self.statics = Statics(
            geom=self.geom, hip_height=self.geom.l_thigh + self.geom.l_shank + self.geom.ankle_height,
            body_weight=bp.mass * GRAVITY, stride_time=float(self.gait.stride_time),
            speed=float(self.gait.speed), dt=sim_params.dt,
            mp=muscle_params, ap=activation_params, cp=contact_params, jl=joint_limits,
            spec=spec, costp=cost_params, sp=sim_params)
        self.sim_params = sim_params
        self.spec = spec
        self.muscle_params = muscle_params
        self.cost_params = cost_params
        self.dtype = dtype
        if feedforward == "cycle":        # the cycle estimate's excitation (params.FEEDFORWARDS)
            from .cycle_estimate import dense_excitation, estimate_cycle
            a = estimate_cycle(self.gait, muscle_params, activation_params, estimation_params,
                               dt=sim_params.dt).a
            self.feedforward = dense_excitation(a, float(self.gait.stride_time), activation_params)
        else:
            self.feedforward = activations.feedforward_profile(self.gait, muscle_params,
                                                               activation_params, estimation_params)
        legs = self.gait.both_legs()
        T = legs.angles.shape[1]
        half = (T - 1) // 2
        #: (T, 9) a_ff and (T, 9) the right leg's data: angles, velocities (rad, rad/s), moments (N·m).
        self.tables = Tables(
            profile=jnp.asarray(self.feedforward, dtype),
            ref=jnp.asarray(np.concatenate([legs.angles[0], legs.velocities[0], legs.torques[0]], axis=1), dtype),
            emg_off=_emg_off_table(dtype) if _reads_emg_mask(cost_params) else None,
            emg_on_bins=(jnp.asarray(emg_on_bins(int(cost_params.emg_agree_bins)), dtype)
                         if cost_params.lam_emg_agree else None))
        self._q0 = jnp.asarray(np.stack([legs.angles[0, 0], legs.angles[0, half]]), dtype)
        self._qd0 = jnp.asarray(np.stack([legs.velocities[0, 0], legs.velocities[0, half]]), dtype)
        #: Genome length: the controller's genes (ControllerSpec.layout).
        self.genome_size = spec.genome_dim
        self.n_steps = int(round(sim_params.t_final / sim_params.dt))
        self.t_final = self.n_steps * sim_params.dt
        self.l_dist = float(self.gait.speed) * self.t_final
        self._evaluate = jax.jit(self._evaluate_impl, static_argnames=("record",))
        self._cost = jax.jit(functools.partial(self._cost_impl, early_exit=True))
        self._sample_outcomes = jax.jit(functools.partial(self._sample_costs_impl, early_exit=True))

    # pure implementations (jitted in __init__) --------------------------------------------
    def _rollout(self, genome, speed_factor=1.0, dpitch=0.0, record=False, early_exit=False, push=None):
        v0 = jnp.asarray(self.gait.speed, self.dtype) * speed_factor
        return rollout_one(self.statics, self.mx, self.data0, genome, self.tables, self._q0,
                           self._qd0, v0, self.n_steps, record, dpitch, early_exit, push)

    def _evaluate_impl(self, s_batch, record=False, speed_factor=1.0, dpitch=0.0):
        f = lambda s: self._rollout(s, speed_factor, dpitch, record, early_exit=not record)
        return jax.vmap(f)(s_batch.astype(self.dtype))

    def _perturbations(self):
        """(K,) speed factors, (K,) pitch offsets and (K, 3) pushes (F, t0, duration) of
        SimParams.robust_samples (``robust_design``); index 0 nominal. "golden": the others on a
        deterministic low-discrepancy (golden-angle) spread over the speed × pitch box, no push;
        "axes": first one perturbation at a time at the ends of its axis, then the spread."""
        sp = self.sim_params
        K = max(int(sp.robust_samples), 1)
        axes = []
        if sp.robust_design == "axes":
            axes = [(1 + sp.robust_dv, 0, 0), (1 - sp.robust_dv, 0, 0), (1, sp.robust_dpitch, 0),
                    (1, -sp.robust_dpitch, 0)]
            if sp.robust_push:
                axes += [(1, 0, sp.robust_push), (1, 0, -sp.robust_push)]
        axes = axes[:K - 1]
        k = np.arange(1, K - len(axes))
        u = 2.0 * np.mod(k * 0.6180339887, 1.0) - 1.0
        w = 2.0 * np.mod(k * 0.7548776662 + 0.5, 1.0) - 1.0
        fv = np.concatenate([[1.0], [a[0] for a in axes], 1.0 + sp.robust_dv * u])
        dp = np.concatenate([[0.0], [a[1] for a in axes], sp.robust_dpitch * w])
        force = np.zeros(K)
        force[1:1 + len(axes)] = [a[2] for a in axes]
        push = np.stack([force, np.full(K, sp.robust_push_t0), np.full(K, sp.robust_push_duration)], axis=1)
        return (jnp.asarray(fv, self.dtype), jnp.asarray(dp, self.dtype), jnp.asarray(push, self.dtype))

    @property
    def cost_is_one_rollout(self) -> bool:
        """True when :meth:`cost` is the nominal rollout's cost alone (robust_samples = 1 and
        robust_replicas = 1), so that callers may take it from a recorded rollout."""
        return self.sim_params.robust_samples <= 1 and self.sim_params.robust_replicas <= 1

    @property
    def _robust_pushes(self) -> bool:
        return self.sim_params.robust_design == "axes" and bool(self.sim_params.robust_push)

    def replica_offsets(self) -> np.ndarray:
        """(R, genome_dim) relative offsets ε z_r of SimParams.robust_replicas: row 0 is 0 (the
        genome itself), rows 1.. are ε N(0, I) draws of ``np.random.default_rng(REPLICA_SEED)``;
        replica r of genome s is s ⊙ (1 + offsets[r])."""
        sp = self.sim_params
        R = int(sp.robust_replicas)
        z = np.random.default_rng(REPLICA_SEED).standard_normal((R - 1, self.genome_size))
        return np.concatenate([np.zeros((1, self.genome_size)), sp.robust_replica_jitter * z])

    def _cost_impl(self, s_batch, early_exit=False, with_horizon=False):
        out, c = self._sample_costs_impl(s_batch, early_exit)
        sp = self.sim_params
        c = jnp.max(c, axis=1) if sp.robust_reduce == "max" else jnp.mean(c, axis=1)   # exact for R·K = 1
        return (c, _horizon_fraction(out, self.t_final)) if with_horizon else c

    def _sample_costs_impl(self, s_batch, early_exit=False):
        """(the rollouts' Summary, leading (P·R,) or (P·R, K); the (P, R·K) costs, each genome's
        replicas r = 0..R-1 in a row, each replica's K robust samples in a row)."""
        s_batch = s_batch.astype(self.dtype)
        sp = self.sim_params
        P, R = s_batch.shape[0], int(sp.robust_replicas)
        if R > 1:                                    # (P·R, G): each genome's replicas in a row
            rel = jnp.asarray(1.0 + self.replica_offsets(), self.dtype)
            s_batch = (s_batch[:, None, :] * rel[None]).reshape(P * R, -1)
        if early_exit and sp.compact_tile:
            out = self._compacted_rollouts(s_batch)
        elif sp.robust_samples <= 1:
            out = jax.vmap(lambda s: self._rollout(s, early_exit=early_exit))(s_batch)
        else:
            # Robustness (SimParams.robust_samples): vmap over individual × perturbation.
            fv, dp, push = self._perturbations()
            if not self._robust_pushes:
                push = None                          # SimParams.push_* (static) for every sample
            f_k = jax.vmap(lambda s, fvk, dpk, pk: self._rollout(s, fvk, dpk, early_exit=early_exit, push=pk),
                           in_axes=(None, 0, 0, None if push is None else 0))
            out = jax.vmap(lambda s: f_k(s, fv, dp, push))(s_batch)    # leading (P·R, K)
        return out, cost_fn(out, self.l_dist, self.cost_params).reshape(P, -1)   # (P, R·K)

    def _compacted_rollouts(self, s_batch):
        """The early-exit rollouts of ``_cost_impl`` (s_batch (M, G), each under every robust
        sample) through :func:`rollout_compacted`, as one flat batch of M · K rollouts; the
        Summary's leading shape is (M,) or (M, K) as in the vmapped path."""
        M, K = s_batch.shape[0], max(int(self.sim_params.robust_samples), 1)
        v0 = jnp.asarray(self.gait.speed, self.dtype)
        if K == 1:
            g, fv, dp, push = s_batch, jnp.ones(M, self.dtype), jnp.zeros(M, self.dtype), None
        else:
            fv, dp, push = self._perturbations()
            g = jnp.repeat(s_batch, K, axis=0)
            fv, dp = jnp.tile(fv, M), jnp.tile(dp, M)
            push = jnp.tile(push, (M, 1)) if self._robust_pushes else None
        out = rollout_compacted(self.statics, self.mx, self.data0, g, self.tables, self._q0, self._qd0,
                                v0 * fv, self.n_steps, dp, push)
        return out if K == 1 else jax.tree_util.tree_map(lambda x: x.reshape((M, K) + x.shape[1:]), out)

    # public API -----------------------------------------------------------------------------
    def _check(self, s_batch):
        s_batch = jnp.asarray(s_batch)
        if s_batch.ndim != 2 or s_batch.shape[1] != self.genome_size:
            raise ValueError(f"s_batch must have shape (P, {self.genome_size}), got {tuple(s_batch.shape)}")
        return s_batch

    def evaluate(self, s_batch, record: bool = False, *, speed_factor: float = 1.0,
                 dpitch: float = 0.0) -> Summary:
        """Roll out a population: s_batch (P, genome_dim) -> :class:`Summary` with a leading
        axis P. ``speed_factor`` scales the initial forward speed, ``dpitch`` (rad) offsets the
        initial trunk pitch (perturbation tests)."""
        return self._evaluate(self._check(s_batch), record=record,
                              speed_factor=jnp.asarray(speed_factor, self.dtype),
                              dpitch=jnp.asarray(dpitch, self.dtype))

    def cost(self, s_batch):
        """(P,) finite costs C (:mod:`jaxgait.cost`), robust over SimParams.robust_samples
        and robust_replicas (P · R · K rollouts in one batch); jitted, with the early exit
        (not reverse-differentiable: use :meth:`cost_fn`)."""
        return self._cost(self._check(s_batch))

    def sample_outcomes(self, s_batch) -> dict:
        """Every robust sample's outcome, not reduced: {"cost": (P, R, K), "fall_time_s": (P, R, K)
        (t_f where the rollout walked it), "fallen": (P, R, K) bool (fallen or diverged)}, R =
        SimParams.robust_replicas, K = robust_samples (index 0 the nominal start, then the
        perturbations of ``robust_design``). One batch with the early exit, as :meth:`cost`;
        :meth:`cost` is the ``robust_reduce`` of "cost" over (R, K). Host numpy arrays."""
        s_batch = self._check(s_batch)
        P = int(s_batch.shape[0])
        R, K = int(self.sim_params.robust_replicas), max(int(self.sim_params.robust_samples), 1)
        out, c = self._sample_outcomes(s_batch)
        fallen, t = fall_outcome(out, self.t_final)
        return {"cost": np.asarray(c, np.float64).reshape(P, R, K), "fall_time_s": t.reshape(P, R, K),
                "fallen": fallen.reshape(P, R, K)}

    def cost_fn(self, early_exit: bool = False, with_horizon: bool = False):
        """The pure function s_batch -> (P,) costs. ``early_exit=False`` (default): plain scans,
        to compose with jax.grad; ``True``: the early-exit loop (forward only, faster).

        ``with_horizon=True``: s_batch -> ((P,) costs, h), h = max fall_time / t_f ∈ (0, 1] the
        batch's longest rollout as a fraction of t_f: with the early exit, the share of the
        horizon the batch's loop ran (``train``'s time estimate). An output, not a host
        callback, so that a program holding it can be kept in JAX's persistent compilation
        cache (:mod:`jaxgait.compile_cache`), which refuses programs with host callbacks."""
        return functools.partial(self._cost_impl, early_exit=early_exit, with_horizon=with_horizon)
