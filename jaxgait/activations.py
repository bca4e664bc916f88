"""Activation estimation of [KJ] §2.3, from joint angles and torques to muscle activations.

Per frame and leg, with θ (3,), θ̇ (3,), the internal joint torques τ (3,) and their rate τ̇ (3,):

1. A = Mᵀ(θ) diag(F_max) and the bounds x_i ≤ ((l_MTC,i - l_slack,i) / (ε l_slack,i))²;
2. x* = argmin ½‖τ - A x‖² + γ‖x‖² on those bounds (:func:`jaxgait.qp.solve`), x = F_SE / F_max;
3. l_SE = l_slack + ε l_slack √x, l_CE = l_MTC - l_SE;
4. l̇_CE = l̇_MTC - l̇_SE, l̇_MTC = ∇_θ f · θ̇ (one ``jax.jvp``), and
   * l̇_SE ≈ 0 as in the paper (``EstimationParams.tendon_velocity`` False; the "kimjo" default), or
   * l̇_SE = ε l_slack ẋ / (2 √x), ẋ = ∂x*/∂θ θ̇ + ∂x*/∂τ τ̇ from the same ``jax.jvp`` through the
     QP's implicit derivative [not in paper; the "gh10" default]: the exact inverse of the Hill
     model of [KJ] §2.2 along the estimated force trajectory;
5. a = F_SE / (F_max f_v(l̇_CE) f_l(l_CE)) = x / (f_v f_l), clipped to [δ, 1].

Every stage is a pure function of one frame, ``jax.vmap``-ed over frames and legs and jitted.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import muscles, qp
from .params import ActivationParams, EstimationParams, MuscleParams


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FrameEstimate:
    """Per-frame results; shapes (..., 9) unless noted."""

    x: jax.Array          # F_SE / F_max
    f_se: jax.Array       # F_SE (N)
    l_mtc: jax.Array
    l_ce: jax.Array
    v_ce: jax.Array       # l̇_CE (m/s)
    v_se: jax.Array       # l̇_SE (m/s); 0 with the paper's l̇_SE ≈ 0
    f_l: jax.Array
    f_v: jax.Array
    a_raw: jax.Array      # x / (f_v f_l) before the clip
    a: jax.Array          # clipped to [δ, 1]
    tau: jax.Array        # (..., 3) the torques asked for
    tau_fit: jax.Array    # (..., 3) Mᵀ F_SE, the torques the muscles produce
    upper: jax.Array      # the QP's upper bounds


def _static_optimization(theta, tau, mp: MuscleParams, ep: EstimationParams):
    """Steps 1-2 of one frame: (x*, l_MTC, M) for θ, τ of shape (3,); x*, l_MTC (9,), M (9, 3)."""
    f_max = jnp.asarray(mp.f_max, dtype=theta.dtype)
    l_mtc = muscles.mtc_length(theta, mp)
    M = muscles.moment_arms(theta, mp)                    # (9, 3)
    A = M.T * f_max[None, :]                              # (3, 9)
    upper = muscles.x_upper_bound(l_mtc, mp)
    x = qp.solve(A, tau, upper, jnp.asarray(ep.gamma, theta.dtype))
    return x, l_mtc, M, upper


def tendon_rate(x, x_dot, mp: MuscleParams, ep: EstimationParams = EstimationParams()):
    """l̇_SE = d/dt [l_slack + ε l_slack √x] = ε l_slack ẋ / (2 √max(x, x_min)), (9,) m/s.

    x_min = ``ep.tendon_rate_floor``: the quadratic SE has no stiffness at slack, so the exact rate
    is unbounded as x -> 0; below x_min it is taken at the stiffness the SE has at x_min.
    """
    l_slack = jnp.asarray(mp.l_slack, dtype=x.dtype)
    return mp.ref_strain * l_slack * x_dot / (2.0 * jnp.sqrt(jnp.maximum(x, ep.tendon_rate_floor)))


def estimate_frame(theta, theta_dot, tau, mp: MuscleParams = MuscleParams(),
                   ap: ActivationParams = ActivationParams(),
                   ep: EstimationParams = EstimationParams(), tau_dot=None) -> FrameEstimate:
    """One frame of one leg: θ, θ̇, τ (and τ̇, needed when ``ep.uses_tendon_velocity(mp)``) of
    shape (3,) -> :class:`FrameEstimate`."""
    f_max = jnp.asarray(mp.f_max, dtype=theta.dtype)
    if ep.uses_tendon_velocity(mp):
        if tau_dot is None:
            raise ValueError("the estimate with l̇_SE (EstimationParams.tendon_velocity) needs tau_dot")
        (x, l_mtc, M, upper), (x_dot, l_mtc_dot, _, _) = jax.jvp(
            lambda th, tq: _static_optimization(th, tq, mp, ep), (theta, tau),
            (theta_dot, jnp.asarray(tau_dot, theta.dtype)))
        v_se = tendon_rate(x, x_dot, mp, ep)
    else:   # [KJ] as printed (the operations of the paper-faithful estimate, unchanged)
        l_mtc, l_mtc_dot = muscles.mtc_velocity(theta, theta_dot, mp)
        M = muscles.moment_arms(theta, mp)                # (9, 3)
        A = M.T * f_max[None, :]                          # (3, 9)
        upper = muscles.x_upper_bound(l_mtc, mp)
        x = qp.solve(A, tau, upper, jnp.asarray(ep.gamma, theta.dtype))
        v_se = jnp.zeros_like(x)                          # l̇_SE ≈ 0
    l_se = muscles.tendon_length_from_x(x, mp)
    l_ce = l_mtc - l_se
    v_ce = l_mtc_dot - v_se
    f_l = muscles.force_length(l_ce, mp)
    f_v = muscles.force_velocity(v_ce, mp)
    a_raw = x / jnp.maximum(f_v * f_l, 1e-12)
    a = jnp.clip(a_raw, ap.delta, 1.0)
    f_se = x * f_max
    return FrameEstimate(x=x, f_se=f_se, l_mtc=l_mtc, l_ce=l_ce, v_ce=v_ce, v_se=v_se, f_l=f_l,
                         f_v=f_v, a_raw=a_raw, a=a, tau=tau, tau_fit=M.T @ f_se, upper=upper)


def estimate_frames(theta, theta_dot, tau, mp: MuscleParams = MuscleParams(),
                    ap: ActivationParams = ActivationParams(),
                    ep: EstimationParams = EstimationParams(), tau_dot=None) -> FrameEstimate:
    """Any leading shape (..., 3) of frames (and legs), jitted and vmapped. ``tau_dot`` (same
    shape as ``tau``) is needed when ``ep.uses_tendon_velocity(mp)`` and ignored otherwise."""
    lead = theta.shape[:-1]
    if not ep.uses_tendon_velocity(mp):
        tau_dot = None
    elif tau_dot is None:
        raise ValueError("the estimate with l̇_SE (EstimationParams.tendon_velocity) needs tau_dot")
    if tau_dot is None:
        f = lambda t, td, tq: estimate_frame(t, td, tq, mp, ap, ep)
        out = jax.vmap(f)(theta.reshape(-1, 3), theta_dot.reshape(-1, 3), tau.reshape(-1, 3))
    else:
        f = lambda t, td, tq, tqd: estimate_frame(t, td, tq, mp, ap, ep, tqd)
        out = jax.vmap(f)(theta.reshape(-1, 3), theta_dot.reshape(-1, 3), tau.reshape(-1, 3),
                          jnp.asarray(tau_dot).reshape(-1, 3))
    return jax.tree_util.tree_map(lambda v: v.reshape(lead + v.shape[1:]), out)


estimate_frames_jit = jax.jit(estimate_frames, static_argnames=("mp", "ap", "ep"))


def torque_rates(gait) -> np.ndarray:
    """(2, T, 3) τ̇ (N·m/s) of both legs on ``gait.pct``: the analytic time derivative of the
    data's Fourier series of the moments (leg 1 = leg 0 half a cycle later, as
    :meth:`jaxgait.gaitdata.GaitData.both_legs`)."""
    from .gaitdata import MOMENT_COLUMNS, fourier_eval

    scale = gait.body_mass * 100.0 / gait.stride_time     # N·m/kg per % -> N·m/s
    legs = [np.stack([fourier_eval(gait.coeffs[q], p, derivative=1) for q in MOMENT_COLUMNS], -1)
            for p in (gait.pct, np.mod(gait.pct - 50.0, 100.0))]
    return np.stack(legs) * scale


def estimate_gait(gait, mp: MuscleParams = MuscleParams(), ap: ActivationParams = ActivationParams(),
                  ep: EstimationParams = EstimationParams()) -> FrameEstimate:
    """Both legs of a :class:`jaxgait.gaitdata.GaitData` cycle: fields of shape (2, T, ...)."""
    legs = gait.both_legs()
    tau_dot = jnp.asarray(torque_rates(gait)) if ep.uses_tendon_velocity(mp) else None
    return estimate_frames_jit(jnp.asarray(legs.angles), jnp.asarray(legs.velocities),
                               jnp.asarray(legs.torques), mp, ap, ep, tau_dot)


def feedforward_profile(gait, mp: MuscleParams = MuscleParams(), ap: ActivationParams = ActivationParams(),
                        ep: EstimationParams = EstimationParams()) -> np.ndarray:
    """a_ff over the cycle for the right leg, (T, 9), with the last frame equal to the first.

    The left leg's profile is the same one half a cycle later (the controller shifts phase).
    """
    est = estimate_gait(gait, mp, ap, ep)
    a = np.asarray(est.a[0], dtype=np.float64)
    a = a.copy()
    a[-1] = a[0]  # 0 % and 100 % are the same instant of a periodic cycle
    return a


def clip_stats(est: FrameEstimate, ap: ActivationParams = ActivationParams()) -> dict:
    """How often the clip to [δ, 1] was hit: fractions of frames per muscle (low, high)."""
    a_raw = np.asarray(est.a_raw).reshape(-1, np.asarray(est.a_raw).shape[-1])
    low = (a_raw < ap.delta).mean(axis=0)
    high = (a_raw > 1.0).mean(axis=0)
    return {"below_delta": low.tolist(), "above_one": high.tolist(),
            "below_delta_total": float((a_raw < ap.delta).mean()),
            "above_one_total": float((a_raw > 1.0).mean())}


# --------------------------------------------------------------------------------------------
# Agreement with EMG on/off timing, and the command line (the Fig. 4 reproduction)
# --------------------------------------------------------------------------------------------

#: The one threshold rule of the EMG agreement score, for all muscles (fixed in
#: :class:`jaxgait.params.EstimationParams` before the scores were looked at).
AGREEMENT_RULE = ("a muscle is 'active' at a frame where its activation a exceeds active_fraction "
                  "x that muscle's peak a over the cycle; agreement = fraction of the cycle "
                  "(trapezoidal weights over % of the cycle) where 'active' equals EMG on/off")


def _cycle_weights(pct: np.ndarray) -> np.ndarray:
    """Trapezoidal weights of the samples pct[0..T-1] (the end samples count half)."""
    T = pct.shape[0]
    if T == 1:
        return np.ones(1)
    d = np.diff(pct)
    w = np.zeros(T)
    w[:-1] += 0.5 * d
    w[1:] += 0.5 * d
    return w


def agreement_scores(a, pct, emg_timing, active_fraction: float = EstimationParams().active_fraction) -> dict:
    """Per-muscle agreement of estimated activations with EMG on/off timing.

    Args:
      a: (T, 9) activations of one leg over the cycle (muscles in ``MUSCLE_NAMES`` order).
      pct: (T,) % of the cycle of each row, increasing (e.g. ``GaitData.pct``, 0..100).
      emg_timing: dict muscle name -> list of (on, off) bursts in % (see
        :func:`jaxgait.gaitdata.load_emg_timing`); a muscle missing from it is "off" everywhere.
      active_fraction: the threshold rule (:data:`AGREEMENT_RULE`): "active" where
        a > active_fraction × max_t a.
    Returns:
      dict with ``rule`` (text), ``active_fraction``, ``per_muscle`` (name -> score in [0, 1]),
      ``mean`` (mean over the 9 muscles), and for information ``active_share`` / ``emg_share``
      (name -> fraction of the cycle active / EMG on).
    """
    from .gaitdata import emg_on_mask
    from .params import MUSCLE_NAMES, N_MUSCLES

    a = np.asarray(a, dtype=np.float64)
    p = np.asarray(pct, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != N_MUSCLES or a.shape[0] < 1:
        raise ValueError(f"a must have shape (T, {N_MUSCLES}), got {a.shape}")
    if p.shape != (a.shape[0],):
        raise ValueError(f"pct must have shape ({a.shape[0]},), got {p.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(p))):
        raise ValueError("a and pct must be finite")
    if p.shape[0] > 1 and not np.all(np.diff(p) > 0):
        raise ValueError("pct must be strictly increasing")
    f = float(active_fraction)
    if not (0.0 <= f < 1.0):
        raise ValueError(f"active_fraction must be in [0, 1), got {active_fraction}")
    on = emg_on_mask(emg_timing, p)                      # (9, T)
    active = (a > f * a.max(axis=0)[None, :]).T          # (9, T)
    w = _cycle_weights(p)
    total = w.sum()
    score = ((active == on) * w[None, :]).sum(axis=1) / total   # exactly 1.0 where all agree
    names = list(MUSCLE_NAMES)
    return {
        "rule": AGREEMENT_RULE,
        "active_fraction": f,
        "per_muscle": {m: float(s) for m, s in zip(names, score)},
        "mean": float(score.mean()),
        "active_share": {m: float(s) for m, s in zip(names, (active * w).sum(axis=1) / total)},
        "emg_share": {m: float(s) for m, s in zip(names, (on * w).sum(axis=1) / total)},
    }


def trivial_baselines(pct, emg_timing, active_fraction: float = EstimationParams().active_fraction) -> dict:
    """Agreement scores of the two trivial estimates: a muscle that is never active (a ≡ 0) and
    one that is always active (a ≡ 1), under the same rule as :func:`agreement_scores`.

    Returns {"never_active": {"per_muscle", "mean"}, "always_active": {...}, "better_mean"}.
    """
    T = np.asarray(pct).shape[0]
    out = {}
    for name, value in (("never_active", 0.0), ("always_active", 1.0)):
        sc = agreement_scores(np.full((T, 9), value), pct, emg_timing, active_fraction)
        out[name] = {"per_muscle": sc["per_muscle"], "mean": sc["mean"]}
    out["better_mean"] = max(out["never_active"]["mean"], out["always_active"]["mean"])
    return out


# --------------------------------------------------------------------------------------------
# Operating range of the fibres (issue 9 §2)
# --------------------------------------------------------------------------------------------

#: Targets of issue 9 §2 for the default geometry on the embedded data.
RANGE_TARGET = (0.5, 1.5)          # l_CE / l_opt over the cycle, every muscle
ABOVE_ONE_TARGET = 0.02            # share of frames with unclipped a > 1, every muscle
TORQUE_FIT_TARGET = 0.01           # torque-fit RMS / torque RMS, every joint


def operating_range(est: FrameEstimate, mp: MuscleParams) -> dict:
    """Per muscle, over all frames of ``est`` (both legs): the l_CE/l_opt range, min f_l, min f_v,
    peak |l̇_CE|/v_max, the share of frames with unclipped a > 1 and the peak unclipped a; and
    the same range / minima over the *loaded* frames only (F_SE > 0), with their share.

    Where F_SE = 0 the estimate's l_CE = l_MTC - l_slack is the length of a fibre whose tendon
    is just taut; it carries no force there, so f_l and f_v do not enter its activation.
    """
    from .params import MUSCLE_NAMES

    n = len(MUSCLE_NAMES)
    flat = lambda v: np.asarray(v, np.float64).reshape(-1, n)
    lr = flat(est.l_ce) / np.asarray(mp.l_opt, np.float64)
    vr = np.abs(flat(est.v_ce)) / mp.vmax()
    fl, fv, araw, x = flat(est.f_l), flat(est.f_v), flat(est.a_raw), flat(est.x)
    out = {}
    for i, m in enumerate(MUSCLE_NAMES):
        ld = x[:, i] > 0.0
        rec = {
            "l_ce_over_l_opt": [float(lr[:, i].min()), float(lr[:, i].max())],
            "min_f_l": float(fl[:, i].min()),
            "min_f_v": float(fv[:, i].min()),
            "peak_abs_v_ce_over_v_max": float(vr[:, i].max()),
            "above_one_share": float((araw[:, i] > 1.0).mean()),
            "peak_a_raw": float(araw[:, i].max()),
            "loaded_share": float(ld.mean()),
        }
        if ld.any():
            rec["loaded"] = {"l_ce_over_l_opt": [float(lr[ld, i].min()), float(lr[ld, i].max())],
                             "min_f_l": float(fl[ld, i].min()), "min_f_v": float(fv[ld, i].min()),
                             "peak_abs_v_ce_over_v_max": float(vr[ld, i].max())}
        out[m] = rec
    return out


def torque_fit(est: FrameEstimate) -> dict:
    """M^T F_SE - τ per joint over both legs and all frames: RMS, max |.|, τ RMS and RMS / τ RMS."""
    from .params import JOINT_NAMES

    tau = np.asarray(est.tau, np.float64)
    resid = np.asarray(est.tau_fit, np.float64) - tau
    rms = np.sqrt(np.mean(resid**2, axis=(0, 1)))
    tau_rms = np.sqrt(np.mean(tau**2, axis=(0, 1)))
    return {
        "definition": "M^T F_SE - tau per joint over both legs and all frames, N*m",
        "rms_Nm": dict(zip(JOINT_NAMES, rms.tolist())),
        "max_abs_Nm": dict(zip(JOINT_NAMES, np.max(np.abs(resid), axis=(0, 1)).tolist())),
        "tau_rms_Nm": dict(zip(JOINT_NAMES, tau_rms.tolist())),
        "rms_over_tau_rms": dict(zip(JOINT_NAMES, (rms / tau_rms).tolist())),
    }


def range_targets(ranges: dict, fit: dict) -> dict:
    """Issue 9 §2's three targets, each {"met": bool, "failing": [...]} (muscles or joints)."""
    lo, hi = RANGE_TARGET
    out_rng = [m for m, r in ranges.items()
               if r["l_ce_over_l_opt"][0] < lo or r["l_ce_over_l_opt"][1] > hi]
    out_a = [m for m, r in ranges.items() if r["above_one_share"] > ABOVE_ONE_TARGET]
    out_fit = [j for j, v in fit["rms_over_tau_rms"].items() if v > TORQUE_FIT_TARGET]
    return {
        "l_ce_within": {"range": list(RANGE_TARGET), "met": not out_rng, "failing": out_rng},
        "above_one_share_at_most": {"value": ABOVE_ONE_TARGET, "met": not out_a, "failing": out_a},
        "torque_fit_rms_over_tau_rms_at_most": {"value": TORQUE_FIT_TARGET, "met": not out_fit,
                                                "failing": out_fit},
    }


def plot_operating_range(curves: dict, path, *, pct, toe_off_pct=None, title=None):
    """Normalised fibre length l_CE/l_opt and unclipped activation over the cycle, per muscle,
    one line per muscle set. ``curves``: name -> (l_ce/l_opt (T, 9), a_raw (T, 9)), right leg."""
    from . import plotting
    from .params import MUSCLE_NAMES

    styles = {"gh10": dict(color="tab:red", lw=1.3), "kimjo": dict(color="tab:blue", lw=1.0, ls="--")}
    fig = plotting._new_figure((8.0, 1.1 + 1.05 * len(MUSCLE_NAMES)))
    gs = fig.add_gridspec(len(MUSCLE_NAMES), 2, hspace=0.18, wspace=0.22, left=0.2, right=0.98,
                          top=0.93 if title else 0.96, bottom=0.05)
    p = np.asarray(pct, np.float64)
    for i, m in enumerate(MUSCLE_NAMES):
        axl, axa = fig.add_subplot(gs[i, 0]), fig.add_subplot(gs[i, 1])
        axl.axhspan(*RANGE_TARGET, color="0.92", lw=0)
        axa.axhline(1.0, color="0.5", lw=0.7, ls=":")
        for name, (lr, ar) in curves.items():
            st = styles.get(name, {})
            axl.plot(p, lr[:, i], label=name, **st)
            axa.plot(p, np.minimum(ar[:, i], 3.0), label=name, **st)
        axl.set_ylim(0.0, 2.0)
        axa.set_ylim(0.0, 3.0)
        for ax in (axl, axa):
            ax.set_xlim(0.0, 100.0)
            ax.tick_params(labelsize=6.5, labelbottom=(i == len(MUSCLE_NAMES) - 1))
            if toe_off_pct is not None:
                ax.axvline(float(toe_off_pct), color="0.4", lw=0.6, ls=":")
        axl.text(-0.12, 0.5, m.replace("_", " "), transform=axl.transAxes, fontsize=7, ha="right",
                 va="center")
        if i == 0:
            axl.set_title("l_CE / l_opt (grey: 0.5-1.5)", fontsize=8)
            axa.set_title("unclipped activation x / (f_l f_v) (cut at 3)", fontsize=8)
            axa.legend(fontsize=6.5, loc="upper left", frameon=False)
    for ax in fig.axes[-2:]:
        ax.set_xlabel("% of gait cycle (right leg, 0 = heel strike)", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    return plotting.save_figure(fig, path)


PROG = "jaxgait.activations"
DEFAULT_OUT = "experiments/results"
FIG_NAME = "fig4_activations.png"
RANGE_FIG_NAME = "operating_range.png"
JSON_NAME = "activations.json"
CYCLE_FIG_NAME = "fig4_activations_cycle.png"
TARGET_MEAN_AGREEMENT = 0.75
TARGET_MARGIN_OVER_TRIVIAL = 0.10


class _UsageError(ValueError):
    pass


def _one_line(e: BaseException) -> str:
    s = str(e).strip()
    return s.splitlines()[0] if s else type(e).__name__


def _rounded(d: dict, nd: int = 6) -> dict:
    return {k: round(v, nd) for k, v in d.items()}


def run(data=None, out=DEFAULT_OUT, *, muscles: str | None = None, mp: MuscleParams | None = None,
        ap: ActivationParams = ActivationParams(), ep: EstimationParams = EstimationParams(),
        gait=None, emg=None, cycle: bool = False) -> dict:
    """Estimate the activations of a gait cycle and write ``fig4_activations.png``,
    ``operating_range.png`` and ``activations.json`` to ``out`` (each atomically). Returns the
    JSON record.

    ``muscles``: the muscle set (:func:`jaxgait.params.muscle_set`, default
    :data:`jaxgait.params.DEFAULT_MUSCLES`) unless ``mp`` is given. ``data``: a gait file for
    :func:`jaxgait.gaitdata.load_gait` (None: the embedded default); ``gait`` / ``emg`` may be
    given already loaded instead. The operating-range figure and ``operating_range`` of the
    JSON hold both geometries (:data:`jaxgait.params.GEOMETRIES`) and the set in use. ``cycle``: also the cycle
    estimate (:mod:`jaxgait.cycle_estimate`, ~20 s): its activation's and excitation's EMG
    agreement under the same rule in ``cycle_estimate`` of the JSON, and ``fig4_activations_cycle.png``.
    """
    from pathlib import Path

    from . import gaitdata, io as jio, plotting
    from .params import DEFAULT_MUSCLES, GEOMETRIES, muscle_set, muscle_set_name

    if mp is None:
        mp = muscle_set(muscles or DEFAULT_MUSCLES)
    if gait is None:
        gait = gaitdata.load_gait(data)
    if emg is None:
        emg = gaitdata.load_emg_timing()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out}: exists and is not a directory")

    est = estimate_gait(gait, mp, ap, ep)
    a = np.asarray(est.a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{data or 'gait data'}: the estimated activations are not finite")
    right = a[0]
    scores = agreement_scores(right, gait.pct, emg, ep.active_fraction)
    trivial = trivial_baselines(gait.pct, emg, ep.active_fraction)
    fit = torque_fit(est)
    ranges, curves = {}, {}
    set_name = muscle_set_name(mp)
    for name in GEOMETRIES + ((set_name,) if set_name not in GEOMETRIES else ()):
        mp_k = mp if name == set_name else muscle_set(name)
        est_k = est if name == set_name else estimate_gait(gait, mp_k, ap, ep)
        ranges[name] = operating_range(est_k, mp_k)
        curves[name] = (np.asarray(est_k.l_ce[0], np.float64) / np.asarray(mp_k.l_opt),
                        np.asarray(est_k.a_raw[0], np.float64))
    clips = clip_stats(est, ap)
    from .params import MUSCLE_NAMES
    clips_named = {
        "below_delta": dict(zip(MUSCLE_NAMES, clips["below_delta"])),
        "above_one": dict(zip(MUSCLE_NAMES, clips["above_one"])),
        "below_delta_total": clips["below_delta_total"],
        "above_one_total": clips["above_one_total"],
        "total": clips["below_delta_total"] + clips["above_one_total"],
        "zero_force_total": float(np.mean(np.asarray(est.x) <= 0.0)),
        "over": "both legs, all frames; zero_force_total: share of muscle-frames with x = F_SE/F_max = 0 "
                "(the QP's lower bound; these are all below delta)",
    }
    margin = scores["mean"] - trivial["better_mean"]
    tv = ep.uses_tendon_velocity(mp)
    record = {
        "description": "Activation estimation of Kim & Jo section 2.3 (static optimisation as a "
                       "bounded QP per frame, then a = F_SE / (F_max f_v f_l) clipped to [delta, 1]) "
                       "and agreement of the right leg's profile with EMG on/off timing (Fig. 4).",
        "command": "python -m jaxgait.activations" + (f" --data {data}" if data is not None else "")
                   + f" --muscles {set_name}",
        "muscles": set_name,
        "tendon_velocity": tv,
        "l_ce_rate": ("l_ce_dot = l_mtc_dot - l_se_dot, l_se_dot the time derivative of the estimated "
                      "l_SE(x*(theta(t), tau(t)))" if tv else "l_ce_dot = l_mtc_dot (the paper's l_se_dot ~ 0)"),
        "data_source": gait.source,
        "data_file": str(data) if data is not None else "embedded default (data/winter2009_gait_fourier.csv)",
        "emg_source": "data/emg_perry1992.csv: Perry J. (1992) Gait Analysis, SLACK (on/off % of the cycle)",
        "leg": "right (0 % = right heel strike)",
        "toe_off_pct": gait.toe_off_pct,
        "n_frames": int(right.shape[0]),
        "rule": {"text": AGREEMENT_RULE, "active_fraction": ep.active_fraction},
        "agreement": _rounded(scores["per_muscle"]),
        "mean_agreement": round(scores["mean"], 6),
        "target_mean_agreement": TARGET_MEAN_AGREEMENT,
        "baseline_never_active_mean_agreement": round(trivial["never_active"]["mean"], 6),
        "baseline_always_active_mean_agreement": round(trivial["always_active"]["mean"], 6),
        "baseline_never_active": _rounded(trivial["never_active"]["per_muscle"]),
        "baseline_always_active": _rounded(trivial["always_active"]["per_muscle"]),
        "margin_over_better_trivial": round(margin, 6),
        "target_margin_over_better_trivial": TARGET_MARGIN_OVER_TRIVIAL,
        "agreement_targets_met": bool(scores["mean"] >= TARGET_MEAN_AGREEMENT
                                      and margin >= TARGET_MARGIN_OVER_TRIVIAL),
        "active_share": _rounded(scores["active_share"]),
        "emg_share": _rounded(scores["emg_share"]),
        "peak_activation": dict(zip(MUSCLE_NAMES, right.max(axis=0).tolist())),
        "clip": clips_named,
        "torque_fit": fit,
        "operating_range": {
            "over": "both legs, all frames of the cycle; 'loaded': frames with F_SE > 0 only; "
                    "v_max per muscle (MuscleParams.vmax); above_one_share: unclipped "
                    "a = x / (f_l f_v) > 1",
            **ranges,
        },
        "range_targets": range_targets(ranges[set_name], fit),
        "gamma": ep.gamma,
        "activation_params": {"delta": ap.delta, "beta": ap.beta, "tau_act": ap.tau_act},
    }
    out.mkdir(parents=True, exist_ok=True)
    if cycle:
        record["cycle_estimate"] = _cycle_record(gait, emg, mp, ap, ep, trivial, out, set_name)
        record["command"] += " --cycle"
    plotting.plot_activations(
        right, out / FIG_NAME, pct=gait.pct, emg=emg, toe_off_pct=gait.toe_off_pct,
        title=f"Estimated activations, right leg, {set_name} muscles (rule a > "
              f"{ep.active_fraction:g} x peak)\nmean EMG agreement {scores['mean']:.2f}; trivial: "
              f"never active {trivial['never_active']['mean']:.2f}, always active "
              f"{trivial['always_active']['mean']:.2f}")
    plot_operating_range(curves, out / RANGE_FIG_NAME, pct=gait.pct, toe_off_pct=gait.toe_off_pct,
                         title="Fibre operating range over the cycle, right leg (estimate of "
                               "Kim & Jo 2.3; gh10: with l_se_dot)")
    jio.atomic_write_json(out / JSON_NAME, record)
    return record


def _cycle_record(gait, emg, mp, ap, ep, trivial, out, set_name: str) -> dict:
    """The ``cycle_estimate`` block of activations.json, and its Fig. 4 (written atomically)."""
    from . import plotting
    from .cycle_estimate import estimate_cycle
    from .params import JOINT_NAMES, MUSCLE_NAMES

    ce = estimate_cycle(gait, mp, ap, ep)
    sa = agreement_scores(ce.a, gait.pct, emg, ep.active_fraction)
    su = agreement_scores(np.clip(ce.u, 0.0, 1.0), gait.pct, emg, ep.active_fraction)
    fit = ce.fit_rel_rms()
    plotting.plot_activations(
        ce.a, out / CYCLE_FIG_NAME, pct=gait.pct, emg=emg, toe_off_pct=gait.toe_off_pct,
        title=f"Cycle estimate (activation dynamics), right leg, {set_name} muscles (rule a > "
              f"{ep.active_fraction:g} x peak)\nmean EMG agreement {sa['mean']:.2f} (its excitation "
              f"{su['mean']:.2f}); trivial: never active {trivial['never_active']['mean']:.2f}, "
              f"always active {trivial['always_active']['mean']:.2f}")
    return {
        "description": "jaxgait.cycle_estimate: the whole cycle as one QP with activation dynamics "
                       "as constraints and the forward muscle model's force gains (not in the paper)",
        "mean_agreement": round(sa["mean"], 6), "agreement": _rounded(sa["per_muscle"]),
        "margin_over_better_trivial": round(sa["mean"] - trivial["better_mean"], 6),
        "excitation_mean_agreement": round(su["mean"], 6),
        "excitation_agreement": _rounded(su["per_muscle"]),
        "peak_activation": _rounded(dict(zip(MUSCLE_NAMES, ce.a.max(axis=0).tolist()))),
        "qp_torque_fit_rel_rms": _rounded(dict(zip(JOINT_NAMES, fit.tolist()))),
        "history": ce.history, "figure": CYCLE_FIG_NAME,
    }


def main(argv=None) -> int:
    """``python -m jaxgait.activations [--data FILE] [--out DIR] [--muscles gh10|kimjo|gh10_r0]``: the
    Fig. 4 reproduction and the operating-range report.

    Exit codes: 0 success; 2 bad input (unreadable or malformed ``--data``, bad arguments, an
    unknown muscle set), with one line on stderr and nothing written.
    """
    import argparse
    import sys

    from .gaitdata import GaitDataError
    from .params import DEFAULT_MUSCLES, MUSCLE_SETS

    class Parser(argparse.ArgumentParser):
        def error(self, message):  # one line, exit code 2 (below)
            raise _UsageError(message.splitlines()[0])

    parser = Parser(prog=f"python -m {PROG}",
                    description="Estimate muscle activations from a gait cycle (Kim & Jo §2.3) and "
                                "write the Fig. 4 reproduction, the EMG agreement scores and the "
                                "fibres' operating range.")
    parser.add_argument("--data", metavar="FILE", default=None,
                        help="gait data file (Fourier CSV, plain CSV or OpenSim .mot/.sto); "
                             "default: the embedded Winter (2009) cycle")
    parser.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                        help=f"output directory (default: {DEFAULT_OUT})")
    parser.add_argument("--muscles", metavar="SET", default=DEFAULT_MUSCLES,
                        help=f"muscle set: {' or '.join(MUSCLE_SETS)} (default: {DEFAULT_MUSCLES})")
    parser.add_argument("--cycle", action="store_true",
                        help="also the cycle estimate (activation dynamics as constraints, ~20 s): "
                             "its EMG agreement in activations.json and fig4_activations_cycle.png")
    try:
        args = parser.parse_args(argv)
        if args.muscles not in MUSCLE_SETS:
            raise _UsageError(f"--muscles: unknown muscle geometry {args.muscles!r} "
                              f"(choose from {', '.join(MUSCLE_SETS)})")
    except SystemExit as e:  # --help
        return int(e.code or 0)
    except _UsageError as e:
        print(f"{PROG}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    try:
        rec = run(args.data, args.out, muscles=args.muscles, cycle=args.cycle)
    except (GaitDataError, OSError, ValueError) as e:
        msg = _one_line(e)
        if args.data is not None and isinstance(e, OSError) and str(args.data) not in msg:
            msg = f"{args.data}: {msg}"
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2
    clip = rec["clip"]
    print(f"muscles: {rec['muscles']} (l_ce_dot: {rec['l_ce_rate']})")
    print(f"mean EMG agreement (right leg, rule a > {rec['rule']['active_fraction']:g} x peak): "
          f"{rec['mean_agreement']:.3f} (target >= {TARGET_MEAN_AGREEMENT} and >= "
          f"{TARGET_MARGIN_OVER_TRIVIAL} above the better trivial estimate; never active "
          f"{rec['baseline_never_active_mean_agreement']:.3f}, always active "
          f"{rec['baseline_always_active_mean_agreement']:.3f})")
    print("agreement per muscle: " + ", ".join(f"{m} {v:.2f}" for m, v in rec["agreement"].items()))
    print(f"clip rate: {100 * clip['total']:.1f} % of muscle-frames "
          f"(below delta {100 * clip['below_delta_total']:.1f} %, above 1 {100 * clip['above_one_total']:.1f} %)")
    print("torque-fit RMS (N*m): " + ", ".join(f"{j} {v:.3g}" for j, v in rec["torque_fit"]["rms_Nm"].items()))
    rng = rec["operating_range"][rec["muscles"]]
    print("operating range (l_CE/l_opt, unclipped a > 1 share): " + ", ".join(
        f"{m} {r['l_ce_over_l_opt'][0]:.2f}-{r['l_ce_over_l_opt'][1]:.2f} {100 * r['above_one_share']:.0f}%"
        for m, r in rng.items()))
    failing = {k: v["failing"] for k, v in rec["range_targets"].items() if not v["met"]}
    print("range targets: " + ("all met" if not failing else "not met: " + "; ".join(
        f"{k} ({', '.join(v)})" for k, v in failing.items())))
    if args.cycle:
        c = rec["cycle_estimate"]
        print(f"cycle estimate: mean EMG agreement {c['mean_agreement']:.3f} (its excitation "
              f"{c['excitation_mean_agreement']:.3f}); QP torque fit "
              + ", ".join(f"{j} {100 * v:.1f} %" for j, v in c["qp_torque_fit_rel_rms"].items()))
    print(f"wrote {args.out}/{FIG_NAME}, {args.out}/{RANGE_FIG_NAME} and {args.out}/{JSON_NAME}"
          + (f" and {args.out}/{CYCLE_FIG_NAME}" if args.cycle else ""))
    return 0


if __name__ == "__main__":
    import sys as _sys

    _sys.exit(main())
