"""The controller interface (issue 10 §1) and the gait events (clock, heel strikes, falls).

Facts checked: a part's parameters, bounds and state are what it declares; composing two parts
concatenates their parameters (a shared name once) and adds their drives; the genome maps onto
the declared layout; the clock's reset / sync rules and the heel-strike / fall rules on
constructed inputs give the events a hand computation gives.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait.control.base import Composite, Drive, Env, Param, Tables, compose_params
from jaxgait.control.clock import Clock
from jaxgait.control.paper import FeedForward, TrunkPD, sample_profile
from jaxgait.control.reflex import Reflex
from jaxgait.controller import ControllerSpec
from jaxgait.sensors import Sensors

ENV = Env(dt=2.5e-4, body_weight=556.0, stride_time=1.0, speed=1.4)


def sensors(**kw):
    base = dict(theta=jnp.zeros((2, 3)), theta_dot=jnp.zeros((2, 3)), pitch=jnp.asarray(0.2),
                pitch_rate=jnp.asarray(0.0), f_se=jnp.full((2, 9), 100.0), l_ce=jnp.full((2, 9), 0.08),
                v_ce=jnp.zeros((2, 9)), load=jnp.array([300.0, 256.0]), contact=jnp.array([True, True]),
                phase=jnp.array([0.25, 0.75]), speed_error=jnp.asarray(0.0),
                d_stance=jnp.asarray(0.0), t=jnp.asarray(0.0))
    base.update(kw)
    return Sensors(**base)


def tables(T=101):
    pct = np.linspace(0, 1, T)
    prof = np.stack([0.5 + 0.4 * np.sin(2 * np.pi * (pct + i / 9)) for i in range(9)], axis=1)
    prof[-1] = prof[0]
    return Tables(profile=jnp.asarray(prof, jnp.float32), ref=jnp.zeros((T, 9), jnp.float32))


def test_composition_concatenates_parameters_with_shared_names_once():
    ff, trunk, reflex = FeedForward(), TrunkPD(), Reflex()
    names = [p.name for p in compose_params((ff, trunk, reflex))]
    expect = [p.name for p in ff.params] + [p.name for p in trunk.params]
    expect += [p.name for p in reflex.params if p.name not in expect]
    assert names == expect
    assert names.count("theta_des") == 1            # declared by trunk and reflex, shared
    bad = Param("kp", 99.0, 0.0, 1.0)
    other = dataclasses.replace(TrunkPD(), name="trunk2", params=(bad,))
    with pytest.raises(ValueError, match="kp"):
        compose_params((trunk, other))


def test_spec_layout_genome_and_bounds():
    spec = ControllerSpec.from_dict({"parts": ["feedforward", "trunk"], "genes": ["s", "kp"],
                                     "bounds": {"s": [0.0, 2.0]}, "values": {"bp": 0.7}})
    assert spec.genome_dim == 10
    assert spec.gene_names()[:2] == ["s[0]", "s[1]"] and spec.gene_names()[-1] == "kp"
    lo, hi = spec.bounds_arrays()
    assert np.all(lo[:9] == 0.0) and np.all(hi[:9] == 2.0)
    kp = next(p for p in TrunkPD().params if p.name == "kp")
    assert (lo[9], hi[9]) == (kp.lo, kp.hi)
    g = jnp.arange(10, dtype=jnp.float32) / 10
    p = spec.param_dict(g)
    np.testing.assert_array_equal(np.asarray(p["s"]), np.asarray(g[:9]))
    assert float(p["kp"]) == pytest.approx(0.9)
    assert float(p["bp"]) == pytest.approx(0.7)                 # fixed by `values`
    assert float(p["theta_des"]) == pytest.approx(math.radians(6.0))   # the declared default
    for bad in ({"parts": ["feedforward"], "genes": ["kp"]},       # not a parameter of the parts
                {"parts": ["nope"], "genes": []},
                {"parts": ["feedforward", "trunk"], "genes": ["s"], "bounds": {"kp": [0, 1]}},
                {"parts": ["feedforward"], "genes": ["s"], "clock": "sundial"}):
        with pytest.raises(ValueError):
            ControllerSpec.from_dict(bad)


def test_drives_of_a_composition_add_up_and_states_are_declared():
    ff, trunk = FeedForward(), TrunkPD()
    both = Composite(parts=(ff, trunk))
    spec = ControllerSpec(parts=("feedforward", "trunk"), genes=("s",))
    p = spec.param_dict(jnp.full(9, 1.5))
    s, tb = sensors(), tables()
    st = both.init(p, s, ENV, tb)
    assert st == ((), ())
    _, d = both.step(p, st, s, ENV, tb)
    _, d1 = ff.step(p, (), s, ENV, tb)
    _, d2 = trunk.step(p, (), s, ENV, tb)
    np.testing.assert_allclose(np.asarray(d.u), np.asarray(d1.u + d2.u), rtol=1e-6)
    # the feed-forward is diag(s) a_ff(φ) at each leg's phase, by direct interpolation
    prof = np.asarray(tb.profile)
    for leg, ph in enumerate((0.25, 0.75)):
        x = ph * (prof.shape[0] - 1)
        i = int(np.floor(x))
        expect = 1.5 * ((i + 1 - x) * prof[i] + (x - i) * prof[i + 1])
        np.testing.assert_allclose(np.asarray(d1.u[leg]), expect, rtol=1e-5)
    # the trunk PD of [KJ]: lean 0.2 rad > θ_des = 6°: e < 0 -> gluteus (extensor) only
    e = 1.91 * (math.radians(6.0) - 0.2)
    assert e < 0
    np.testing.assert_allclose(np.asarray(d2.u[:, 1]), -e, rtol=1e-5)
    assert np.all(np.asarray(d2.u[:, 0]) == 0.0)
    # the reflex declares a pytree state whose delay lines are sized by dt
    r = Reflex()
    rs = r.init(spec.param_dict(jnp.full(9, 1.0)) | {q.name: jnp.asarray(q.default_array()[0])
                                                       for q in r.params}, s, ENV, tb)
    assert r.n_steps(ENV.dt) == (20, 40, 80)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(rs))


def test_sample_profile_is_periodic():
    tb = tables()
    a = sample_profile(tb.profile, jnp.array([0.3, 1.3, -0.7]))
    np.testing.assert_allclose(np.asarray(a[0]), np.asarray(a[1]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(a[0]), np.asarray(a[2]), atol=1e-6)


# ---------------------------------------------------------------------------------------------
# The clock (phase reset / sync) on constructed events
# ---------------------------------------------------------------------------------------------

def test_clock_free_ignores_events_and_reset_zeroes_the_striking_leg():
    T, dt = 1.1, 1e-3
    phase0 = jnp.array([0.0, 0.5])
    strike = jnp.array([False, True])
    on = jnp.array([True, True])
    free = Clock("free").update(phase0, 0.37, strike, on, dt, T)
    np.testing.assert_array_equal(np.asarray(free), np.asarray(phase0))
    reset = Clock("reset").update(phase0, 0.37, strike, on, dt, T)
    ph = Clock.phase(reset, 0.37, T)
    assert float(ph[1]) == pytest.approx(0.0, abs=1e-7)            # the left leg restarts at 0
    assert float(ph[0]) == pytest.approx(0.37 / T, abs=1e-7)       # the right leg untouched


def test_clock_sync_sets_half_a_cycle_and_holds_in_late_swing():
    T, dt = 1.0, 1e-3
    c = Clock("sync", hold=0.97)
    ph0 = c.update(jnp.array([0.3, 0.8]), 2.0, jnp.array([False, True]), jnp.array([True, True]), dt, T)
    ph = np.asarray(Clock.phase(ph0, 2.0, T))
    np.testing.assert_allclose(np.mod(ph, 1.0), [0.5, 0.0], atol=1e-6)
    # right leg at 0.975 of its cycle, foot in the air: the clock holds (φ does not advance)
    t = 5.0
    phase0 = jnp.array([0.975 - t / T - dt / T, 0.475 - t / T - dt / T])
    held = c.update(phase0, t, jnp.array([False, False]), jnp.array([False, True]), dt, T)
    np.testing.assert_allclose(np.asarray(Clock.phase(held, t + dt, T)),
                               np.asarray(Clock.phase(phase0, t, T)), atol=1e-6)
    # the same with the foot down: it advances by dt / T
    go = c.update(phase0, t, jnp.array([False, False]), jnp.array([True, True]), dt, T)
    np.testing.assert_allclose(np.asarray(Clock.phase(go, t + dt, T) - Clock.phase(phase0, t, T)),
                               dt / T, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Heel strikes and falls (jaxgait.simulation.foot_events / fell_over) on constructed inputs
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def statics():
    from jaxgait.params import SimParams
    from jaxgait.simulation import Simulator
    return Simulator(sim_params=SimParams(t_final=0.01)).statics


def _state(statics, **kw):
    from jaxgait.simulation import SimState
    z = jnp.zeros(())
    base = dict(qpos=jnp.zeros(9), qvel=jnp.zeros(9), act=jnp.zeros((2, 9)), l_ce=jnp.zeros((2, 9)),
                v_ce=jnp.zeros((2, 9)), anchor=jnp.zeros(4), t=z, phase0=jnp.zeros(2), ctrl=(),
                foot_on=jnp.array([True, False]), t_off=jnp.zeros(2), heel_strikes=jnp.zeros(2, jnp.int32),
                y_init=jnp.asarray(1.2), x_init=z, y_min=z, y_max=z, barrier_sum=z, tau_sq=jnp.zeros(2),
                pen_sum=jnp.zeros(3), z_strike=jnp.zeros(0), drift=jnp.zeros(2), track=jnp.zeros(0),
                alive=jnp.array(True), fallen=jnp.array(False),
                diverged=jnp.array(False), fall_time=z)
    base.update(kw)
    return SimState(**base)


def test_heel_strike_needs_a_swing_and_the_flag_has_hysteresis(statics):
    from jaxgait.simulation import foot_events
    bw, T = statics.body_weight, statics.stride_time
    ev = statics.ev
    # left foot in the air since t_off = 1.0; at t = 1.0 + 0.3 T it touches with 0.1 BW: a strike
    st = _state(statics, t=jnp.asarray(1.0 + 0.3 * T), t_off=jnp.array([0.0, 1.0]))
    on, strike, _ = foot_events(statics, st, jnp.array([bw, 0.1 * bw]))
    assert np.asarray(on).tolist() == [True, True] and np.asarray(strike).tolist() == [False, True]
    # the same touchdown only 0.1 T after lift-off is a bounce, not a heel strike
    st = _state(statics, t=jnp.asarray(1.0 + 0.1 * T), t_off=jnp.array([0.0, 1.0]))
    _, strike, _ = foot_events(statics, st, jnp.array([bw, 0.1 * bw]))
    assert not bool(strike[1])
    # hysteresis: a loaded foot stays on between off_bw and on_bw; a free foot stays off there
    mid = 0.5 * (ev.on_bw + ev.off_bw) * bw
    on, _, t_off = foot_events(statics, _state(statics, t=jnp.asarray(2.0)), jnp.array([mid, mid]))
    assert np.asarray(on).tolist() == [True, False]
    # lift-off below off_bw records t_off
    on, _, t_off = foot_events(statics, _state(statics, t=jnp.asarray(2.0)),
                               jnp.array([0.5 * ev.off_bw * bw, 0.0]))
    assert not bool(on[0]) and float(t_off[0]) == pytest.approx(2.0)


def test_fall_rules(statics):
    from jaxgait.simulation import fell_over
    st = _state(statics)
    y0 = 1.2
    ok = jnp.zeros(9)
    assert not bool(fell_over(statics, st, ok, jnp.array([0.0, y0])))
    assert bool(fell_over(statics, st, ok, jnp.array([0.0, 0.6 * y0])))              # trunk low
    assert bool(fell_over(statics, st, ok.at[2].set(statics.ev.pitch_limit + 0.01), jnp.array([0.0, y0])))
    knee_max = math.radians(statics.jl.knee[1] + statics.sp.joint_margin_deg + 1.0)
    assert bool(fell_over(statics, st, ok.at[4].set(knee_max), jnp.array([0.0, y0])))
    knee_in = math.radians(statics.jl.knee[1] + statics.sp.joint_margin_deg - 1.0)
    assert not bool(fell_over(statics, st, ok.at[4].set(knee_in), jnp.array([0.0, y0])))


def test_prestim_constants_follow_each_legs_contact_and_add_to_the_reflex():
    from jaxgait.control.prestim import PreStim
    part = PreStim(muscles=("TA", "soleus"))
    assert [p.name for p in part.params] == ["c0_stance_TA", "c0_swing_TA", "c0_stance_SOL",
                                             "c0_swing_SOL"]
    assert all((p.default, p.lo) == (0.0, 0.0) and p.hi > 0 for p in part.params)
    p = {"c0_stance_TA": jnp.asarray(0.3), "c0_swing_TA": jnp.asarray(0.1),
         "c0_stance_SOL": jnp.asarray(0.05), "c0_swing_SOL": jnp.asarray(0.0)}
    s = sensors(contact=jnp.array([True, False]))
    _, d = part.step(p, part.init(p, s, ENV), s, ENV)
    expect = np.zeros((2, 9))
    expect[0, 4], expect[1, 4], expect[0, 5] = 0.3, 0.1, 0.05      # TA = 4, SOL = 5
    np.testing.assert_allclose(np.asarray(d.u), expect, rtol=1e-6)
    assert np.all(np.asarray(d.tau) == 0.0)
    # composed with the reflex: the genome is the reflex's genes then the two constants, and
    # the drive is the reflex's plus the constants (here with the constants at 0.2 / 0.4)
    spec = ControllerSpec.from_dict({"parts": ["reflex", "prestim"], "genes": "ALL"})
    n = len(Reflex().params)
    assert spec.genome_dim == n + 2 and spec.gene_names()[n:] == ["c0_stance_TA", "c0_swing_TA"]
    g = jnp.asarray(np.concatenate([spec.default_genome()[:n], [0.2, 0.4]]), jnp.float32)
    pd = spec.param_dict(g)
    both, tb = spec.build(), tables()
    _, d_both = both.step(pd, both.init(pd, s, ENV, tb), s, ENV, tb)
    r = Reflex()
    _, d_r = r.step(pd, r.init(pd, s, ENV, tb), s, ENV, tb)
    diff = np.asarray(d_both.u - d_r.u)
    np.testing.assert_allclose(diff[:, 4], [0.2, 0.4], rtol=1e-6)
    assert np.all(np.delete(diff, 4, axis=1) == 0.0)
    for bad in ({"muscles": ["TA", "tibialis_anterior"]}, {"muscles": ["toe"]}, {"muscles": []}):
        with pytest.raises(ValueError):
            ControllerSpec.from_dict({"parts": ["reflex", "prestim"], "genes": "ALL",
                                      "options": {"prestim": bad}})


def test_prestim_layout_moves_the_shared_prestimulations_without_changing_the_excitations():
    """experiments/prestim_layout.py re-expresses a reflex genome with one pre-stimulation per
    muscle and gait state: with the constants at the shared S_0's values the composed controller's
    excitations equal the reflex's (both legs, both contact states), and --zero removes exactly
    that constant from that muscle and phase."""
    import importlib.util
    from pathlib import Path

    from jaxgait.config import build_config

    spec_file = Path(__file__).resolve().parent.parent / "experiments" / "prestim_layout.py"
    mod_spec = importlib.util.spec_from_file_location("prestim_layout", spec_file)
    layout = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(layout)

    cfg = build_config(preset="reflex-gpu")
    old = cfg.controller
    lo, hi = (np.asarray(b) for b in old.bounds_arrays())
    g = np.random.default_rng(3).uniform(lo, hi)
    vals = dict(zip(old.genes, map(float, g)))
    d, g_new = layout.relayout(cfg.to_dict(), vals)
    new = build_config(file_values=d).controller
    assert "prestim" in new.parts and not {"s0_stance", "s0_swing"} & set(new.genes)
    assert len(g_new) == new.genome_dim == old.genome_dim - 2 + 14

    def drive(spec, genome, s):
        p, part, tb = spec.param_dict(jnp.asarray(genome, jnp.float32)), spec.build(), tables()
        return np.asarray(part.step(p, part.init(p, s, ENV, tb), s, ENV, tb)[1].u)

    for contact in ([True, False], [False, True]):
        s = sensors(contact=jnp.array(contact), load=jnp.array([300.0, 0.0] if contact[0] else [0.0, 300.0]))
        u_old = drive(old, g, s)
        np.testing.assert_allclose(drive(new, g_new, s), u_old, rtol=1e-5, atol=1e-6)
        _, g_zero = layout.relayout(cfg.to_dict(), vals, zero=("c0_stance_RF",))
        diff = u_old - drive(new, g_zero, s)
        stance = int(not contact[0])                      # the leg that is loaded
        np.testing.assert_allclose(diff[stance, 6], vals["s0_stance"], rtol=1e-5)   # RF = 6
        diff[stance, 6] = 0.0
        np.testing.assert_allclose(diff, 0.0, atol=1e-6)
    with pytest.raises(ValueError, match="zero"):
        layout.relayout(cfg.to_dict(), vals, zero=("c0_stance_HFL",))


def test_landing_position_is_the_ankle_ahead_of_the_hip_of_the_body_in_leg_lengths():
    """ankle_ahead equals (ankle x - hip x) / (thigh + shank) of the body's own forward
    kinematics (body.leg_points) over postures of gait; the two segments differ by 0.2 % in
    length ([W09] 0.245 H and 0.246 H), which bounds the difference."""
    from jaxgait import body
    from jaxgait.control.landing import ankle_ahead
    g = body.geometry()
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.zeros(9)
        q[2] = rng.uniform(-0.3, 0.3)                       # trunk pitch
        q[[3, 6]] = rng.uniform(-0.4, 0.6, 2)               # hips
        q[[4, 7]] = rng.uniform(0.0, 1.2, 2)                # knees
        q[[5, 8]] = rng.uniform(-0.3, 0.3, 2)               # ankles
        pts = body.leg_points(g, jnp.asarray(q), 1.0)
        fk = (np.asarray(pts["ankle"])[:, 0] - np.asarray(pts["hip"])[:, 0]) / (g.l_thigh + g.l_shank)
        s = sensors(theta=jnp.asarray(q[3:].reshape(2, 3)), pitch=jnp.asarray(q[2]))
        np.testing.assert_allclose(np.asarray(ankle_ahead(s)), fk, atol=2e-3)
        assert np.max(np.abs(fk)) > 0.05                    # the postures do move the ankle


def test_landing_state_latches_from_the_threshold_until_touchdown_and_adds_its_constants():
    from jaxgait.control.landing import Landing
    part = Landing(muscles=("HAM", "vasti"))
    assert [p.name for p in part.params] == ["land_pos", "c0_land_HAM", "c0_land_VAS"]
    assert all(p.default == 0.0 and p.lo < 0.0 < p.hi for p in part.params)
    p = {"land_pos": jnp.asarray(0.1), "c0_land_HAM": jnp.asarray(0.2), "c0_land_VAS": jnp.asarray(-0.05)}

    def at(hip, contact):        # both legs at the same hip angle, knee straight, no pitch
        th = jnp.zeros((2, 3)).at[:, 0].set(jnp.asarray(hip))
        return sensors(theta=th, pitch=jnp.asarray(0.0), contact=jnp.asarray(contact))

    # right leg: swing below (x = sin 0.05), past (sin 0.3), back below, touchdown, swing below;
    # left leg loaded throughout
    hips = ([0.05, 0.05], [0.3, 0.3], [0.05, 0.05], [0.05, 0.05], [0.05, 0.05])
    contacts = ([False, True], [False, True], [False, True], [True, True], [False, True])
    expect = [False, True, True, False, False]
    s0 = at(hips[0], contacts[0])
    state = part.init(p, s0, ENV)
    seen = []
    for hip, c in zip(hips, contacts):
        state, d = part.step(p, state, at(hip, c), ENV)
        u = np.asarray(d.u)
        seen.append(bool(np.asarray(state)[0]))
        assert not bool(np.asarray(state)[1])                         # a loaded leg never lands
        want = np.zeros((2, 9))
        if seen[-1]:
            want[0, 7], want[0, 3] = 0.2, -0.05                       # HAM = 7, VAS = 3
        np.testing.assert_allclose(u, want, atol=1e-7)
        assert np.all(np.asarray(d.tau) == 0.0)
    assert seen == expect
    # an unloaded leg already past the threshold starts in the state (SCONE's first update)
    assert np.asarray(part.init(p, at([0.3, 0.3], [False, True]), ENV)).tolist() == [True, False]
    # at the defaults the part adds nothing to the reflex
    spec = ControllerSpec.from_dict({"parts": ["reflex", "landing"], "genes": "ALL"})
    pd = spec.param_dict(jnp.asarray(spec.default_genome(), jnp.float32))
    s, tb = at([0.5, 0.05], [False, True]), tables()
    both, r = spec.build(), Reflex()
    _, d_both = both.step(pd, both.init(pd, s, ENV, tb), s, ENV, tb)
    _, d_r = r.step(pd, r.init(pd, s, ENV, tb), s, ENV, tb)
    assert np.array_equal(np.asarray(d_both.u), np.asarray(d_r.u))
    with pytest.raises(ValueError):
        Landing(muscles=("HAM", "hamstrings"))
