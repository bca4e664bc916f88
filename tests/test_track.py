"""The joint-angle tracking term (CostParams.lam_track) and the EMG-timing term (lam_emg), which
share each leg's phase: it restarts at the leg's own heel strike; the rollout's integrals equal
the data error recomputed from the recorded joint angles with numpy (the data's angles
interpolated at t / T_data and 0.5 + t / T_data before the first strike, where the initial
posture is the data's and the error is 0) and the activation outside Perry's EMG bursts
recomputed from the recorded activations and data/emg_perry1992.csv; and switching them on,
with the drift term (CostParams.lam_drift, tests/test_drift.py), observes the rollout without
changing it (every other field of the summary bitwise the same)."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import body
from jaxgait import config as jconfig
from jaxgait import evaluate as jeval
from jaxgait.params import CostParams


def test_each_legs_phase_restarts_at_its_heel_strike():
    from jaxgait.simulation import _track_update

    T, dt = 1.0, 0.01
    x = np.linspace(0.0, 1.0, 11)
    ref = np.zeros((11, 9), np.float32)
    ref[:, 0] = np.sin(2 * np.pi * x)                 # a periodic hip reference; knee, ankle 0
    r = lambda ph: np.interp(ph, x, ref[:, 0])
    St = type("St", (), {"costp": CostParams(lam_track=1.0, track_weights=(2.0, 0.0, 0.0)),
                         "stride_time": T, "dt": dt})   # the Statics fields _track_update reads

    class S:                                           # the SimState fields it reads
        pass
    s = S()
    tables = type("Tb", (), {"ref": jnp.asarray(ref)})()
    thetas = jnp.zeros((2, 3), jnp.float32).at[:, 0].set(0.1)

    def update(t, track, strike):
        s.t, s.track = jnp.asarray(t, jnp.float32), jnp.asarray(track, jnp.float32)
        return np.asarray(_track_update(St, s, jnp.asarray(strike), thetas, tables)["track"])

    out = update(0.30, [0.0, -0.5, 0.0, 0.0], [False, True])
    # phases 0.3 (right) and 0.8 (left), weight 2 on the hip; then the left leg struck at t + dt;
    # the EMG term is off, so its integral stays 0
    want = dt * 2.0 * ((0.1 - r(0.3)) ** 2 + (0.1 - r(0.8)) ** 2)
    np.testing.assert_allclose(out, [0.0, 0.31, want, 0.0], rtol=1e-5)
    out2 = update(0.31, out, [False, False])
    # the left leg's phase is 0 again, the right one's 0.31
    np.testing.assert_allclose(out2[2] - out[2], dt * 2.0 * ((0.1 - r(0.31)) ** 2 + (0.1 - r(0.0)) ** 2),
                               rtol=1e-4)
    # a leg that has not struck for more than T_data is held at the cycle's end (the data's
    # heel-strike posture), not wrapped into the next cycle (phase 1.7 would read r(0.7))
    out3 = update(1.7, [0.0, 1.7, 0.0, 0.0], [False, False])
    np.testing.assert_allclose(out3[2], dt * 2.0 * ((0.1 - r(1.0)) ** 2 + (0.1 - r(0.0)) ** 2), rtol=1e-5)


def test_emg_term_weighs_each_legs_activation_by_the_off_mask_at_its_own_phase():
    from jaxgait.simulation import _track_update

    T, dt = 1.0, 0.01
    off = np.ones((101, 9), np.float32)
    off[:61, 0] = 0.0                       # muscle 0 on over 0..60 % (off from 61 %)
    off[:, 1] = 0.0                         # muscle 1 on all cycle; muscles 2..8 never on
    act = np.full((2, 9), 0.2, np.float32)
    act[:, 0] = (0.5, 0.9)
    St = type("St", (), {"costp": CostParams(lam_emg=1.0), "stride_time": T, "dt": dt})
    s = type("S", (), {})()
    tables = type("Tb", (), {"emg_off": jnp.asarray(off)})()
    s.act = jnp.asarray(act)

    def update(t, track, strike):
        s.t, s.track = jnp.asarray(t, jnp.float32), jnp.asarray(track, jnp.float32)
        return np.asarray(_track_update(St, s, jnp.asarray(strike), jnp.zeros((2, 3)), tables)["track"])

    # right leg at 30 % (muscle 0 on), left leg at 80 % (muscle 0 off): 7 silent-phase muscles
    # per leg at 0.2, plus the left leg's muscle 0 at 0.9; the tracking integral stays 0
    out = update(0.30, [0.0, -0.5, 0.0, 0.0], [True, False])
    np.testing.assert_allclose(out, [0.31, -0.5, 0.0, dt * (2 * 7 * 0.2 + 0.9) / 18], rtol=1e-5)
    # between grid points the mask is interpolated: at 60.5 % (right) muscle 0 is half off;
    # the left leg, struck at 0.3 s, is at 30.5 % (on)
    out = update(0.605, [0.0, 0.3, 0.0, 0.0], [False, False])
    np.testing.assert_allclose(out[3], dt * (2 * 7 * 0.2 + 0.5 * 0.5) / 18, rtol=1e-4)
    # a leg held at the cycle's end (phase clipped to 1 = 100 %) reads the mask at heel strike
    out = update(1.7, [0.0, 0.3, 0.0, 0.0], [False, False])
    np.testing.assert_allclose(out[3], dt * (2 * 7 * 0.2) / 18, rtol=1e-5)


def test_track_term_integrates_the_data_error_and_observes_the_rollout():
    # the paper's quick preset (the bookkeeping is the simulator's, whatever the controller, and
    # this one compiles fast); 0.1 s, every step recorded, no heel strike yet
    base = jconfig.build_config(preset="quick", overrides={"t_final": 0.1, "sim": {"decimation": 1}})
    w = (1.0, 2.0, 3.0)
    sims = [jeval.build_simulator(dataclasses.replace(base, cost=dataclasses.replace(
        base.cost, lam_track=lam, track_weights=w, lam_drift=lam, lam_emg=lam, lam_emg_burst=lam,
        lam_emg_agree=lam)))
        for lam in (0.0, 1.0)]
    g = jnp.asarray(base.default_genome(), jnp.float32)[None]
    a, b = (s.evaluate(g, record=True) for s in sims)
    for f in dataclasses.fields(a):
        if f.name in ("trajectory", "track_sq", "drift", "emg_off", "emg_burst", "emg_disagree"):
            continue
        np.testing.assert_array_equal(np.asarray(getattr(a, f.name)), np.asarray(getattr(b, f.name)), f.name)
    assert float(a.track_sq[0]) == 0.0 == float(a.emg_off[0]) == float(a.emg_burst[0]) == float(a.emg_disagree[0])
    assert int(np.asarray(b.heel_strikes).sum()) == 0
    tr = b.trajectory
    t = np.asarray(tr["time"][0], np.float64)                  # t_1 .. t_N (states after each step)
    q = np.asarray(tr["qpos"][0], np.float64)
    gait = sims[1].gait
    T = float(gait.stride_time)
    x = np.asarray(gait.pct, np.float64) / 100.0
    err = np.zeros(len(t))
    for leg, (dofs, phi0) in enumerate(zip(body.LEG_DOFS, (0.0, 0.5))):
        ph = np.clip(t / T + phi0, 0.0, 1.0)
        for j in range(3):
            ref = np.interp(ph, x, np.asarray(gait.angles[:, j], np.float64))
            err += w[j] * (q[:, dofs[j]] - ref) ** 2
    dt = base.sim.dt
    # the rectangle rule over each step's start: the first step's error is 0 (the data's posture)
    want = dt * err[:-1].sum() / t[-1]
    assert want > 0
    # (to float32 round-off: the error at each step's end instead differs by 6e-3 here)
    np.testing.assert_allclose(float(b.track_sq[0]), want, rtol=1e-4)
    np.testing.assert_allclose(float(sims[1].cost_params.lam_track), 1.0)
    # the EMG term: activations at each step's start (the initial state's, then the recorded
    # ones) weighed by 1 - Perry's on/off mask at each leg's phase, linearly interpolated
    from jaxgait.gaitdata import load_emg_timing
    from jaxgait.simulation import initial_state

    sim = sims[1]
    s0 = initial_state(sim.statics, sim.spec.param_dict(g[0]), sim.tables, sim._q0, sim._qd0,
                       jnp.asarray(gait.speed, jnp.float32))
    act = np.concatenate([np.asarray(s0.act, np.float64)[None], np.asarray(tr["act"][0], np.float64)[:-1]])
    t0 = np.concatenate([[0.0], t[:-1]])
    timing = load_emg_timing()
    grid = np.arange(101.0)
    total, ratios, hits = 0.0, [], []
    B = sim.cost_params.emg_agree_bins
    centres = 100.0 * (np.arange(B) + 0.5) / B
    for leg, phi0 in enumerate((0.0, 0.5)):
        pct = 100.0 * np.clip(t0 / T + phi0, 0.0, 1.0)
        # each step's phase bin (a phase on a bin's edge, as the left leg's first, counts in
        # the bin it starts)
        k = np.minimum(np.floor(pct / 100.0 * B + 1e-3).astype(int), B - 1)
        reached = np.unique(k)
        for m, name in enumerate(timing):
            on = np.zeros(101)
            for lo, hi in timing[name]:
                on[(grid >= lo) & (grid <= hi)] = 1.0
            off = 1.0 - np.interp(pct, grid, on)
            total += np.sum(off * act[:, leg, m])
            # the burst contrast: mean activation outside / inside the bursts (a window not
            # reached in these 0.1 s counts 1e-9 s, so it adds 0 to its side)
            o = dt * np.sum(off * act[:, leg, m]) / max(dt * off.sum(), 1e-9)
            i = dt * np.sum((1 - off) * act[:, leg, m]) / max(t[-1] - dt * off.sum(), 1e-9)
            ratios.append(o / (o + i + sim.cost_params.emg_burst_eps))
            # the agreement term: the mean activation in each phase bin reached, a sigmoid
            # about a fifth of its peak, against the mask at the bin's centre
            p = np.array([act[k == b, leg, m].mean() for b in reached])
            s = 1.0 / (1.0 + np.exp(-(p - 0.2 * p.max()) / (sim.cost_params.emg_agree_width * p.max())))
            o_b = np.zeros(B)
            for lo, hi in timing[name]:
                o_b[(centres >= lo) & (centres <= hi)] = 1.0
            o_b = o_b[reached]
            hits.append(np.mean(o_b * s + (1 - o_b) * (1 - s)))
    want_emg = dt * total / 18 / t[-1]
    assert want_emg > 0
    np.testing.assert_allclose(float(b.emg_off[0]), want_emg, rtol=1e-4)
    # 0.1 s in, each leg has seen some muscles' windows from one side only (ratio 0 or ~1)
    # and others from both
    assert 0.05 < float(np.mean(ratios)) < 0.95 and min(ratios) < 0.01 and max(ratios) > 0.99
    np.testing.assert_allclose(float(b.emg_burst[0]), np.mean(ratios), rtol=1e-4)
    assert 0.05 < 1.0 - np.mean(hits) < 0.95
    np.testing.assert_allclose(float(b.emg_disagree[0]), 1.0 - np.mean(hits), rtol=1e-4)


def test_track_weights_from_toml_and_bad_settings_refused():
    cfg = jconfig.build_config(overrides={"cost": {"lam_track": 5, "track_weights": [0, 0, 1]}})
    assert cfg.cost.lam_track == 5.0 and cfg.cost.track_weights == (0.0, 0.0, 1.0)
    assert jconfig.TrainConfig.from_dict(cfg.to_dict()).cost == cfg.cost
    assert jconfig.build_config(overrides={"cost": {"lam_emg": 2}}).cost.lam_emg == 2.0
    assert jconfig.build_config(overrides={"cost": {"lam_emg_burst": 3}}).cost.lam_emg_burst == 3.0
    c = jconfig.build_config(overrides={"cost": {"lam_emg_agree": 4, "emg_agree_bins": 20}}).cost
    assert c.lam_emg_agree == 4.0 and c.emg_agree_bins == 20
    for table, needle in (({"lam_track": -1.0}, "lam_track"), ({"lam_emg": -1.0}, "lam_emg"),
                          ({"lam_emg_burst": -1.0}, "lam_emg_burst"),
                          ({"emg_burst_eps": 0.0}, "emg_burst_eps"),
                          ({"lam_emg_agree": -1.0}, "lam_emg_agree"),
                          ({"emg_agree_bins": 1}, "emg_agree_bins"),
                          ({"emg_agree_bins": 2.5}, "emg_agree_bins"),
                          ({"emg_agree_width": 0.0}, "emg_agree_width"),
                          ({"track_weights": [1.0, 2.0]}, "track_weights"),
                          ({"track_weights": [1.0, -1.0, 0.0]}, "track_weights"),
                          ({"track_weights": "ankle"}, "track_weights")):
        with pytest.raises(jconfig.ConfigError, match=needle):
            jconfig.build_config(overrides={"cost": table})


def test_emg_burst_contrast_is_0_in_bursts_half_when_flat_and_free_of_scale():
    """A muscle active only inside its burst scores 0 (two of them here, at two levels), one
    flat all cycle 1/2, one active only outside its burst ~1, a silent one 0; multiplying every
    activation by 4 changes the mean only through ε; each leg's windows are read at its own
    phase (the left leg half a cycle on)."""
    from jaxgait.simulation import _track_update, emg_burst_contrast

    T, dt = 1.0, 0.01
    off = np.ones((101, 9), np.float32)
    off[:51, :] = 0.0                         # every muscle's burst: 0..50 % of the cycle
    cp = CostParams(lam_emg_burst=1.0)
    St = type("St", (), {"costp": cp, "stride_time": T, "dt": dt})
    tables = type("Tb", (), {"emg_off": jnp.asarray(off)})()

    def rollout(scale):
        s = type("S", (), {})()
        s.track = jnp.zeros(58, jnp.float32).at[1].set(-0.5 * T)
        for k in range(100):                  # one cycle of the right leg, t = 0 .. 0.99 s
            s.t = jnp.asarray(k * dt, jnp.float32)
            act = np.zeros((2, 9), np.float32)
            for leg, ph in enumerate(((k * dt) % 1.0, (k * dt + 0.5) % 1.0)):
                inside = ph <= 0.505
                act[leg, 0] = 0.5 if inside else 0.0     # in its burst only
                act[leg, 1] = 0.3                        # flat
                act[leg, 2] = 0.0 if inside else 0.2     # outside its burst only
                act[leg, 3] = 0.1 if inside else 0.0     # in its burst only, at another level
            s.act = jnp.asarray(scale * act)
            strike = jnp.asarray([False, k == 49])          # the left leg strikes at 0.5 s
            s.track = _track_update(St, s, strike, jnp.zeros((2, 3)), tables)["track"]
        return s.track

    per = []
    for scale in (1.0, 4.0):
        tr = rollout(scale)
        # the right leg spent 51 of its 100 steps in the burst window, the left leg likewise
        np.testing.assert_allclose(np.asarray(tr[4 + 36:4 + 54]).reshape(2, 9)[:, 0], 0.49, atol=0.011)
        o = np.asarray(tr[4:22]).reshape(2, 9) / np.asarray(tr[40:58]).reshape(2, 9)
        per.append(o)
        c = float(emg_burst_contrast(tr[4:], jnp.asarray(1.0, jnp.float32), cp.emg_burst_eps))
        eps = cp.emg_burst_eps
        want = 2 * (0.0 + 0.3 * scale / (0.6 * scale + eps) + 0.2 * scale / (0.2 * scale + eps)) / 18
        np.testing.assert_allclose(c, want, rtol=2e-3)
    assert abs(2 * (0.5 + 1.0) / 18 - want) < 1e-3    # the flat muscle 1/2, the off-only one ~1
    np.testing.assert_allclose(per[1], 4.0 * per[0], rtol=1e-5)


def test_emg_agreement_term_tends_to_the_agreement_score_and_is_free_of_scale():
    """Over one cycle of both legs (the left half a cycle on), the term's soft agreement with a
    narrow sigmoid is the score of jaxgait.activations.agreement_scores on the same activations
    sampled finely (to the bins' resolution), whatever the activations' scale; a wide sigmoid
    moves it off that score; activations that follow Perry's bursts at each leg's own phase
    score ~1, and would not if a leg were binned at the other leg's phase."""
    from jaxgait.activations import agreement_scores
    from jaxgait.gaitdata import emg_on_mask, load_emg_timing
    from jaxgait.simulation import _track_update, emg_disagreement, emg_on_bins

    T, dt, B = 1.0, 0.001, 100
    cp = CostParams(lam_emg_agree=1.0, emg_agree_bins=B)
    St = type("St", (), {"costp": cp, "stride_time": T, "dt": dt})
    rng = np.random.default_rng(3)
    centre, width, level = rng.uniform(0, 1, (3, 9)), rng.uniform(0.05, 0.2, 9), rng.uniform(0.02, 0.3, 9)
    timing = load_emg_timing()

    def bursts(ph):                                   # (9,) a smooth burst per muscle, on a floor
        d = np.abs((ph - centre[0] + 0.5) % 1.0 - 0.5)
        return 0.01 + level * np.exp(-0.5 * (d / width) ** 2) + 0.02 * centre[1] * np.cos(2 * np.pi * (ph - centre[2]))

    def perry(ph):                                    # (9,) on in Perry's bursts, a floor elsewhere
        return 0.01 + 0.5 * emg_on_mask(timing, np.atleast_1d(100.0 * ph))[:, 0]

    def rollout(act_at, scale=1.0):
        s = type("S", (), {})()
        s.track = jnp.zeros(4 + 20 * B, jnp.float32).at[1].set(-0.5 * T)
        for k in range(1000):                         # one cycle of the right leg, t = 0 .. 0.999 s
            s.t = jnp.asarray(k * dt, jnp.float32)
            s.act = jnp.asarray(scale * np.stack([act_at((k * dt) % 1.0), act_at((k * dt + 0.5) % 1.0)]), jnp.float32)
            strike = jnp.asarray([False, k == 499])   # the left leg strikes at 0.5 s
            s.track = _track_update(St, s, strike, jnp.zeros((2, 3)), None)["track"]
        return s.track[4:]

    on = emg_on_bins(B)
    score = lambda agree, w=1e-4: 1.0 - float(emg_disagreement(agree, on, w))   # noqa: E731
    pct = np.linspace(0.0, 100.0, 2001)
    want = agreement_scores(np.stack([bursts(p / 100.0) for p in pct]), pct, timing)["mean"]
    agree = rollout(bursts)
    got = score(agree)
    assert 0.3 < want < 0.7 and abs(got - want) < 0.02, (got, want)
    np.testing.assert_allclose(score(rollout(bursts, 3.0)), got, atol=1e-5)
    assert abs(score(agree, 5.0) - got) > 0.04
    agree = rollout(perry)
    assert score(agree) > 0.98
    # the left leg's block read at the right leg's phase (its bins shifted by half a cycle)
    a, t = np.array(agree[:18 * B]).reshape(2, 9, B), np.array(agree[18 * B:]).reshape(2, B)
    a[1], t[1] = np.roll(a[1], B // 2, axis=-1), np.roll(t[1], B // 2, axis=-1)
    assert score(jnp.asarray(np.concatenate([a.ravel(), t.ravel()]))) < 0.8
