"""Issue 5: the population sharded over 4 (forced host) devices gives the one-device GA: the same
populations and best genome bitwise, the costs to a few float32 ulps (XLA does not promise
bitwise equality across batch splits).

XLA's host device count must be set before JAX starts, so each check runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=4``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

SCRIPT = textwrap.dedent(r"""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    from jaxgait import ga
    from jaxgait.config import build_config
    from jaxgait.evaluate import build_simulator
    from jax.sharding import NamedSharding, PartitionSpec
    from jaxgait.sharding import population_mesh, shard_evaluate, padded_size
    assert len(jax.devices()) == 4, jax.devices()
    # the paper's controller (9 genes s), whose rollout compiles fastest of the presets
    sim = build_simulator(build_config(preset="quick"), None, t_final=0.05)
    costs = {"rollout": sim.cost_fn(), "sphere": lambda x: jnp.sum((x - 2.0) ** 2, axis=1)}
    out = {}
    for label in sys.argv[1:]:
        name, P = label.split(":")
        P = int(P)
        params = ga.GAParams(population=P, lo=0.5, hi=8.0, elite=1)
        out[label] = {"padded": padded_size(P, 4)}
        for n in (1, 4):
            fn = shard_evaluate(costs[name], n)
            st = ga.init(jax.random.PRNGKey(3), params)
            if n > 1:
                # start where a generation leaves the state (replicated over the mesh): both
                # generations then run one compiled program (a start on one device compiles the
                # same generation a second time, for its other input placement)
                st = jax.device_put(st, NamedSharding(population_mesh(n), PartitionSpec()))
            for _ in range(2):
                st = ga.generation_step(st, fn, params)
            out[label][n] = {"fitness": np.asarray(st.fitness).tolist(),
                             "best_x": np.asarray(st.best_x).tolist(),
                             "pop": np.asarray(st.population).tolist()}
    print(json.dumps(out))
""")


def _run(code, *args, devices=4, timeout=600):
    # the session's flags (conftest.TEST_XLA_FLAGS) and the host device count
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"
    env = dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, env=env, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


#: Relative tolerance on the float32 costs: 8 ulps (2⁻²³ each). Measured (2026-12-17, the paper
#: controller's rollout): 6.7e-8 (< 1 ulp) for populations 6 and 8, as before with the reflex
#: rollout.
COST_RTOL = 8 * 2.0 ** -23


def test_sharded_generation_matches_unsharded():
    """Two GA generations, 4 devices against 1, in one subprocess: with the real (short) rollout
    cost of the paper's controller for a population of 6, which does not divide by 4 (padded
    to 8, the padding dropped), and with a sphere cost for populations 8 (an even split) and 6.

    The rollout's costs are not bitwise equal: XLA vectorises a per-device batch of 2
    differently from one of 6, which moves a float32 cost by about an ulp; they agree to
    COST_RTOL. The GA uses the costs only through their order (tournaments, elites), so the
    populations and the best genome after two generations are bitwise equal.
    """
    labels = ("rollout:6", "sphere:8", "sphere:6")
    out = json.loads(_run(SCRIPT, *labels).strip().splitlines()[-1])
    assert set(out) == set(labels)
    for label, res in out.items():
        one, four = res["1"], res["4"]
        population = int(label.split(":")[1])
        assert len(four["fitness"]) == len(one["fitness"]) == population
        assert res["padded"] == 8
        np.testing.assert_allclose(np.asarray(four["fitness"]), np.asarray(one["fitness"]),
                                   rtol=COST_RTOL, err_msg=label)
        np.testing.assert_array_equal(np.asarray(four["best_x"]), np.asarray(one["best_x"]))
        np.testing.assert_array_equal(np.asarray(four["pop"]), np.asarray(one["pop"]))
    assert np.ptp(out["rollout:6"]["1"]["fitness"]) > 0          # the individuals' costs differ


def test_checkpoint_from_4_devices_resumes_on_1(tmp_path):
    """A run checkpointed on 4 devices, resumed on 1, equals an uninterrupted 1-device run."""
    common = ["--preset", "quick", "--population", "6", "--t-final", "0.05", "--seed", "5",
              "--no-progress"]
    a, b = tmp_path / "a", tmp_path / "b"
    # The three runs in one process of 4 host devices (one start-up and one compilation of each
    # program instead of three): the first on all 4, its resume and the uninterrupted run on one
    # of them (--devices 1), so the two 1-device runs are the same XLA program. Each run's
    # result.json is read back between the runs, so that the resume finds what the 4-device run
    # left on disk, not anything in memory. The runs differ in search settings only (their
    # generations, devices and directories), so they share one Simulator and its programs, as
    # tests/test_train_cli.py's runs do (``_util.train_memos``): the recorded rollout (the
    # result's re-simulation) is traced and compiled once, and so is the 1-device generation
    # that the resume and the uninterrupted run both run; the 4-device generation is the real
    # compile. Neither holds state of a run, and a run whose config the simulator reads
    # differently (a resume that rebuilt another config) would get its own.
    train = textwrap.dedent("""
        import json, sys
        from pathlib import Path
        sys.path.insert(0, sys.argv[2])                 # tests/, for _util
        from _util import train_memos
        from jaxgait import train
        patches, sims = train_memos(train)
        for name, fn in patches.items():
            setattr(train, name, fn)
        devices = []
        for argv in json.loads(sys.argv[1]):
            assert train.main(argv) == 0, argv
            out = Path(argv[argv.index("--out") + 1])
            devices.append(json.loads((out / "result.json").read_text())["devices"])
        print(json.dumps([devices, len(sims)]))
    """)
    runs = [[*common, "--generations", "1", "--out", str(a), "--devices", "4"],
            ["--resume", "--generations", "2", "--out", str(a), "--devices", "1", "--no-progress"],
            [*common, "--generations", "2", "--out", str(b), "--devices", "1"]]
    tests_dir = os.path.dirname(os.path.abspath(__file__))
    devices, n_sims = json.loads(_run(train, json.dumps(runs), tests_dir).strip().splitlines()[-1])
    assert devices == [4, 1, 1]
    assert n_sims == 1                  # the resume rebuilt the run's simulation config
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (a, b))
    np.testing.assert_allclose(ra["ga_best_s"], rb["ga_best_s"], rtol=1e-6)
    for k in rb["cost_history"]:
        np.testing.assert_allclose(ra["cost_history"][k], rb["cost_history"][k], rtol=1e-5)


CORES_SCRIPT = textwrap.dedent(r"""
    import json, sys
    from jaxgait.sharding import expose_cpu_cores
    requested = None if sys.argv[1] == "none" else int(sys.argv[1])
    n = expose_cpu_cores(requested)
    import jax
    before = len(jax.devices())
    again = expose_cpu_cores(7)                 # JAX runs now: left as it is
    print(json.dumps([n, before, again, len(jax.devices())]))
""")


def _run_plain(code, *args, env_extra=None, force=None):
    """``_run`` without the forced host device count unless ``force`` gives one."""
    flags = os.environ.get("XLA_FLAGS", "")
    if force is not None:
        flags = f"{flags} --xla_force_host_platform_device_count={force}"
    env = dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu", **(env_extra or {}))
    if "JAXGAIT_CPU_DEVICES" not in (env_extra or {}):
        env.pop("JAXGAIT_CPU_DEVICES", None)
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=300)


def test_the_cpu_is_split_into_the_devices_asked_for_before_jax_starts():
    """expose_cpu_cores gives the CPU backend N devices when it runs first (N from the argument,
    else $JAXGAIT_CPU_DEVICES, else the usable cores); once JAX runs, or where XLA_FLAGS sets the
    host device count itself, it changes nothing and says so (None)."""
    from jaxgait.sharding import usable_cores
    r = _run_plain(CORES_SCRIPT, 3)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [3, 3, None, 3]
    r = _run_plain(CORES_SCRIPT, "none", env_extra={"JAXGAIT_CPU_DEVICES": "5"})
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [5, 5, None, 5]
    r = _run_plain(CORES_SCRIPT, "none")
    n = usable_cores()
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [n, n, None, n]
    r = _run_plain(CORES_SCRIPT, 3, force=2)             # the user's XLA_FLAGS win
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [None, 2, None, 2]
    r = _run_plain(CORES_SCRIPT, "none", env_extra={"JAXGAIT_CPU_DEVICES": "two"})
    assert r.returncode != 0 and "JAXGAIT_CPU_DEVICES='two': expected an integer >= 1" in r.stderr


def test_train_refuses_a_bad_cpu_device_count_with_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "jaxgait.train", "--preset", "quick", "--out",
                        str(tmp_path / "r")], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, JAXGAIT_CPU_DEVICES="0", JAX_PLATFORMS="cpu"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["jaxgait.train: error: JAXGAIT_CPU_DEVICES=0: expected an integer >= 1"]
    assert not (tmp_path / "r").exists()


SELECT_SCRIPT = textwrap.dedent(r"""
    import json
    from typing import NamedTuple
    import jax, jax.numpy as jnp, numpy as np
    import jaxgait.sharding as sh
    from jaxgait import selection
    assert len(jax.devices()) == 2, jax.devices()

    class Out(NamedTuple):                      # the Summary fields the selection reads
        fallen: jax.Array
        diverged: jax.Array
        fall_time: jax.Array

    # A stand-in simulator whose outcomes are per-row functions of the genome: a row's result
    # depends on that row alone, so a lost, duplicated or reordered row changes the answer.
    @jax.jit
    def rollouts(s):
        t = jnp.abs(jnp.sin(3.0 * s[:, 0] + s[:, 1]))
        return Out(t < 0.5, s[:, 2] > 1.2, t), jnp.sum(s ** 2, axis=1) + jnp.cos(s[:, 0])

    @jax.jit
    def samples(s):                             # (P, R = 1, K = 7), as Simulator.sample_outcomes
        t = jnp.abs(jnp.sin(s[:, :1] * jnp.arange(1.0, 8.0)))[:, None, :]
        return t, t < 0.4, jnp.sum(s, axis=1)[:, None, None] * t

    class Sim:
        cost_is_one_rollout, t_final = False, 1.0
        def evaluate(self, s):
            self.rows = int(s.shape[0]); self.shards = len(s.sharding.device_set)
            return rollouts(s)[0]
        def cost(self, s):
            return rollouts(s)[1]
        def sample_outcomes(self, s):
            t, fallen, c = (np.asarray(a) for a in samples(s))
            return {"cost": c, "fall_time_s": np.where(fallen, t, 1.0), "fallen": fallen}

    X = np.random.default_rng(0).uniform(0.0, 2.0, (3, 4)).astype(np.float32)
    sim = Sim()
    def both():
        return {**selection.validate(sim, X),
                **{"robust_" + k: v for k, v in selection.validate_robust(sim, X).items()}}
    split = both()
    placed = (sim.rows, sim.shards)
    orig = sh.split_rows
    sh.split_rows = lambda x, n_devices=None: orig(x, 1)          # the same calls on one device
    one = both()
    print(json.dumps({"rows": placed[0], "n_shards": placed[1], "one_rows": sim.rows,
                      **{k: {"split": np.asarray(split[k], float).tolist(),
                             "one": np.asarray(one[k], float).tolist()} for k in split}}))
""")


def test_the_selection_splits_its_candidates_over_the_devices():
    """selection.validate and validate_robust on 2 devices: 3 candidates padded to 4, two on
    each device, the padding dropped; every row's outcome is the one of the same calls on one
    device (a stand-in simulator whose outcome is a per-row function of the genome: the real
    rollout split over devices is the sharded generation's test above)."""
    r = _run_plain(SELECT_SCRIPT, force=2)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert (out.pop("rows"), out.pop("n_shards"), out.pop("one_rows")) == (4, 2, 3)
    assert set(out) == {"cost", "fall_time_s", "fallen", "robust_cost", "robust_fall_time_s", "robust_fallen"}
    for key, v in out.items():
        split, one = np.asarray(v["split"]), np.asarray(v["one"])
        assert split.shape[0] == 3 and split.shape == one.shape, key
        np.testing.assert_allclose(split, one, rtol=COST_RTOL, err_msg=key)
    assert np.ptp(out["cost"]["one"]) > 0 and 0 < np.sum(out["fallen"]["one"]) < 3
    assert np.asarray(out["robust_fallen"]["one"]).any()
