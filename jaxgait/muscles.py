"""Hill-type muscle-tendon units of [KJ] §2.2 (Tables 1-2), as pure jittable functions.

Angle convention of the project (radians): θ = (θ_hip, θ_knee, θ_ankle) with hip flexion +,
knee flexion + and ankle dorsiflexion +. The hip angle is the thigh relative to the trunk.

Table 2 of the paper is written for a knee angle θ_k that is negative in flexion (the OpenSim
sign): only then do rows 3 (BFSH) and 4 (vasti) act as knee flexor and extensor over the whole
walking range. :func:`mtc_length` therefore evaluates Table 2 at θ_k = -θ_knee. Two slips of
Table 2 are fixed (docs/parameters.md):

* row 8 uses θ_o,7; it should be θ_o,8 (both are π/6, so the numbers do not change);
* row 9 reads cos(θ_a - θ_o,9); with θ_o,9 = π/2 that makes gastrocnemius a dorsiflexor. Rows 5
  and 6 use θ_a + θ_o, and so does the fixed row 9, which then matches soleus (row 6) at the
  ankle, as a plantarflexor.

Moment arms are M(θ) = -∂l_MTC/∂θ (``jax.jacfwd``; no hand-written derivative), so that the
joint torques are τ = Mᵀ F_SE with τ positive towards positive angles (virtual work).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .params import ANATOMICAL_ACTION, MUSCLE_SETS, ActivationParams, GH10Geometry, MuscleParams


def _p(mp: MuscleParams):
    a = mp.arrays()
    return {k: jnp.asarray(v) for k, v in a.items()}


def mtc_length(theta: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """l_MTC(θ) of the geometry ``mp.geometry``: Table 2 of [KJ] ("kimjo") or [GH10] ("gh10").

    Args:
      theta: (..., 3) joint angles (hip, knee, ankle), rad, project convention.
    Returns:
      (..., 9) muscle-tendon lengths (m).
    """
    if mp.geometry == "gh10":
        return mtc_length_gh10(theta, mp)
    if mp.geometry != "kimjo":
        raise ValueError(f"unknown muscle geometry {mp.geometry!r} (choose from {', '.join(MUSCLE_SETS)})")
    return mtc_length_kimjo(theta, mp)


def _gh10_arrays(geo: GH10Geometry = GH10Geometry()):
    """(A ρ r0, φ_max, φ_ref) as (9, 3) numpy arrays (rad), A the anatomical action."""
    A = ANATOMICAL_ACTION.astype(np.float64)
    arm = A * np.asarray(geo.rho) * np.asarray(geo.r0)
    return arm, np.deg2rad(geo.phi_max_deg), np.deg2rad(geo.phi_ref_deg)


#: Offsets φ = φ0 - θ from the project's angles to [GH10]'s interior angles (hip, knee, ankle).
_PHI0 = np.array([np.pi, np.pi, np.pi / 2])


def mtc_length_gh10(theta: jnp.ndarray, mp: MuscleParams, geo: GH10Geometry = GH10Geometry()) -> jnp.ndarray:
    """l_MTC = l_opt + l_slack + Σ_j Δl_j of [GH10] (:class:`jaxgait.params.GH10Geometry`):

        hip:          Δl = -A ρ r0 (θ_hip - θ_ref),  θ_ref = π - φ_ref
        knee, ankle:  Δl = A ρ r0 [sin(φ - φ_max) - sin(φ_ref - φ_max)],  φ = φ0 - θ
    """
    p = _p(mp)
    arm, phi_max, phi_ref = _gh10_arrays(geo)
    dt = theta.dtype
    phi = jnp.asarray(_PHI0, dt) - theta                                  # (..., 3)
    hip = -arm[:, 0] * (theta[..., None, 0] - (np.pi - phi_ref[:, 0]))    # (..., 9)
    cos_j = (jnp.sin(phi[..., None, 1:] - phi_max[:, 1:]) - np.sin(phi_ref[:, 1:] - phi_max[:, 1:]))
    dist = jnp.sum(jnp.asarray(arm[:, 1:], dt) * cos_j, axis=-1)
    return p["l_slack"] + p["l_opt"] + hip.astype(dt) + dist


def moment_arms_gh10(theta: jnp.ndarray, geo: GH10Geometry = GH10Geometry()) -> jnp.ndarray:
    """Closed form of -∂l_MTC/∂θ for [GH10]: (9, 3), A ρ r0 at the hip, A ρ r0 cos(φ - φ_max)
    at the knee and ankle (θ of shape (3,))."""
    arm, phi_max, _ = _gh10_arrays(geo)
    phi = jnp.asarray(_PHI0, theta.dtype) - theta
    c = jnp.concatenate([jnp.ones((9, 1), theta.dtype), jnp.cos(phi[None, 1:] - phi_max[:, 1:])], axis=1)
    return jnp.asarray(arm, theta.dtype) * c


def mtc_length_kimjo(theta: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """l_MTC(θ) = l_slack + l_opt + f(θ, θ_o) of Table 2 of [KJ] (θ: (..., 3) -> (..., 9))."""
    p = _p(mp)
    to = p["theta_o"]
    th, tk_proj, ta = theta[..., 0], theta[..., 1], theta[..., 2]
    tk = -tk_proj  # Table 2's knee angle is negative in flexion
    rh, rk, rb, rta, ra = mp.r_hip, mp.r_knee, mp.r_knee_bi, mp.r_ta, mp.r_ankle
    knee_bi = rb * (1.0 - jnp.cos(tk))
    f = jnp.stack(
        [
            -rh * (th - to[0]),
            +rh * (th - to[1]),
            +rk * jnp.cos(tk - to[2]),
            -rk * jnp.cos(tk - to[3]),
            +rta * jnp.cos(ta + to[4]),
            -ra * jnp.cos(ta + to[5]),
            -rh * (th - to[6]) + knee_bi,
            +rh * (th - to[7]) - knee_bi,    # Table 2 prints θ_o,7 here (slip; equal values)
            -ra * jnp.cos(ta + to[8]) - knee_bi,  # Table 2 prints θ_a - θ_o,9 (sign slip)
        ],
        axis=-1,
    )
    return p["l_slack"] + p["l_opt"] + f


def moment_arms(theta: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """M(θ) = -∂l_MTC/∂θ, shape (9, 3) for one leg's θ of shape (3,): closed form for "gh10",
    ``jax.jacfwd`` of Table 2 for "kimjo"."""
    if mp.geometry == "gh10":
        return moment_arms_gh10(theta)
    return -jax.jacfwd(lambda t: mtc_length(t, mp))(theta)


def mtc_velocity(theta: jnp.ndarray, theta_dot: jnp.ndarray, mp: MuscleParams = MuscleParams()):
    """(l_MTC, l̇_MTC) = (f(θ), ∇_θ f · θ̇) via one ``jax.jvp``; θ, θ̇ of shape (3,)."""
    return jax.jvp(lambda t: mtc_length(t, mp), (theta,), (theta_dot,))


def force_length(l_ce: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """f_l(l_CE) = exp(c |(l_CE - l_opt) / (l_opt w)|³), c = ln 0.05."""
    l_opt = _p(mp)["l_opt"]
    return jnp.exp(mp.c * jnp.abs((l_ce - l_opt) / (l_opt * mp.width)) ** 3)


def _vmax(mp: MuscleParams):
    """(9,) v_max = -vmax_factor l_opt (m/s, shortening negative)."""
    l_opt = _p(mp)["l_opt"]
    return -jnp.asarray(mp.vmax_factor, l_opt.dtype) * l_opt


def force_velocity(v_ce: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """f_v(l̇_CE), both branches of [KJ]; v_max = -vmax_factor l_opt (shortening negative).

        f_v = (v_max - v) / (v_max + K v)                      v < 0 (shortening), clipped ≥ 0
        f_v = N + (N - 1) (v_max + v) / (7.56 K v - v_max)     v ≥ 0 (lengthening)
    """
    vmax = _vmax(mp)
    K, N = mp.K, mp.N
    v_s = jnp.minimum(v_ce, 0.0)
    v_l = jnp.maximum(v_ce, 0.0)
    short = (vmax - v_s) / (vmax + K * v_s)
    leng = N + (N - 1.0) * (vmax + v_l) / (7.56 * K * v_l - vmax)
    return jnp.where(v_ce < 0.0, jnp.maximum(short, 0.0), leng)


def force_velocity_max(mp: MuscleParams = MuscleParams()) -> float:
    """Lengthening asymptote lim_{v→∞} f_v = N + (N - 1) / (7.56 K)."""
    return mp.N + (mp.N - 1.0) / (7.56 * mp.K)


def force_velocity_inverse(r: jnp.ndarray, mp: MuscleParams = MuscleParams(),
                           margin: float = 1e-3) -> jnp.ndarray:
    """f_v⁻¹(r): the CE velocity at which f_v = r (m/s).

    r is clipped to [0, (1 - margin) f_v,max] so that the lengthening branch stays finite.
        r < 1:  v = v_max (1 - r) / (1 + K r)
        r ≥ 1:  v = v_max (r - 1) / (7.56 K (r - N) - (N - 1))
    """
    vmax = _vmax(mp)
    K, N = mp.K, mp.N
    r = jnp.clip(r, 0.0, (1.0 - margin) * force_velocity_max(mp))
    r_s = jnp.minimum(r, 1.0)
    r_l = jnp.maximum(r, 1.0)
    v_short = vmax * (1.0 - r_s) / (1.0 + K * r_s)
    v_long = vmax * (r_l - 1.0) / (7.56 * K * (r_l - N) - (N - 1.0))
    return jnp.where(r < 1.0, v_short, v_long)


def tendon_force(l_se: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """F_SE(l_SE) = F_max ((l_SE - l_slack) / (ε l_slack))² for l_SE > l_slack, else 0."""
    p = _p(mp)
    strain = jnp.maximum(l_se - p["l_slack"], 0.0) / (mp.ref_strain * p["l_slack"])
    return p["f_max"] * strain**2


def tendon_length_from_x(x: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """l_SE = l_slack + ε l_slack √x, the inverse of x = F_SE / F_max."""
    l_slack = _p(mp)["l_slack"]
    return l_slack + mp.ref_strain * l_slack * jnp.sqrt(jnp.maximum(x, 0.0))


def x_upper_bound(l_mtc: jnp.ndarray, mp: MuscleParams = MuscleParams()) -> jnp.ndarray:
    """The QP's upper bound ((l_MTC - l_slack) / (ε l_slack))², 0 when l_MTC ≤ l_slack."""
    l_slack = _p(mp)["l_slack"]
    return (jnp.maximum(l_mtc - l_slack, 0.0) / (mp.ref_strain * l_slack)) ** 2


def activation_rate(a: jnp.ndarray, u: jnp.ndarray, ap: ActivationParams = ActivationParams()):
    """ȧ = (u - (β + (1 - β) u) a) / τ_act  ([KJ] Eq. 1, after [Z89])."""
    return (u - (ap.beta + (1.0 - ap.beta) * u) * a) / ap.tau_act


def activation_step(a, u, dt, ap: ActivationParams = ActivationParams()):
    """Exact step of the activation ODE for u held over dt (it is linear in a), then a ∈ [δ, 1].

    With k = (β + (1 - β) u)/τ_act and a_∞ = u / (β + (1 - β) u):
    a(t + dt) = a_∞ + (a - a_∞) exp(-k dt). Unconditionally stable for any dt.
    """
    u = jnp.clip(u, 0.0, 1.0)
    denom = ap.beta + (1.0 - ap.beta) * u
    a_inf = u / denom
    a_new = a_inf + (a - a_inf) * jnp.exp(-denom / ap.tau_act * dt)
    return jnp.clip(a_new, ap.delta, 1.0)


# --------------------------------------------------------------------------------------------
# CE-SE dynamics (the forward muscle model of the simulator)
# --------------------------------------------------------------------------------------------

#: Guard on a f_l in the CE velocity (the "usual guard for a f_l -> 0").
_AFL_MIN = 1e-2


def ce_velocity(l_ce, l_mtc, a, mp: MuscleParams):
    """g(l_CE) = f_v⁻¹(F_SE(l_MTC - l_CE) / (max(a f_l(l_CE), ε_a) F_max)), elementwise."""
    f_max = jnp.asarray(mp.f_max, dtype=l_ce.dtype)
    f_se = tendon_force(l_mtc - l_ce, mp)
    afl = jnp.maximum(a * force_length(l_ce, mp), _AFL_MIN)
    return force_velocity_inverse(f_se / (afl * f_max), mp)


def ce_step(l_ce, l_mtc, a, dt, mp: MuscleParams, unroll: bool = False):
    """One step of l̇_CE = g(l_CE) (:func:`ce_velocity`), by ``mp.ce_solver``:

    * "linear_implicit": l_CE + dt g / (1 - dt g'), g' = ∂g/∂l_CE (elementwise jvp);
    * "backward_euler": :func:`ce_step_backward_euler`, with ``mp.ce_bisection_steps`` and
      ``mp.ce_clip_polish``.

    Either way the result is clipped to [0.05, 3] l_opt.
    """
    if mp.ce_solver == "backward_euler":
        return ce_step_backward_euler(l_ce, l_mtc, a, dt, mp, iters=int(mp.ce_bisection_steps), unroll=unroll,
                                      clip_polish=bool(mp.ce_clip_polish))
    if mp.ce_solver != "linear_implicit":
        raise ValueError(f"unknown ce_solver {mp.ce_solver!r} (choose from linear_implicit, backward_euler)")
    g, dg = jax.jvp(lambda l: ce_velocity(l, l_mtc, a, mp), (l_ce,), (jnp.ones_like(l_ce),))
    denom = jnp.maximum(1.0 - dt * dg, 1.0)
    l_new = l_ce + dt * g / denom
    l_opt = jnp.asarray(mp.l_opt, dtype=l_ce.dtype)
    return jnp.clip(l_new, 0.05 * l_opt, 3.0 * l_opt)


#: Bisection steps of the backward-Euler CE step: the bracket of width dt (v_max + v_len) ≈
#: 0.03 l_opt at dt = 0.25 ms shrinks to ≈ 5e-7 l_opt (≈ 4e-8 m, a few float32 ulps of l_MTC).
#: The simulator takes a set's ``MuscleParams.ce_bisection_steps``, whose default this is.
CE_BISECTION_STEPS = MuscleParams.ce_bisection_steps


def ce_step_backward_euler(l_ce, l_mtc, a, dt, mp: MuscleParams, iters: int = CE_BISECTION_STEPS,
                           unroll: bool = False, clip_polish: bool = False):
    """Backward Euler: the root l_new of h(l_new) = l_new - l_CE - dt g(l_new), elementwise.

    g ∈ [-v_max, v_len] (v_len: f_v⁻¹ at its lengthening clip), so h(l_CE - dt v_max) ≤ 0 ≤
    h(l_CE + dt v_len) and bisection on that bracket always converges. Unlike the linearly
    implicit step it cannot overshoot the tendon's slack point: a step into slack (F_SE = 0,
    g = -v_max) has h > 0. The derivative with respect to l_CE, l_MTC and a is that of the root
    (implicit function theorem), through one Newton step from the bisection's root.
    ``unroll``: the bisection as straight-line code that XLA fuses (SimParams.unroll), not a
    loop; the same operations.
    ``clip_polish``: keep the Newton step inside the bisection's final bracket [lo, hi]. Where h
    is far from linear across the bracket (at kinks of g) the unclipped step can land thousands
    of bracket widths away: on random gh10 states up to 1.4e-3 l_opt from the root, against 4e-6
    clipped (experiments/ce_step_accuracy.py, docs/benchmarks.md). Off by default, so that the
    simulator's step, and every saved run, stay as they are until the integrator is re-decided.
    """
    dt = jnp.asarray(dt, l_ce.dtype)
    v_max = jnp.asarray(mp.vmax(), l_ce.dtype)
    v_len = force_velocity_inverse(jnp.full_like(l_ce, 2.0 * force_velocity_max(mp)), mp)
    l0, lm0, a0 = (jax.lax.stop_gradient(v) for v in (l_ce, l_mtc, a))

    def h(x, l, lm, aa):
        return x - l - dt * ce_velocity(x, lm, aa, mp)

    def body_(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        pos = h(mid, l0, lm0, a0) > 0
        return jnp.where(pos, lo, mid), jnp.where(pos, mid, hi)

    lo, hi = jax.lax.fori_loop(0, iters, body_, (l0 - dt * v_max, l0 + dt * v_len), unroll=True if unroll else 1)
    root = 0.5 * (lo + hi)
    dh = jax.lax.stop_gradient(jax.jvp(lambda x: h(x, l0, lm0, a0), (root,), (jnp.ones_like(root),))[1])
    dh = jnp.where(jnp.abs(dh) > 1e-6, dh, 1.0)
    # one Newton step from the bisection's root: its value is the root refined to second order
    # (so the step is a smooth function of its inputs, not piecewise constant at the bracket's
    # width), its derivative that of the root (implicit function theorem).
    l_new = root - h(root, l_ce, l_mtc, a) / dh
    if clip_polish:                              # the derivative stays the root's inside the bracket
        l_new = root + jnp.clip(l_new - root, jax.lax.stop_gradient(lo - root), jax.lax.stop_gradient(hi - root))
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
        return tendon_force(l_mtc - l, mp) - a * f_max * force_length(l, mp)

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


