"""Tests of the muscle-tendon geometries (issue 9): "gh10" (Geyer & Herr 2010, the default) and
"kimjo" (Table 2 of the paper), the estimate's tendon rate, the backward-Euler CE step, the
operating-range report and the inverse-forward consistency on the embedded Winter cycle.

Facts checked: the moment arms are -∂l_MTC/∂θ (numpy central differences), every muscle acts
in its anatomical direction over the gait's joint ranges, the estimate's l̇_SE is the time
derivative of its own l_SE (central differences in time through the QP), the forward muscle
model reproduces the estimated tendon forces where the estimate is dynamically feasible, a
backward-Euler CE step reaches the Hill steady state of a constant-speed stretch, the cycle
estimate (jaxgait.cycle_estimate) needs no excitation outside [0, 1] and its forward activation
follows it, and the issue's
validation targets (operating range, torque fit, consistency) on the embedded data.

Only the project's own data/ and files written into tmp_path are read.
"""
from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import activations as act
from jaxgait import consistency, cycle_estimate, gaitdata, muscles
from jaxgait.params import (ANATOMICAL_ACTION, MUSCLE_NAMES, MUSCLE_SETS, ActivationParams,
                            CycleEstimationParams, EstimationParams, muscle_set)

from _util import snapshot  # noqa: E402

GH10 = muscle_set("gh10")
AP = ActivationParams()


@pytest.fixture(scope="module")
def gait():
    return gaitdata.load_gait()


@pytest.fixture(scope="module")
def est_gh10(gait):
    return act.estimate_gait(gait, GH10)


@pytest.fixture(scope="module")
def gait_box(gait):
    """(n, 3) joint angles spanning the embedded data's range of each joint (both legs): a 9³
    grid over [min, max] per joint plus every frame of the cycle."""
    ang = gait.both_legs().angles.reshape(-1, 3)
    lo, hi = ang.min(axis=0), ang.max(axis=0)
    axes = [np.linspace(lo[j], hi[j], 9) for j in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.concatenate([grid, ang])


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", MUSCLE_SETS)
def test_moment_arms_are_minus_gradient_of_mtc_length(name, gait_box):
    """M(θ) = -∂l_MTC/∂θ, checked against numpy central differences of l_MTC (float64)."""
    mp = muscle_set(name)
    h = 1e-6
    with jax.enable_x64(True):
        th = gait_box.astype(np.float64)
        M = np.asarray(jax.jit(jax.vmap(lambda t: muscles.moment_arms(t, mp)))(jnp.asarray(th)))
        length = jax.jit(lambda t: muscles.mtc_length(t, mp))
        fd = np.empty_like(M)
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            lp = np.asarray(length(jnp.asarray(th + e)), np.float64)
            lm = np.asarray(length(jnp.asarray(th - e)), np.float64)
            fd[:, :, j] = -(lp - lm) / (2 * h)
    np.testing.assert_allclose(M, fd, rtol=1e-6, atol=1e-9)
    assert np.abs(M).max() > 0.01       # not trivially zero


@pytest.mark.parametrize("name", MUSCLE_SETS)
def test_anatomical_action_over_the_gait_range(name, gait_box):
    """Each muscle moves each joint it crosses towards its anatomical direction
    (params.ANATOMICAL_ACTION) everywhere in the data's joint ranges, and no other joint.

    gh10: everywhere, with arms of at least 1 mm. kimjo: everywhere except where Table 2 cannot:
    its biarticular knee term 0.06 (1 - cos θ_k) (RF, HAM, GAS) has zero arm at full extension
    and the reversed sign in hyperextension, which the data reach (knee down to -2.8°).
    """
    mp = muscle_set(name)
    M = np.asarray(jax.jit(jax.vmap(lambda t: muscles.moment_arms(t, mp)))(
        jnp.asarray(gait_box, jnp.float32)), np.float64)                # (n, 9, 3)
    A = ANATOMICAL_ACTION.astype(np.float64)
    crosses = A != 0
    np.testing.assert_array_equal(M[:, ~crosses], 0.0)
    wrong = (M * A[None] <= 0.0) & crosses[None]                        # (n, 9, 3)
    if mp.geometry == "gh10":
        assert not wrong.any()
        assert (M * A[None])[:, crosses].min() > 1e-3
        return
    n_idx, m_idx, j_idx = np.nonzero(wrong)
    assert set(zip(m_idx.tolist(), j_idx.tolist())) == {(6, 1), (7, 1), (8, 1)}
    assert np.all(gait_box[n_idx, 1] <= 0.0)
    assert not wrong[gait_box[:, 1] > 0.0].any()


def test_gh10_r0_makes_gh10s_joint_torques_with_the_energy_consistent_arm(gait_box):
    """The "gh10_r0" set's M(θ) F_max equals [GH10]'s torque law at full force, written here
    from the geometry table: A r0 F_max at the hip, A r0 cos(φ - φ_max) F_max at the knee and
    ankle (φ [GH10]'s interior angle), F_max [GC06]'s ("gh10"). Exact for every muscle and
    joint but RF's hip, whose ρ (0.3) is not the knee's (0.5) that scales its force: there the
    torque is 0.3 / 0.5 of [GH10]'s. "gh10" itself makes ρ times [GH10]'s torque."""
    from jaxgait.params import GH10Geometry
    geo = GH10Geometry()
    r0, rho = np.asarray(geo.r0), np.asarray(geo.rho)
    phi_max = np.deg2rad(np.asarray(geo.phi_max_deg))
    A = ANATOMICAL_ACTION.astype(np.float64)
    th = gait_box.astype(np.float64)
    phi = np.array([np.pi, np.pi, np.pi / 2]) - th                       # (n, 3)
    cos = np.concatenate([np.ones((th.shape[0], 9, 1)),
                          np.cos(phi[:, None, 1:] - phi_max[None, :, 1:])], axis=2)
    tau_gh10 = A * r0 * cos * np.asarray(GH10.f_max)[None, :, None]      # (n, 9, 3), N·m
    r0_set = muscle_set("gh10_r0")
    assert r0_set.geometry == "gh10" and r0_set.l_opt == GH10.l_opt and r0_set.l_slack == GH10.l_slack
    with jax.enable_x64(True):
        M = np.asarray(jax.vmap(lambda t: muscles.moment_arms(t, r0_set))(jnp.asarray(th)))
        M_gh10 = np.asarray(jax.vmap(lambda t: muscles.moment_arms(t, GH10))(jnp.asarray(th)))
    tau = M * np.asarray(r0_set.f_max)[None, :, None]
    expect = tau_gh10.copy()
    rf = MUSCLE_NAMES.index("rectus_femoris")
    expect[:, rf, 0] *= 0.3 / 0.5
    np.testing.assert_allclose(tau, expect, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(M_gh10 * np.asarray(GH10.f_max)[None, :, None],
                               tau_gh10 * rho[None], rtol=1e-9, atol=1e-9)
    assert np.abs(tau_gh10).max() > 100.0
    from jaxgait.config import build_config
    from jaxgait.params import muscle_set_name
    assert build_config(overrides={"muscles": "gh10_r0"}).muscle_params() == r0_set
    assert [muscle_set_name(muscle_set(n)) for n in MUSCLE_SETS] == list(MUSCLE_SETS)
    assert muscle_set_name(muscle_set("gh10", width=0.5)) == "gh10+custom"


# --------------------------------------------------------------------------------------------
# The estimate's tendon rate
# --------------------------------------------------------------------------------------------

def test_tendon_rate_is_the_time_derivative_of_the_estimated_tendon_length(gait):
    """gh10's l̇_SE (one jvp through the QP's implicit derivative, τ̇ from the data's series)
    equals the central difference in time of the estimate's own l_SE = l_MTC - l_CE."""
    with jax.enable_x64(True):
        est = act.estimate_gait(gait, GH10)
        h = 1e-6                                                     # cycles (≈ 1 µs)

        def l_se_at(dphase):
            ph = gait.pct / 100.0 + dphase
            s = [gait.sample(ph), gait.sample(ph - 0.5)]
            th = jnp.asarray(np.stack([x.angles for x in s]))
            e = act.estimate_frames_jit(th, jnp.asarray(np.stack([x.velocities for x in s])),
                                        jnp.asarray(np.stack([x.torques for x in s])), GH10, AP,
                                        EstimationParams(), jnp.zeros_like(th))
            return (np.asarray(e.l_mtc) - np.asarray(e.l_ce)), np.asarray(e.x), np.asarray(e.upper)

        lp, xp, up = l_se_at(h)
        lm, xm, um = l_se_at(-h)
        fd = (lp - lm) / (2 * h * gait.stride_time)
        x, upper = np.asarray(est.x), np.asarray(est.upper)
        state = lambda x_, u_: (x_ > 0) + 2 * (x_ >= u_)          # active set of the QP
        same = (state(xp, up) == state(x, upper)) & (state(xm, um) == state(x, upper))
        ok = same & (np.minimum(np.minimum(xp, xm), x) > EstimationParams().tendon_rate_floor)
    assert ok.mean() > 0.3                                         # a real sample of frames
    np.testing.assert_allclose(np.asarray(est.v_se)[ok], fd[ok], rtol=1e-4, atol=1e-7)
    assert np.abs(fd[ok]).max() > 0.01                             # tendons do move (m/s)


# --------------------------------------------------------------------------------------------
# The forward CE step
# --------------------------------------------------------------------------------------------

def test_backward_euler_ce_step_reaches_the_hill_steady_state_of_a_stretch():
    """A constant-speed stretch v = 0.2 v_max at constant a = 0.02: after the transient the
    tendon force is a F_max f_l(l_CE) f_v(v) (the forward f_v, not the f_v⁻¹ the step uses),
    every muscle, within 0.2 %, with no chatter at this low activation."""
    mp = GH10
    assert mp.ce_solver == "backward_euler"
    dt, n = 2.5e-4, 400
    v = 0.2 * mp.vmax()
    lm = np.asarray(mp.l_opt) * 0.85 + np.asarray(mp.l_slack) * 1.001 + v * dt * np.arange(n + 1)[:, None]
    lm = jnp.asarray(lm, jnp.float32)
    a = jnp.full(9, 0.02, jnp.float32)

    def one(l, lms):
        lm_k, lm_next = lms
        return muscles.ce_step(l, lm_next, a, dt, mp), (muscles.tendon_force(lm_k - l, mp), l)

    l0 = muscles.equilibrium_l_ce(lm[0], a, mp)
    _, (F, L) = jax.jit(lambda l: jax.lax.scan(one, l, (lm[:-1], lm[1:])))(l0)
    F, L = np.asarray(F, np.float64)[n // 2:], L[n // 2:]
    steady = 0.02 * np.asarray(mp.f_max) * np.asarray(muscles.force_length(L, mp)) * \
        np.asarray(muscles.force_velocity(jnp.broadcast_to(jnp.asarray(v, jnp.float32), L.shape), mp))
    np.testing.assert_allclose(F, steady, rtol=2e-3)


def test_unrolled_ce_bisection_is_the_loop_bit_for_bit():
    """SimParams.unroll: the 16 bisection steps written out are the same operations as the loop,
    so the CE step is bitwise the same, at lengths from slack to stretched tendons and at every
    activation (issue 12 §4: a change meant to be exact keeps the result)."""
    mp = GH10
    rng = np.random.default_rng(7)
    n = 256
    l_opt, l_slack = np.asarray(mp.l_opt), np.asarray(mp.l_slack)
    l_ce = jnp.asarray(l_opt * rng.uniform(0.5, 1.5, (n, 9)), jnp.float32)
    l_mtc = jnp.asarray(l_ce + l_slack * rng.uniform(0.97, 1.06, (n, 9)), jnp.float32)
    a = jnp.asarray(rng.uniform(0.01, 1.0, (n, 9)), jnp.float32)

    def step(unroll):
        return jax.jit(jax.vmap(lambda l, m, x: muscles.ce_step(l, m, x, 2.5e-4, mp, unroll)))(l_ce, l_mtc, a)

    rolled, unrolled = np.asarray(step(False)), np.asarray(step(True))
    assert np.all(rolled != np.asarray(l_ce))                  # the step moves every fibre
    np.testing.assert_array_equal(unrolled, rolled)


@pytest.mark.parametrize("k", [8, 12])
def test_clipped_ce_polish_stays_within_the_bisection_bracket_of_the_backward_euler_root(k):
    """``clip_polish``: after k bisection steps the root of h(x) = x - l_CE - dt g(x) lies in a
    bracket of width dt (v_max + v_len) / 2^k, and the clipped Newton step stays in it, so the step
    is within that width of the root (here against a float64 bisection of 60 steps of h alone).
    The unclipped polish leaves it on some of these states (docs/benchmarks.md): a clip that
    did nothing would fail the first assertion. Through ``muscles.ce_step`` with the set's
    ``ce_bisection_steps`` = k and ``ce_clip_polish`` (the ``[muscle]`` keys of a config)."""
    mp, dt = GH10, 2.5e-4
    rng = np.random.default_rng(11)
    n = 400
    l_opt, l_slack = np.asarray(mp.l_opt), np.asarray(mp.l_slack)
    l_ce = l_opt * rng.uniform(0.5, 1.5, (n, 9))
    l_mtc = l_ce + l_slack * (1.0 + rng.uniform(-0.02, 0.05, (n, 9)))
    a = rng.uniform(0.01, 1.0, (n, 9))
    x32 = [jnp.asarray(v, jnp.float32) for v in (l_ce, l_mtc, a)]

    def step(clip):
        mpk = dataclasses.replace(mp, ce_bisection_steps=k, ce_clip_polish=clip)
        f = jax.vmap(lambda l, m, x: muscles.ce_step(l, m, x, dt, mpk))
        return np.asarray(jax.jit(f)(*x32), np.float64)

    l32, lm32, a32 = (np.asarray(v, np.float64) for v in x32)      # the float32 inputs, exactly
    v_max = np.asarray(mp.vmax())
    with jax.enable_x64(True):
        v_len = np.asarray(muscles.force_velocity_inverse(
            jnp.full((9,), 2.0 * muscles.force_velocity_max(mp), jnp.float64), mp))
        g = jax.jit(jax.vmap(lambda x, m, aa: muscles.ce_velocity(x, m, aa, mp)))
        lo, hi = l32 - dt * v_max, l32 + dt * v_len
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            pos = mid - l32 - dt * np.asarray(g(jnp.asarray(mid), jnp.asarray(lm32), jnp.asarray(a32))) > 0
            lo, hi = np.where(pos, lo, mid), np.where(pos, mid, hi)
    root = 0.5 * (lo + hi)
    width = dt * (v_max + v_len) / 2 ** k                            # the final bracket's
    bound = width * 1.01 + 1e-6 * l_opt
    clipped, free = np.abs(step(True) - root), np.abs(step(False) - root)
    assert np.all(clipped <= bound), float((clipped / bound).max())
    assert np.any(free > bound)
    assert np.median(clipped) < 0.05 * np.median(width)   # the polish still polishes (a midpoint: ~width / 4)


# --------------------------------------------------------------------------------------------
# Validation targets on the embedded data (issue 9 §2, §3)
# --------------------------------------------------------------------------------------------

def test_torque_fit_within_one_percent_of_joint_torque(est_gh10):
    fit = act.torque_fit(est_gh10)
    assert max(fit["rms_over_tau_rms"].values()) <= act.TORQUE_FIT_TARGET
    assert min(fit["tau_rms_Nm"].values()) > 5.0


@pytest.mark.xfail(strict=True, reason="issue 9 §2 not met with the gh10 set: gastrocnemius 0.12 "
                   "and hamstrings 0.47 l_opt at toe-off / early swing, where F_SE = 0 (slack MTC); "
                   "docs/results.md 'Muscle geometry: kimjo vs gh10'")
def test_every_fibre_within_half_to_one_and_a_half_optimal_length(est_gh10):
    rng = act.operating_range(est_gh10, GH10)
    lo = min(r["l_ce_over_l_opt"][0] for r in rng.values())
    hi = max(r["l_ce_over_l_opt"][1] for r in rng.values())
    assert act.RANGE_TARGET[0] <= lo and hi <= act.RANGE_TARGET[1]


@pytest.mark.xfail(strict=True, reason="issue 9 §2 not met with the gh10 set: unclipped a > 1 on "
                   "18 % of frames for soleus and 14 % for gastrocnemius (push-off)")
def test_unclipped_activation_above_one_on_at_most_two_percent_of_frames(est_gh10):
    rng = act.operating_range(est_gh10, GH10)
    assert max(r["above_one_share"] for r in rng.values()) <= act.ABOVE_ONE_TARGET


@pytest.fixture(scope="module")
def consistency_gh10(gait):
    return {v: consistency.run(gait, mp=GH10, variant=v) for v in consistency.VARIANTS}


def test_forward_model_reproduces_the_exact_inverse_where_it_is_feasible(gait, consistency_gh10):
    """Over 20-36 % of the cycle (vasti and soleus loaded, a < 1, activation rising or slowly
    falling) the forward muscle model driven by the inverted excitation reproduces the
    estimate's F_SE within 2 % on average; the estimate with the paper's l̇_SE ≈ 0 is not the
    inverse of the compliant-tendon model, and misses soleus by more than 10 %."""
    def mean_rel_err(r, est, window=(20.0, 36.0), muscles_=(3, 5)):
        pct = np.mod(r.t / gait.stride_time, 1.0) * 100.0
        f_est = consistency.periodic_interp(np.asarray(est.f_se[0], np.float64), pct / 100.0)[0]
        w = (pct >= window[0]) & (pct <= window[1])
        return [float(np.mean(np.abs(r.f_se[0, w, i] - f_est[w, i]) / f_est[w, i])) for i in muscles_]

    est = act.estimate_gait(gait, GH10)
    assert max(mean_rel_err(consistency_gh10["invert"], est)) < 0.02
    rigid = EstimationParams(tendon_velocity=False)
    r_rigid = consistency.run(gait, mp=GH10, variant="invert", ep=rigid)
    assert mean_rel_err(r_rigid, act.estimate_gait(gait, GH10, ep=rigid))[1] > 0.10


@pytest.mark.parametrize("variant", consistency.VARIANTS)
@pytest.mark.xfail(strict=True, reason="issue 9 §3 not met with the gh10 set: a fed as u: hip 121 %, "
                   "knee 181 %, ankle 30 %; u inverted: hip 20 %, knee 22 %, ankle 23 % (deactivation "
                   "lag, the a <= 1 clip at push-off, baseline forces at a = delta)")
def test_inverse_forward_consistency_within_ten_percent(consistency_gh10, variant):
    r = consistency_gh10[variant]
    assert np.all(np.isfinite(r.tau_model))
    assert r.rel.max() <= consistency.TARGET_REL_RMS


@pytest.fixture(scope="module")
def cycle_gh10(gait):
    """The cycle estimate on gh10 (4 fixed-point iterations, half the default, to keep the suite
    short: hip 1.0 %, knee 2.3 %) and the forward model driven by its inverted excitation."""
    ce = cycle_estimate.estimate_cycle(gait, GH10, cp=CycleEstimationParams(iterations=4))
    return ce, consistency.run(gait, mp=GH10, variant="invert", profile=ce.a)


def test_cycle_estimate_obeys_activation_dynamics(gait, cycle_gh10):
    """The cycle estimate's rise and fall need no excitation outside [0, 1], so the forward
    activation dynamics driven by the inverted excitation reproduce its a(t) (within 0.005)
    where the frame estimate's need u < 0 and lag behind by up to ~0.3 (soleus after push-off)."""
    ce, r = cycle_gh10
    assert ce.u.min() >= -1e-5 and ce.u.max() <= 1.0 + 1e-5
    pct = np.mod(r.t / gait.stride_time, 1.0)
    a_ff = consistency.periodic_interp(ce.a, pct)[0]
    assert np.max(np.abs(r.a[0] - a_ff)) < 5e-3
    frame = consistency.run(gait, mp=GH10, variant="invert")
    a_frame = consistency.periodic_interp(act.feedforward_profile(gait, GH10), pct)[0]
    assert np.max(np.abs(frame.a[0] - a_frame)) > 0.1


def test_cycle_estimate_consistency_within_ten_percent_at_hip_and_knee(cycle_gh10):
    """Issue 9 §3 at the hip and the knee (both legs): the forward model makes the data's
    torques within 10 % RMS (0.4 % and 1.1 % after the default 8 iterations) with the cycle
    estimate."""
    r = cycle_gh10[1]
    assert np.all(np.isfinite(r.tau_model))
    assert r.rel[:, :2].max() <= consistency.TARGET_REL_RMS


@pytest.mark.xfail(strict=True, reason="issue 9 §3 not met at the ankle with the gh10 set: 18 %; at "
                   "push-off soleus and gastrocnemius at a = 1 make ~75 of the data's 90 N·m (the "
                   "energy-consistent arm rho r0, docs/results.md)")
def test_cycle_estimate_consistency_within_ten_percent_at_the_ankle(cycle_gh10):
    assert cycle_gh10[1].rel[:, 2].max() <= consistency.TARGET_REL_RMS


def test_gh10_torque_set_cycle_estimate_makes_the_data_torques_at_every_joint(gait):
    """Issue 9 §3 with the gh10_r0 set ([GH10]'s joint torques r0 cos(φ − φ_max) F, made
    energy-consistent as F_max / ρ on the ρ r0 arm): the plantarflexors are then strong enough at
    push-off, so the cycle estimate's inverted excitation makes the data's hip, knee and ankle
    torques within 10 % RMS on both legs (3 fixed-point iterations: 1.3 / 2.7 / 2.9 %), where
    gh10's ankle stays at 18 % (the xfail above)."""
    mp = muscle_set("gh10_r0")
    ce = cycle_estimate.estimate_cycle(gait, mp, cp=CycleEstimationParams(iterations=3))
    assert ce.u.min() >= -1e-5 and ce.u.max() <= 1.0 + 1e-5
    r = consistency.run(gait, mp=mp, variant="invert", profile=ce.a)
    assert np.all(np.isfinite(r.tau_model))
    assert r.rel.max() <= consistency.TARGET_REL_RMS


def test_consistency_refuses_bad_estimate_and_profile(gait):
    with pytest.raises(ValueError, match="unknown estimate"):
        consistency.run(gait, mp=GH10, estimate="window")
    with pytest.raises(ValueError, match="profile must have shape"):
        consistency.run(gait, mp=GH10, profile=np.zeros((10, 8)))
    with pytest.raises(ValueError, match="periodic"):
        consistency.run(gait, mp=GH10, profile=np.linspace(0.0, 1.0, 90).reshape(10, 9))
    with pytest.raises(ValueError, match="relaxation"):
        cycle_estimate.estimate_cycle(gait, GH10, cp=CycleEstimationParams(relaxation=0.0))
    with pytest.raises(ValueError, match="iterations"):
        cycle_estimate.estimate_cycle(gait, GH10, cp=CycleEstimationParams(iterations=2.5))


def test_dense_excitation_fed_as_u_makes_the_hip_and_knee_torques(gait, cycle_gh10):
    """What the controller samples with feedforward = "cycle" (the excitation on a 10x finer
    grid, read by linear interpolation and fed as u, no inversion in the loop) drives the muscles
    as the inverted excitation does: hip and knee within 10 %, and within 1 point of it."""
    ce, r_inv = cycle_gh10
    u = cycle_estimate.dense_excitation(ce.a, gait.stride_time, AP)
    assert u.min() >= -1e-5 and u.max() <= 1.0 + 1e-5
    r = consistency.run(gait, mp=GH10, variant="feed_a", profile=u)
    assert r.rel[:, :2].max() <= consistency.TARGET_REL_RMS
    assert np.max(np.abs(r.rel - r_inv.rel)) < 0.01


def test_consistency_legs_are_the_same_cycle_half_a_period_apart(consistency_gh10):
    """Both legs see the same cycle (the left shifted by half a period) over one full cycle, so
    their errors agree; and the data torques are the Fourier torques of the cycle."""
    r = consistency_gh10["invert"]
    np.testing.assert_allclose(r.rel[0], r.rel[1], rtol=2e-2)
    assert r.tau_data.shape == r.tau_model.shape and r.tau_data.shape[-1] == 3
    assert r.t[-1] - r.t[0] == pytest.approx(gaitdata.load_gait().stride_time, abs=2 * r.dt)


def test_inverted_excitation_reproduces_the_activation_it_was_computed_from():
    """u = (τ ȧ + β a)/(1 - (1 - β) a) makes ȧ = (u - (β + (1 - β)u) a)/τ the given ȧ."""
    a = np.linspace(0.02, 0.95, 40)
    a_dot = np.linspace(-0.2, 4.0, 40)
    u = consistency.invert_activation(a, a_dot, AP)
    back = np.asarray(muscles.activation_rate(jnp.asarray(a), jnp.asarray(u), AP))
    inside = (u > 0) & (u < 1)
    assert inside.sum() > 20
    np.testing.assert_allclose(back[inside], a_dot[inside], rtol=1e-5, atol=1e-5)


# --------------------------------------------------------------------------------------------
# EMG baselines and the command line
# --------------------------------------------------------------------------------------------

def test_trivial_baselines_are_complements(gait):
    """Never active scores 1 - (EMG-on share), always active scores the EMG-on share."""
    emg = gaitdata.load_emg_timing()
    b = act.trivial_baselines(gait.pct, emg)
    share = act.agreement_scores(np.ones((gait.pct.shape[0], 9)), gait.pct, emg)["emg_share"]
    for m in MUSCLE_NAMES:
        assert b["never_active"]["per_muscle"][m] == pytest.approx(1.0 - share[m], abs=1e-12)
        assert b["always_active"]["per_muscle"][m] == pytest.approx(share[m], abs=1e-12)
    assert b["better_mean"] == max(b["never_active"]["mean"], b["always_active"]["mean"])


def test_cli_refuses_an_unknown_geometry_with_exit_2(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    (out / "activations.json").write_text("{}")
    before = snapshot(tmp_path)
    rc = act.main(["--muscles", "hill", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "hill" in lines[0] and "gh10" in lines[0]
    assert snapshot(tmp_path) == before
    assert json.loads((out / "activations.json").read_text()) == {}
