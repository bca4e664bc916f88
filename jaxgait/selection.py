"""The run's result chosen on a longer horizon than the search's (an extension, not in [KJ]).

The search ranks a genome by its cost over one horizon t_f (5 s by default). A gait that walks
t_f may fall soon after it, and which one does is decided by float32 round-off: the rollout is
chaotic (docs/results.md §0.5). So ``train`` keeps an archive of the best individual of every
generation, (x_g, C_g) for g = 1..G, and at the end, with ``select_seconds`` = T_sel > 0:

    candidates  K = the ``select_candidates`` archive entries of lowest C_g (finite, distinct),
                and the search's start genome x_0 (generation 0; a stage of a staged search
                starts from the result of the one before, and must not end worse than it:
                CMA-ES never evaluates its centre x_0 itself, and the GA's archive holds x_0
                only where it was its generation's best)
    choice      k* = argmin_{k ∈ W} C_T(x_k) when W ≠ ∅, else argmin_k C_T(x_k); C_T the same
                cost (:mod:`jaxgait.cost`, robust over the config's samples) of one rollout over
                T_sel instead of t_f, W the candidates whose nominal rollout walks the T_sel (with a
                finite C_T)

A walker comes first because a robust C_T (the worst or the mean over perturbed starts or
round-off replicas) can rank a candidate that falls nominally below one that walks nominally
and falls from a perturbed start only: both costs are then those of falls (docs/results.md
§0.49, where a stage with a +10 % start in its cost would otherwise have ended on a genome that
falls at 5.4 s, its start walking). None of the 78 selections recorded in the committed results
and the draws of §0.46–§0.48 had a fallen choice beside a walker, so the rule changes none of them.

With ``robustness`` on (a second round, [not in paper]): among the candidates that walk the
T_sel (W, at least two), the choice is instead

    k* = the k ∈ W that walks the most of the seven runs j of the robustness test of issue 10 §5
         (params.ROBUSTNESS_TEST: the nominal start, initial speed ± 10 %, initial pitch
         ± 0.05 rad, a ± 50 N push at 5 s; one rollout each over T_sel), ties to the lower C_T

so the first round's choice stands unless another walker walks more of the seven. The result's
robustness is then measured on runs that chose it (in sample); round-off replicas of the test
(``evaluate --replicas``) and other perturbation sizes stay held out. It adds |W| · 7 · T_sel
simulated seconds.

All candidates are simulated in one batch (:meth:`Simulator.evaluate`, with the early exit).
This is model selection on a held-out horizon, as in SCONE's practice of re-evaluating the best
of several optimisations before reporting one; it adds K · T_sel simulated seconds to the
search's λ · G · t_f, times R + 1 with R > 1 robust samples (a nominal rollout for the fall
times, then the robust cost); the default run's stage 3: 13 × 30 s against 32 × 12 × 20 s (5 %).

Shapes: D genes, G generations, K candidates.
"""
from __future__ import annotations

import numpy as np


def archive_append(archive: dict, population, fitness, generation: int) -> dict:
    """The archive with the best of one told generation appended.

    archive: {"x": list of (D,), "f": list of float, "generation": list of int};
    population (P, D), fitness (P,) as the optimiser's state holds them after ``tell``
    (+inf for invalid or non-finite). A generation with no finite fitness adds nothing.
    """
    f = np.asarray(fitness, np.float64)
    if not np.isfinite(f).any():
        return archive
    i = int(np.nanargmin(np.where(np.isfinite(f), f, np.inf)))
    return {"x": archive["x"] + [np.asarray(population, np.float64)[i].tolist()],
            "f": archive["f"] + [float(f[i])],
            "generation": archive["generation"] + [int(generation)]}


def empty_archive() -> dict:
    return {"x": [], "f": [], "generation": []}


def candidates(archive: dict, k: int, extra=(), start=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The k archive entries of lowest search cost, distinct genomes only, best first:
    (X (≤k(+1), D), C, generation). ``extra``: (x, f, generation) triples offered too (the
    search's best-ever individual, which is in the archive unless a checkpoint predates it).
    ``start`` (D,): the start genome, appended last unless it is one of them: with its search
    cost and generation where the archive holds it (the GA's first generation may), else
    search cost +inf and generation 0."""
    xs = [np.asarray(x, np.float64) for x in archive["x"]] + [np.asarray(e[0], np.float64) for e in extra]
    fs = list(archive["f"]) + [float(e[1]) for e in extra]
    gs = list(archive["generation"]) + [int(e[2]) for e in extra]
    chosen: list[int] = []
    for i in np.argsort(np.asarray(fs, np.float64), kind="stable"):
        if len(chosen) == k:
            break
        if not np.isfinite(fs[i]) or any(np.array_equal(xs[i], xs[j]) for j in chosen):
            continue
        chosen.append(int(i))
    X = [xs[i] for i in chosen]
    F, G = [fs[i] for i in chosen], [gs[i] for i in chosen]
    x0 = None if start is None else np.asarray(start, np.float64)
    if x0 is not None and not any(np.array_equal(x0, x) for x in X):
        seen = [i for i in range(len(xs)) if np.isfinite(fs[i]) and np.array_equal(xs[i], x0)]
        i0 = min(seen, key=fs.__getitem__, default=None)     # evaluated by the search after all
        X.append(x0)
        F.append(np.inf if i0 is None else fs[i0])
        G.append(0 if i0 is None else gs[i0])
    if not X:
        return np.zeros((0, 0)), np.zeros(0), np.zeros(0, int)
    return np.stack(X), np.asarray(F, np.float64), np.asarray(G, int)


def validate(sim, X: np.ndarray) -> dict:
    """Costs C_T (K,) over ``sim``'s horizon (:meth:`Simulator.cost`: robust over its samples,
    with the early exit) and the nominal rollouts' fall times (K,) (T_sel where none) of the
    candidates X (K, D), in one batch each."""
    import jax
    import jax.numpy as jnp

    from .cost import cost
    from .sharding import split_rows
    from .simulation import fall_outcome
    s, k = split_rows(jnp.asarray(X, jnp.float32))    # the candidates over the devices
    out = jax.tree_util.tree_map(lambda a: a[:k], sim.evaluate(s))
    if sim.cost_is_one_rollout:                       # the cost is this rollout's
        c = np.asarray(cost(out, sim.l_dist, sim.cost_params), np.float64)
    else:
        c = np.asarray(sim.cost(s), np.float64)[:k]
    fallen, t = fall_outcome(out, sim.t_final)
    return {"cost": c, "fall_time_s": t, "fallen": fallen}


def choose(search_cost, generation, validation: dict, seconds: float) -> tuple[int, dict]:
    """(k*, the record written to result.json["selection"]): the candidate of lowest C_T among
    those that walk the T_sel (all of them when none does), ties to the better search cost
    (candidates come best first)."""
    c = np.asarray(validation["cost"], np.float64)
    pool = np.isfinite(c)
    walks = pool & ~np.asarray(validation["fallen"], bool)
    k = int(np.argmin(np.where(walks if walks.any() else pool, c, np.inf)))
    rows = [{"generation": int(g), "search_cost": float(f) if np.isfinite(f) else None,
             "cost": float(ci),
             "fall_time_s": float(t), "fallen": bool(fl)}
            for g, f, ci, t, fl in zip(generation, search_cost, c, validation["fall_time_s"],
                                       validation["fallen"])]
    return k, {"seconds": float(seconds), "candidates": rows, "chosen": k}


def validate_robust(sim, X: np.ndarray) -> dict:
    """The robustness test's outcome of candidates X (W, D) under ``sim`` (a simulator with the
    robust samples of params.ROBUSTNESS_TEST): {"cost": (W,) the mean cost over the samples, and per
    sample "fall_time_s", "fallen" (W, K)} (:meth:`Simulator.sample_outcomes`, its replica axis
    of 1 dropped)."""
    import jax.numpy as jnp

    from .sharding import split_rows
    s, w = split_rows(jnp.asarray(X, jnp.float32))    # the walkers over the devices
    o = {key: v[:w].reshape(w, -1) for key, v in sim.sample_outcomes(s).items()}
    return {"cost": o["cost"].mean(axis=1), "fall_time_s": o["fall_time_s"], "fallen": o["fallen"]}


def walkers(info: dict) -> list[int]:
    """The indices of the candidates of a :func:`choose` record that walked the selection's horizon."""
    return [i for i, r in enumerate(info["candidates"]) if not r["fallen"]]


def choose_robust(k: int, info: dict, idx: list[int], robust: dict, samples: list[str]) -> tuple[int, dict]:
    """(k*, the record with a "robustness" entry): the candidate of ``idx`` (the walkers) that
    walks the most of the robustness test's runs (:func:`validate_robust`), ties to the lower
    cost of the first round (:func:`choose`'s C_T), then to the first; ``k`` is the first
    round's choice, kept in the record as "chosen_by_cost"."""
    n = (~np.asarray(robust["fallen"], bool)).sum(axis=1)
    c1 = np.asarray([info["candidates"][i]["cost"] for i in idx], np.float64)
    j = int(np.lexsort((np.arange(len(idx)), np.where(np.isfinite(c1), c1, np.inf), -n))[0])
    rows = [{"candidate": int(i), "walked": [name for name, f in zip(samples, fl) if not f],
             "mean_cost": float(ci),
             "fall_time_s": {name: float(t) for name, t, f in zip(samples, ft, fl) if f}}
            for i, ci, ft, fl in zip(idx, robust["cost"], robust["fall_time_s"], robust["fallen"])]
    out = dict(info, chosen=int(idx[j]), chosen_by_cost=int(k),
               robustness={"samples": list(samples), "candidates": rows, "chosen": j})
    return int(idx[j]), out
