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
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import activations, body, contact, controller, muscles
from . import controller as _controller
from .cost import barrier, cost as cost_fn
from .params import (ActivationParams, BodyParams, ContactParams, ControllerParams, CostParams,
                     EstimationParams, JointLimitParams, MuscleParams, SimParams)
from .summary import Summary

#: The paper's optimised scale vector ([KJ] §3).
PAPER_S = (4.0, 8.0, 2.57, 3.0, 0.69, 0.82, 6.71, 3.29, 4.67)

#: Guard on a f_l in the CE velocity (the "usual guard for a f_l -> 0").
_AFL_MIN = 1e-2
#: Foot-load thresholds (fractions of body weight) of the contact flag, with hysteresis.
_ON_BW, _OFF_BW = 0.05, 0.01
#: Minimum swing (fraction of the stride time) before a touchdown counts as a heel strike.
_MIN_SWING = 0.2


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SimState:
    """The state of one individual (see the module docstring)."""

    qpos: jax.Array        # (9,)
    qvel: jax.Array        # (9,)
    act: jax.Array         # (2, 9) a
    l_ce: jax.Array        # (2, 9) l_CE (m)
    anchor: jax.Array      # (4,)  stiction anchors x_0 (m)
    t: jax.Array           # ()    time (s)
    phase0: jax.Array      # (2,)  phase offsets of the legs
    foot_on: jax.Array     # (2,)  bool, foot loaded
    t_off: jax.Array       # (2,)  time at which the foot was last unloaded (s)
    heel_strikes: jax.Array  # (2,) int32
    y_init: jax.Array
    x_init: jax.Array
    y_min: jax.Array
    y_max: jax.Array
    barrier_sum: jax.Array
    tau_sq: jax.Array      # (2,)  ∫ Σ_joints τ² dt of the reserve actuators and of the muscles (N²m²s)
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
    ctrl: ControllerParams
    costp: CostParams
    sp: SimParams


# ------------------------------------------------------------------------------------------
# Pieces of a step
# ------------------------------------------------------------------------------------------

def _contact_kinematics(st: Statics, qpos, qvel):
    fk = lambda q: body.contact_points(st.geom, q, st.hip_height)
    pos = fk(qpos)
    J = jax.jacfwd(fk)(qpos)                   # (4, 2, 9)
    vel = jnp.einsum("pcq,q->pc", J, qvel)
    return pos, vel, J


def _leg_muscles(st: Statics, theta, l_ce):
    """F_SE (9,) and τ = Mᵀ F_SE (3,) of one leg."""
    l_mtc = muscles.mtc_length(theta, st.mp)
    f_se = muscles.tendon_force(l_mtc - l_ce, st.mp)
    M = muscles.moment_arms(theta, st.mp)
    return l_mtc, f_se, M.T @ f_se


def ce_velocity(l_ce, l_mtc, a, mp: MuscleParams):
    """g(l_CE) = f_v⁻¹(F_SE(l_MTC - l_CE) / (max(a f_l(l_CE), ε_a) F_max)), elementwise."""
    f_max = jnp.asarray(mp.f_max, dtype=l_ce.dtype)
    f_se = muscles.tendon_force(l_mtc - l_ce, mp)
    afl = jnp.maximum(a * muscles.force_length(l_ce, mp), _AFL_MIN)
    return muscles.force_velocity_inverse(f_se / (afl * f_max), mp)


def ce_step(l_ce, l_mtc, a, dt, mp: MuscleParams):
    """Linearly implicit Euler: l_CE + dt g / (1 - dt g'), g' = ∂g/∂l_CE (elementwise jvp)."""
    g, dg = jax.jvp(lambda l: ce_velocity(l, l_mtc, a, mp), (l_ce,), (jnp.ones_like(l_ce),))
    denom = jnp.maximum(1.0 - dt * dg, 1.0)
    l_new = l_ce + dt * g / denom
    l_opt = jnp.asarray(mp.l_opt, dtype=l_ce.dtype)
    return jnp.clip(l_new, 0.05 * l_opt, 3.0 * l_opt)


def equilibrium_l_ce(l_mtc, a, mp: MuscleParams, iters: int = 50):
    """Isometric equilibrium h(l_CE) = F_SE(l_MTC - l_CE) - a F_max f_l(l_CE) = 0, elementwise.

    The root is found by bisection (robust, no derivative); its derivative with respect to
    l_MTC and a comes from the implicit function theorem, dl = -(∂h/∂l)⁻¹ (∂h/∂l_MTC dl_MTC +
    ∂h/∂a da), through one Newton step whose value is zero at the root.
    """
    l_opt = jnp.asarray(mp.l_opt, dtype=l_mtc.dtype)
    l_slack = jnp.asarray(mp.l_slack, dtype=l_mtc.dtype)
    f_max = jnp.asarray(mp.f_max, dtype=l_mtc.dtype)

    def h(l, l_mtc, a):
        return muscles.tendon_force(l_mtc - l, mp) - a * f_max * muscles.force_length(l, mp)

    lm0, a0 = jax.lax.stop_gradient(l_mtc), jax.lax.stop_gradient(a)
    lo = jnp.full_like(lm0, 0.05) * l_opt
    hi = jnp.maximum(lm0 - l_slack, lo)

    def body_(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        pos = h(mid, lm0, a0) > 0  # tendon force too high: CE must be longer
        return jnp.where(pos, mid, lo), jnp.where(pos, hi, mid)

    lo, hi = jax.lax.fori_loop(0, iters, body_, (lo, hi))
    root = 0.5 * (lo + hi)
    dh = jax.lax.stop_gradient(jax.jvp(lambda x: h(x, lm0, a0), (root,), (jnp.ones_like(root),))[1])
    dh = jnp.where(jnp.abs(dh) > 1e-9, dh, 1.0)
    return root - (h(root, l_mtc, a) - jax.lax.stop_gradient(h(root, lm0, a0))) / dh


def _joint_out_of_range(st: Statics, qpos):
    m = np.deg2rad(st.sp.joint_margin_deg)
    lo = np.deg2rad([st.jl.hip[0], st.jl.knee[0], st.jl.ankle[0]] * 2) - m
    hi = np.deg2rad([st.jl.hip[1], st.jl.knee[1], st.jl.ankle[1]] * 2) + m
    q = qpos[3:]
    return jnp.any((q < lo) | (q > hi))


def _phase(st: Statics, state: SimState):
    return state.t / st.stride_time + state.phase0


def step(st: Statics, mx, data, genome, profile, ref, state: SimState):
    """One step of one individual; returns (new state, grf (4, 2)) (the MJX data is not carried).

    genome: (9 + len(ctrl.tuned),) the scales s followed by the tuned controller gains.
    """
    qpos, qvel = state.qpos, state.qvel
    pos, vel, J = _contact_kinematics(st, qpos, qvel)
    grf, w = contact.contact_forces(pos, vel, state.anchor, st.body_weight, st.cp)
    load = jnp.stack([grf[0, 1] + grf[1, 1], grf[2, 1] + grf[3, 1]])

    thetas = jnp.stack([qpos[jnp.array(d)] for d in body.LEG_DOFS])       # (2, 3)
    l_mtc, f_se, tau_legs = jax.vmap(lambda th, lc: _leg_muscles(st, th, lc))(thetas, state.l_ce)

    share = load / (load.sum() + 1.0)
    thetadots = jnp.stack([qvel[jnp.array(d)] for d in body.LEG_DOFS])
    g = controller.gains_from(st.ctrl, genome[9:], st.ctrl.tuned)
    # hip x minus the load-weighted stance-foot x (SIMBICON's d; ControllerParams.track_cd)
    foot_x = 0.5 * (pos[0::2, 0] + pos[1::2, 0])
    d_stance = qpos[0] - ((load * foot_x).sum() + foot_x.mean()) / (load.sum() + 1.0)
    u = controller.excitation(genome[:9], profile, _phase(st, state), qpos[2], qvel[2], share, g,
                              st.ctrl, thetas, thetadots, ref, qvel[0] - st.speed, d_stance)

    ref_now = controller.sample_profile(ref, _phase(st, state)) if st.ctrl.reserve else None

    def reserve(qv):
        """(2, 3) reserve torques (ControllerParams.reserve), a function of q̇ for the implicit step."""
        th_d = jnp.stack([qv[jnp.array(d)] for d in body.LEG_DOFS])
        return controller.reserve_torques(thetas, th_d, ref_now, qpos[2], qv[2], share, g,
                                          qv[0] - st.speed, d_stance)

    def applied(qv):
        """Velocity-dependent generalized forces: ground contact, joint-limit damping and the
        reserve actuators (when on); the (2, 3) reserve torques ride along as an aux output."""
        g_, w_ = contact.contact_forces(pos, jnp.einsum("pcq,q->pc", J, qv), state.anchor,
                                        st.body_weight, st.cp)
        q = jnp.einsum("pcq,pc->q", J, g_) + body.joint_limit_torques(qpos, qv, st.jl)
        r = jnp.zeros((2, 3), qpos.dtype)
        if st.ctrl.reserve:
            r = reserve(qv)
            q = q.at[3:6].add(r[0]).at[6:9].add(r[1])
        return q, r

    q_ext, tau_res = applied(qvel)
    q_mus = jnp.zeros(9, qpos.dtype).at[3:6].set(tau_legs[0]).at[6:9].set(tau_legs[1])
    tau_res_sq = jnp.sum(tau_res ** 2)
    tau_sq = state.tau_sq + st.dt * jnp.stack([tau_res_sq, jnp.sum(tau_legs ** 2)])
    data = data.replace(qpos=qpos, qvel=qvel, qfrc_applied=q_ext + q_mus)
    if st.sp.integrator == "mjx_euler":
        data = _mjx_step(mx, data)
        qpos_new, qvel_new = data.qpos, data.qvel
    else:
        # Linearly implicit Euler in the velocity-dependent forces (like MuJoCo's
        # "implicitfast" for its own damping): (M - dt ∂Q/∂q̇) q̈ = qfrc_smooth.
        D, _ = jax.jacfwd(applied, has_aux=True)(qvel)
        data = _mjx_forward(mx, data)
        M = _mjx_full_m(mx, data)
        qacc = jnp.linalg.solve(M - st.dt * D, data.qfrc_smooth)
        qvel_new = qvel + st.dt * qacc
        qpos_new = qpos + st.dt * qvel_new   # hinge and slide joints only: exact
    data = data.replace(qpos=qpos_new, qvel=qvel_new)

    act = muscles.activation_step(state.act, u, st.dt, st.ap)
    l_ce = jax.vmap(lambda l, lm, a: ce_step(l, lm, a, st.dt, st.mp))(state.l_ce, l_mtc, act)
    anchor = contact.update_anchor(pos, vel, state.anchor, w, st.dt, st.cp)

    # Events: foot-contact flag with hysteresis; a rising edge is a heel strike.
    bw = st.body_weight
    on = jnp.where(state.foot_on, load > _OFF_BW * bw, load > _ON_BW * bw)
    # A touchdown counts as a heel strike only after a swing of at least _MIN_SWING stride times
    # (a foot bouncing off the ground is not a new step).
    strike = on & ~state.foot_on & (state.t - state.t_off > _MIN_SWING * st.stride_time)
    t_off = jnp.where(state.foot_on & ~on, state.t, state.t_off)
    phase0 = state.phase0
    if st.ctrl.phase_reset:
        phase0 = jnp.where(strike, -state.t / st.stride_time, phase0)
    if st.ctrl.phase_sync:
        # One gait clock for both legs, a SIMBICON-like state machine (ControllerParams.phase_sync)
        tau = -state.t / st.stride_time
        phase0 = jnp.where(strike[0], jnp.stack([tau, tau + 0.5]), phase0)
        phase0 = jnp.where(strike[1] & ~strike[0], jnp.stack([tau + 0.5, tau]), phase0)
        frac = jnp.mod((state.t + st.dt) / st.stride_time + phase0, 1.0)
        hold = jnp.any((frac > st.ctrl.phase_hold) & ~on)
        phase0 = jnp.where(hold, phase0 - st.dt / st.stride_time, phase0)

    t = state.t + st.dt
    com = body.trunk_com(st.geom, data.qpos, st.hip_height)
    new = dataclasses.replace(
        state, qpos=data.qpos, qvel=data.qvel, act=act, l_ce=l_ce, anchor=anchor, t=t,
        phase0=phase0, foot_on=on, t_off=t_off, heel_strikes=state.heel_strikes + strike.astype(jnp.int32),
        y_min=jnp.minimum(state.y_min, com[1]), y_max=jnp.maximum(state.y_max, com[1]),
        barrier_sum=state.barrier_sum + barrier(com[1], state.y_init, st.costp) * st.dt,
        tau_sq=tau_sq,
    )
    # Safety: divergence (non-finite) keeps the old state; a fall keeps the new one. Either way
    # the individual is frozen from here on.
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in
                                (new.qpos, new.qvel, new.act, new.l_ce, new.anchor)]))
    fell = ((com[1] < st.sp.fall_height_frac * state.y_init) | (jnp.abs(data.qpos[2]) > 1.2)
            | _joint_out_of_range(st, data.qpos))
    alive = state.alive & finite & ~fell
    just_died = state.alive & ~alive
    new = dataclasses.replace(new, alive=alive, fallen=state.fallen | (state.alive & finite & fell),
                              diverged=state.diverged | (state.alive & ~finite),
                              fall_time=jnp.where(just_died, t, state.fall_time))
    keep_new = state.alive & finite
    out = jax.tree_util.tree_map(lambda a, b: jnp.where(keep_new, a, b), new, state)
    # flags and fall time always come from `new`
    out = dataclasses.replace(out, alive=new.alive, fallen=new.fallen, diverged=new.diverged,
                              fall_time=new.fall_time)
    grf = jnp.where(keep_new, grf, 0.0)
    return out, grf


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


def _mjx_forward(mx, data):
    return import_mjx().forward(mx, data)


def _mjx_full_m(mx, data):
    return import_mjx().full_m(mx, data)


# ------------------------------------------------------------------------------------------
# Initial state
# ------------------------------------------------------------------------------------------

def initial_state(st: Statics, genome, profile, ref, q0_legs, qd0_legs, speed, dpitch=0.0) -> SimState:
    """The state at right heel strike, from the gait data (see docs/simulation.md).

    q0_legs, qd0_legs: (2, 3) joint angles / velocities of the right leg at 0 % and the left leg
    at 50 % of the cycle. The trunk is at θ_pitch,des with no pitch rate, the root moves forward
    at the data's speed, and the body is lowered until its lowest contact point touches y = 0.
    The muscles start at equilibrium: a = a_∞(u_d(0)), l_CE isometric (f_v = 1).
    """
    dtype = profile.dtype
    qpos = jnp.zeros(9, dtype).at[3:6].set(q0_legs[0]).at[6:9].set(q0_legs[1])
    qvel = jnp.zeros(9, dtype).at[0].set(speed).at[3:6].set(qd0_legs[0]).at[6:9].set(qd0_legs[1])
    phase0 = jnp.array([0.0, 0.5], dtype)
    g = controller.gains_from(st.ctrl, genome[9:], st.ctrl.tuned)
    qpos = qpos.at[2].set(g["theta_des"] + dpitch)      # dpitch: SimParams.robust_* perturbation
    pts = body.contact_points(st.geom, qpos, st.hip_height)
    qpos = qpos.at[1].set(-jnp.min(pts[:, 1]))
    u0 = controller.excitation(genome[:9], profile, phase0, qpos[2], 0.0, jnp.array([0.5, 0.5], dtype),
                               g, st.ctrl, q0_legs, qd0_legs, ref)
    a0 = jnp.clip(u0 / (st.ap.beta + (1.0 - st.ap.beta) * u0), st.ap.delta, 1.0)
    thetas = jnp.stack([q0_legs[0], q0_legs[1]])
    l_mtc = jax.vmap(lambda th: muscles.mtc_length(th, st.mp))(thetas)
    l_ce = jax.vmap(lambda lm, a: equilibrium_l_ce(lm, a, st.mp))(l_mtc, a0)
    pts = body.contact_points(st.geom, qpos, st.hip_height)
    com = body.trunk_com(st.geom, qpos, st.hip_height)
    zero = jnp.zeros((), dtype)
    return SimState(
        qpos=qpos, qvel=qvel, act=a0, l_ce=l_ce, anchor=pts[:, 0], t=zero, phase0=phase0,
        foot_on=jnp.array([True, True]), t_off=jnp.zeros(2, dtype), heel_strikes=jnp.zeros(2, jnp.int32),
        y_init=com[1], x_init=com[0], y_min=com[1], y_max=com[1], barrier_sum=zero,
        tau_sq=jnp.zeros(2, dtype),
        alive=jnp.array(True), fallen=jnp.array(False), diverged=jnp.array(False),
        fall_time=jnp.asarray(st.sp.t_final, dtype),
    )


# ------------------------------------------------------------------------------------------
# Rollout
# ------------------------------------------------------------------------------------------

def _summarize(st: Statics, state: SimState, trajectory) -> Summary:
    com = body.trunk_com(st.geom, state.qpos, st.hip_height)
    t_end = jnp.minimum(state.fall_time, st.sp.t_final)
    t_run = jnp.maximum(state.t, st.dt)
    # After a fall the barrier counts for the rest of the horizon at the trunk height of a body
    # on the ground (at most the fall threshold), whatever criterion stopped the run (low trunk,
    # pitch, joint range): otherwise a run that ends early by pitch or joint range with the trunk
    # still high would look better than one that keeps walking and dips.
    y_tail = jnp.minimum(com[1], st.sp.fall_height_frac * state.y_init)
    bar_tail = barrier(y_tail, state.y_init, st.costp) * (st.sp.t_final - state.t)
    return Summary(
        x_final=com[0], y_min=state.y_min, y_max=state.y_max, y_init=state.y_init,
        x_init=state.x_init,
        barrier_mean=(state.barrier_sum + jnp.maximum(bar_tail, 0.0)) / st.sp.t_final,
        fall_time=t_end, fallen=state.fallen | state.diverged, diverged=state.diverged,
        heel_strikes=state.heel_strikes,
        reserve_rms=jnp.sqrt(state.tau_sq[0] / (6.0 * t_run)),
        muscle_rms=jnp.sqrt(state.tau_sq[1] / (6.0 * t_run)),
        mean_speed=(com[0] - state.x_init) / jnp.minimum(t_run, t_end),
        t_final=jnp.asarray(st.sp.t_final, com.dtype), trajectory=trajectory,
    )


def rollout_one(st: Statics, mx, data0, genome, profile, ref, q0_legs, qd0_legs, speed, n_steps: int,
                record: bool = False, dpitch=0.0) -> Summary:
    """Simulate one individual for ``n_steps`` steps (pure; vmap it over s).

    profile: (T, 9) a_ff; ref: (T, 6) the data's right-leg joint angles and velocities.
    """
    state = initial_state(st, genome, profile, ref, q0_legs, qd0_legs, speed, dpitch)

    def one(carry, _):
        state = carry
        state, grf = step(st, mx, data0, genome, profile, ref, state)
        return state, grf

    if not record:
        state, _ = jax.lax.scan(one, state, None, length=n_steps)
        return _summarize(st, state, None)

    dec = st.sp.decimation
    n_rec = n_steps // dec

    def outer(state, _):
        state, grfs = jax.lax.scan(one, state, None, length=dec)
        frame = {"time": state.t, "qpos": state.qpos, "qvel": state.qvel, "act": state.act,
                 "grf": grfs[-1], "alive": state.alive,
                 "trunk_com": body.trunk_com(st.geom, state.qpos, st.hip_height)}
        return state, frame

    state, traj = jax.lax.scan(outer, state, None, length=n_rec)
    return _summarize(st, state, traj)


class Simulator:
    """The batched, jitted, differentiable simulator (one MJX model, one gait, one controller).

    >>> sim = Simulator(sim_params=SimParams(t_final=1.0))
    >>> summary = sim.evaluate(jnp.asarray([PAPER_S]))      # (P, 9) -> Summary (leading P)
    >>> c = sim.cost(jnp.asarray([PAPER_S]))                  # (P,) finite costs, differentiable
    """

    def __init__(self, gait=None, *, sim_params: SimParams = SimParams(),
                 controller: ControllerParams = ControllerParams(),
                 cost_params: CostParams = CostParams(), body_params: BodyParams | None = None,
                 muscle_params: MuscleParams = MuscleParams(),
                 activation_params: ActivationParams = ActivationParams(),
                 estimation_params: EstimationParams = EstimationParams(),
                 contact_params: ContactParams = ContactParams(),
                 joint_limits: JointLimitParams = JointLimitParams(),
                 dtype=jnp.float32):
        from .gaitdata import load_gait

        mjx = import_mjx()

        if not (sim_params.t_final > 0):
            raise ValueError(f"t_final must be > 0, got {sim_params.t_final}")
        if not (0 < sim_params.dt <= 0.01):
            raise ValueError(f"dt must be in (0, 0.01] s, got {sim_params.dt}")
        self.gait = load_gait() if gait is None else gait
        bp = body_params or BodyParams(mass=float(self.gait.body_mass))
        self.body_params = bp
        self.geom = body.geometry(bp)
        self.mj_model = body.build_model(bp, sim_params.dt)
        self.mx = mjx.put_model(self.mj_model)
        self.data0 = mjx.make_data(self.mx)
        self.statics = Statics(
            geom=self.geom, hip_height=self.geom.l_thigh + self.geom.l_shank + self.geom.ankle_height,
            body_weight=bp.mass * 9.81, stride_time=float(self.gait.stride_time),
            speed=float(self.gait.speed), dt=sim_params.dt,
            mp=muscle_params, ap=activation_params, cp=contact_params, jl=joint_limits,
            ctrl=controller, costp=cost_params, sp=sim_params)
        self.sim_params = sim_params
        self.controller = controller
        self.cost_params = cost_params
        self.dtype = dtype
        self.feedforward = activations.feedforward_profile(self.gait, muscle_params, activation_params,
                                                           estimation_params)
        legs = self.gait.both_legs()
        T = legs.angles.shape[1]
        half = (T - 1) // 2
        self._profile = jnp.asarray(self.feedforward, dtype)
        #: (T, 9) the right leg's data: angles, velocities (rad, rad/s), moments (N·m).
        self._ref = jnp.asarray(np.concatenate([legs.angles[0], legs.velocities[0], legs.torques[0]],
                                               axis=1), dtype)
        self._q0 = jnp.asarray(np.stack([legs.angles[0, 0], legs.angles[0, half]]), dtype)
        self._qd0 = jnp.asarray(np.stack([legs.velocities[0, 0], legs.velocities[0, half]]), dtype)
        bad = [k for k in controller.tuned if k not in _controller.GAIN_NAMES]
        if bad:
            raise ValueError(f"unknown tuned controller gain(s) {bad}; choose from {_controller.GAIN_NAMES}")
        #: Genome length: the 9 scales s, then the tuned gains (ControllerParams.tuned).
        self.genome_size = 9 + len(controller.tuned)
        self.n_steps = int(round(sim_params.t_final / sim_params.dt))
        self.t_final = self.n_steps * sim_params.dt
        self.l_dist = float(self.gait.speed) * self.t_final
        self._evaluate = jax.jit(self._evaluate_impl, static_argnames=("record",))
        self._cost = jax.jit(self._cost_impl)

    # pure implementations (jitted in __init__) --------------------------------------------
    def _evaluate_impl(self, s_batch, record=False):
        f = lambda s: rollout_one(self.statics, self.mx, self.data0, s, self._profile, self._ref, self._q0,
                                  self._qd0, jnp.asarray(self.gait.speed, self.dtype), self.n_steps,
                                  record)
        return jax.vmap(f)(s_batch.astype(self.dtype))

    def _perturbations(self):
        """(K,) speed factors and (K,) pitch offsets of SimParams.robust_samples; index 0 nominal,
        the others on a deterministic low-discrepancy (golden-angle) spread over the box."""
        sp = self.sim_params
        K = max(int(sp.robust_samples), 1)
        k = np.arange(1, K)
        u = 2.0 * np.mod(k * 0.6180339887, 1.0) - 1.0
        w = 2.0 * np.mod(k * 0.7548776662 + 0.5, 1.0) - 1.0
        fv = np.concatenate([[1.0], 1.0 + sp.robust_dv * u])
        dp = np.concatenate([[0.0], sp.robust_dpitch * w])
        return jnp.asarray(fv, self.dtype), jnp.asarray(dp, self.dtype)

    def _cost_impl(self, s_batch):
        if self.sim_params.robust_samples <= 1:
            return cost_fn(self._evaluate_impl(s_batch), self.l_dist, self.cost_params)
        # Robustness (SimParams.robust_samples): vmap over individual × perturbation, reduce per
        # individual.
        fv, dp = self._perturbations()
        v0 = jnp.asarray(self.gait.speed, self.dtype)
        f = lambda s, fvk, dpk: rollout_one(self.statics, self.mx, self.data0, s, self._profile,
                                            self._ref, self._q0, self._qd0, v0 * fvk,
                                            self.n_steps, False, dpk)
        f_k = jax.vmap(f, in_axes=(None, 0, 0))
        out = jax.vmap(lambda s: f_k(s, fv, dp))(s_batch.astype(self.dtype))   # leading (P, K)
        c = cost_fn(out, self.l_dist, self.cost_params)
        return jnp.max(c, axis=1) if self.sim_params.robust_reduce == "max" else jnp.mean(c, axis=1)

    # public API -----------------------------------------------------------------------------
    def evaluate(self, s_batch, record: bool = False) -> Summary:
        """Roll out a population: s_batch (P, 9) -> :class:`Summary` with a leading axis P."""
        s_batch = jnp.asarray(s_batch)
        if s_batch.ndim != 2 or s_batch.shape[1] != self.genome_size:
            raise ValueError(f"s_batch must have shape (P, {self.genome_size}), got {tuple(s_batch.shape)}")
        return self._evaluate(s_batch, record=record)

    def cost(self, s_batch):
        """(P,) finite costs C (:mod:`jaxgait.cost`); jittable and differentiable in s_batch."""
        return self._cost(jnp.asarray(s_batch))

    def cost_fn(self):
        """The pure function s_batch -> (P,) costs (to compose with jax.grad / jax.jit)."""
        return self._cost_impl
