"""Inverse-forward consistency of the muscle model (issue 9 §3): does the feed-forward make the
data's torques?

The forward muscle model of the simulator is driven along the data's joint trajectories with the
joints *prescribed* (not simulated), both legs:

* θ(t): the data's cycle read at the phase φ = t / T_stride (right leg) and φ - ½ (left leg),
  through the same Fourier series as :meth:`jaxgait.gaitdata.GaitData.both_legs`;
* the excitation u(t) (one of two variants):

  - ``"feed_a"`` (the paper, [KJ] §2.4: the estimated activation a is fed as the excitation):
    u = a_ff(φ), the right leg's profile of :func:`jaxgait.activations.feedforward_profile`
    read by periodic linear interpolation, as the controller reads it with s = 1
    (:func:`jaxgait.control.paper.sample_profile`);
  - ``"invert"`` (activation dynamics inverted): u solving ȧ = (u - (β + (1 - β)u) a)/τ_act for
    the same a(t) = a_ff(φ) and its rate ȧ (the slope of the interpolant),
    u = (τ_act ȧ + β a) / (1 - (1 - β) a), clipped to [0, 1];

* activation dynamics: :func:`jaxgait.muscles.activation_step` (exact step, a ∈ [δ, 1]); then the
  CE-SE dynamics: :func:`jaxgait.muscles.ce_step` at the simulator's dt, in the simulator's order
  (forces from the state at t_k, a_{k+1} from u_k, l_CE,k+1 from a_{k+1} and l_MTC(θ_k));
* l_CE(0) = :func:`jaxgait.muscles.equilibrium_l_ce` (l_MTC(θ(0)), a(0)), a(0) = a_ff(0).

The muscles' joint torques τ = Mᵀ(θ) F_SE are compared with the data's torques over one cycle
after ``warmup`` cycles: per leg and joint, RMS(τ_muscles - τ_data) / RMS(τ_data).

One ``lax.scan`` over the steps, jitted; the (steps, 2, 9) l_MTC and u tracks are computed
before the scan (vectorised), so the loop holds only the two muscle states.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import activations, muscles
from .params import (ActivationParams, EstimationParams, JOINT_NAMES, MuscleParams, SimParams)

VARIANTS = ("feed_a", "invert")
#: Which activation estimate a_ff is: per frame ([KJ] §2.3) or over the cycle (jaxgait.cycle_estimate).
ESTIMATES = ("frame", "cycle")
#: Target of issue 9 §3 for the default geometry: RMS error ≤ 10 % of each joint's torque RMS.
TARGET_REL_RMS = 0.10


@dataclass(frozen=True)
class Consistency:
    """The compared cycle (n steps after the warm-up), numpy arrays.

    t: (n,) s; tau_model, tau_data: (2, n, 3) N·m (legs: right, left; joints: hip, knee, ankle);
    rms_err, tau_rms, rel: (2, 3) RMS(τ_model - τ_data), RMS(τ_data) and their ratio;
    a, u: (2, n, 9) the activation and the excitation; f_se: (2, n, 9) N; l_ce: (2, n, 9) m.
    """

    variant: str
    muscles: str
    dt: float
    t: np.ndarray
    tau_model: np.ndarray
    tau_data: np.ndarray
    rms_err: np.ndarray
    tau_rms: np.ndarray
    rel: np.ndarray
    a: np.ndarray
    u: np.ndarray
    f_se: np.ndarray
    l_ce: np.ndarray
    estimate: str = "frame"       # which a_ff: "frame", "cycle" or "given" (a profile passed in)

    def summary(self) -> dict:
        """JSON-ready summary: rel RMS per leg and joint, the worst, and the target check."""
        legs = ("right", "left")
        per = {leg: dict(zip(JOINT_NAMES, map(float, self.rel[k]))) for k, leg in enumerate(legs)}
        err = {leg: dict(zip(JOINT_NAMES, map(float, self.rms_err[k]))) for k, leg in enumerate(legs)}
        ref = {leg: dict(zip(JOINT_NAMES, map(float, self.tau_rms[k]))) for k, leg in enumerate(legs)}
        worst = float(np.max(self.rel))
        return {"variant": self.variant, "estimate": self.estimate, "muscles": self.muscles, "dt": self.dt,
                "rel_rms": per, "rms_err_Nm": err, "tau_rms_Nm": ref, "worst_rel_rms": worst,
                "target_rel_rms": TARGET_REL_RMS, "target_met": worst <= TARGET_REL_RMS}


def periodic_interp(profile: np.ndarray, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Periodic linear interpolation of a (T, K) profile on pct 0..100 (row T-1 = row 0) at
    ``phase`` (any shape, cycles): (value, d value / d phase), each (..., K). The value is the
    controller's a_ff(φ) (:func:`jaxgait.control.paper.sample_profile`); the slope is that of
    the same piecewise-linear interpolant."""
    prof = np.asarray(profile, np.float64)
    n = prof.shape[0] - 1
    x = np.mod(np.asarray(phase, np.float64), 1.0) * n
    i0 = np.clip(np.floor(x).astype(np.int64), 0, n - 1)
    f = (x - i0)[..., None]
    value = (1.0 - f) * prof[i0] + f * prof[i0 + 1]
    slope = (prof[i0 + 1] - prof[i0]) * n
    return value, slope


def invert_activation(a, a_dot, ap: ActivationParams = ActivationParams(), clip: bool = True):
    """u with ȧ = (u - (β + (1 - β) u) a) / τ_act:  u = (τ_act ȧ + β a) / (1 - (1 - β) a),
    clipped to [0, 1] (``clip``; unclipped it shows how far ȧ is from reachable)."""
    a = np.asarray(a, np.float64)
    u = (ap.tau_act * np.asarray(a_dot, np.float64) + ap.beta * a) / (1.0 - (1.0 - ap.beta) * a)
    return np.clip(u, 0.0, 1.0) if clip else u


def _tracks(gait, profile, t, mp: MuscleParams, ap: ActivationParams, variant: str):
    """θ (n, 2, 3), τ_data (n, 2, 3), l_MTC (n, 2, 9), M (n, 2, 9, 3), u (n, 2, 9), a_ff (n, 2, 9)."""
    phase = np.stack([t / gait.stride_time, t / gait.stride_time - 0.5], axis=1)   # (n, 2)
    s = gait.sample(phase)
    a_ff, slope = periodic_interp(profile, phase)
    if variant == "feed_a":
        u = np.clip(a_ff, 0.0, 1.0)
    elif variant == "invert":
        u = invert_activation(a_ff, slope / gait.stride_time, ap)
    else:
        raise ValueError(f"unknown variant {variant!r} (choose from {', '.join(VARIANTS)})")
    th = jnp.asarray(s.angles)
    l_mtc = jax.jit(lambda q: muscles.mtc_length(q, mp))(th)
    M = jax.jit(jax.vmap(jax.vmap(lambda q: muscles.moment_arms(q, mp))))(th)
    return s.angles, s.torques, l_mtc, M, u, a_ff


@partial(jax.jit, static_argnames=("mp", "ap", "dt"))
def simulate(l_mtc, u, a0, mp: MuscleParams, ap: ActivationParams, dt: float):
    """The simulator's muscle dynamics along prescribed l_MTC: (n, L, 9) tracks -> (a, l_CE,
    F_SE), each (n, L, 9), at the start of every step (F_SE from the state at t_k)."""
    l_ce0 = jax.vmap(lambda lm, a: muscles.equilibrium_l_ce(lm, a, mp))(l_mtc[0], a0)

    def one(carry, inp):
        act, l_ce = carry
        lm, uk = inp
        f_se = muscles.tendon_force(lm - l_ce, mp)
        act_new = muscles.activation_step(act, uk, dt, ap)
        l_new = jax.vmap(lambda l, m, a: muscles.ce_step(l, m, a, dt, mp))(l_ce, lm, act_new)
        return (act_new, l_new), (act, l_ce, f_se)

    _, out = jax.lax.scan(one, (a0, l_ce0), (l_mtc, u))
    return out


def run(gait=None, *, mp: MuscleParams | None = None, variant: str = "feed_a",
        ap: ActivationParams = ActivationParams(), ep: EstimationParams = EstimationParams(),
        dt: float = SimParams().dt, warmup: int = 1, dtype=jnp.float32,
        estimate: str = "frame", profile=None) -> Consistency:
    """Drive the forward muscle model along the data (module docstring) and compare torques.

    ``mp``: the muscle set (default :func:`jaxgait.params.muscle_set` of ``DEFAULT_MUSCLES``);
    the feed-forward a_ff is estimated with the same ``mp``, ``ap``, ``ep``: per frame
    (``estimate="frame"``, [KJ] §2.3, :func:`jaxgait.activations.feedforward_profile`) or over
    the cycle with activation dynamics (``"cycle"``, :func:`jaxgait.cycle_estimate.estimate_cycle`),
    or given as ``profile`` (R, 9) on R equally spaced phases 0..1 (row R - 1 = row 0). ``dtype``: of the muscle dynamics
    (float32, as the simulator's default; float64 needs ``jax_enable_x64``).
    """
    from .gaitdata import load_gait
    from .params import DEFAULT_MUSCLES, muscle_set

    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r} (choose from {', '.join(VARIANTS)})")
    if not (dt > 0):
        raise ValueError(f"dt must be > 0, got {dt}")
    if estimate not in ESTIMATES:
        raise ValueError(f"unknown estimate {estimate!r} (choose from {', '.join(ESTIMATES)})")
    gait = load_gait() if gait is None else gait
    mp = muscle_set(DEFAULT_MUSCLES) if mp is None else mp
    given = profile is not None
    if given:
        profile = np.asarray(profile, np.float64)
        if profile.ndim != 2 or profile.shape[0] < 2 or profile.shape[1] != 9:
            raise ValueError(f"profile must have shape (R >= 2, 9), got {profile.shape}")
        if not np.all(np.isfinite(profile)) or not np.allclose(profile[0], profile[-1]):
            raise ValueError("profile must be finite and periodic (its last row equal to its first)")
    elif estimate == "cycle":
        from .cycle_estimate import estimate_cycle
        profile = estimate_cycle(gait, mp, ap, ep, dt=dt).a
    else:
        profile = activations.feedforward_profile(gait, mp, ap, ep)
    n_cycle = int(round(gait.stride_time / dt))
    n = (warmup + 1) * n_cycle
    t = np.arange(n) * dt
    theta, tau_data, l_mtc, M, u, a_ff = _tracks(gait, profile, t, mp, ap, variant)
    a0 = jnp.asarray(np.clip(a_ff[0], ap.delta, 1.0), dtype)
    act, l_ce, f_se = simulate(jnp.asarray(l_mtc, dtype), jnp.asarray(u, dtype), a0, mp, ap, float(dt))
    sl = slice(warmup * n_cycle, n)
    f_se = np.asarray(f_se, np.float64)[sl]                               # (m, 2, 9)
    tau_model = np.einsum("tlmj,tlm->tlj", np.asarray(M, np.float64)[sl], f_se)
    tau_d = np.asarray(tau_data, np.float64)[sl]
    err = np.sqrt(np.mean((tau_model - tau_d) ** 2, axis=0))             # (2, 3)
    ref = np.sqrt(np.mean(tau_d ** 2, axis=0))                            # (2, 3)
    tr = lambda v: np.swapaxes(np.asarray(v, np.float64)[sl], 0, 1)      # (2, m, ...)
    return Consistency(variant=variant, muscles=mp.geometry, dt=float(dt), t=t[sl],
                       tau_model=np.swapaxes(tau_model, 0, 1), tau_data=np.swapaxes(tau_d, 0, 1),
                       rms_err=err, tau_rms=ref, rel=err / ref, a=tr(act), u=np.swapaxes(u[sl], 0, 1),
                       f_se=np.swapaxes(f_se, 0, 1), l_ce=tr(l_ce),
                       estimate="given" if given else estimate)
