"""The Geyer & Herr (2010) reflex controller (jaxgait.control.reflex) and its delay lines
(jaxgait.control.delay), on hand-built sensors (CPU, no MJX): exact neural delays, the stance /
swing gating, the trunk-balance signs and load scaling, the knee over-extension inhibition, the
double-support modulation of the trailing leg, the take-off lean memory, jit + vmap, gradients."""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait.control import delay
from jaxgait.control.base import Env
from jaxgait.control.reflex import (BFSH, GAS, GLU, HAM, HFL, PARAMS, RF, SOL, TA, VAS, Reflex)
from jaxgait.params import MuscleParams
from jaxgait.sensors import Sensors

R = Reflex()
MP = MuscleParams()
BW = 75.0 * 9.81
P = {prm.name: jnp.float32(prm.default) for prm in PARAMS}
D = {prm.name: prm.default for prm in PARAMS}
F_MAX = np.asarray(MP.f_max)
L_OPT = np.asarray(MP.l_opt)


def _env(dt=2.5e-4, mp=MP):
    return Env(dt=dt, body_weight=BW, stride_time=1.1, speed=1.3, mp=mp)


def _sensors(*, contact=(True, False), load=(BW, 0.0), f=None, l=None, theta=None,
             theta_dot=None, pitch=None, pitch_rate=0.0, mp=MP) -> Sensors:
    """Sensors of one individual; f, l: (2, 9) as fractions of F_max, l_opt."""
    f = np.zeros((2, 9)) if f is None else np.asarray(f, float)
    l = np.ones((2, 9)) if l is None else np.asarray(l, float)
    th = np.zeros((2, 3)) if theta is None else np.asarray(theta, float)
    thd = np.zeros((2, 3)) if theta_dot is None else np.asarray(theta_dot, float)
    pitch = D["theta_des"] if pitch is None else pitch
    a = lambda x: jnp.asarray(x, jnp.float32)
    return Sensors(theta=a(th), theta_dot=a(thd), pitch=a(pitch), pitch_rate=a(pitch_rate),
                   f_se=a(f * np.asarray(mp.f_max)), l_ce=a(l * np.asarray(mp.l_opt)),
                   v_ce=a(np.zeros((2, 9))), load=a(load), contact=jnp.asarray(contact, bool),
                   phase=a(np.zeros(2)), speed_error=a(0.0), d_stance=a(0.0), t=a(0.0))


def _steady(s: Sensors, p=P, env=None) -> np.ndarray:
    """u (2, 9) once the delay lines hold s (init fills them with s; one step)."""
    env = env or _env()
    st = R.init(p, s, env, None)
    _, d = R.step(p, st, s, env, None)
    return np.asarray(d.u)


def _stack(seq):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *seq)


def _rollout(seq, p=P, env=None):
    """u (T, 2, 9) of a sensor sequence (list of Sensors), init with its first element."""
    env = env or _env()
    return np.asarray(_scan(env, p, R.init(p, seq[0], env, None), _stack(seq)))


@functools.partial(jax.jit, static_argnums=0)
def _scan(env, p, st0, xs):
    return jax.lax.scan(lambda st, s: (lambda o: (o[0], o[1].u))(R.step(p, st, s, env, None)),
                        st0, xs)[1]


# ------------------------------------------------------------------------------------ delay


@pytest.mark.parametrize("n", [1, 3, 20])
def test_delay_line_is_exactly_n_steps(n):
    """y_k = x_{k-n} (x0 before), for a pytree signal, under jit + scan."""
    T = n + 15
    xs = {"a": jnp.arange(1, T + 1, dtype=jnp.float32),
          "b": jnp.arange(1, T + 1, dtype=jnp.float32)[:, None, None] * jnp.ones((1, 2, 3))}
    buf = delay.init({"a": jnp.float32(0.0), "b": jnp.zeros((2, 3))}, n)
    _, ys = jax.jit(lambda b, x: jax.lax.scan(delay.step, b, x))(buf, xs)
    k = np.arange(T)
    want = np.where(k >= n, k - n + 1, 0).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(ys["a"]), want)
    np.testing.assert_array_equal(np.asarray(ys["b"]), np.broadcast_to(want[:, None, None], (T, 2, 3)))
    assert buf.n == n


@pytest.mark.parametrize("delays", [(80, 40, 20), (7, 1, 7, 3)])
def test_delay_line_read_at_several_delays_is_separate_lines(delays):
    """One line of max(delays) samples read at each delay (step_taps) gives, step by step, what
    a separate line of each length gives (y_k = x_{k-d}, x0 before), under jit + vmap + scan."""
    n, T = max(delays), max(delays) + 25
    x0 = jnp.asarray([[-1.0, -2.0], [-3.0, -4.0]])
    xs = jnp.arange(1, T + 1, dtype=jnp.float32)[:, None, None, None] * jnp.ones((1, 3, 2, 2)) \
        + jnp.arange(3, dtype=jnp.float32)[None, :, None, None] * 1000.0      # (T, batch 3, 2, 2)
    one = jax.vmap(lambda x: delay.init(x0 + 0.0 * x, n))(xs[0])
    sep = [jax.vmap(lambda x, d=d: delay.init(x0 + 0.0 * x, d))(xs[0]) for d in delays]
    tapped = jax.jit(lambda b, x: jax.lax.scan(
        lambda c, xk: jax.vmap(lambda bb, xx: delay.step_taps(bb, xx, delays))(c, xk), b, x))(one, xs)[1]
    for i, (d, b) in enumerate(zip(delays, sep)):
        ys = jax.jit(lambda b, x: jax.lax.scan(jax.vmap(delay.step), b, x))(b, xs)[1]
        np.testing.assert_array_equal(np.asarray(tapped[i]), np.asarray(ys))
        k = np.arange(T)[:, None, None, None]
        want = np.where(k >= d, np.asarray(xs)[np.maximum(k[:, 0, 0, 0] - d, 0)], np.asarray(x0)[None, None])
        np.testing.assert_array_equal(np.asarray(tapped[i]), want)
    with pytest.raises(ValueError, match="reads delays 1..80"):
        delay.read_at(delay.init(x0, 80), 81)
    with pytest.raises(ValueError, match="reads delays 1..80"):
        delay.read_at(delay.init(x0, 80), 0)


def test_delay_steps_and_bad_n():
    assert delay.n_steps(0.020, 2.5e-4) == 80 and delay.n_steps(0.005, 2.5e-4) == 20
    assert delay.n_steps(0.010, 5e-4) == 20 and delay.n_steps(0.0, 1e-3) == 1
    with pytest.raises(ValueError):
        delay.init(jnp.zeros(2), 0)


# ------------------------------------------------------------------------- reflex delays


#: case -> (Δt, leg, sensor kind, source muscle, target muscle, gain, value before, after);
#: leg 0 in stance, leg 1 in swing.
_DELAY_CASES = {
    "ankle_sol_force": (0.020, 0, "f", SOL, SOL, D["sol_gf"], 0.1, 0.6),
    "ankle_ta_length": (0.020, 1, "l", TA, TA, D["ta_gl"], 0.9, 1.2),
    "knee_vas_force": (0.010, 0, "f", VAS, VAS, D["vas_gf"], 0.1, 0.6),
    "knee_ham_on_bfsh": (0.010, 1, "f", HAM, BFSH, D["bfsh_hamgf"], 0.1, 0.6),
    "hip_glu_force": (0.005, 1, "f", GLU, GLU, D["glu_gf"], 0.1, 0.6),
    "hip_hfl_length": (0.005, 1, "l", HFL, HFL, D["hfl_gl"], 0.8, 1.1),
}


@pytest.mark.parametrize("dt", [2.5e-4, 5e-4])
@pytest.mark.parametrize("case", sorted(_DELAY_CASES))
def test_sensor_step_reaches_u_after_exactly_the_neural_delay(dt, case):
    """A step in a muscle's F_SE or l_CE at step k0 changes the target's u first at step
    k0 + round(Δt/dt) (Δt = 20 ms ankle, 10 ms knee, 5 ms hip), by gain · Δ(F/F_max or l/l_opt)."""
    delay_s, leg, kind, src, tgt, gain, lo, hi = _DELAY_CASES[case]
    n = int(round(delay_s / dt))
    k0, T = 7, 7 + n + 12
    f, l = np.full((2, 9), 0.1), np.full((2, 9), 0.5)     # lengths below every l_off
    th = np.zeros((2, 3)); th[:, 1] = 0.4                  # knee well flexed: no over-extension

    def at(k):
        ff, ll = f.copy(), l.copy()
        (ff if kind == "f" else ll)[leg, src] = lo if k < k0 else hi
        return _sensors(f=ff, l=ll, theta=th)

    u = _rollout([at(k) for k in range(T)], env=_env(dt))[:, leg, tgt]
    changed = np.flatnonzero(np.abs(u - u[0]) > 1e-6)
    assert changed[0] == k0 + n, (changed[0], k0 + n)
    np.testing.assert_allclose(u[k0 + n:] - u[0], gain * (hi - lo), rtol=1e-5)


# ---------------------------------------------------------------------- stance and swing


def _stance_swing_forces():
    f = np.zeros((2, 9))
    f[:, SOL], f[:, GAS], f[:, VAS], f[:, HAM], f[:, GLU] = 0.5, 0.4, 0.3, 0.2, 0.2
    l = np.ones((2, 9))
    l[:, TA], l[:, HFL], l[:, HAM], l[:, RF] = 1.0, 1.2, 0.8, 0.9
    th = np.zeros((2, 3)); th[:, 1] = 0.35
    return f, l, th


def test_stance_set_excites_the_extensors_and_swing_set_gates_them_off():
    """Leg 0 loaded (stance) with typical stance forces: SOL, GAS, VAS well above their S_0.
    Leg 1 unloaded (swing) with the same forces and HFL, TA stretched: HFL and TA active, and
    SOL, GAS, VAS at the swing pre-stimulation whatever their forces."""
    f, l, th = _stance_swing_forces()
    u = _steady(_sensors(f=f, l=l, theta=th))
    s0 = D["s0_swing"]
    for m in (SOL, GAS):
        assert u[0, m] > D["s0_stance"] + 0.3, (m, u[0, m])
    assert u[0, VAS] > D["s0_vas"] + 0.2
    for m in (SOL, GAS, VAS):
        np.testing.assert_allclose(u[1, m], s0, atol=1e-7)
    assert u[1, HFL] > s0 + 0.1 and u[1, TA] > s0 + 0.1
    # swing HFL: length feedback only once l_CE,HFL passes l_off, HAM stretch inhibits it
    l2 = l.copy(); l2[1, HFL] = D["hfl_loff"] - 0.05
    assert _steady(_sensors(f=f, l=l2, theta=th))[1, HFL] == pytest.approx(s0, abs=1e-6)
    l3 = l.copy(); l3[1, HAM] = D["ham_loff"] + 0.1
    assert _steady(_sensors(f=f, l=l3, theta=th))[1, HFL] < u[1, HFL] - 0.3
    # SOL inhibits TA in stance only: stance TA < swing TA at equal l_CE,TA
    assert u[0, TA] < u[1, TA] - 0.1


def test_forces_and_lengths_are_normalised_by_this_envs_muscles():
    """Doubling F_max (and the tendon forces with it) and l_opt (and the fibre lengths) leaves
    u unchanged: the laws read F/F_max and l_CE/l_opt of env.mp, not fixed constants."""
    f, l, th = _stance_swing_forces()
    mp2 = MuscleParams(f_max=tuple(2.0 * F_MAX), l_opt=tuple(2.0 * L_OPT))
    u1 = _steady(_sensors(f=f, l=l, theta=th))
    u2 = _steady(_sensors(f=f, l=l, theta=th, mp=mp2), env=_env(mp=mp2))
    np.testing.assert_allclose(u1, u2, rtol=1e-5, atol=1e-7)
    u3 = _steady(_sensors(f=f, l=l, theta=th, mp=mp2), env=_env())   # same N, other F_max
    assert u3[0, SOL] > u1[0, SOL] + 0.3


def test_trunk_balance_sign_and_load_scaling():
    """A forward lean (from a backward one), or a forward pitch rate, raises GLU and HAM and
    lowers HFL of the loaded stance leg; the effect scales with the leg's load / body weight;
    the swing leg's hip muscles ignore the current lean."""
    th = np.zeros((2, 3)); th[:, 1] = 0.35
    back = _steady(_sensors(theta=th, pitch=D["theta_des"] - 0.05))
    fwd = _steady(_sensors(theta=th, pitch=D["theta_des"] + 0.05))
    for m in (GLU, HAM):
        assert fwd[0, m] > back[0, m] + 0.05
    assert fwd[0, HFL] < back[0, HFL] - 0.05
    rate = _steady(_sensors(theta=th, pitch_rate=0.5))
    assert rate[0, GLU] > back[0, GLU] + 0.05
    half = _steady(_sensors(theta=th, load=(0.5 * BW, 0.0), pitch=D["theta_des"] + 0.05))
    np.testing.assert_allclose(half[0, GLU] - D["s0_bal"], 0.5 * (fwd[0, GLU] - D["s0_bal"]),
                               rtol=1e-4)
    # swing leg: a lean change during its swing (past the hip delay) leaves GLU, HAM, HFL
    s_back = _sensors(theta=th, pitch=D["theta_des"] - 0.05)
    s_fwd = _sensors(theta=th, pitch=D["theta_des"] + 0.05)
    u = _rollout([s_back] + [s_fwd] * (int(round(0.005 / 2.5e-4)) + 3))
    np.testing.assert_allclose(u[-1, 1, [GLU, HAM, HFL]], u[0, 1, [GLU, HAM, HFL]], atol=1e-7)
    assert u[-1, 0, GLU] > u[0, 0, GLU] + 0.05


def test_vas_knee_overextension_inhibition():
    """VAS drops when the knee, 3° from straight, is extending (φ_k > φ_off, φ̇_k > 0), by
    k_φ (φ_k - φ_off) with φ_k = 180° - 3°; not when it flexes, nor at 20° flexion."""
    f = np.zeros((2, 9)); f[:, VAS] = 0.3

    def vas(knee_deg, knee_rate):
        th = np.zeros((2, 3)); th[:, 1] = math.radians(knee_deg)
        thd = np.zeros((2, 3)); thd[:, 1] = knee_rate
        return _steady(_sensors(f=f, theta=th, theta_dot=thd))[0, VAS]

    ext, flex, bent = vas(3.0, -1.0), vas(3.0, +1.0), vas(20.0, -1.0)
    np.testing.assert_allclose(flex, bent, atol=1e-7)
    dphi = (math.pi - math.radians(3.0)) - D["vas_phi_off"]
    np.testing.assert_allclose(flex - ext, D["vas_kphi"] * dphi, rtol=1e-4)
    assert ext < flex - 0.1


def test_double_support_modulates_the_trailing_leg_only():
    """Leg 0 in stance, leg 1 touches down carrying half the body weight: leg 0 (trailing)
    gets HFL + ΔS, GLU - ΔS and VAS - k_bw F_leg,1/(m g) (after the knee delay); leg 1 (leading)
    none of them. Leg 0 taking off ends it."""
    th = np.zeros((2, 3)); th[:, 1] = 0.35
    f = np.zeros((2, 9)); f[:, VAS] = 0.3
    single = _sensors(f=f, theta=th, contact=(True, False), load=(BW, 0.5 * BW))
    double = _sensors(f=f, theta=th, contact=(True, True), load=(BW, 0.5 * BW))
    n_k = int(round(0.010 / 2.5e-4))
    seq = [single] * 5 + [double] * (n_k + 3)
    u = _rollout(seq)
    ref1, last = u[4], u[-1]
    np.testing.assert_allclose(last[0, HFL] - ref1[0, HFL], D["ds_delta"], rtol=1e-5)
    np.testing.assert_allclose(last[0, GLU] - ref1[0, GLU], -D["ds_delta"], rtol=1e-5)
    np.testing.assert_allclose(last[0, VAS] - ref1[0, VAS], -D["vas_kbw"] * 0.5, rtol=1e-5)
    # leading leg: plain stance values
    np.testing.assert_allclose(last[1, HFL], D["s0_bal"], atol=1e-6)
    np.testing.assert_allclose(last[1, GLU], D["s0_bal"], atol=1e-6)
    np.testing.assert_allclose(last[1, VAS], D["s0_vas"] + D["vas_gf"] * 0.3, rtol=1e-5)
    # trailing leg lifts off -> swing laws, no ΔS on the other leg
    lifted = _sensors(f=f, theta=th, contact=(False, True), load=(0.0, BW))
    u2 = _rollout(seq + [lifted] * 3)[-1]
    np.testing.assert_allclose(u2[1, HFL], D["s0_bal"], atol=1e-6)


def test_swing_hfl_uses_the_lean_at_take_off():
    """Swing HFL = ... + k_lean (θ_TO - θ_des): the lean when the foot left the ground (after
    the hip delay), not the current one."""
    th = np.zeros((2, 3)); th[:, 1] = 0.35
    l = np.ones((2, 9)); l[:, HFL] = 0.5; l[:, HAM] = 0.5     # no HFL length / HAM terms
    lean = D["theta_des"] + 0.1
    n_h = int(round(0.005 / 2.5e-4))
    stance = _sensors(l=l, theta=th, contact=(True, True), load=(0.5 * BW, 0.5 * BW), pitch=lean)
    seq = [stance] * (n_h + 2)
    seq += [_sensors(l=l, theta=th, contact=(False, True), load=(0.0, BW), pitch=lean)]
    seq += [_sensors(l=l, theta=th, contact=(False, True), load=(0.0, BW),
                     pitch=D["theta_des"] - 0.1)] * (n_h + 5)
    u = _rollout(seq)[:, 0, HFL]
    np.testing.assert_allclose(u[-1], D["s0_swing"] + D["hfl_klean"] * 0.1, rtol=1e-4)


def test_rf_and_bfsh_pathways():
    """RF: length feedback past l_off in both phases; BFSH: HAM force in swing only."""
    f, l, th = _stance_swing_forces()
    l[:, RF] = D["rf_loff"] + 0.2
    u = _steady(_sensors(f=f, l=l, theta=th))
    np.testing.assert_allclose(u[:, RF] - [D["s0_stance"], D["s0_swing"]], D["rf_gl"] * 0.2,
                               rtol=1e-4)
    np.testing.assert_allclose(u[0, BFSH], D["s0_stance"], atol=1e-7)
    np.testing.assert_allclose(u[1, BFSH], D["s0_swing"] + D["bfsh_hamgf"] * 0.2, rtol=1e-5)


# ------------------------------------------------------------------- batch and gradients


def _random_individual(rng):
    f = rng.uniform(0.0, 0.8, (2, 9))
    l = rng.uniform(0.5, 1.4, (2, 9))
    th = rng.uniform(-0.3, 0.8, (2, 3)); thd = rng.uniform(-3, 3, (2, 3))
    c = rng.random(2) < 0.6
    return _sensors(f=f, l=l, theta=th, theta_dot=thd, contact=tuple(c),
                    load=tuple(rng.uniform(0, BW, 2) * c), pitch=rng.uniform(-0.1, 0.3),
                    pitch_rate=rng.uniform(-1, 1))


def test_jit_vmap_batch_matches_single_rollouts():
    """A batch of 5 individuals (own sensors and gains), 60 steps under jit(vmap(scan)):
    finite, and each row equal to that individual's own rollout."""
    rng = np.random.default_rng(0)
    B, T = 5, 60
    seqs = [[_random_individual(rng) for _ in range(T)] for _ in range(B)]
    ps = [{k: jnp.float32(prm.default * rng.uniform(0.5, 1.5)) for k, prm in
           ((prm.name, prm) for prm in PARAMS)} for _ in range(B)]
    env = _env(dt=5e-4)
    xs = _stack([_stack(s) for s in seqs])                  # (B, T, ...)
    pb = _stack(ps)
    s0 = _stack([s[0] for s in seqs])

    def one(p, s_init, x):
        st = R.init(p, s_init, env, None)
        return jax.lax.scan(lambda st, s: (lambda o: (o[0], o[1].u))(R.step(p, st, s, env, None)),
                            st, x)[1]

    u = np.asarray(jax.jit(jax.vmap(one))(pb, s0, xs))
    assert u.shape == (B, T, 2, 9) and np.all(np.isfinite(u))
    for b in (0, 3):
        np.testing.assert_allclose(u[b], _rollout(seqs[b], p=ps[b], env=env), rtol=1e-5, atol=1e-6)
    assert np.std(u[:, -1]) > 0.01


@pytest.mark.parametrize("name", ["sol_gf", "trunk_kp", "vas_kphi", "hfl_klean", "ta_loff",
                                  "theta_des", "ds_delta"])
def test_gradient_wrt_a_gain_matches_finite_differences(name):
    """d Σ_t w·u(t) / d gain by jax.grad through the scanned controller = central differences."""
    rng = np.random.default_rng(1)
    T = 50
    th = np.zeros((2, 3)); th[:, 1] = math.radians(4.0)
    thd = np.zeros((2, 3)); thd[:, 1] = -1.0                # over-extension term active
    f = np.full((2, 9), 0.3); l = np.full((2, 9), 1.0); l[:, HFL] = 1.1; l[:, TA] = 0.9
    seq = []
    for k in range(T):
        c = (True, k >= 30) if k < 40 else (False, True)
        seq.append(_sensors(f=f * (1 + 0.3 * np.sin(0.2 * k)), l=l, theta=th, theta_dot=thd,
                            contact=c, load=(0.7 * BW, 0.3 * BW * (k >= 30)),
                            pitch=D["theta_des"] + 0.1 * math.sin(0.15 * k), pitch_rate=0.2))
    env = _env(dt=1e-3)
    xs = _stack(seq)
    wts = jnp.asarray(rng.uniform(0.5, 1.5, (2, 9)), jnp.float32)

    def loss(x):
        p = dict(P, **{name: x})
        st = R.init(p, seq[0], env, None)
        _, us = jax.lax.scan(lambda st, s: (lambda o: (o[0], o[1].u))(R.step(p, st, s, env, None)),
                             st, xs)
        return jnp.sum(us * wts)

    x0 = jnp.float32(D[name])
    g = float(jax.jit(jax.grad(loss))(x0))
    h = 1e-2 * max(abs(D[name]), 0.1)
    lj = jax.jit(loss)
    fd = (float(lj(x0 + h)) - float(lj(x0 - h))) / (2 * h)
    assert np.isfinite(g) and abs(g) > 1e-3
    np.testing.assert_allclose(g, fd, rtol=2e-3, atol=1e-3)


# ------------------------------------------------------------ stance force feedback (force part)


@pytest.mark.parametrize("dt", [2.5e-4, 5e-4])
def test_force_part_feeds_back_the_stance_TA_force_after_exactly_its_delay(dt):
    """jaxgait.control.force: a step of TA's F_SE at step k0 changes TA's u first at step
    k0 + round(20 ms / dt), by kf · ΔF/F_max, on the loaded leg only; nothing else moves."""
    from jaxgait.control.force import ForceFeedback
    part = ForceFeedback()
    assert [(q.name, q.default, q.lo) for q in part.params] == [("kf_stance_TA", 0.0, 0.0)]
    p = {"kf_stance_TA": jnp.float32(0.7)}
    n, k0, env = int(round(0.020 / dt)), 5, _env(dt)
    f = lambda k: np.full((2, 9), 0.3 if k < k0 else 0.8)           # both legs' forces step
    seq = _stack([_sensors(f=f(k), contact=(True, False)) for k in range(k0 + n + 6)])

    @jax.jit
    def roll(st0, xs):
        return jax.lax.scan(lambda st, s: (lambda o: (o[0], o[1].u))(part.step(p, st, s, env)),
                            st0, xs)[1]

    u = np.asarray(roll(part.init(p, _sensors(f=f(0)), env), seq))
    np.testing.assert_allclose(u[: k0 + n, 0, TA], 0.7 * 0.3, rtol=1e-6)
    np.testing.assert_allclose(u[k0 + n:, 0, TA], 0.7 * 0.8, rtol=1e-6)
    assert np.all(u[:, 1, :] == 0.0)                                 # swing leg: no term
    assert np.all(np.delete(u, TA, axis=2) == 0.0)                   # only TA
    from jaxgait.controller import ControllerSpec          # composed: its gene comes last
    spec = ControllerSpec.from_dict({"parts": ["reflex", "force"], "genes": "ALL"})
    assert spec.genome_dim == len(PARAMS) + 1 and spec.gene_names()[-1] == "kf_stance_TA"
    with pytest.raises(ValueError):
        ForceFeedback(delay=-0.01)
    with pytest.raises(ValueError):
        ForceFeedback(muscles=("TA", "tibialis_anterior"))
