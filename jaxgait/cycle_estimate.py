r"""The activation estimate over a whole cycle, with activation dynamics [not in paper].

[KJ] §2.3 estimates every frame on its own (:mod:`jaxgait.activations`). Its activations rise
and fall faster than activation dynamics allow (soleus 1 -> 0.02 in 80 ms after push-off, where
τ_deact = τ_act / β = 60 ms) and assume a fibre state the forward model does not reach, so the
simulator's muscles, driven along the data by the excitation that inverts them, miss the data's
torques by 20-23 % (issue 9 §3, docs/results.md). Here the right leg's cycle of T frames
(step h = T_stride / T, periodic) is estimated at once, the unknowns a (T, 9):

.. math::

    \min_a \sum_k \tfrac12 \lVert r_k - B_k a_k \rVert^2
              + \gamma \lVert g_k \circ a_k + p_k \rVert^2 + \tfrac12 \gamma_a \lVert a_k \rVert^2

    \text{s.t.}\quad \delta \le a_k \le \bar a_k, \qquad
    (1 + \beta h / \tau_{act})\, a_{k+1} - a_k \ge 0, \qquad
    (1 + h / \tau_{act})\, a_{k+1} - a_k \le h / \tau_{act},

* F_SE = F_max (g ∘ a + p): g (T, 9) the force per unit of activation (f_l f_v), p (T, 9) the
  rest (parallel elements, non-equilibrium), both in units of F_max;
* B_k = Mᵀ(θ_k) diag(F_max g_k), r_k = τ_k - Mᵀ(θ_k) (F_max p_k): the data's torques τ_k;
* γ the frame estimate's γ (x = g a + p is its x = F_SE / F_max), γ_a = ``effort``;
* ā_k = min(1, (x̄_k - p_k) / g_k) (at least δ) with x̄_k the slack bound of the frame estimate
  (:func:`jaxgait.muscles.x_upper_bound`): x = g a + p ≤ x̄;
* the rate rows are activation dynamics, ȧ ∈ [-β a / τ_act, (1 - a) / τ_act] for u ∈ [0, 1]
  ([KJ] Eq. 1), on the linear interpolant between frames, taken at the segment's end, where they
  bind: the excitation that inverts activation dynamics along the interpolant
  (:func:`jaxgait.consistency.invert_activation`) is then in [0, 1] without clipping.

g and p: first the frame estimate's f_l f_v and 0; then, ``iterations`` times, the forward
model's own ĝ = f_l(l_CE) f_v(l̇_CE) and p̂ = F_SE / F_max - ĝ a, sampled at the frames of the
second cycle of the simulator's activation and CE-SE dynamics driven along the data by the
inverted excitation of the current a (:func:`jaxgait.consistency.run`, joints prescribed),
relaxed: g ← (1 - ω) g + ω ĝ (p likewise). Each QP is solved by ADMM (:mod:`jaxgait.admm`), warm
started, in float64.

The problem (torque tracking and effort, subject to activation and contraction dynamics) is the
muscle redundancy problem of De Groote F., Kinney A.L., Rao A.V., Fregly B.J. (2016) "Evaluation
of direct collocation optimal control problem formulations for solving the muscle redundancy
problem", Ann. Biomed. Eng. 44:2922-2936, solved there by direct collocation; here by a fixed
point of QPs whose contraction dynamics come from the forward model. The excitation bounds on
activation dynamics are those of computed muscle control (Thelen D.G., Anderson F.C., Delp S.L.
2003, J. Biomech. 36:321-328).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from . import activations, admm, muscles
from .params import (ActivationParams, CycleEstimationParams, EstimationParams, MuscleParams,
                     N_MUSCLES, SimParams)


@dataclass(frozen=True)
class CycleEstimate:
    """The right leg's cycle, numpy float64.

    a: (T + 1, 9) the activation profile on ``pct`` (row T = row 0, as
    :func:`jaxgait.activations.feedforward_profile`); u: (T + 1, 9) the excitation that makes it
    (activation dynamics inverted on the interpolant's segment ending at each frame; row 0 =
    row T); g, p: (T, 9) the final gains; tau, tau_fit: (T, 3) the data's torques and
    Mᵀ F_max (g a + p); history: per iteration, the QP's solve (ADMM steps, KKT residual) and
    the forward model's torque error (rel. RMS per joint, of the gains it was solved with).
    """

    a: np.ndarray
    u: np.ndarray
    g: np.ndarray
    p: np.ndarray
    tau: np.ndarray
    tau_fit: np.ndarray
    pct: np.ndarray
    history: list

    def fit_rel_rms(self) -> np.ndarray:
        """(3,) RMS(τ_fit - τ) / RMS(τ) per joint: how well the QP itself fits the data."""
        return np.sqrt(np.mean((self.tau_fit - self.tau) ** 2, 0)) / np.sqrt(np.mean(self.tau ** 2, 0))


def rate_rows(T: int, c_fall: float, c_rise: float) -> tuple[np.ndarray, np.ndarray]:
    """(R_fall, R_rise), each (9T, 9T), frame-major a: rows c a_{k+1} - a_k with c = c_fall,
    c_rise (:meth:`BoundsAndRates.of`), the frame after T - 1 being 0 (periodic)."""
    shift = np.roll(np.eye(T), 1, axis=1)                      # row k picks a_{k+1 mod T}
    eye = np.eye(N_MUSCLES)
    return (np.kron(c_fall * shift - np.eye(T), eye), np.kron(c_rise * shift - np.eye(T), eye))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class BoundsAndRates:
    """C = [I; R_fall; R_rise] of the cycle QP as an operator for :func:`jaxgait.admm.solve`:
    C a = [a; c_f S a - a; c_r S a - a] with (S a)_k = a_{k+1 mod T}, c_f = 1 + β h/τ_act,
    c_r = 1 + h/τ_act; products in O(9T) by rolling the frames, CᵀC dense in :meth:`gram`."""

    frames: int = field(metadata=dict(static=True))
    c_fall: float = field(metadata=dict(static=True))
    c_rise: float = field(metadata=dict(static=True))
    transposed: bool = field(default=False, metadata=dict(static=True))

    @classmethod
    def of(cls, frames: int, h: float, ap: ActivationParams) -> "BoundsAndRates":
        """The rows of activation dynamics between frames h apart: c_f = 1 + β h/τ_act (the
        fastest fall, u = 0), c_r = 1 + h/τ_act (the fastest rise, u = 1)."""
        return cls(frames, 1.0 + ap.beta * h / ap.tau_act, 1.0 + h / ap.tau_act)

    @property
    def T(self) -> "BoundsAndRates":
        return dataclasses.replace(self, transposed=not self.transposed)

    def __matmul__(self, v):
        k = self.frames
        if not self.transposed:                                   # (9T,) -> (27T,)
            a = v.reshape(k, N_MUSCLES)
            nxt = jnp.roll(a, -1, axis=0)
            return jnp.concatenate([v, (self.c_fall * nxt - a).ravel(), (self.c_rise * nxt - a).ravel()])
        y1, y2, y3 = (w.reshape(k, N_MUSCLES) for w in jnp.split(v, 3))   # (27T,) -> (9T,)
        back = jnp.roll(self.c_fall * y2 + self.c_rise * y3, 1, axis=0)
        return (y1 + back - y2 - y3).ravel()

    def gram(self):
        """CᵀC (9T, 9T) dense, from :func:`rate_rows` (the operator's fields are static)."""
        rf, rr = rate_rows(self.frames, self.c_fall, self.c_rise)
        return jnp.asarray(np.eye(self.frames * N_MUSCLES) + rf.T @ rf + rr.T @ rr)


def cycle_qp(M, tau, g, p, upper, h: float, mp: MuscleParams, ap: ActivationParams,
             gamma: float, effort: float):
    """The QP of the module docstring as (P, q, C, l, u) for :func:`jaxgait.admm.solve`.

    M: (T, 9, 3) moment arms; tau: (T, 3); g, p, upper: (T, 9). Variables: a, frame-major (9T,).
    """
    T = tau.shape[0]
    f_max = np.asarray(mp.f_max, np.float64)
    A = np.swapaxes(M, 1, 2) * f_max[None, None, :]            # (T, 3, 9) Mᵀ diag(F_max)
    B = A * g[:, None, :]
    r = tau - np.einsum("tjm,tm->tj", A, p)
    blocks = np.einsum("tjm,tjn->tmn", B, B) + (2.0 * gamma * g ** 2 + effort)[:, :, None] * np.eye(9)
    P = np.zeros((T, 9, T, 9))
    k = np.arange(T)
    P[k, :, k, :] = blocks                                     # block diagonal, frame-major
    P = P.reshape(9 * T, 9 * T)
    q = (-np.einsum("tjm,tj->tm", B, r) + 2.0 * gamma * g * p).ravel()
    a_bar = np.where(g > 1e-9, (upper - p) / np.maximum(g, 1e-9), 1.0)
    a_bar = np.clip(a_bar, ap.delta, 1.0).ravel()
    n = 9 * T
    C = BoundsAndRates.of(T, h, ap)
    lo = np.concatenate([np.full(n, ap.delta), np.zeros(n), np.full(n, -np.inf)])
    hi = np.concatenate([a_bar, np.full(n, np.inf), np.full(n, h / ap.tau_act)])
    return P, q, C, lo, hi


def forward_gains(profile, gait, mp: MuscleParams, ap: ActivationParams, ep: EstimationParams,
                  cp: CycleEstimationParams, dt: float):
    """(ĝ, p̂, rel) from the forward model driven along the data by the inverted excitation of
    ``profile`` (T + 1, 9): ĝ = f_l f_v and p̂ = F_SE / F_max - ĝ a at the T frames of the
    sampled cycle (right leg), and the forward torque error rel (2, 3) of that run."""
    from . import consistency

    r = consistency.run(gait, mp=mp, variant="invert", ap=ap, ep=ep, dt=dt, warmup=cp.warmup,
                        profile=profile)
    T = profile.shape[0] - 1
    h = gait.stride_time / T
    idx = np.minimum(np.round(np.arange(T) * h / dt).astype(int), r.t.shape[0] - 2)
    l_ce = r.l_ce[0]
    v_ce = np.gradient(l_ce, dt, axis=0)
    fl = np.asarray(muscles.force_length(jnp.asarray(l_ce[idx]), mp), np.float64)
    fv = np.asarray(muscles.force_velocity(jnp.asarray(v_ce[idx]), mp), np.float64)
    g_hat = fl * fv
    x = r.f_se[0, idx] / np.asarray(mp.f_max, np.float64)
    p_hat = x - g_hat * r.a[0, idx]
    return g_hat, p_hat, r.rel


def excitation(profile, h: float, ap: ActivationParams) -> np.ndarray:
    """u (T + 1, 9) that inverts activation dynamics at the end of each interpolant segment
    (:func:`jaxgait.consistency.invert_activation`, unclipped) with ȧ = (a_k - a_{k-1}) / h
    (row 0: the segment ending at frame 0 = T). In [0, 1] where the rate rows hold."""
    from .consistency import invert_activation

    a = np.asarray(profile, np.float64)
    a_dot = np.empty_like(a)
    a_dot[1:] = (a[1:] - a[:-1]) / h
    a_dot[0] = a_dot[-1]
    return invert_activation(a, a_dot, ap, clip=False)


def dense_excitation(profile, stride_time: float, ap: ActivationParams, factor: int = 10) -> np.ndarray:
    """u (factor T + 1, 9) on a grid ``factor`` times finer than the frames: the excitation that
    inverts activation dynamics along the piecewise-linear a(φ) of ``profile`` (T + 1, 9), at
    each grid point from the slope of the frame segment it lies in (the segment's start for a
    point on a frame). Read by periodic linear interpolation (the controller's
    :func:`jaxgait.control.paper.sample_profile`) it drives the activation along a(φ) within
    the grid's 1/factor of a frame, where the frame-rate ``CycleEstimate.u`` lags a frame."""
    from .consistency import invert_activation, periodic_interp

    T = np.asarray(profile).shape[0] - 1
    phase = np.arange(factor * T + 1) / (factor * T)
    a, slope = periodic_interp(profile, phase)
    u = invert_activation(a, slope / stride_time, ap)
    u[-1] = u[0]
    return u


def estimate_cycle(gait=None, mp: MuscleParams | None = None,
                   ap: ActivationParams = ActivationParams(),
                   ep: EstimationParams = EstimationParams(),
                   cp: CycleEstimationParams = CycleEstimationParams(),
                   dt: float = SimParams().dt) -> CycleEstimate:
    """The estimate of the module docstring for a :class:`jaxgait.gaitdata.GaitData` cycle
    (default: the embedded one) and muscle set ``mp`` (default: ``DEFAULT_MUSCLES``)."""
    from .gaitdata import load_gait
    from .params import DEFAULT_MUSCLES, muscle_set

    gait = load_gait() if gait is None else gait
    mp = muscle_set(DEFAULT_MUSCLES) if mp is None else mp
    cp.check()
    est = activations.estimate_gait(gait, mp, ap, ep)
    T = gait.pct.shape[0] - 1
    h = gait.stride_time / T
    legs = gait.both_legs()
    M = np.asarray(jax.vmap(lambda q: muscles.moment_arms(q, mp))(jnp.asarray(legs.angles[0, :T])),
                   np.float64)
    tau = np.asarray(legs.torques[0, :T], np.float64)
    upper = np.asarray(est.upper[0, :T], np.float64)
    g = np.asarray(est.f_l[0, :T] * est.f_v[0, :T], np.float64)
    p = np.zeros_like(g)
    x0 = y0 = None
    history = []
    for it in range(cp.iterations + 1):
        P, q, C, lo, hi = cycle_qp(M, tau, g, p, upper, h, mp, ap, ep.gamma, cp.effort)
        s = 1.0 / np.max(np.diag(P))
        with jax.enable_x64(True):
            args = [jnp.asarray(P * s), jnp.asarray(q * s), C, jnp.asarray(lo), jnp.asarray(hi)]
            sol = admm.solve(*args, x0=x0, y0=y0, rho=cp.rho, eps_abs=cp.eps, eps_rel=cp.eps,
                             max_iter=cp.max_iter)
            kkt = float(admm.kkt_residual(*args, sol.x, sol.y))
            x0, y0 = sol.x, sol.y
            a = np.clip(np.asarray(sol.x, np.float64).reshape(T, 9), ap.delta, 1.0)
        profile = np.vstack([a, a[:1]])
        if not (np.isfinite(kkt) and np.all(np.isfinite(a))):
            raise ValueError(f"cycle estimate: the QP of iteration {it} has no finite solution")
        entry = {"admm_steps": int(sol.iterations), "kkt_residual_scaled": kkt,
                 "converged": bool(sol.iterations < cp.max_iter)}
        if it < cp.iterations:
            g_hat, p_hat, rel = forward_gains(profile, gait, mp, ap, ep, cp, dt)
            entry["forward_rel_rms"] = rel[0].tolist()
            g = (1.0 - cp.relaxation) * g + cp.relaxation * g_hat
            p = (1.0 - cp.relaxation) * p + cp.relaxation * p_hat
        history.append(entry)
    f_max = np.asarray(mp.f_max, np.float64)
    tau_fit = np.einsum("tmj,tm->tj", M, f_max * (g * a + p))
    return CycleEstimate(a=profile, u=excitation(profile, h, ap), g=g, p=p, tau=tau,
                         tau_fit=tau_fit, pct=np.asarray(gait.pct, np.float64), history=history)
