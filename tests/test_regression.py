"""The controller-parts refactor keeps the rollouts of the configurations that existed before it.

tests/data/regression_8659b85.json was recorded by experiments/make_regression_reference.py
from the code of commit 8659b85 (the last commit before the refactor; the old ControllerParams
switches): the paper's s and the quick run's best s under the paper-faithful controller
(muscle set kimjo, 0.6 s), and the committed reserve-fallback genomes (default = walk,
walk-track, 1 s). The same saved configs, translated to controller parts
(TrainConfig.from_dict), must give the same posture over the first 0.25 s and, for the rollouts that do not fall, the
same distance, final posture, heel strikes and torque RMS within float32 round-off (a fall is
chaotic, so for the falling one only the fall's window is checked).
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait.config import TrainConfig
from jaxgait.evaluate import build_simulator

REF = json.loads((Path(__file__).parent / "data" / "regression_8659b85.json").read_text())


@functools.lru_cache(maxsize=None)
def _simulator(config_json: str, t_final: float):
    """One Simulator per saved config and horizon: the paper's s and the quick run's best share
    theirs, so their recorded rollout is traced and compiled once (genomes are its argument)."""
    return build_simulator(TrainConfig.from_dict(json.loads(config_json)), None, t_final=t_final)


@pytest.mark.parametrize("name", sorted(REF))
def test_rollout_unchanged_by_refactor(name):
    r = REF[name]
    cfg = TrainConfig.from_dict(r["config"])
    assert cfg.muscles == "kimjo"
    sim = _simulator(json.dumps(r["config"], sort_keys=True), r["t_final"])
    s = sim.evaluate(jnp.asarray([r["genome"]], jnp.float32), record=True)
    q = np.asarray(s.trajectory["qpos"][0])
    np.testing.assert_allclose(np.asarray(s.trajectory["time"][0, [39, 99]]), r["t_frames"], atol=1e-6)
    # The first 0.25 s (before any fall) agree to float32 round-off grown over 1000 steps. The
    # paper's s drives the right knee into its soft hyperextension limit at once (θ_knee < 0),
    # whose damping switches with the sign of θ̇: there round-off grows faster (measured 6e-4
    # rad at 0.1 s), hence the wider tolerance for the rollouts that fall.
    tol = 2e-3 if r["fallen"] else 1e-4
    np.testing.assert_allclose(q[39], r["qpos_0.1s"], atol=tol)
    np.testing.assert_allclose(q[99], r["qpos_0.25s"], atol=10 * tol)
    assert bool(s.fallen[0]) == r["fallen"]
    if r["fallen"]:
        # A fall is chaotic: round-off differences of the same arithmetic in another order
        # (closed-form Jacobians, one contact-law call) move it; only its window is checked.
        assert abs(float(s.fall_time[0]) - r["fall_time"]) < 0.2
        return
    np.testing.assert_allclose(float(s.x_final[0]), r["x_final"], atol=2e-3)
    np.testing.assert_allclose(q[-1], r["qpos_final"], atol=5e-3)
    assert np.asarray(s.heel_strikes[0]).tolist() == r["heel_strikes"]
    np.testing.assert_allclose(float(s.reserve_rms[0]), r["reserve_rms"], rtol=2e-3, atol=1e-3)
    np.testing.assert_allclose(float(s.muscle_rms[0]), r["muscle_rms"], rtol=2e-3)
