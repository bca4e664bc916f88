"""jaxgait.selection's bookkeeping: the archive keeps each generation's argmin, and the
candidates are the k lowest finite search costs among distinct genomes, best first."""
import numpy as np

from jaxgait import selection


def test_archive_appends_the_generations_argmin_and_skips_a_generation_with_nothing_finite():
    a = selection.empty_archive()
    pop = np.arange(12.0).reshape(4, 3)
    a = selection.archive_append(a, pop, [3.0, np.inf, 1.5, np.nan], 1)
    assert a["x"] == [[6.0, 7.0, 8.0]] and a["f"] == [1.5] and a["generation"] == [1]
    a = selection.archive_append(a, pop, [np.inf, np.nan, np.inf, np.inf], 2)
    assert a["generation"] == [1]


def test_candidates_are_the_k_best_distinct_finite_genomes_best_first():
    a = {"x": [[0.0], [1.0], [2.0], [1.0], [3.0]], "f": [5.0, 1.0, np.inf, 1.0, 2.0],
         "generation": [1, 2, 3, 4, 5]}
    X, f, g = selection.candidates(a, 3, extra=[([9.0], 0.5, 6)])
    np.testing.assert_array_equal(X[:, 0], [9.0, 1.0, 3.0])       # the duplicate [1.0] once
    np.testing.assert_array_equal(f, [0.5, 1.0, 2.0])
    np.testing.assert_array_equal(g, [6, 2, 5])
    X, f, g = selection.candidates(a, 10)
    np.testing.assert_array_equal(g, [2, 5, 1])                    # the inf never
    assert selection.candidates(selection.empty_archive(), 4)[1].size == 0
    # the start genome comes last, never evaluated by the search (cost +inf), and only once
    X, f, g = selection.candidates(a, 2, start=[7.0])
    np.testing.assert_array_equal(X[:, 0], [1.0, 3.0, 7.0])
    assert f[-1] == np.inf and g[-1] == 0
    X, f, g = selection.candidates(a, 2, start=[3.0])
    np.testing.assert_array_equal(X[:, 0], [1.0, 3.0])
    X, f, g = selection.candidates(selection.empty_archive(), 2, start=[7.0])
    assert X.shape == (1, 1) and g.tolist() == [0]
    # a start genome that the search did evaluate (in the archive, below the k best) keeps its
    # search cost and generation
    X, f, g = selection.candidates(a, 1, start=[3.0])
    np.testing.assert_array_equal(X[:, 0], [1.0, 3.0])
    assert f[-1] == a["f"][a["x"].index([3.0])] and g[-1] == a["generation"][a["x"].index([3.0])]


def test_choice_is_the_lowest_validation_cost_ties_to_the_better_search_cost():
    val = {"cost": np.array([4.0, 2.0, 2.0]), "fall_time_s": np.array([3.0, 20.0, 20.0]),
           "fallen": np.array([True, False, False])}
    k, info = selection.choose([1.0, 2.0, 3.0], [7, 8, 9], val, 20.0)
    assert k == 1 and info["chosen"] == 1 and info["candidates"][0]["fallen"]
    val["cost"] = np.array([np.nan, 5.0, 6.0])
    assert selection.choose([1.0, 2.0, 3.0], [7, 8, 9], val, 20.0)[0] == 1
    # the start genome (search cost +inf, recorded as None) wins when it walks best
    val["cost"] = np.array([9.0, 8.0, 1.0])
    k, info = selection.choose([1.0, 2.0, np.inf], [7, 8, 0], val, 20.0)
    assert k == 2 and info["candidates"][2]["search_cost"] is None


def test_a_candidate_that_walks_wins_over_a_cheaper_one_that_falls():
    """A robust C_T (worst over a perturbed start, say) may cost a nominal walker more than a
    candidate that falls nominally; the walker is chosen all the same, the cheapest walker among
    several; with no walker the cheapest candidate, as before."""
    val = {"cost": np.array([9.1e4, 9.3e4, 1.07e5, 1.2e5]), "fall_time_s": np.array([5.4, 4.8, 30.0, 30.0]),
           "fallen": np.array([True, True, False, False])}
    assert selection.choose([1.0, 2.0, 3.0, np.inf], [23, 24, 3, 0], val, 30.0)[0] == 2
    val["cost"][2] = np.nan                                    # a walker without a finite cost is no choice
    assert selection.choose([1.0, 2.0, 3.0, np.inf], [23, 24, 3, 0], val, 30.0)[0] == 3
    val["fallen"][:] = True
    assert selection.choose([1.0, 2.0, 3.0, np.inf], [23, 24, 3, 0], val, 30.0)[0] == 0


def test_robustness_round_keeps_the_walker_that_walks_the_most_runs_ties_to_the_first_rounds_cost():
    """selection.choose_robust: among the walkers of the first round, the one that walks the most
    of the robustness test's runs wins, though the first round preferred another; among equally
    robust walkers the lower first-round cost wins (not the lower mean over the runs); the
    record names, per walker, the runs it walked and the fall times of the others, and keeps
    the first round's choice."""
    val = {"cost": np.array([1.0, 5.0, 3.0, 4.0]), "fall_time_s": np.array([30.0, 2.0, 30.0, 30.0]),
           "fallen": np.array([False, True, False, False])}
    k, info = selection.choose([1.0, 2.0, 3.0, 4.0], [1, 2, 3, 4], val, 30.0)
    idx = selection.walkers(info)
    assert k == 0 and idx == [0, 2, 3]
    names = ["nominal", "a", "b"]
    fallen = np.array([[False, True, True], [False, False, True], [False, False, True]])
    sample_cost = np.array([[1.0, 9e3, 8e3], [3.0, 4.0, 7e3], [2.0, 1.0, 6e3]])
    robust = {"cost": sample_cost.mean(axis=1),
              "fall_time_s": np.where(fallen, 1.5, 30.0), "fallen": fallen}
    k2, rec = selection.choose_robust(k, info, idx, robust, names)
    assert k2 == 2 and rec["chosen"] == 2 and rec["chosen_by_cost"] == 0     # 3 (cost 4) has the lower mean
    r = rec["robustness"]
    assert r["chosen"] == 1 and [c["candidate"] for c in r["candidates"]] == idx
    assert r["candidates"][0]["walked"] == ["nominal"] and r["candidates"][0]["fall_time_s"] == {"a": 1.5, "b": 1.5}
    assert info["chosen"] == 0                                         # the first round's record untouched
    robust["fallen"] = np.zeros((3, 3), bool)                          # all walk all: the first round's choice
    assert selection.choose_robust(k, info, idx, robust, names)[0] == 0
    info["candidates"][0]["cost"] = np.nan                             # a non-finite first-round cost last
    assert selection.choose_robust(k, info, idx, robust, names)[0] == 2
