"""The rollout (jaxgait.simulation): muscles in the loop, activation bounds, NaN isolation,
the rollout as a scan of single steps, the initial state, the trunk-feedback sign, gradients
(FD check and ≥ 2 s) and the gradient refinement (jaxgait.refine, ``--refine-steps``).

Cost of this file on 2 CPU cores: dominated by XLA compilation (one forward rollout, one
cost, one step, and two reverse-mode rollouts: float64 0.1 s and float32 2 s). The float64
simulator is shared with tests/test_integrator.py (``_util.simulator``).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgait import body, muscles, refine
from jaxgait import simulation as S
from jaxgait.control.base import Env, Tables
from jaxgait.control.paper import TrunkPD
from jaxgait.controller import ControllerSpec
from jaxgait.cost import WORST_COST, cost as cost_of
from jaxgait.params import MUSCLE_SETS, ActivationParams, MuscleParams, SimParams, muscle_set
from jaxgait.sensors import Sensors

from _util import initial, leg_mtc_lengths, simulator, stepper

MP = MuscleParams()
AP = ActivationParams()
PAPER_S = np.asarray(S.PAPER_S, np.float32)
S_HI = np.full(9, 8.0, np.float32)
S_NAN = PAPER_S.copy(); S_NAN[3] = np.nan
S_INF = PAPER_S.copy(); S_INF[5] = np.inf


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
                                      for x, y in zip(la, lb))


def _row(tree, i):
    return jax.tree_util.tree_map(lambda v: np.asarray(v)[i], tree)


@pytest.fixture(scope="module")
def sim():
    return S.Simulator(sim_params=SimParams(t_final=0.3))


@pytest.fixture(scope="module")
def runs(sim):
    """Batches of 4, all through the same compiled (P = 4, record=True) rollout, in this order:
    ref, bad, the three "alone" batches, ref again."""
    bad = np.stack([PAPER_S, S_NAN, S_HI, S_INF])
    ref = np.stack([PAPER_S, 0.5 * PAPER_S, S_HI, S_INF])
    out = {"bad_s": bad, "ref": sim.evaluate(jnp.asarray(ref), record=True)}
    out["bad"] = sim.evaluate(jnp.asarray(bad), record=True)
    out["alone"] = [sim.evaluate(jnp.asarray(np.stack([s] * 4)), record=True) for s in (PAPER_S, S_HI, S_INF)]
    out["ref2"] = sim.evaluate(jnp.asarray(ref), record=True)
    return out


@pytest.fixture(scope="module")
def one_step(sim):
    """The jitted single step of the paper's s (shared by the tests below)."""
    return stepper(sim, PAPER_S)


# --------------------------------------------------------------------------------------------
# (a) muscle force zero below slack
# --------------------------------------------------------------------------------------------

def test_tendon_force_zero_below_slack():
    l_slack = np.asarray(MP.l_slack)
    f_max = np.asarray(MP.f_max)
    for dl in (-0.05, -1e-3, -1e-6, 0.0):
        assert np.all(np.asarray(muscles.tendon_force(jnp.asarray(l_slack + dl), MP)) == 0.0)
    f = np.asarray(muscles.tendon_force(jnp.asarray(l_slack * (1 + MP.ref_strain)), MP))
    np.testing.assert_allclose(f, f_max, rtol=1e-5)           # F_max at the reference strain
    assert np.all(np.asarray(muscles.tendon_force(jnp.asarray(l_slack + 1e-4), MP)) > 0.0)


def test_slack_tendons_apply_no_force_in_the_step(sim, one_step):
    """Inside a step: with every tendon slack (l_MTC - l_CE < l_slack) the body's motion does
    not depend on how slack they are -- the muscles contribute no torque -- while a taut tendon
    does change it."""
    state0 = initial(sim, PAPER_S)
    l_mtc = leg_mtc_lengths(sim, state0.qpos)
    l_slack = jnp.asarray(sim.statics.mp.l_slack, jnp.float32)
    step = lambda state: one_step(state)[0]     # noqa: E731

    def with_slack(extra):   # l_SE = l_slack - extra
        return dataclasses.replace(state0, l_ce=l_mtc - l_slack + extra)

    a, b, taut = step(with_slack(1e-3)), step(with_slack(5e-3)), step(with_slack(-1e-3))
    assert bool(a.alive) and bool(b.alive) and bool(taut.alive)
    np.testing.assert_array_equal(np.asarray(a.qvel), np.asarray(b.qvel))
    np.testing.assert_array_equal(np.asarray(a.qpos), np.asarray(b.qpos))
    assert np.abs(np.asarray(taut.qvel) - np.asarray(a.qvel))[3:].max() > 1e-3


# --------------------------------------------------------------------------------------------
# (b) activation bounds
# --------------------------------------------------------------------------------------------

def test_activation_stays_in_delta_one(runs):
    for key, rows in (("ref", (0, 1, 2, 3)), ("bad", (0, 2, 3))):
        act = np.asarray(runs[key].trajectory["act"])[list(rows)]
        assert act.shape[1] >= 20 and act.shape[-2:] == (2, 9)
        assert np.all(np.isfinite(act))
        assert np.all(act >= AP.delta) and np.all(act <= 1.0)
    act = np.asarray(runs["ref"].trajectory["act"])
    assert act[2].max() > 0.95            # s = 8: saturated excitation drives a to ~1
    assert act.min() < 0.05               # and low scales let muscles relax towards δ


# --------------------------------------------------------------------------------------------
# (c) NaN isolation
# --------------------------------------------------------------------------------------------

def test_nan_individual_does_not_contaminate_the_batch(sim, runs):
    bad, ref = runs["bad"], runs["ref"]
    # the other individuals are bitwise what they are next to a clean individual ...
    for i in (0, 2, 3):
        assert _leaves_equal(_row(bad, i), _row(ref, i)), i
    # ... and what they are alone (a batch of copies of themselves)
    for i, alone in zip((0, 2, 3), runs["alone"]):
        assert _leaves_equal(_row(bad, i), _row(alone, 0)), i
    # the NaN individual is flagged and frozen at its first step
    assert bool(bad.diverged[1]) and bool(bad.fallen[1])
    assert float(bad.fall_time[1]) == pytest.approx(sim.statics.dt, rel=1e-5)
    assert not bool(bad.diverged[0]) and not bool(bad.diverged[2]) and not bool(bad.diverged[3])
    for f in ("x_final", "y_min", "y_max", "barrier_mean", "fall_time", "mean_speed"):
        assert np.all(np.isfinite(np.asarray(getattr(bad, f)))), f
    # its cost is finite (the worst), the others' costs are unchanged
    c = np.asarray(sim.cost(jnp.asarray(runs["bad_s"])))
    assert np.all(np.isfinite(c))
    assert c[1] == WORST_COST
    c_ref = np.asarray(sim.cost(jnp.asarray(np.stack([PAPER_S, 0.5 * PAPER_S, S_HI, S_INF]))))
    np.testing.assert_array_equal(c[[0, 2, 3]], c_ref[[0, 2, 3]])
    # sim.cost is jaxgait.cost on the summary (the recorded rollout is a differently fused XLA
    # program, so it agrees to float32 round-off, not bitwise)
    c_sum = np.asarray(cost_of(bad, sim.l_dist, sim.cost_params))
    np.testing.assert_allclose(c, c_sum, rtol=1e-3, atol=1e-5)
    # an infinite scale saturates the excitation; it is not a NaN
    assert np.all(np.isfinite(np.asarray(runs["bad"].trajectory["qpos"])[3]))


def test_cost_reports_the_share_of_the_horizon_the_batch_ran(sim, runs):
    """Simulator.cost_fn(with_horizon=True) returns, beside the costs, max fall_time / t_f of the
    batch (train's time estimate) and leaves the costs as they are: a batch that diverges at its
    first step ran dt / t_f of the horizon, one with a survivor the whole of it. The program has
    no host callback, so JAX's persistent cache may keep it (jaxgait.compile_cache)."""
    f = jax.jit(sim.cost_fn(early_exit=True, with_horizon=True))
    c_dead, h_dead = f(jnp.asarray(np.stack([S_NAN] * 4)))
    c_bad, h_bad = f(jnp.asarray(runs["bad_s"]))
    assert float(h_dead) == pytest.approx(sim.statics.dt / sim.t_final, rel=1e-4)
    assert float(h_bad) == pytest.approx(1.0, rel=1e-6)
    assert np.all(np.asarray(c_dead) == WORST_COST)
    np.testing.assert_allclose(np.asarray(c_bad), np.asarray(sim.cost(jnp.asarray(runs["bad_s"]))),
                               rtol=1e-6)
    hlo = f.lower(jnp.asarray(runs["bad_s"])).as_text()
    assert "callback" not in hlo.lower()


def test_compacted_rollouts_are_the_batch_rollouts_in_float64():
    """SimParams.compact_tile (issue 12 §2): the early-exit cost path with the batch compacted
    (live rollouts sorted to the front, only tiles of B stepped once few are alive) takes every
    rollout through the same steps as the whole-batch path, so in float64 (where the batch a row
    is stepped in does not move its round-off) the costs agree to 1e-12 and the fall times
    exactly. With the default run's step (4 sub-steps, body-rate bookkeeping), a chunk that does
    not divide the horizon (the rest steps), the 6 samples of the "axes" design (pushes
    included, the (P, K) reshape) and a NaN individual, which stays flagged and frozen (its
    cost the worst) without reaching the tiles it is stepped in. The fall times are spread so
    that chunks with 1..4 of the 36 rollouts alive run (the tile branch), and each B = 2 tile
    then holds a frozen row beside a live one whenever an odd number is alive."""
    kw = dict(t_final=0.6, chunk=28, substeps=4, bookkeeping="body", decimation=20, robust_samples=6,
              robust_design="axes", robust_push=80.0, robust_push_t0=0.2, compact_tiles=2)
    with jax.enable_x64(True):
        sims = [S.Simulator(sim_params=SimParams(**kw, compact_tile=b), dtype=jnp.float64) for b in (0, 2)]
        batch = jnp.asarray(np.concatenate([PAPER_S[None] * np.array([[1.0], [0.5], [1.5], [0.8], [0.3]]),
                                            S_NAN[None]]), jnp.float64)
        c_ref, c_new = (np.asarray(jax.jit(sim.cost_fn(early_exit=True))(batch)) for sim in sims)
        out = jax.jit(sims[1]._compacted_rollouts)(batch)
        fv, dp, push = sims[0]._perturbations()
        one = lambda g: jax.vmap(lambda f, d, p: sims[0]._rollout(g, f, d, early_exit=True, push=p))(fv, dp, push)
        ref = jax.jit(jax.vmap(one))(batch)
    assert out.fall_time.shape == (6, 6) and sims[0].n_steps // 4 % (28 // 4)     # rest steps ran
    np.testing.assert_array_equal(np.asarray(out.fall_time), np.asarray(ref.fall_time))
    for f in ("x_final", "barrier_mean", "mean_speed", "effort"):
        np.testing.assert_allclose(np.asarray(getattr(out, f)), np.asarray(getattr(ref, f)), rtol=1e-12, err_msg=f)
    np.testing.assert_allclose(c_new, c_ref, rtol=1e-12)
    assert c_new[5] == WORST_COST and np.all(np.asarray(out.diverged[5])) and np.all(np.isfinite(c_new))
    ft = np.sort(np.asarray(out.fall_time[:5]).ravel())[::-1]
    chunk_s = 28 * sims[1].statics.dt
    assert ft[0] - ft[4] > 2 * chunk_s and ft[4] > ft[-1] + chunk_s, ft      # the tile branch ran


# --------------------------------------------------------------------------------------------
# (g) the rollout is the scan of single steps; no state between calls
# --------------------------------------------------------------------------------------------

def test_recorded_rollout_is_the_scan_of_single_steps(sim, runs, one_step):
    """Frame k of ``evaluate(record=True)`` is the state after (k + 1)·decimation steps of
    ``simulation.step`` from the initial state, with the GRF of the last of those steps and
    t = (k + 1)·decimation·dt: checked against the single step called by hand (a separately
    compiled program, so to float32 round-off) for the first 4 frames of the paper's s. The
    frame's ``load_peak`` is each foot's largest vertical load over those steps, not the last's."""
    dec, n_frames = sim.sim_params.decimation, 4
    traj = runs["ref"].trajectory
    state = initial(sim, PAPER_S)
    peak_differs = False
    for k in range(n_frames):
        peak = np.full(2, -np.inf)
        for _ in range(dec):
            state, grf = one_step(state)
            g = np.asarray(grf)
            peak = np.maximum(peak, [g[0, 1] + g[1, 1], g[2, 1] + g[3, 1]])
        assert bool(state.alive)
        np.testing.assert_allclose(np.asarray(traj["load_peak"][0, k]), peak, rtol=1e-4, atol=1e-2)
        peak_differs |= bool(np.any(peak > np.asarray([g[0, 1] + g[1, 1], g[2, 1] + g[3, 1]]) + 1.0))
        assert float(traj["time"][0, k]) == pytest.approx((k + 1) * dec * sim.statics.dt, rel=1e-5)
        for key, val in (("qpos", state.qpos), ("qvel", state.qvel), ("act", state.act), ("grf", grf)):
            ref = np.asarray(val)
            np.testing.assert_allclose(np.asarray(traj[key][0, k]), ref, rtol=1e-4,
                                       atol=1e-5 * max(1.0, np.abs(ref).max()), err_msg=f"{key}, frame {k}")
    # the body moves between frames (the comparison is not of a constant), and the loads within
    # a frame change, so a peak that were the last step's load would fail above
    assert np.abs(np.diff(np.asarray(traj["qpos"][0, :n_frames]), axis=0)).max() > 1e-3
    assert peak_differs


def test_evaluate_keeps_no_state_between_calls(runs):
    """The same batch evaluated before and after five other batches (one with a NaN
    individual) gives bitwise the same summaries and trajectories: nothing of a rollout (the
    MJX data, the tables, the controller state) survives into the next call."""
    assert _leaves_equal(runs["ref"], runs["ref2"])
    assert not _leaves_equal(_row(runs["ref"], 1), _row(runs["bad"], 1))


# --------------------------------------------------------------------------------------------
# (h) initial state
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("s", [PAPER_S, S_HI, np.full(9, 0.5, np.float32)], ids=["paper", "hi", "low"])
def test_initial_state_on_ground_and_muscles_at_equilibrium(sim, s):
    st = sim.statics
    mp = st.mp
    state = initial(sim, s)
    pts = np.asarray(body.contact_points(st.geom, state.qpos, st.hip_height))
    assert abs(pts[:, 1].min()) < 1e-6
    assert float(state.qvel[0]) == pytest.approx(float(sim.gait.speed), rel=1e-6)
    com = np.asarray(body.trunk_com(st.geom, state.qpos, st.hip_height))
    assert float(state.y_init) == pytest.approx(com[1], abs=1e-6)
    a = np.asarray(state.act)
    assert np.all((a >= AP.delta) & (a <= 1.0))
    thetas = jnp.stack([state.qpos[jnp.array(d)] for d in body.LEG_DOFS])
    l_mtc = jax.vmap(lambda th: muscles.mtc_length(th, mp))(thetas)
    f_se = np.asarray(muscles.tendon_force(l_mtc - state.l_ce, mp))
    f_ce = a * np.asarray(mp.f_max) * np.asarray(muscles.force_length(state.l_ce, mp))
    # float32 bisection: |F_SE - a F_max f_l| within 1e-3 F_max
    assert np.all(np.abs(f_se - f_ce) <= 1e-3 * np.asarray(mp.f_max)), np.abs(f_se - f_ce).max()
    # and the tendons are not all slack (the muscles do carry the posture)
    assert np.sum(f_se > 1.0) >= 4


def test_a_live_individuals_barrier_does_not_depend_on_its_clocks_round_off(sim):
    """Σ dt in float32 ends short of t_f (2.6 ms at 10 s, 5.9 ms at 16 s): a live walker's
    barrier term is its integral over the run, whatever that residue; only a fallen one is
    charged the barrier at the fall height for the rest of the horizon."""
    from jaxgait.cost import barrier

    st = sim.statics
    t_f = st.sp.t_final
    s0 = initial(sim, PAPER_S)
    summarize = jax.jit(lambda s: S._summarize(st, s, None))
    f32 = lambda v: jnp.asarray(v, jnp.float32)             # noqa: E731
    b_sum = 0.05                                            # ∫ B dt so far (s)
    for residue in (0.0, 4e-7, 6e-3):
        live = dataclasses.replace(s0, t=f32(t_f - residue), barrier_sum=f32(b_sum))
        assert float(summarize(live).barrier_mean) == pytest.approx(b_sum / t_f, rel=1e-6), residue
    t_fall = 0.5 * t_f
    fallen = dataclasses.replace(s0, t=f32(t_fall), barrier_sum=f32(b_sum), alive=jnp.array(False),
                                 fallen=jnp.array(True), fall_time=f32(t_fall))
    y_fall = st.sp.fall_height_frac * float(s0.y_init)      # the trunk is above it: the tail's height
    tail = float(barrier(f32(y_fall), s0.y_init, st.costp)) * (t_f - t_fall)
    assert tail > 10 * b_sum
    assert float(summarize(fallen).barrier_mean) == pytest.approx((b_sum + tail) / t_f, rel=1e-5)


# --------------------------------------------------------------------------------------------
# (f) trunk-feedback sign
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("muscle_set_name", MUSCLE_SETS)
def test_trunk_feedback_has_the_stabilising_sign(muscle_set_name):
    """A forward-leaning trunk (pitch > θ_des) gives more gluteus and no more iliopsoas
    excitation (less than a backward-leaning one), and the resulting hip moment Mᵀ(Δu F_max)
    is an extension moment (< 0) for each leg and both muscle geometries; in MuJoCo a
    hip-extension torque pitches the trunk backwards."""
    mp = muscle_set(muscle_set_name)
    spec = ControllerSpec()                               # the paper's: feed-forward + trunk PD
    ctrl = spec.build()
    p = spec.param_dict(jnp.ones(9, jnp.float32))
    tables = Tables(profile=jnp.full((101, 9), 0.3, jnp.float32), ref=jnp.zeros((101, 9), jnp.float32))
    env = Env(dt=1e-3, body_weight=550.0, stride_time=1.1, speed=1.3, mp=mp)
    z = jnp.zeros((2, 3), jnp.float32)

    def u(pitch, rate=0.0):
        sens = Sensors(theta=z, theta_dot=z, pitch=jnp.float32(pitch), pitch_rate=jnp.float32(rate),
                       f_se=jnp.zeros((2, 9)), l_ce=jnp.zeros((2, 9)), v_ce=jnp.zeros((2, 9)),
                       load=jnp.full(2, 275.0), contact=jnp.array([True, True]),
                       phase=jnp.array([0.0, 0.5]), speed_error=jnp.float32(0.0),
                       d_stance=jnp.float32(0.0), t=jnp.float32(0.0))
        _, drive = ctrl.step(p, ctrl.init(p, sens, env, tables), sens, env, tables)
        return np.asarray(jnp.clip(drive.u, 0.0, 1.0))

    th = float(p["theta_des"])
    up, fwd, back = u(th), u(th + 0.1), u(th - 0.1)
    ilio, glu = 0, 1
    assert np.all(fwd[:, glu] > up[:, glu]) and np.all(fwd[:, ilio] <= up[:, ilio])
    assert np.all(fwd[:, ilio] < back[:, ilio]) and np.all(back[:, glu] < fwd[:, glu])
    # a trunk pitching forward (rate > 0) at θ_des is also pulled back
    assert np.all(u(th, 1.0)[:, glu] > up[:, glu])
    # only the trunk-feedback muscles change
    changed = np.any(fwd != up, axis=0) | np.any(back != up, axis=0)
    trunk = TrunkPD()
    assert set(np.flatnonzero(changed)) <= set(trunk.flexor_muscles) | set(trunk.extensor_muscles)

    f_max = np.asarray(mp.f_max)
    rng = np.random.default_rng(0)
    postures = [np.zeros(3), np.array([0.35, 0.1, 0.0]), np.array([-0.2, 0.05, -0.2])]
    postures += list(rng.uniform([-0.3, 0.0, -0.3], [0.6, 1.0, 0.3], (5, 3)))
    for leg in range(2):
        for theta in postures:
            M = np.asarray(muscles.moment_arms(jnp.asarray(theta, jnp.float32), mp))   # (9, 3)
            tau = M.T @ ((fwd[leg] - up[leg]) * f_max)
            assert tau[0] < 0.0, (leg, theta, tau)
            assert np.all(np.abs(tau[1:]) < 1e-3 * abs(tau[0]))   # a pure hip moment

    # the body's sign: a hip-extension torque on both hips pitches the trunk back (no gravity)
    m = body.build_model()
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[2] = th + 0.1
    for leg in range(2):
        d.qfrc_applied[body.LEG_DOFS[leg][0]] = -50.0
    mujoco.mj_forward(m, d)
    assert d.qacc[2] < 0.0


# --------------------------------------------------------------------------------------------
# (d), (e) gradients
# --------------------------------------------------------------------------------------------

def test_gradient_matches_central_differences_float64():
    """d cost / d s over a 0.1 s rollout at the default dt = 0.25 ms (400 steps), reverse mode
    vs central differences, in float64. Tolerance: |∇_AD - ∇_FD| ≤ 1e-4 max|∇_FD| per
    component (h = 1e-5; measured 2.2e-6, and 2.5e-2, 2.2e-4 for h = 1e-3, 1e-4: the h² of a
    smooth cost, experiments/fd_gradient.py). The plain scan: the checkpointed rollout
    (SimParams.remat_chunk) is the same steps in segments, held to the plain scan's value and
    gradient by test_checkpointed_scan_is_the_plain_scan_with_its_gradient, and its gradient
    runs through 1 s in tests/test_train_cli.py's refinement (compiling this float64 gradient
    checkpointed takes 2.4x as long, 68 s against 28 s on 2 cores)."""
    with jax.enable_x64(True):
        sim = simulator(0.1, 2.5e-4, float64=True)
        f = sim.cost_fn()
        # one program: the batch holds s0 and its 18 shifts s0 ± h e_i (independent rollouts),
        # so d(sum of costs)/d(row 0) is ∇cost(s0), and the costs give the central differences
        vg = jax.jit(jax.value_and_grad(lambda s: (lambda c: (c.sum(), c))(f(s)), has_aux=True))
        h = 1e-5
        s0 = np.asarray(PAPER_S, np.float64)
        batch = jnp.asarray(s0 + np.concatenate([np.zeros((1, 9)), np.eye(9), -np.eye(9)]) * h)
        (_, c), g = vg(batch)
        c, g = np.asarray(c, np.float64), np.asarray(g)[0]
        assert g.dtype == np.float64 and np.all(np.isfinite(g))
        c0, fd = c[0], (c[1:10] - c[10:]) / (2 * h)
    assert np.isfinite(float(c0)) and np.abs(fd).max() > 0
    err = np.abs(g - fd)
    assert np.all(err <= 1e-4 * np.abs(fd).max()), (g, fd)


def test_checkpointed_scan_is_the_plain_scan_with_its_gradient():
    """simulation._checkpointed (SimParams.remat_chunk): 103 steps of a nonlinear map in
    segments of 10 under jax.checkpoint plus 3 plain ones give the plain scan's value and
    gradient (float64: to round-off), and dropping a step would change the value."""
    from jaxgait.simulation import _checkpointed

    def one(x, _):
        return x + 0.05 * jnp.sin(1.3 * x) + 0.01, None

    def plain(x, n=103):
        return jax.lax.scan(one, x, None, length=n)[0]

    with jax.enable_x64(True):
        x0 = jnp.asarray([0.3, -0.7, 1.1], jnp.float64)
        seg = jax.jit(lambda x: _checkpointed(one, x, 103, 10))
        np.testing.assert_allclose(seg(x0), plain(x0), rtol=1e-12, atol=0)
        assert np.all(np.abs(np.asarray(plain(x0, 102) - plain(x0))) > 1e-6)
        g_seg = jax.grad(lambda x: seg(x).sum())(x0)
        g_plain = jax.grad(lambda x: plain(x).sum())(x0)
        np.testing.assert_allclose(g_seg, g_plain, rtol=1e-10, atol=1e-14)


# --------------------------------------------------------------------------------------------
# (i) gradient refinement (jaxgait.refine; train --refine-steps on the simulator is tested
#     end to end in tests/test_train_cli.py, which pays the one reverse-mode compile)
# --------------------------------------------------------------------------------------------

def test_refine_keeps_the_best_and_respects_the_box():
    """On functions with known minimisers: (a) a quadratic with its minimiser partly outside
    the box ends at the projected minimiser (the KKT point: clipped coordinates on the bound,
    the others at the unconstrained minimum); (b) a step size that overshoots makes the
    iterates worse, and the start (the best seen) is kept: the cost never rises; (c) a
    non-finite gradient skips the step."""
    c = jnp.array([-1.0, 0.3, 5.0, 0.7])
    quad = lambda s: jnp.sum((s - c) ** 2)             # noqa: E731
    r = refine.refine(quad, np.full(4, 0.5), 0.0, 1.0, steps=300, lr=0.02)
    np.testing.assert_array_equal(r.s_best[[0, 2]], [0.0, 1.0])         # on the bounds exactly
    np.testing.assert_allclose(r.s_best[[1, 3]], [0.3, 0.7], atol=0.02)
    assert r.cost_after == pytest.approx(float(quad(jnp.asarray(r.s_best))), rel=1e-6)
    assert r.cost_after == pytest.approx(1.0 + 16.0, abs=2e-3)          # the constrained minimum

    s0 = np.array([0.31, 0.69])
    r = refine.refine(lambda s: jnp.sum((s - jnp.array([0.3, 0.7])) ** 2), s0, -50.0, 50.0,
                      steps=5, lr=5.0)
    assert np.all(r.history[1:] > r.history[0])          # every step made it worse ...
    np.testing.assert_array_equal(r.s_best, s0.astype(np.float32))       # ... so the start is kept
    assert r.cost_after == r.cost_before

    kink = lambda s: jnp.sum(jnp.sqrt(jnp.abs(s)))     # noqa: E731  (∞ gradient at 0)
    r = refine.refine(kink, np.array([0.0, 0.0]), -1.0, 1.0, steps=3, lr=0.1)
    np.testing.assert_array_equal(r.s_best, [0.0, 0.0])
    np.testing.assert_array_equal(r.history, 0.0)


def test_robust_axes_design_is_the_perturbation_test_and_its_pushes_reach_their_samples():
    """SimParams.robust_design = "axes": samples 1-6 are the six perturbations of the
    robustness test, one at a time (speed ±dv, pitch ±dθ, push ±F), sample 7 a combined one
    from the golden spread without push; and a traced per-sample push moves the body exactly as
    the static ``SimParams.push_*`` of ``evaluate --push`` does (and does move it)."""
    F, t0, dur = 400.0, 0.05, 0.1
    sp = SimParams(t_final=0.2, robust_samples=8, robust_design="axes", robust_dv=0.1,
                   robust_dpitch=0.05, robust_push=F, robust_push_t0=t0, robust_push_duration=dur)
    sim = S.Simulator(sim_params=sp)
    fv, dp, push = (np.asarray(x, np.float64) for x in sim._perturbations())
    np.testing.assert_allclose(fv[:7], [1, 1.1, 0.9, 1, 1, 1, 1], atol=1e-6)
    np.testing.assert_allclose(dp[:7], [0, 0, 0, 0.05, -0.05, 0, 0], atol=1e-7)
    np.testing.assert_allclose(push[:, 0], [0, 0, 0, 0, 0, F, -F, 0])
    np.testing.assert_allclose(push[:, 1:], np.tile([t0, dur], (8, 1)), rtol=1e-6)
    assert 0.9 <= fv[7] <= 1.1 and abs(dp[7]) <= 0.05 and (fv[7], dp[7]) != (1.0, 0.0)

    genome = jnp.asarray(PAPER_S)
    traced = jax.jit(lambda p: sim._rollout(genome, push=p).x_final)
    x_push, x_none = float(traced(jnp.asarray(push[5], sim.dtype))), float(traced(jnp.zeros(3, sim.dtype)))
    static = S.Simulator(sim_params=SimParams(t_final=0.2, push_force=F, push_t0=t0, push_duration=dur))
    x_static = float(static.evaluate(genome[None]).x_final[0])
    assert abs(x_push - x_static) < 1e-5, (x_push, x_static)
    # 400 N for 0.1 s on ~75 kg: Δv ≈ 0.5 m/s, ≥ 1 cm more trunk travel by 0.2 s
    assert x_push - x_none > 0.01, (x_push, x_none)


def test_round_off_replicas_are_jittered_copies_whose_costs_the_cost_reduces_per_genome():
    """SimParams.robust_replicas = R: the cost of each genome is the ``robust_reduce`` of the
    costs of its R copies s ⊙ (1 + ε z_r) (row 0 the genome itself), each rolled out as its own
    individual: here the mean, against the costs of the same copies' nominal rollouts from
    ``evaluate`` (another program, so to float32 round-off). The copies really differ (their
    costs spread far beyond that round-off), the offsets have the size ε asked for, and they
    are not the draws of ``evaluate --replicas`` (seed 0), which stay a held-out test."""
    eps, R = 1e-2, 3
    sim = S.Simulator(sim_params=SimParams(t_final=0.1, robust_replicas=R, robust_replica_jitter=eps,
                                           robust_reduce="mean"))
    assert not sim.cost_is_one_rollout
    off = sim.replica_offsets()
    assert off.shape == (R, PAPER_S.size) and not off[0].any()
    assert 0.3 * eps < np.std(off[1:]) < 3 * eps
    from jaxgait.params import TEST_REPLICA_SEED          # evaluate --replicas' draws
    test_z = np.random.default_rng(TEST_REPLICA_SEED).standard_normal((R - 1, PAPER_S.size))
    assert not np.allclose(off[1:] / eps, test_z)
    genomes = np.stack([PAPER_S, 1.05 * PAPER_S])
    got = np.asarray(sim.cost(jnp.asarray(genomes)), np.float64)
    copies = (genomes[:, None, :] * (1.0 + off[None])).reshape(2 * R, -1).astype(np.float32)
    each = np.asarray(cost_of(sim.evaluate(jnp.asarray(copies)), sim.l_dist, sim.cost_params),
                      np.float64).reshape(2, R)
    np.testing.assert_allclose(got, each.mean(axis=1), rtol=2e-5)
    assert np.all(np.ptp(each, axis=1) > 1e-4 * np.abs(each).mean(axis=1)), each   # 5× the rtol
    assert abs(got[1] - got[0]) > 1e-3 * abs(got[0])                               # per genome


def test_multirate_body_step_holds_the_rigid_terms_to_first_order():
    """Multi-rate stepping (SimParams.substeps = N, :func:`simulation.body_step`): M and the
    bias forces b are taken once at the start of a body step and held over its N sub-steps.
    (i) ``rigid_terms`` is the split of MJX's dynamics: a step with (M, b) of its own state
    equals the plain step; (ii) holding them is a first-order hold, so the velocity error after
    N sub-steps against N plain steps grows like Σ_k k dt² = N (N - 1) / 2 · dt²: six times
    larger for N = 4 than for N = 2 (float64, dt = 0.25 ms, in double stance); and it is small
    beside the velocity change itself, yet not zero (the terms really are held)."""
    with jax.enable_x64(True):
        sim = simulator(0.1, 2.5e-4, float64=True)
        st, p = sim.statics, sim.statics.spec.param_dict(jnp.asarray(PAPER_S, jnp.float64))
        one = jax.jit(lambda s: S.step(st, sim.mx, sim.data0, p, sim.tables, s)[0])
        # committed to the device, as the outputs of the programs below are (they read the
        # model's device arrays): every call of each program then sees the same placement, so
        # none is compiled a second time for another one
        s0 = jax.device_put(initial(sim, PAPER_S), jax.devices()[0])
        for _ in range(120):                            # 30 ms into the gait: moving, both feet down
            s0 = one(s0)
        # the step given held (M, b): one compilation
        sub = jax.jit(lambda s, r: S.step(st, sim.mx, sim.data0, p, sim.tables, s, None, r))
        rigid = jax.jit(S.rigid_terms)(sim.mx, sim.data0, s0.qpos, s0.qvel)
        held = sub(s0, rigid)[0]
        plain = one(s0)
        np.testing.assert_allclose(held.qvel, plain.qvel, rtol=0, atol=1e-11)

        # the body step for N = 4 (one compilation); N sub-steps under held (M, b) are also
        # N calls of ``sub`` with the rigid terms of s0, which gives N = 2 without a compile
        st4 = dataclasses.replace(st, sp=dataclasses.replace(st.sp, substeps=4))
        out4 = jax.jit(lambda s: S.body_step(st4, sim.mx, sim.data0, p, sim.tables, s))(s0)
        held_n, s, loads = {}, s0, []
        for k in range(1, 5):
            s, grf = sub(s, rigid)
            g = np.asarray(grf)
            loads.append([g[0, 1] + g[1, 1], g[2, 1] + g[3, 1]])
            held_n[k] = s
        np.testing.assert_allclose(out4[0].qvel, held_n[4].qvel, rtol=0, atol=1e-11)

        errs, change = {}, None
        for n in (2, 4):
            ref = s0
            for _ in range(n):
                ref = one(ref)
            errs[n] = float(jnp.max(jnp.abs(held_n[n].qvel - ref.qvel)))
            change = float(jnp.max(jnp.abs(ref.qvel - s0.qvel)))
        assert 0 < errs[4] < 1e-2 * change, (errs, change)
        assert 3.0 < errs[4] / errs[2] < 12.0, errs

        # (iii) the body step's third output is each foot's largest vertical load over its
        # sub-steps (the recorded GRF peak), here against the 4 held sub-steps by hand
        peak = out4[2]
        loads = np.asarray(loads)
        np.testing.assert_allclose(np.asarray(peak), loads.max(axis=0), rtol=1e-9)
        assert np.ptp(loads, axis=0).max() > 1.0          # the loads change over the sub-steps


def test_body_rate_bookkeeping_keeps_the_trajectory_and_bounds_the_fall_time():
    """``SimParams.bookkeeping = "body"`` (with substeps = N = 4): the trunk-height barrier,
    the fall and divergence checks and the freeze run once per body step of N dt instead of after
    every sub-step. Against "substep" on the same batch (the paper's s, which falls at ~0.5 s; a
    NaN gene; s = 8): the trajectory of a live individual is the same; the fall is seen at the
    end of the body step in which "substep" saw it (a multiple of N dt, at most (N - 1) dt
    later); the NaN individual is flagged at the first body step with its state frozen at the
    initial one, and the others are what they are in a batch without it; the barrier integral
    differs only by its coarser quadrature."""
    n, dt = 4, 2.5e-4
    base = SimParams(t_final=0.7, substeps=n, decimation=20)
    batch = jnp.asarray(np.stack([PAPER_S, S_NAN, S_HI]))
    sub = S.Simulator(sim_params=base).evaluate(batch, record=True)
    body_sim = S.Simulator(sim_params=dataclasses.replace(base, bookkeeping="body"))
    bod = body_sim.evaluate(batch, record=True)

    t_sub, t_bod = np.asarray(sub.fall_time), np.asarray(bod.fall_time)
    assert 0.3 < t_sub[0] < 0.7 and bool(bod.fallen[0])               # the paper's s falls
    k = t_bod[0] / (n * dt)
    assert abs(k - round(k)) < 2e-2, t_bod[0]       # at a body step's end (t: a float32 sum of dt)
    assert 0 <= t_bod[0] - t_sub[0] <= (n - 1) * dt + 1e-6, (t_sub[0], t_bod[0])
    # while alive, the same trajectory: the bookkeeping does not feed back into the physics (the
    # two programs fuse differently, and float32 round-off grows in a gait: compared to 0.4 s)
    q_sub, q_bod = np.asarray(sub.trajectory["qpos"]), np.asarray(bod.trajectory["qpos"])
    early = np.asarray(sub.trajectory["time"])[0] < 0.4
    for i in (0, 2):
        np.testing.assert_allclose(q_bod[i][early], q_sub[i][early], rtol=0, atol=1e-4)
    # the NaN individual: flagged at the first body step, frozen at the initial state
    assert bool(bod.diverged[1]) and not bool(bod.diverged[0]) and not bool(bod.diverged[2])
    assert t_bod[1] == pytest.approx(n * dt, rel=1e-5)
    q0 = np.asarray(initial(body_sim, PAPER_S).qpos)
    np.testing.assert_allclose(q_bod[1], np.broadcast_to(q0, q_bod[1].shape), rtol=0, atol=1e-6)
    clean = body_sim.evaluate(jnp.asarray(np.stack([PAPER_S, PAPER_S, S_HI])), record=True)
    for i in (0, 2):
        assert _leaves_equal(_row(bod, i), _row(clean, i)), i
    # the barrier: the same integral by the rectangle rule on a grid N times coarser, taken at
    # each body step's end; for a trunk that falls, B grows exponentially, so the coarse rule
    # (and the later detection) lies above the fine one, by a few per cent (measured 2-7 %)
    for i in (0, 2):
        b_sub, b_bod = np.asarray(sub.barrier_mean)[i], np.asarray(bod.barrier_mean)[i]
        assert b_sub <= b_bod <= 1.1 * b_sub, (i, b_sub, b_bod)


def test_sample_outcomes_are_each_replica_and_samples_own_rollout_unreduced():
    """:meth:`Simulator.sample_outcomes`: the (P, R, K) costs that :meth:`Simulator.cost`
    reduces (here the mean), and sample k of replica 0 is the rollout of ``evaluate`` from that
    sample's perturbed start (another program: float32 round-off), its fall time included: over
    0.6 s the paper's s falls (~0.45 s), and the perturbations move the fall."""
    sp = SimParams(t_final=0.6, robust_samples=5, robust_design="axes", robust_dv=0.1, robust_dpitch=0.05,
                   robust_replicas=2, robust_reduce="mean")
    sim = S.Simulator(sim_params=sp)
    genomes = jnp.asarray(np.stack([PAPER_S, 1.05 * PAPER_S]), jnp.float32)
    o = sim.sample_outcomes(genomes)
    assert o["cost"].shape == o["fall_time_s"].shape == o["fallen"].shape == (2, 2, 5)
    np.testing.assert_allclose(np.asarray(sim.cost(genomes), np.float64), o["cost"].mean(axis=(1, 2)), rtol=1e-6)
    assert o["fallen"].all() and (o["fall_time_s"] < sim.t_final).all()
    fv, dp, _ = (np.asarray(x, np.float64) for x in sim._perturbations())
    for k in range(5):
        out = sim.evaluate(genomes, speed_factor=float(fv[k]), dpitch=float(dp[k]))
        np.testing.assert_allclose(o["cost"][:, 0, k], np.asarray(cost_of(out, sim.l_dist, sim.cost_params)),
                                   rtol=2e-5)
        np.testing.assert_allclose(o["fall_time_s"][:, 0, k], np.asarray(out.fall_time), atol=2 * sp.dt)
    assert np.ptp(o["fall_time_s"][0, 0]) > 0.01, o["fall_time_s"][0, 0]     # the samples differ


def test_the_robustness_test_as_robust_samples_is_the_seven_runs_of_robustness_sh():
    """params.ROBUSTNESS_TEST (the selection's robustness round) and the runs of
    experiments/robustness.sh (experiments/robustness_runs.txt, what the results report) are
    the same seven perturbations, in the order of params.ROBUSTNESS_TEST_SAMPLES."""
    from pathlib import Path

    from jaxgait.params import ROBUSTNESS_TEST, ROBUSTNESS_TEST_SAMPLES
    sp = SimParams(t_final=6.0, **ROBUSTNESS_TEST)
    sim = S.Simulator(sim_params=sp)
    fv, dp, push = (np.asarray(x, np.float64) for x in sim._perturbations())
    runs = []
    for line in (Path(__file__).parent.parent / "experiments" / "robustness_runs.txt").read_text().splitlines():
        name, *args = line.split()
        r = {"v": 1.0, "p": 0.0, "push": (0.0, sp.robust_push_t0, sp.robust_push_duration)}
        for i, a in enumerate(args):
            if a == "--init-speed-factor":
                r["v"] = float(args[i + 1])
            elif a == "--init-dpitch":
                r["p"] = float(args[i + 1])
            elif a.startswith("--push="):
                r["push"] = tuple(float(x) for x in a.split("=")[1].split(","))
        runs.append(r)
    assert len(runs) == len(ROBUSTNESS_TEST_SAMPLES) == sp.robust_samples == 7
    np.testing.assert_allclose(fv, [r["v"] for r in runs], atol=1e-6)
    np.testing.assert_allclose(dp, [r["p"] for r in runs], atol=1e-7)
    np.testing.assert_allclose(push, [r["push"] for r in runs], atol=1e-6)
    assert sim._robust_pushes and sp.robust_replicas == 1
