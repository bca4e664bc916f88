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
    from jaxgait.sharding import shard_evaluate, padded_size
    from jaxgait.simulation import Simulator
    from jaxgait.params import SimParams
    assert len(jax.devices()) == 4, jax.devices()
    sim = Simulator(sim_params=SimParams(t_final=0.05))
    cost = sim.cost_fn()
    fns = {n: shard_evaluate(cost, n) for n in (1, 4)}
    out = {}
    for P in map(int, sys.argv[1:]):
        params = ga.GAParams(population=P, lo=0.5, hi=8.0, elite=1)
        out[P] = {"padded": padded_size(P, 4)}
        for n, fn in fns.items():
            st = ga.init(jax.random.PRNGKey(3), params)
            for _ in range(2):
                st = ga.generation_step(st, fn, params)
            out[P][n] = {"fitness": np.asarray(st.fitness).tolist(),
                         "best_x": np.asarray(st.best_x).tolist(),
                         "pop": np.asarray(st.population).tolist()}
    print(json.dumps(out))
""")


def _run(code, *args, devices=4, timeout=600):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
               JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, env=env, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


#: Relative tolerance on the float32 costs: 8 ulps (2⁻²³ each). Measured: 6.7e-8 (< 1 ulp) for
#: both population sizes.
COST_RTOL = 8 * 2.0 ** -23


def test_sharded_generation_matches_unsharded():
    """Two GA generations with the real (short) rollout cost, 4 devices against 1, for a
    population of 8 and one of 6, in one subprocess (one start and one simulator build for
    both).

    The costs are not bitwise equal: XLA vectorises a per-device batch of 2 differently from
    one of 8, which moves a float32 cost by about an ulp; they agree to COST_RTOL. The GA uses
    the costs only through their order (tournaments, elites), so the populations and the best
    genome after two generations are bitwise equal. population 6 does not divide by 4: it is
    padded to 8 and the padding is dropped.
    """
    out = json.loads(_run(SCRIPT, 8, 6).strip().splitlines()[-1])
    assert set(out) == {"8", "6"}
    for population, res in out.items():
        one, four = res["1"], res["4"]
        assert len(four["fitness"]) == int(population)
        assert res["padded"] == 8
        np.testing.assert_allclose(np.asarray(four["fitness"]), np.asarray(one["fitness"]),
                                   rtol=COST_RTOL, err_msg=population)
        np.testing.assert_array_equal(np.asarray(four["best_x"]), np.asarray(one["best_x"]))
        np.testing.assert_array_equal(np.asarray(four["pop"]), np.asarray(one["pop"]))


def test_checkpoint_from_4_devices_resumes_on_1(tmp_path):
    """A run checkpointed on 4 devices, resumed on 1, equals an uninterrupted 1-device run."""
    common = ["--population", "6", "--t-final", "0.05", "--seed", "5", "--no-progress"]
    a, b = tmp_path / "a", tmp_path / "b"
    train = "import sys; from jaxgait.train import main; sys.exit(main(sys.argv[1:]))"
    _run(train, *common, "--generations", "1", "--out", a, "--devices", "4")
    meta = json.loads((a / "result.json").read_text())
    assert meta["devices"] == 4
    _run(train, "--resume", "--generations", "2", "--out", a, "--devices", "1", "--no-progress")
    # The same 4 host devices as the resume (of which --devices 1 uses one), so that the two
    # 1-device runs are the same XLA program and the second is a compilation-cache hit.
    _run(train, *common, "--generations", "2", "--out", b, "--devices", "1")
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (a, b))
    assert ra["devices"] == 1
    np.testing.assert_allclose(ra["ga_best_s"], rb["ga_best_s"], rtol=1e-6)
    for k in rb["cost_history"]:
        np.testing.assert_allclose(ra["cost_history"][k], rb["cost_history"][k], rtol=1e-5)
