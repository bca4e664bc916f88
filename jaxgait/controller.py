"""The controller of [KJ] §2.4: scaled feed-forward activations plus trunk-pitch feedback.

    u_d = diag(s) a_ff(φ) + (k_p (θ_pitch,des - θ_pitch) - b_p θ̇_pitch)

a_ff(φ) is the estimated activation profile (:mod:`jaxgait.activations`) read at the leg's gait
phase φ ∈ [0, 1) by periodic linear interpolation; the left leg runs half a cycle behind
(φ_l = φ_r + 0.5). φ advances at the data's stride frequency.

Which muscles the trunk term drives, and with which sign, the paper does not say. Here
e = k_p (θ_des - θ_pitch) - b_p θ̇_pitch (θ_pitch = forward lean) drives the hip flexors with +e
and the hip extensors with -e, each part clipped at zero (a muscle can only pull): a trunk that
leans forward (e < 0) recruits gluteus, whose hip-extension moment rotates the trunk back over
the stance leg; a trunk that leans back recruits iliopsoas. Both legs receive it in the
paper-faithful configuration; ``stance_weighted`` (an extension) scales each leg's share by its
vertical ground load, like the stance-leg hip feedback of [GH10]. :func:`reserve_torques` is the
reserve-actuator extension (ideal joint torques under a SIMBICON balance law, docs/results.md
§2.1), applied by the simulation beside the muscles.
"""
from __future__ import annotations

import jax.numpy as jnp

from .params import ControllerParams


def sample_profile(profile: jnp.ndarray, phase: jnp.ndarray) -> jnp.ndarray:
    """a_ff(φ): periodic linear interpolation of a (T, 9) profile sampled at pct 0..100.

    ``profile[0]`` and ``profile[-1]`` are the same instant (0 % and 100 %). φ may have any
    leading shape; returns (..., 9).
    """
    n = profile.shape[0] - 1
    x = jnp.mod(phase, 1.0) * n
    i0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, n - 1)
    f = (x - i0)[..., None]
    return (1.0 - f) * profile[i0] + f * profile[i0 + 1]


#: The continuous controller gains (traced values, so a GA can tune them per individual).
GAIN_NAMES = ("kp", "bp", "theta_des", "track_kp", "track_kd", "track_cv", "track_cd", "swing_comp",
              "swing_knee", "swing_ankle", "swing_pf_cut", "reserve_kp", "reserve_kd",
              "reserve_ankle", "reserve_torso_kp", "reserve_torso_kd", "reserve_cd", "reserve_cv",
              "reserve_ff", "reserve_max")


def gains_from(cp: ControllerParams, genome_tail=None, tuned: tuple[str, ...] = ()) -> dict:
    """The gains of ``cp`` as a dict of scalars, with the names in ``tuned`` taken from
    ``genome_tail`` (the entries of the genome after the 9 scales), in that order."""
    dtype = jnp.float32 if genome_tail is None else genome_tail.dtype
    g = {k: jnp.asarray(getattr(cp, k), dtype) for k in GAIN_NAMES}
    for i, k in enumerate(tuned):
        g[k] = genome_tail[i]
    return g


def trunk_feedback(pitch, pitch_rate, g: dict):
    """e = k_p (θ_pitch,des - θ_pitch) - b_p θ̇_pitch (dimensionless excitation)."""
    return g["kp"] * (g["theta_des"] - pitch) - g["bp"] * pitch_rate


def feedback_excitation(e, cp: ControllerParams = ControllerParams(), n_muscles: int = 9):
    """The (9,) excitation added by the trunk term: +e on the flexor side, -e on the extensor side."""
    u = jnp.zeros(n_muscles, dtype=jnp.result_type(e))
    flex = jnp.maximum(e, 0.0)
    ext = jnp.maximum(-e, 0.0)
    for i in cp.flexor_muscles:
        u = u.at[i].add(flex)
    for i in cp.extensor_muscles:
        u = u.at[i].add(ext)
    return u


#: The monoarticular (flexor side, extensor side) pair of each joint: hip, knee, ankle.
JOINT_PAIRS = ((0, 1), (2, 3), (4, 5))


def tracking_excitation(theta, theta_dot, ref, ref_dot, hip_weight, g: dict, cp: ControllerParams,
                        pitch=0.0, pitch_rate=0.0, speed_error=0.0, d_stance=0.0, return_hip=False):
    """The (2, 9) excitation of the joint-tracking extension.

    e_j = k_t (θ_ref - θ) + d_t (θ̇_ref - θ̇) per leg and joint; +e_j drives the flexor of the
    joint's monoarticular pair, -e_j its extensor. ``hip_weight`` (2,) scales the hip term.
    With ``track_world_hip`` the hip coordinate is the thigh angle to the vertical
    ψ = θ_hip - θ_pitch with target ψ_ref = θ_hip,data - θ_des + c_v (ẋ - v_data).
    """
    if cp.track_world_hip:
        theta = theta.at[:, 0].add(-pitch)
        theta_dot = theta_dot.at[:, 0].add(-pitch_rate)
        ref = ref.at[:, 0].add(-g["theta_des"] + g["track_cv"] * speed_error
                               + g["track_cd"] * d_stance)
    e = g["track_kp"] * (ref - theta) + g["track_kd"] * (ref_dot - theta_dot)      # (2, 3)
    e = e.at[:, 0].multiply(hip_weight)
    e_hip = e[:, 0]
    u = jnp.zeros(theta.shape[:-1] + (9,), dtype=e.dtype)
    for j, (fl, ex) in enumerate(JOINT_PAIRS):
        u = u.at[:, fl].add(jnp.maximum(e[:, j], 0.0)).at[:, ex].add(jnp.maximum(-e[:, j], 0.0))
    if return_hip:
        return u, e_hip
    return u


def swing_compensation(e_hip, load_share, g: dict, cp: ControllerParams, n_muscles: int = 9):
    """(2, 9) SIMBICON stance-hip compensation (Yin, Loken & van de Panne 2007:
    τ_stance = -τ_torso - τ_swing): each leg's hip receives -k_c·(the other leg's hip tracking
    excitation), weighted by its own load share, on the trunk-feedback muscles (flexor side
    ``flexor_muscles``, extensor side ``extensor_muscles``), so the swing hip's reaction on
    the trunk is cancelled by the stance hip."""
    e = -g["swing_comp"] * 2.0 * load_share * e_hip[::-1]          # (2,)
    u = jnp.zeros((2, n_muscles), dtype=e.dtype)
    for i in cp.flexor_muscles:
        u = u.at[:, i].add(jnp.maximum(e, 0.0))
    for i in cp.extensor_muscles:
        u = u.at[:, i].add(jnp.maximum(-e, 0.0))
    return u


def excitation(s, profile, phase, pitch, pitch_rate, load_share, g: dict,
               cp: ControllerParams = ControllerParams(), theta=None, theta_dot=None,
               ref_profile=None, speed_error=0.0, d_stance=0.0):
    """u_d for both legs, (2, 9), clipped to [0, 1].

    Args:
      s: (9,) scale vector (shared by both legs).
      profile: (T, 9) feed-forward activation a_ff over the cycle.
      phase: (2,) gait phase of the right and left leg.
      pitch, pitch_rate: trunk forward lean (rad) and its rate (rad/s).
      load_share: (2,) vertical load share of each leg (used by the extensions only).
      g: the gains (:func:`gains_from`).
      theta, theta_dot: (2, 3) joint angles and velocities; ref_profile: (T, 6) the data's
        angles and velocities; speed_error: ẋ - v_data (tracking extension only).
    """
    ff = s[None, :] * sample_profile(profile, phase)
    fb = feedback_excitation(trunk_feedback(pitch, pitch_rate, g), cp, profile.shape[-1])
    if cp.stance_weighted:
        fb = load_share[:, None] * fb[None, :] * 2.0
    else:
        fb = jnp.broadcast_to(fb, ff.shape)
    u = ff + fb
    if cp.tracking:
        ref = sample_profile(ref_profile, phase)                 # (2, 6): angles, velocities
        # swing-leg knee-flexion / ankle-dorsiflexion target offsets (toe clearance; zero = off)
        w_sw = 1.0 - load_share
        ref = ref.at[:, 1].add(g["swing_knee"] * w_sw).at[:, 2].add(g["swing_ankle"] * w_sw)
        hip_w = (1.0 - load_share) if cp.stance_weighted else jnp.ones_like(phase)
        ut, e_hip = tracking_excitation(theta, theta_dot, ref[:, :3], ref[:, 3:6], hip_w, g, cp,
                                        pitch, pitch_rate, speed_error, d_stance, return_hip=True)
        u = u + ut
        if cp.swing_comp_on:
            u = u + swing_compensation(e_hip, load_share, g, cp, profile.shape[-1])
    # swing-leg plantarflexor (SOL, GAS) suppression, ControllerParams.swing_pf_cut (0 = off)
    cut = 1.0 - jnp.clip(g["swing_pf_cut"], 0.0, 1.0) * (1.0 - load_share)
    u = u.at[:, 5].multiply(cut).at[:, 8].multiply(cut)
    return jnp.clip(u, 0.0, 1.0)


def reserve_torques(theta, theta_dot, ref, pitch, pitch_rate, load_share, g: dict,
                    speed_error=0.0, d_stance=0.0):
    """(2, 3) joint torques (N·m) of the reserve-actuator extension (ControllerParams.reserve).

    theta, theta_dot: (2, 3) joint angles / rates; ref: (2, 9) the data at each leg's phase
    (angles, rates, moments in N·m). Per leg i with load share σ_i and swing weight 1 - σ_i:

        τ_knee,ankle = f_ff M_data + k_r (θ_data - θ) + d_r (θ̇_data - θ̇)   (ankle × reserve_ankle)
        τ_sw,i  = f_ff M_hip + k_r (ψ_ref - ψ) + d_r (ψ̇_data - ψ̇),  ψ = θ_hip - θ_pitch,
                  ψ_ref = θ_hip,data - θ_des + c_d d + c_v (ẋ - v_data)
        τ_hip,i = (1 - σ_i) τ_sw,i + σ_i (τ_torso - Σ_k (1 - σ_k) τ_sw,k),
        τ_torso = k_t (θ_des - θ_pitch) - d_t θ̇_pitch

    (a hip-flexion torque pitches the trunk forward, so the stance hip supplies the trunk
    torque less the swing hip's reaction, SIMBICON), each clipped to ±reserve_max.
    """
    kp, kd, f_ff = g["reserve_kp"], g["reserve_kd"], g["reserve_ff"]
    ang, vel, mom = ref[:, :3], ref[:, 3:6], ref[:, 6:9]
    psi = theta[:, 0] - pitch
    psi_dot = theta_dot[:, 0] - pitch_rate
    psi_ref = ang[:, 0] - g["theta_des"] + g["reserve_cd"] * d_stance + g["reserve_cv"] * speed_error
    tau_sw = f_ff * mom[:, 0] + kp * (psi_ref - psi) + kd * (vel[:, 0] - psi_dot)
    w_sw = 1.0 - load_share
    tau_torso = g["reserve_torso_kp"] * (g["theta_des"] - pitch) - g["reserve_torso_kd"] * pitch_rate
    tau_hip = w_sw * tau_sw + load_share * (tau_torso - jnp.sum(w_sw * tau_sw))
    tau_kn = f_ff * mom[:, 1:] + kp * (ang[:, 1:] - theta[:, 1:]) + kd * (vel[:, 1:] - theta_dot[:, 1:])
    tau_kn = tau_kn.at[:, 1].multiply(g["reserve_ankle"])
    tau = jnp.concatenate([tau_hip[:, None], tau_kn], axis=1)
    return jnp.clip(tau, -g["reserve_max"], g["reserve_max"])
