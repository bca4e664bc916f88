"""The reserve-actuator extension (ControllerParams.reserve, jaxgait.controller.reserve_torques):
zero at the reference, the SIMBICON stance-hip identity, the signs in MuJoCo, the clip, and that
the torques enter the rollout (zero gains = reserves off) and the cost (λ_r τ_RMS²)."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgait import body, controller
from jaxgait import simulation as S
from jaxgait.cost import cost as cost_of
from jaxgait.params import ControllerParams, CostParams, SimParams

CP = ControllerParams(reserve=True)
G = controller.gains_from(CP)
RNG = np.random.default_rng(3)


def _ref(theta, theta_dot, mom=None):
    mom = np.zeros((2, 3)) if mom is None else mom
    return jnp.asarray(np.concatenate([theta, theta_dot, mom], axis=1), jnp.float32)


def _tau(theta, theta_dot, ref, pitch, rate, share, g=G, v_err=0.0, d=0.0):
    f = lambda x: jnp.asarray(x, jnp.float32)
    return np.asarray(controller.reserve_torques(f(theta), f(theta_dot), ref, f(pitch), f(rate),
                                                 f(share), g, f(v_err), f(d)))


def test_zero_on_the_reference():
    """θ = θ_data (hip: ψ = ψ_data), θ̇ = θ̇_data, θ_pitch = θ_des, no feed-forward: τ = 0."""
    th = RNG.uniform(-0.5, 0.5, (2, 3))
    thd = RNG.uniform(-2, 2, (2, 3))
    ref = th.copy(); ref[:, 0] -= 0.0          # hip in the trunk frame; ψ = θ_hip - θ_pitch
    pitch = float(G["theta_des"])
    ref_ = ref.copy(); ref_[:, 0] = th[:, 0] - pitch + float(G["theta_des"])
    tau = _tau(th, thd, _ref(ref_, thd), pitch, 0.0, [0.7, 0.3])
    np.testing.assert_allclose(tau, 0.0, atol=1e-3)


@pytest.mark.parametrize("share", [[1.0, 0.0], [0.6, 0.4], [0.2, 0.8]])
def test_stance_hip_supplies_the_trunk_torque(share):
    """Σ_i τ_hip,i = τ_torso = k_t (θ_des - θ_pitch) - d_t θ̇_pitch when the load shares sum to 1
    (SIMBICON: the stance hip supplies the trunk torque less the swing hip's reaction)."""
    for _ in range(5):
        th, ref = RNG.uniform(-0.3, 0.3, (2, 2, 3))
        thd, refd = RNG.uniform(-1, 1, (2, 2, 3))
        pitch, rate = RNG.uniform(-0.1, 0.2), RNG.uniform(-0.5, 0.5)
        g = dict(G, reserve_max=jnp.float32(1e6))
        tau = _tau(th, thd, _ref(ref, refd), pitch, rate, share, g)
        tau_torso = float(G["reserve_torso_kp"]) * (float(G["theta_des"]) - pitch) \
            - float(G["reserve_torso_kd"]) * rate
        np.testing.assert_allclose(tau[:, 0].sum(), tau_torso, rtol=1e-4, atol=1e-2)
        # knee and ankle: PD on the relative angles (ankle × reserve_ankle)
        kn = float(G["reserve_kp"]) * (ref[:, 1:] - th[:, 1:]) + float(G["reserve_kd"]) * (refd[:, 1:] - thd[:, 1:])
        kn[:, 1] *= float(G["reserve_ankle"])
        np.testing.assert_allclose(tau[:, 1:], kn, rtol=1e-4, atol=1e-2)


def test_clip_and_feed_forward():
    th = np.zeros((2, 3)); mom = np.full((2, 3), 80.0)
    g = dict(G, reserve_ff=jnp.float32(1.0), reserve_max=jnp.float32(50.0))
    ref = _ref(th + np.array([0.0, 0.0, 0.0]), th, mom)
    tau = _tau(th, th, ref, float(G["theta_des"]), 0.0, [0.0, 0.0], g)
    np.testing.assert_allclose(tau, 50.0, rtol=1e-6)     # 80 N·m asked, clipped at 50


def test_signs_in_mujoco():
    """A trunk leaning forward over a loaded right leg gets a stance-hip extension torque, which
    in MuJoCo (no gravity) pitches the trunk back; a knee flexed less than its target gets a
    flexion torque, which flexes it."""
    th = np.zeros((2, 3))
    pitch = float(G["theta_des"]) + 0.2
    ref = th.copy(); ref[:, 0] = pitch - float(G["theta_des"])   # legs at their world target
    ref[0, 1] = 0.3                                               # right knee target: 0.3 rad
    tau = _tau(th, th, _ref(ref, th), pitch, 0.0, [1.0, 0.0])
    assert tau[0, 0] < 0.0 and tau[0, 1] > 0.0
    m = body.build_model()
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[2] = pitch
    for leg, dofs in enumerate(body.LEG_DOFS):
        d.qfrc_applied[list(dofs)] = tau[leg]
    mujoco.mj_forward(m, d)
    assert d.qacc[2] < 0.0                       # trunk pitches back
    assert d.qacc[body.LEG_DOFS[0][1]] > 0.0     # right knee flexes


@pytest.fixture(scope="module")
def pair():
    """Short rollouts with the reserves off, on with zero gains, and on with the defaults."""
    sp = SimParams(t_final=0.1)
    tuned = ("reserve_kp", "reserve_kd", "reserve_torso_kp", "reserve_torso_kd", "reserve_cv")
    on = S.Simulator(sim_params=sp, controller=ControllerParams(reserve=True, tuned=tuned))
    off = S.Simulator(sim_params=sp)
    s = np.asarray(S.PAPER_S, np.float32)
    zero = np.concatenate([s, np.zeros(5, np.float32)])
    dflt = np.concatenate([s, [float(getattr(ControllerParams(), k)) for k in tuned]]).astype(np.float32)
    return on, off, on.evaluate(jnp.asarray(np.stack([zero, dflt]))), off.evaluate(jnp.asarray(s[None]))


def test_zero_gains_are_the_paper_controller(pair):
    on, off, r_on, r_off = pair
    assert float(r_off.reserve_rms[0]) == 0.0 and float(r_on.reserve_rms[0]) == 0.0
    for k in ("x_final", "y_min", "y_max", "muscle_rms"):
        np.testing.assert_allclose(np.asarray(getattr(r_on, k))[0], np.asarray(getattr(r_off, k))[0],
                                   rtol=2e-4, err_msg=k)   # float32, batch 2 vs 1
    # default gains: the reserves act and change the motion
    assert float(r_on.reserve_rms[1]) > 1.0
    assert abs(float(r_on.y_min[1]) - float(r_off.y_min[0])) + abs(float(r_on.x_final[1]) - float(r_off.x_final[0])) > 1e-4


def test_reserve_penalty_in_the_cost(pair):
    on, _, r_on, _ = pair
    c0 = np.asarray(cost_of(r_on, on.l_dist, CostParams()))
    c1 = np.asarray(cost_of(r_on, on.l_dist, CostParams(lam_reserve=1e-3)))
    np.testing.assert_allclose(c1 - c0, 1e-3 * np.asarray(r_on.reserve_rms) ** 2, rtol=1e-4, atol=1e-3)


#: The best genome of the committed `walk-gpu` run (experiments/results/walk_gpu_h100/result.json):
#: 9 scales s, θ_des, then the 8 reserve gains of config.WALK_TUNED.
WALK_GENOME = [1.1397262811660767, 0.9169201254844666, 1.7347432374954224, 0.7928887009620667,
               1.163221836090088, 2.0, 0.0, 1.317047119140625, 2.0, 0.09721626341342926, 1500.0,
               85.72149658203125, 1.273237705230713, 670.9105834960938, 12.823912620544434,
               0.4651874899864197, 0.27542397379875183, 0.805274486541748]


#: The best genome of the committed `walk-track` run (experiments/results/cpu_walk_track): then
#: the tracking gains track_kp, track_kd.
WALK_TRACK_GENOME = [0.7131823897361755, 0.4998076856136322, 0.14025025069713593,
                     0.7119717001914978, 0.701932966709137, 0.5236732959747314, 0.4032639265060425,
                     1.2196606397628784, 0.9641550183296204, 0.016540171578526497,
                     1175.096435546875, 84.25752258300781, 0.39757299423217773, 993.4055786132812,
                     67.02283477783203, 0.4502054750919342, 0.12733452022075653,
                     0.7346539497375488, 1.6037182807922363, 0.22226780652999878]


@pytest.mark.parametrize("preset, genome, muscle_share", [
    ("walk", WALK_GENOME, 0.2),
    ("walk-track", WALK_TRACK_GENOME, 0.35),   # muscle tracking: the muscles carry more
])
def test_walk_preset_genome_walks(preset, genome, muscle_share):
    """The walking presets' controllers with their committed genomes walk on the CPU: no fall in
    3 s, both feet strike at least twice, mean speed within 15 % of the data's, the trunk stays
    within the cost's barrier band (a gait, not a stumble), and the muscles supply at least the
    given share of the summed torque RMS."""
    from jaxgait.config import build_config
    from jaxgait.evaluate import build_simulator

    cfg = build_config(preset=preset)
    assert cfg.genome_dim == len(genome)
    sim = build_simulator(cfg, t_final=3.0)
    out = sim.evaluate(jnp.asarray([genome], jnp.float32))
    assert not bool(out.fallen[0]) and not bool(out.diverged[0])
    assert np.all(np.asarray(out.heel_strikes[0]) >= 2), out.heel_strikes
    speed = float(out.mean_speed[0])
    assert abs(speed - float(sim.gait.speed)) < 0.15 * float(sim.gait.speed), speed
    cp = CostParams()
    dy = np.array([float(out.y_min[0]), float(out.y_max[0])]) - float(out.y_init[0])
    assert cp.y_down < dy[0] and dy[1] < cp.y_up, dy
    r, m = float(out.reserve_rms[0]), float(out.muscle_rms[0])
    assert r > 1.0 and m / (r + m) > muscle_share, (r, m)
