"""The GA cost of [KJ] §2.4, from a rollout :class:`~jaxgait.summary.Summary`.

    C = λ1 (x_c,trunk(t_f) - l_dist)²
      + λ2 mean_t[exp(α(y_c,trunk - y_o^u)) + exp(-α(y_c,trunk - y_o^d))]
      + λ_fall (1 - t_fall / t_f)
      + λ_r τ_res,RMS²          (reserve actuators, an extension; λ_r = 0 by default)
      + λ_v max(v_min - v, 0)² + λ_e mean a³ + λ_g GRF excess + λ_l joint-limit torque²
                                (after SCONE's gait objective; all 0 in the paper's presets)
      + λ_s [max(T̂ - T_max, 0)² + max(T_min - T̂, 0)²]
                                (stride-time band, T̂ = t_fall / strides; 0 in every preset)
      + λ_d mean_k |W (z_k - z_{k-1})|²
                                (stride-to-stride drift at right heel strikes; 0 in every preset)
      + λ_θ mean_t Σ_legs Σ_j w_j (θ_j - θ̄_j(φ_leg))²
                                (joint-angle tracking of the data, each leg's phase from its
                                last heel strike; 0 in every preset)
      + λ_u mean_t (1/18) Σ_legs Σ_m (1 - on_m(φ_leg)) a_m
                                (activation outside Perry 1992's EMG on-bursts, at the
                                tracking term's phase; 0 in every preset)
      + λ_b (1/18) Σ_legs Σ_m ō_m / (ō_m + ī_m + ε)
                                (EMG burst contrast; 0 in every preset)
      + λ_A (1 - soft EMG agreement of the phase-binned activations)
                                (:func:`jaxgait.simulation.emg_disagreement`; 0 in every preset)

with l_dist = v_data t_f. y_o^u and y_o^d are taken relative to the initial trunk COM height.
The barrier is a time average ([not in paper]: the paper does not say whether it is taken at t_f;
averaging penalises a dip at any time). After a fall the rest of the horizon counts at the trunk
height of a fallen body (at most the fall threshold), so every way of falling costs the same per
second lost (:func:`jaxgait.simulation._summarize`). The exponents are clipped at ``exp_clip`` so that the
cost of a fallen or diverged individual is large and finite, never inf or NaN; non-finite
inputs are replaced by the worst value.
"""
from __future__ import annotations

import jax.numpy as jnp

from .params import CostParams
from .summary import Summary

#: The cost assigned to an individual whose summary is not finite.
WORST_COST = 1e6


def barrier(y, y_init, cp: CostParams = CostParams()):
    """exp(α(y - y_o^u)) + exp(-α(y - y_o^d)), with y_o^{u,d} = y_init + offsets; clipped exponents."""
    up = jnp.minimum(cp.alpha * (y - (y_init + cp.y_up)), cp.exp_clip)
    down = jnp.minimum(-cp.alpha * (y - (y_init + cp.y_down)), cp.exp_clip)
    return jnp.exp(up) + jnp.exp(down)


def cost(summary: Summary, l_dist, cp: CostParams = CostParams()):
    """C per individual, shape like ``summary.x_final``. Finite for every input."""
    t_f = summary.t_final
    dist = cp.lam1 * (summary.x_final - l_dist) ** 2
    bar = cp.lam2 * summary.barrier_mean
    fall = cp.lam_fall * (1.0 - summary.fall_time / t_f)
    c = dist + bar + fall + cp.lam_reserve * summary.reserve_rms ** 2
    if cp.lam_speed or cp.lam_effort or cp.lam_grf or cp.lam_limit:     # SCONE-like terms
        c = (c + cp.lam_speed * jnp.maximum(cp.v_min - summary.mean_speed, 0.0) ** 2
             + cp.lam_effort * summary.effort + cp.lam_grf * summary.grf_excess
             + cp.lam_limit * summary.limit_sq)
    if cp.lam_stride:
        c = c + cp.lam_stride * stride_band(summary, cp)
    if cp.lam_drift:
        c = c + cp.lam_drift * summary.drift
    if cp.lam_track:
        c = c + cp.lam_track * summary.track_sq
    if cp.lam_emg:
        c = c + cp.lam_emg * summary.emg_off
    if cp.lam_emg_burst:
        c = c + cp.lam_emg_burst * summary.emg_burst
    if cp.lam_emg_agree:
        c = c + cp.lam_emg_agree * summary.emg_disagree
    bad = ~jnp.isfinite(c) | summary.diverged
    return jnp.where(bad, WORST_COST, jnp.minimum(c, WORST_COST))


def stride_band(summary: Summary, cp: CostParams = CostParams()):
    """max(T̂ - T_max, 0)² + max(T_min - T̂, 0)² (s²), T̂ = t_fall / max(mean_feet strikes, 1):
    the time walked per stride, from the heel strikes (..., 2) of the two feet."""
    strides = jnp.maximum(jnp.mean(summary.heel_strikes.astype(summary.fall_time.dtype), axis=-1), 1.0)
    t_hat = summary.fall_time / strides
    return (jnp.maximum(t_hat - cp.stride_max, 0.0) ** 2
            + jnp.maximum(cp.stride_min - t_hat, 0.0) ** 2)
