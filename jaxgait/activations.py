"""Activation estimation of [KJ] §2.3, from joint angles and torques to muscle activations.

Per frame and leg, with θ (3,), θ̇ (3,) and the internal joint torques τ (3,):

1. A = Mᵀ(θ) diag(F_max) and the bounds x_i ≤ ((l_MTC,i - l_slack,i) / (ε l_slack,i))²;
2. x* = argmin ½‖τ - A x‖² + γ‖x‖² on those bounds (:func:`jaxgait.qp.solve`), x = F_SE / F_max;
3. l_SE = l_slack + ε l_slack √x, l_CE = l_MTC - l_SE;
4. l̇_CE = ∇_θ f · θ̇ (one ``jax.jvp``; l̇_SE ≈ 0 as in the paper);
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
    f_l: jax.Array
    f_v: jax.Array
    a_raw: jax.Array      # x / (f_v f_l) before the clip
    a: jax.Array          # clipped to [δ, 1]
    tau: jax.Array        # (..., 3) the torques asked for
    tau_fit: jax.Array    # (..., 3) Mᵀ F_SE, the torques the muscles produce
    upper: jax.Array      # the QP's upper bounds


def estimate_frame(theta, theta_dot, tau, mp: MuscleParams = MuscleParams(),
                   ap: ActivationParams = ActivationParams(),
                   ep: EstimationParams = EstimationParams()) -> FrameEstimate:
    """One frame of one leg: θ, θ̇, τ of shape (3,) -> :class:`FrameEstimate`."""
    f_max = jnp.asarray(mp.f_max, dtype=theta.dtype)
    l_mtc, l_mtc_dot = muscles.mtc_velocity(theta, theta_dot, mp)
    M = muscles.moment_arms(theta, mp)                    # (9, 3)
    A = M.T * f_max[None, :]                              # (3, 9)
    upper = muscles.x_upper_bound(l_mtc, mp)
    x = qp.solve(A, tau, upper, jnp.asarray(ep.gamma, theta.dtype))
    l_se = muscles.tendon_length_from_x(x, mp)
    l_ce = l_mtc - l_se
    v_ce = l_mtc_dot                                      # l̇_SE ≈ 0
    f_l = muscles.force_length(l_ce, mp)
    f_v = muscles.force_velocity(v_ce, mp)
    a_raw = x / jnp.maximum(f_v * f_l, 1e-12)
    a = jnp.clip(a_raw, ap.delta, 1.0)
    f_se = x * f_max
    return FrameEstimate(x=x, f_se=f_se, l_mtc=l_mtc, l_ce=l_ce, v_ce=v_ce, f_l=f_l, f_v=f_v,
                         a_raw=a_raw, a=a, tau=tau, tau_fit=M.T @ f_se, upper=upper)


def estimate_frames(theta, theta_dot, tau, mp: MuscleParams = MuscleParams(),
                    ap: ActivationParams = ActivationParams(),
                    ep: EstimationParams = EstimationParams()) -> FrameEstimate:
    """Any leading shape (..., 3) of frames (and legs), jitted and vmapped."""
    lead = theta.shape[:-1]
    f = lambda t, td, tq: estimate_frame(t, td, tq, mp, ap, ep)
    out = jax.vmap(f)(theta.reshape(-1, 3), theta_dot.reshape(-1, 3), tau.reshape(-1, 3))
    return jax.tree_util.tree_map(lambda v: v.reshape(lead + v.shape[1:]), out)


estimate_frames_jit = jax.jit(estimate_frames, static_argnames=("mp", "ap", "ep"))


def estimate_gait(gait, mp: MuscleParams = MuscleParams(), ap: ActivationParams = ActivationParams(),
                  ep: EstimationParams = EstimationParams()) -> FrameEstimate:
    """Both legs of a :class:`jaxgait.gaitdata.GaitData` cycle: fields of shape (2, T, ...)."""
    legs = gait.both_legs()
    return estimate_frames_jit(jnp.asarray(legs.angles), jnp.asarray(legs.velocities),
                               jnp.asarray(legs.torques), mp, ap, ep)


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


PROG = "jaxgait.activations"
DEFAULT_OUT = "experiments/results"
FIG_NAME = "fig4_activations.png"
JSON_NAME = "activations.json"
TARGET_MEAN_AGREEMENT = 0.7


class _UsageError(ValueError):
    pass


def _one_line(e: BaseException) -> str:
    s = str(e).strip()
    return s.splitlines()[0] if s else type(e).__name__


def run(data=None, out=DEFAULT_OUT, *, mp: MuscleParams = MuscleParams(),
        ap: ActivationParams = ActivationParams(), ep: EstimationParams = EstimationParams(),
        gait=None, emg=None) -> dict:
    """Estimate the activations of a gait cycle and write ``fig4_activations.png`` and
    ``activations.json`` to ``out`` (both atomically). Returns the JSON record.

    ``data``: a gait file for :func:`jaxgait.gaitdata.load_gait` (None: the embedded default);
    ``gait`` / ``emg`` may be given already loaded instead.
    """
    from pathlib import Path

    from . import gaitdata, io as jio, plotting
    from .params import JOINT_NAMES, MUSCLE_NAMES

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
    resid = np.asarray(est.tau_fit, np.float64) - np.asarray(est.tau, np.float64)   # (2, T, 3)
    rms = np.sqrt(np.mean(resid**2, axis=(0, 1)))
    mx = np.max(np.abs(resid), axis=(0, 1))
    tau_rms = np.sqrt(np.mean(np.asarray(est.tau, np.float64) ** 2, axis=(0, 1)))
    clips = clip_stats(est, ap)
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
    record = {
        "description": "Activation estimation of Kim & Jo section 2.3 (static optimisation as a "
                       "bounded QP per frame, then a = F_SE / (F_max f_v f_l) clipped to [delta, 1]) "
                       "and agreement of the right leg's profile with EMG on/off timing (Fig. 4).",
        "command": "python -m jaxgait.activations" + (f" --data {data}" if data is not None else ""),
        "data_source": gait.source,
        "data_file": str(data) if data is not None else "embedded default (data/winter2009_gait_fourier.csv)",
        "emg_source": "data/emg_perry1992.csv: Perry J. (1992) Gait Analysis, SLACK (on/off % of the cycle)",
        "leg": "right (0 % = right heel strike)",
        "toe_off_pct": gait.toe_off_pct,
        "n_frames": int(right.shape[0]),
        "rule": {"text": AGREEMENT_RULE, "active_fraction": ep.active_fraction},
        "agreement": {m: round(v, 6) for m, v in scores["per_muscle"].items()},
        "mean_agreement": round(scores["mean"], 6),
        "target_mean_agreement": TARGET_MEAN_AGREEMENT,
        "baseline_never_active_mean_agreement": round(
            agreement_scores(np.zeros_like(right), gait.pct, emg, ep.active_fraction)["mean"], 6),
        "active_share": {m: round(v, 6) for m, v in scores["active_share"].items()},
        "emg_share": {m: round(v, 6) for m, v in scores["emg_share"].items()},
        "peak_activation": dict(zip(MUSCLE_NAMES, right.max(axis=0).tolist())),
        "clip": clips_named,
        "torque_fit": {
            "definition": "M^T F_SE - tau per joint over both legs and all frames, N*m",
            "rms_Nm": dict(zip(JOINT_NAMES, rms.tolist())),
            "max_abs_Nm": dict(zip(JOINT_NAMES, mx.tolist())),
            "tau_rms_Nm": dict(zip(JOINT_NAMES, tau_rms.tolist())),
        },
        "gamma": ep.gamma,
        "activation_params": {"delta": ap.delta, "beta": ap.beta, "tau_act": ap.tau_act},
    }
    out.mkdir(parents=True, exist_ok=True)
    plotting.plot_activations(
        right, out / FIG_NAME, pct=gait.pct, emg=emg, toe_off_pct=gait.toe_off_pct,
        title=f"Estimated activations, right leg (mean EMG agreement {scores['mean']:.2f}; "
              f"rule a > {ep.active_fraction:g} x peak)")
    jio.atomic_write_json(out / JSON_NAME, record)
    return record


def main(argv=None) -> int:
    """``python -m jaxgait.activations [--data FILE] [--out DIR]``: the Fig. 4 reproduction.

    Exit codes: 0 success; 2 bad input (unreadable or malformed ``--data``, bad arguments), with
    one line on stderr and nothing written.
    """
    import argparse
    import sys

    from .gaitdata import GaitDataError

    class Parser(argparse.ArgumentParser):
        def error(self, message):  # one line, exit code 2 (below)
            raise _UsageError(message.splitlines()[0])

    parser = Parser(prog=f"python -m {PROG}",
                    description="Estimate muscle activations from a gait cycle (Kim & Jo §2.3) and "
                                "write the Fig. 4 reproduction and the EMG agreement scores.")
    parser.add_argument("--data", metavar="FILE", default=None,
                        help="gait data file (Fourier CSV, plain CSV or OpenSim .mot/.sto); "
                             "default: the embedded Winter (2009) cycle")
    parser.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                        help=f"output directory (default: {DEFAULT_OUT})")
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help
        return int(e.code or 0)
    except _UsageError as e:
        print(f"{PROG}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    try:
        rec = run(args.data, args.out)
    except (GaitDataError, OSError, ValueError) as e:
        msg = _one_line(e)
        if args.data is not None and isinstance(e, OSError) and str(args.data) not in msg:
            msg = f"{args.data}: {msg}"
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2
    clip = rec["clip"]
    print(f"mean EMG agreement (right leg, rule a > {rec['rule']['active_fraction']:g} x peak): "
          f"{rec['mean_agreement']:.3f} (target >= {TARGET_MEAN_AGREEMENT}; a never-active profile "
          f"scores {rec['baseline_never_active_mean_agreement']:.3f})")
    print("agreement per muscle: " + ", ".join(f"{m} {v:.2f}" for m, v in rec["agreement"].items()))
    print(f"clip rate: {100 * clip['total']:.1f} % of muscle-frames "
          f"(below delta {100 * clip['below_delta_total']:.1f} %, above 1 {100 * clip['above_one_total']:.1f} %)")
    print("torque-fit RMS (N*m): " + ", ".join(f"{j} {v:.3g}" for j, v in rec["torque_fit"]["rms_Nm"].items()))
    print(f"wrote {args.out}/{FIG_NAME} and {args.out}/{JSON_NAME}")
    return 0


if __name__ == "__main__":
    import sys as _sys

    _sys.exit(main())
