"""The step's speed-ups are exact (issue 12 §4): same results as the step they replaced.

* the closed-form contact Jacobian (body.contact_points_and_jacobian) is jax.jacfwd of
  body.contact_points, at random postures (float32 round-off; float64 to 1e-12);
* the joint-limit damping diagonal is jax.jacfwd of joint_limit_torques in q̇, exactly;
* the contact law's velocity Jacobian (contact.contact_forces_and_jacobian) is the full
  jax.jacfwd of contact_forces restricted to its diagonal blocks, and the other blocks are zero
  (the points are independent, which D = Jᵀ K J relies on);
* the MJX stages of the step give mjx.forward + full_m's M and qfrc_smooth;
* one step of jaxgait.simulation.step (with either contact Jacobian) equals the step before issue 12 (``step_old``, kept
  verbatim in experiments/profile_step.py) at random states, for the default preset (reflexes,
  gh10 muscles), the paper-faithful controller (kimjo) and the reserve fallback (``walk``: joint
  torques inside the implicit matrix); a rollout of the default preset keeps its distance,
  posture and heel strikes.
"""
from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import body, contact
from jaxgait import simulation as S
from jaxgait.config import build_config
from jaxgait.evaluate import build_simulator
from jaxgait.params import BodyParams, ContactParams, JointLimitParams

from _util import initial

_spec = importlib.util.spec_from_file_location(
    "profile_step", Path(__file__).resolve().parent.parent / "experiments" / "profile_step.py")
REF = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(REF)

GEOM = body.geometry(BodyParams())
HIP = GEOM.l_thigh + GEOM.l_shank + GEOM.ankle_height


def _random_qpos(rng, n, dtype):
    q = rng.uniform(-1.5, 1.5, (n, 9))
    q[:, :2] = rng.uniform(-0.5, 0.5, (n, 2))
    return jnp.asarray(q, dtype)


def _jacfwd_contact(q):
    return jax.jacfwd(lambda x: body.contact_points(GEOM, x, HIP))(q)


def test_contact_jacobian_is_jacfwd_of_the_contact_points_float32():
    qs = _random_qpos(np.random.default_rng(0), 64, jnp.float32)
    pos, J = jax.vmap(lambda q: body.contact_points_and_jacobian(GEOM, q, HIP))(qs)
    np.testing.assert_array_equal(pos, jax.vmap(lambda q: body.contact_points(GEOM, q, HIP))(qs))
    J_ad = jax.vmap(_jacfwd_contact)(qs)
    assert J.shape == (64, 4, 2, 9)
    # segment lengths are < 0.5 m: round-off of sums of three O(0.5) products
    np.testing.assert_allclose(J, J_ad, rtol=0, atol=2e-7)
    # a leg's points do not move with the other leg's joints
    assert np.all(np.asarray(J)[:, :2, :, 6:] == 0) and np.all(np.asarray(J)[:, 2:, :, 3:6] == 0)


def test_contact_jacobian_is_jacfwd_of_the_contact_points_float64():
    with jax.enable_x64(True):
        qs = _random_qpos(np.random.default_rng(1), 32, jnp.float64)
        _, J = jax.vmap(lambda q: body.contact_points_and_jacobian(GEOM, q, HIP))(qs)
        np.testing.assert_allclose(J, jax.vmap(_jacfwd_contact)(qs), rtol=0, atol=1e-14)


def test_contact_jacobian_predicts_the_motion_of_the_points_float64():
    """Central differences of the points along a random q̇ (independent of autodiff)."""
    with jax.enable_x64(True):
        rng = np.random.default_rng(2)
        q, v = _random_qpos(rng, 1, jnp.float64)[0], jnp.asarray(rng.normal(size=9))
        _, J = body.contact_points_and_jacobian(GEOM, q, HIP)
        h = 1e-6
        fd = (body.contact_points(GEOM, q + h * v, HIP) - body.contact_points(GEOM, q - h * v, HIP)) / (2 * h)
        np.testing.assert_allclose(jnp.einsum("pcq,q->pc", J, v), fd, atol=1e-9)


def test_joint_limit_damping_is_the_velocity_jacobian_of_the_limit_torques():
    rng = np.random.default_rng(3)
    jl = JointLimitParams()
    for _ in range(20):
        q = jnp.asarray(rng.uniform(-2.5, 2.5, 9), jnp.float32)     # many joints beyond a limit
        v = jnp.asarray(rng.normal(size=9), jnp.float32)
        ad = jax.jacfwd(lambda x: body.joint_limit_torques(q, x, jl))(v)
        np.testing.assert_array_equal(ad, jnp.diag(body.joint_limit_damping(q, v, jl)))
    # and it is not trivially zero: some joint beyond its limit moving out
    q = jnp.zeros(9).at[4].set(jnp.deg2rad(jl.knee[1]) + 0.2)
    v = jnp.zeros(9).at[4].set(1.0)
    assert float(body.joint_limit_damping(q, v, jl)[4]) == np.float32(-jl.damping)


def _contact_case(rng, n):
    pos = np.stack([rng.uniform(-1, 1, (n, 4)), rng.uniform(-3e-3, 1e-3, (n, 4))], axis=-1)
    vel = rng.normal(scale=0.3, size=(n, 4, 2))
    anchor = pos[..., 0] + rng.uniform(-2e-3, 2e-3, (n, 4))
    return (jnp.asarray(x, jnp.float32) for x in (pos, vel, anchor))


def test_contact_law_jacobian_blocks():
    bw, cp = 700.0, ContactParams()
    pos, vel, anchor = _contact_case(np.random.default_rng(4), 32)
    F, w, K = jax.vmap(lambda p, v, a: contact.contact_forces_and_jacobian(p, v, a, bw, cp))(pos, vel, anchor)
    F0, w0 = jax.vmap(lambda p, v, a: contact.contact_forces(p, v, a, bw, cp))(pos, vel, anchor)
    np.testing.assert_array_equal(F, F0)
    np.testing.assert_array_equal(w, w0)
    full = jax.vmap(lambda p, v, a: jax.jacfwd(lambda x: contact.contact_forces(p, x, a, bw, cp)[0])(v))(pos, vel, anchor)
    full = np.asarray(full)                                            # (n, 4, 2, 4, 2)
    diag = np.stack([full[:, i, :, i, :] for i in range(4)], axis=1)
    scale = np.abs(diag).max()
    assert scale > 1e3                                                 # points in contact
    np.testing.assert_allclose(K, diag, rtol=1e-6, atol=1e-6 * scale)
    off = full.copy()
    for i in range(4):
        off[:, i, :, i, :] = 0.0
    assert np.all(off == 0.0)


# ------------------------------------------------------------------------------------------
# The step against the step before issue 12
# ------------------------------------------------------------------------------------------

PRESETS = ("default", "quick", "walk")


@pytest.fixture(params=PRESETS)
def kit(request):
    """(preset, results): the new and the old step at 16 random states, and the new step's
    implicit terms and MJX terms next to the old ones, all from one compiled function; for the
    default preset also the step with the closed-form contact Jacobian (not the default, so
    compiled once only: the Jacobian itself is held to jacfwd above for any posture)."""
    cfg = build_config(preset=request.param)
    sim = build_simulator(cfg, None, t_final=0.5)
    st, mx, d0, tables = sim.statics, sim.mx, sim.data0, sim.tables
    params, states = _random_states(sim, cfg, 16, seed=5)

    def both(state):
        ins = REF.stage_inputs(st, mx, d0, params, tables, state)
        pos, vel, J = S._contact_kinematics(st, state.qpos, state.qvel)
        grf, w, K = S._contact_law(st, pos, vel, state.anchor)
        q, r, D = S._implicit_terms(st, params, tables, state, pos, J, ins["f_se"], ins["load"], grf, K)
        M, f = S._mjx_dynamics(mx, d0, state.qpos, state.qvel, ins["qfrc"])
        out = dict(new=S.step(st, mx, d0, params, tables, state),
                   old=REF.step_old(st, mx, d0, params, tables, state),
                   ins=ins, terms=(q, r, D, M, f))
        if request.param == "default":
            saved = S.JACOBIAN_BY_JACFWD
            try:                            # the closed-form contact Jacobian in the step
                S.JACOBIAN_BY_JACFWD = False
                out["closed"] = S.step(st, mx, d0, params, tables, state)
            finally:
                S.JACOBIAN_BY_JACFWD = saved
        return out

    return request.param, jax.jit(jax.vmap(both))(states)


def _random_states(sim, cfg, n, seed):
    """States near the initial posture: random joint angles and velocities, feet in and out
    of the ground, anchors off the points (stick and slip), CE lengths off equilibrium."""
    rng = np.random.default_rng(seed)
    st = sim.statics
    g = jnp.asarray(cfg.default_genome(), jnp.float32)
    params = st.spec.param_dict(g)
    s0 = initial(sim, g)                                # jitted (op by op it takes seconds)
    out = []
    for _ in range(n):
        qpos = np.asarray(s0.qpos) + np.r_[0.0, rng.uniform(-0.01, 0.004), rng.normal(scale=0.1, size=7)]
        qvel = np.asarray(s0.qvel) + rng.normal(scale=0.5, size=9)
        pts = body.contact_points(st.geom, jnp.asarray(qpos, jnp.float32), st.hip_height)
        anchor = np.asarray(pts[:, 0]) + rng.uniform(-3e-3, 3e-3, 4)
        l_ce = np.asarray(s0.l_ce) * rng.uniform(0.95, 1.05, (2, 9))
        act = np.clip(np.asarray(s0.act) + rng.uniform(0, 0.3, (2, 9)), 0.01, 1.0)
        out.append(dataclasses.replace(
            s0, qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32),
            anchor=jnp.asarray(anchor, jnp.float32), l_ce=jnp.asarray(l_ce, jnp.float32),
            act=jnp.asarray(act, jnp.float32)))
    return params, jax.tree_util.tree_map(lambda *x: jnp.stack(x), *out)


def _scale(x):
    return max(float(np.abs(x).max()), 1e-6)


def test_step_and_its_terms_equal_the_step_before_issue_12(kit):
    """Both checks on each preset's kit (its one compiled program, the file's most expensive):

    * the step: ``new``, the step as it runs (jacfwd contact Jacobian), every preset;
      ``closed``, with simulation.JACOBIAN_BY_JACFWD = False (the closed-form Jacobian), the
      default preset;
    * its terms: D = Jᵀ K J + ... against jacfwd of the old applied(q̇); M and qfrc_smooth of
      the MJX stages against mjx.forward + full_m.

    One test rather than two sharing a module-scoped kit: pytest-xdist's work stealing could
    hand the two to different workers, and each would compile the kit."""
    name, res = kit
    variants = ("new", "closed") if name == "default" else ("new",)
    assert ("closed" in res) == (name == "default")
    for variant in variants:
        _check_step_against_old(f"{name}, {variant}", res[variant], res["old"])
    _check_terms_against_old(name, res)


def _check_step_against_old(name, new, old):
    (a, grf_a), (b, grf_b) = new, old
    assert int(np.sum(np.asarray(grf_b)[..., 1] > 0)) > 8            # many points in contact
    assert bool(np.all(np.asarray(b.alive)))
    # float32 round-off of one step: the Jacobians agree to ~1e-7 relative, the solve of
    # (M - dt D) spreads it; q̇ changes by dt q̈ with q̈ up to ~1e3
    for field, rtol in (("qpos", 1e-6), ("qvel", 1e-5), ("act", 1e-6), ("l_ce", 1e-6),
                        ("anchor", 1e-6), ("tau_sq", 1e-5), ("pen_sum", 1e-5)):
        x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
        np.testing.assert_allclose(x, y, rtol=0, atol=rtol * _scale(y), err_msg=f"{name}: {field}")
    np.testing.assert_allclose(grf_a, grf_b, rtol=0, atol=1e-5 * _scale(grf_b))
    for field in ("foot_on", "heel_strikes", "alive", "fallen", "diverged"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=f"{name}: {field}")
    jax.tree_util.tree_map(lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6), a.ctrl, b.ctrl)


def _check_terms_against_old(name, res):
    ins, (q, r, D, M, f) = res["ins"], res["terms"]
    D_old = np.asarray(ins["D"])
    assert _scale(D_old) > 1e3
    np.testing.assert_allclose(D, D_old, rtol=0, atol=1e-5 * _scale(D_old), err_msg=name)
    np.testing.assert_allclose(r, ins["tau_res"], rtol=0, atol=1e-5 * _scale(ins["tau_res"]), err_msg=name)
    if name == "walk":
        assert _scale(ins["tau_res"]) > 1.0                          # the reserves are active
    np.testing.assert_allclose(M, ins["M"], rtol=1e-6, atol=1e-7 * _scale(ins["M"]))
    np.testing.assert_allclose(f, ins["qfrc_smooth"], rtol=1e-6, atol=1e-6 * _scale(ins["qfrc_smooth"]))


def test_default_rollout_unchanged():
    """0.5 s of the default preset (reflexes, gh10 muscles; two genomes) with the new step and
    with the old one: same distance, posture, heel strikes and fall flags."""
    cfg = build_config(preset="default")
    sim = build_simulator(cfg, None, t_final=0.5)
    st, mx, d0, tables = sim.statics, sim.mx, sim.data0, sim.tables
    g = np.asarray(cfg.default_genome(), np.float32)
    genomes = jnp.asarray(np.stack([g, g * np.float32(1.05)]))
    new = sim.evaluate(genomes)

    def old_rollout(genome):
        p = st.spec.param_dict(genome)
        s = S.initial_state(st, p, tables, sim._q0, sim._qd0, jnp.asarray(sim.gait.speed, jnp.float32))
        s, _ = jax.lax.scan(lambda c, _: (REF.step_old(st, mx, d0, p, tables, c)[0], None), s, None,
                            length=sim.n_steps)
        return S._summarize(st, s, None)

    old = jax.jit(jax.vmap(old_rollout))(genomes)
    assert float(np.min(old.x_final - old.x_init)) > 0.2               # it walks somewhere
    np.testing.assert_array_equal(new.fallen, old.fallen)
    np.testing.assert_allclose(new.fall_time, old.fall_time, atol=1e-3)
    np.testing.assert_allclose(new.x_final, old.x_final, atol=2e-3)
    np.testing.assert_array_equal(new.heel_strikes, old.heel_strikes)
    np.testing.assert_allclose(new.muscle_rms, old.muscle_rms, rtol=2e-3)
