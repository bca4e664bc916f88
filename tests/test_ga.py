"""The GA (jaxgait.ga), gradient refinement (jaxgait.refine) and checkpoints (jaxgait.io).

Known objectives only (no simulator): sphere and a shifted Rosenbrock inside the bounds.
"""
from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import ga, io as jio
from jaxgait.refine import refine

CENTER = jnp.asarray([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 2.5, 4.5], jnp.float32)


def sphere(X):
    return jnp.sum((X - CENTER) ** 2, axis=1)


def rosenbrock(X):
    """Shifted, scaled Rosenbrock: minimum 0 at X = 4 (inside [0.5, 8])."""
    Y = (X - 4.0) / 2.0 + 1.0
    return jnp.sum(100.0 * (Y[:, 1:] - Y[:, :-1] ** 2) ** 2 + (1.0 - Y[:, :-1]) ** 2, axis=1)


P = ga.GAParams(population=48, elite=2)


def _state_equal(a: ga.GAState, b: ga.GAState) -> bool:
    return all(np.array_equal(x, y, equal_nan=True)
               for x, y in zip(ga.state_to_arrays(a).values(), ga.state_to_arrays(b).values()))


# ---------------------------------------------------------------------------------------------
# Optimisation
# ---------------------------------------------------------------------------------------------

def test_sphere_cost_drops():
    state, hist = ga.run(0, P, sphere, 30)
    best = np.asarray(hist["best"])
    assert best[-1] < 0.05 * best[0]
    assert float(state.best_fitness) == pytest.approx(float(sphere(state.best_x[None])[0]))
    assert np.all(np.asarray(state.best_x) >= 0.5) and np.all(np.asarray(state.best_x) <= 8.0)


def test_rosenbrock_cost_drops():
    state, hist = ga.run(1, ga.GAParams(population=96, elite=4), rosenbrock, 40)
    assert float(hist["best_ever"][-1]) < 0.2 * float(hist["best"][0])


@pytest.mark.parametrize("crossover", ["sbx", "blx"])
def test_both_crossovers_work_and_stay_in_bounds(crossover):
    p = ga.GAParams(population=32, lo=1.0, hi=(5.0,) * 9, crossover=crossover, mutation_sigma=0.3)
    state = ga.init(3, p)
    for _ in range(5):
        pop, _ = ga.ask(state, p)
        assert np.all(np.asarray(pop) >= 1.0) and np.all(np.asarray(pop) <= 5.0)
        state = ga.generation_step(state, sphere, p)
    assert np.isfinite(float(state.best_fitness))


def test_generation_step_matches_ask_tell():
    s0 = ga.init(5, P)
    a = ga.generation_step(ga.generation_step(s0, sphere, P), sphere, P)
    b = s0
    for _ in range(2):
        pop, b = ga.ask(b, P)
        b = ga.tell(b, pop, sphere(pop), P)
    # eager and jitted float arithmetic may differ in the last bit; the random draws may not
    np.testing.assert_array_equal(np.asarray(a.key), np.asarray(b.key))
    assert int(a.generation) == int(b.generation) == 2
    np.testing.assert_allclose(np.asarray(a.population), np.asarray(b.population), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(a.fitness), np.asarray(b.fitness), rtol=1e-4)


def test_init_seeds_x0_and_first_ask_returns_initial_population():
    x0 = np.asarray([4, 8, 2.57, 3, 0.69, 0.82, 6.71, 3.29, 4.67], np.float32)
    state = ga.init(0, P, x0)
    pop, _ = ga.ask(state, P)
    np.testing.assert_array_equal(np.asarray(pop), np.asarray(state.population))
    np.testing.assert_allclose(np.asarray(pop[0]), x0)
    pop = np.asarray(pop)
    assert np.all(pop >= 0.5) and np.all(pop <= 8.0)


# ---------------------------------------------------------------------------------------------
# Reproducibility and elitism
# ---------------------------------------------------------------------------------------------

def test_same_seed_bitwise_identical():
    s1, h1 = ga.run(7, P, sphere, 10)
    s2, h2 = ga.run(7, P, sphere, 10)
    for k in h1:
        assert np.array_equal(np.asarray(h1[k]), np.asarray(h2[k]))
    assert _state_equal(s1, s2)


def test_different_seed_differs():
    _, h1 = ga.run(7, P, sphere, 5)
    _, h2 = ga.run(8, P, sphere, 5)
    assert not np.array_equal(np.asarray(h1["best"]), np.asarray(h2["best"]))


def test_stepwise_loop_reproducible_and_resumable_from_host_arrays():
    """A state round-tripped through numpy (as in a checkpoint) continues bit for bit."""
    s = ga.init(11, P)
    for _ in range(3):
        s = ga.generation_step(s, sphere, P)
    restored = ga.state_from_arrays(ga.state_to_arrays(s))
    a, b = s, restored
    for _ in range(3):
        a = ga.generation_step(a, sphere, P)
        b = ga.generation_step(b, sphere, P)
    assert _state_equal(a, b)


def test_best_ever_non_increasing_and_elites_kept():
    p = ga.GAParams(population=32, elite=3, mutation_sigma=0.5, mutation_rate=0.8)
    state = ga.init(2, p)
    prev = np.inf
    for g in range(12):
        state = ga.generation_step(state, rosenbrock, p)
        cur = float(state.best_fitness)
        assert cur <= prev
        prev = cur
        if g > 0:  # elitism: the generation's best is the best ever (elites re-evaluated)
            assert float(state.gen_best) == cur


# ---------------------------------------------------------------------------------------------
# Non-finite fitness and invalid (padded) individuals
# ---------------------------------------------------------------------------------------------

def nan_half(X):
    """Sphere, but NaN/inf for every individual whose first gene is below 4 (a big region)."""
    f = sphere(X)
    f = jnp.where(X[:, 0] < 2.0, -jnp.inf, f)           # -inf would "win" if not sanitised
    return jnp.where(X[:, 0] < 4.0, jnp.nan, f)


def test_nan_fitness_never_best():
    state = ga.init(0, P)
    for _ in range(8):
        pop, state = ga.ask(state, P)
        f = nan_half(pop)
        state = ga.tell(state, pop, f, P)
        assert np.isfinite(float(state.best_fitness))
        assert float(state.best_x[0]) >= 4.0
        assert np.isfinite(float(state.gen_mean))
    # elites come from finite individuals only
    pop, _ = ga.ask(state, P)
    assert np.all(np.isfinite(np.asarray(nan_half(pop[: P.elite]))))


def test_all_nan_generation_keeps_previous_best():
    state = ga.generation_step(ga.init(0, P), sphere, P)
    best = float(state.best_fitness)
    pop, state = ga.ask(state, P)
    state = ga.tell(state, pop, jnp.full((P.population,), jnp.nan), P)
    assert float(state.best_fitness) == best
    assert np.isnan(float(state.gen_best)) and np.isnan(float(state.gen_mean))


def test_invalid_individuals_never_selected():
    """Padded rows (valid=False) have the best raw fitness, yet never win anything."""
    p = ga.GAParams(population=16, elite=2, tournament=4)
    n_pad = 5
    valid = jnp.arange(16) < 16 - n_pad
    marker = 7.77

    def fit(X):   # the padded rows are exactly `marker` and score -1e9 (better than anyone)
        return jnp.where(valid, sphere(X), -1e9)

    state = ga.init(4, p)
    for _ in range(6):
        pop, state = ga.ask(state, p)
        pop = jnp.where(valid[:, None], pop, marker)        # padding content
        state = ga.tell(state, pop, fit(pop), p, valid=valid)
        assert float(state.best_fitness) > -1e9
        assert not np.allclose(np.asarray(state.best_x), marker)
        nxt, _ = ga.ask(state, p)
        # no child/elite is a copy of a padded row (marker value in every gene)
        assert not np.any(np.all(np.isclose(np.asarray(nxt), marker), axis=1))
        # the statistics ignore padding
        assert float(state.gen_mean) == pytest.approx(float(jnp.mean(sphere(pop)[valid])), rel=1e-5)


def test_generation_step_accepts_valid_mask():
    valid = jnp.arange(P.population) < P.population - 3
    state = ga.init(0, P)
    for _ in range(3):
        state = ga.generation_step(state, sphere, P, valid)
    assert not bool(np.any(np.asarray(state.valid)[-3:]))


def test_params_validation():
    with pytest.raises(ValueError, match="population"):
        ga.GAParams(population=1)
    with pytest.raises(ValueError, match="inverted"):
        ga.GAParams(population=4, lo=(0.5,) * 8 + (9.0,))
    with pytest.raises(ValueError, match="elite"):
        ga.GAParams(population=4, elite=4)


# ---------------------------------------------------------------------------------------------
# Checkpoints and atomic writes
# ---------------------------------------------------------------------------------------------

def _ckpt_of(state):
    return {f"ga_{k}": v for k, v in ga.state_to_arrays(state).items()}


def test_checkpoint_round_trip(tmp_path):
    state = ga.generation_step(ga.init(9, P), sphere, P)
    path = tmp_path / "checkpoint.npz"
    jio.save_checkpoint(path, _ckpt_of(state), {"generation": 1, "config": {"population": 48}})
    ck = jio.load_checkpoint(path)
    assert ck.meta["generation"] == 1 and ck.meta["config"] == {"population": 48}
    restored = ga.state_from_arrays({k[3:]: v for k, v in ck.arrays.items()})
    assert _state_equal(state, restored)
    assert restored.key.dtype == state.key.dtype and restored.generation.dtype == state.generation.dtype
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.npz"]   # no temp files left


def test_truncated_or_corrupt_checkpoint_raises_clear_error(tmp_path):
    path = tmp_path / "checkpoint.npz"
    jio.save_checkpoint(path, {"x": np.arange(1000.0)}, {"a": 1})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(jio.CheckpointError, match="checkpoint"):
        jio.load_checkpoint(path)
    path.write_bytes(b"not a zip file at all")
    with pytest.raises(jio.CheckpointError, match="corrupt"):
        jio.load_checkpoint(path)
    with pytest.raises(jio.CheckpointError, match="no checkpoint"):
        jio.load_checkpoint(tmp_path / "missing.npz")


def test_interrupted_checkpoint_write_keeps_previous(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.npz"
    jio.save_checkpoint(path, {"g": np.asarray(1)}, {"generation": 1})

    def boom(src, dst):   # the temp file is fully written, then the process "dies"
        assert os.path.getsize(src) > 0
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(jio.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        jio.save_checkpoint(path, {"g": np.asarray(2)}, {"generation": 2})
    monkeypatch.undo()
    ck = jio.load_checkpoint(path)
    assert ck.meta["generation"] == 1 and int(ck.arrays["g"]) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.npz"]


def test_interrupted_write_midway_keeps_previous(tmp_path, monkeypatch):
    """A failure while the temp file is half written leaves the old file intact."""
    path = tmp_path / "result.json"
    jio.atomic_write_json(path, {"v": 1})
    real_fsync = jio.os.fsync

    def bad_fsync(fd):
        raise OSError("disk full")

    monkeypatch.setattr(jio.os, "fsync", bad_fsync)
    with pytest.raises(OSError):
        jio.atomic_write_json(path, {"v": 2})
    monkeypatch.setattr(jio.os, "fsync", real_fsync)
    assert jio.read_json(path) == {"v": 1}


def test_json_strict_and_versions(tmp_path):
    p = tmp_path / "x.json"
    jio.atomic_write_json(p, {"a": np.float32(1.5), "b": float("nan"), "c": np.arange(3)})
    assert jio.read_json(p) == {"a": 1.5, "b": None, "c": [0, 1, 2]}
    v = jio.versions()
    for k in ("python", "jax", "jaxlib", "mujoco", "mujoco-mjx", "optax", "numpy", "jaxgait"):
        assert k in v
    assert v["jax"] and v["numpy"]


# ---------------------------------------------------------------------------------------------
# Gradient refinement
# ---------------------------------------------------------------------------------------------

def test_refine_reduces_quadratic_and_respects_bounds():
    target = jnp.asarray([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 9.5, 0.1])   # last two outside

    def q(s):
        return jnp.sum((s - target) ** 2)

    s0 = np.full(9, 4.0, np.float32)
    r = refine(q, s0, 0.5, 8.0, steps=300, lr=0.1, clip=5.0)
    assert r.cost_after < 0.05 * r.cost_before
    assert np.all(r.s_best >= 0.5) and np.all(r.s_best <= 8.0)
    np.testing.assert_allclose(r.s_best[-2:], [8.0, 0.5], atol=1e-3)
    assert len(r.history) == 301 and r.history[0] == pytest.approx(r.cost_before)


def test_refine_keeps_start_when_it_is_best():
    def q(s):   # minimum exactly at the start; a large lr overshoots
        return jnp.sum((s - 3.0) ** 2)

    r = refine(q, np.full(9, 3.0), 0.5, 8.0, steps=5, lr=1.0)
    assert r.cost_after == r.cost_before == 0.0
    np.testing.assert_array_equal(r.s_best, np.full(9, 3.0, np.float32))
