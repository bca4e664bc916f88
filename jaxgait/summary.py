"""The per-individual result of a rollout (a pytree; batched along a leading population axis)."""
from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Summary:
    """What :meth:`jaxgait.simulation.Simulator.evaluate` returns, per individual.

    Shapes are per individual; a population adds a leading axis P.

    Attributes:
      x_final:      ()   trunk COM x at t_f, x_c,trunk(t_f) (m); frozen at the fall if it fell.
      y_min, y_max: ()   min / max trunk COM height y_c,trunk over the run (m).
      y_init:       ()   initial trunk COM height (m), the reference of y_o^u, y_o^d.
      x_init:       ()   initial trunk COM x (m); distance = x_final - x_init.
      barrier_mean: ()   time mean of exp(α(y - y_init - y_o^u)) + exp(-α(y - y_init - y_o^d)).
      fall_time:    ()   time of fall or divergence (s); t_f if it did not fall.
      fallen:       ()   bool, trunk too low or a joint far out of range.
      diverged:     ()   bool, a non-finite state appeared (the individual was frozen).
      heel_strikes: (2,) int, heel strikes of the right and left foot.
      reserve_rms:  ()   RMS over time and the 6 leg joints of the reserve torques (N·m; 0 when off).
      muscle_rms:   ()   the same of the muscle torques Mᵀ F_SE (N·m).
      mean_speed:   ()   mean forward speed of the trunk COM up to t_f or the fall (m/s).
      t_final:      ()   simulated horizon t_f (s).
      effort:       ()   time mean of the mean cubed activation (CostParams.lam_effort).
      grf_excess:   ()   time mean of Σ_feet max(F_y/(m g) - grf_max_bw, 0)² (CostParams.lam_grf).
      limit_sq:     ()   time mean of Σ_joints (τ_limit / CostParams.limit_scale_nm)² (CostParams.lam_limit).
      drift:        ()   mean |W Δz|² between consecutive right heel strikes (CostParams.lam_drift;
                         0 when the term is off or no stride was counted).
      track_sq:     ()   time mean of Σ_legs Σ_j w_j (θ_j - θ̄_j(φ_leg))², the joint-angle
                         tracking error against the data (CostParams.lam_track; 0 when off).
      emg_off:      ()   time mean of (1/18) Σ_legs Σ_m off_m(φ_leg) a_m, the activation
                         outside Perry's EMG bursts (CostParams.lam_emg; 0 when off).
      emg_burst:    ()   (1/18) Σ_legs Σ_m ō_m / (ō_m + ī_m + ε), each muscle's mean activation
                         outside its bursts against inside (CostParams.lam_emg_burst; 0 when off).
      emg_disagree: ()   1 - the soft EMG agreement of each leg's phase-binned mean activations
                         with Perry's timing (CostParams.lam_emg_agree; 0 when off).
      trajectory:   dict of decimated arrays (time, qpos, act, grf, ...) or None.
    """

    x_final: jax.Array
    y_min: jax.Array
    y_max: jax.Array
    y_init: jax.Array
    x_init: jax.Array
    barrier_mean: jax.Array
    fall_time: jax.Array
    fallen: jax.Array
    diverged: jax.Array
    heel_strikes: jax.Array
    reserve_rms: jax.Array
    muscle_rms: jax.Array
    mean_speed: jax.Array
    t_final: jax.Array
    effort: jax.Array
    grf_excess: jax.Array
    limit_sq: jax.Array
    drift: jax.Array | float = 0.0
    track_sq: jax.Array | float = 0.0
    emg_off: jax.Array | float = 0.0
    emg_burst: jax.Array | float = 0.0
    emg_disagree: jax.Array | float = 0.0
    trajectory: dict | None = field(default=None)
