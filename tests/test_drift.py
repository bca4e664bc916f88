"""The stride-to-stride drift term (CostParams.lam_drift): it counts the change of the stride
state between consecutive right heel strikes, only after the first drift_skip of them, only at
strikes; a periodic sequence costs nothing (that switching it on observes the rollout without
changing it: tests/test_track.py)."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import config as jconfig
from jaxgait.params import DRIFT_SCALES, CostParams


class _St:                    # the two Statics fields _drift_update reads
    def __init__(self, skip):
        self.costp = CostParams(lam_drift=1.0, drift_skip=skip)


def _run(zs, strikes, skip):
    """Feed _drift_update the stride states zs (T, 9) at steps where strikes (T,) is True."""
    from jaxgait.simulation import _drift_update

    class S:                  # the SimState fields it reads
        pass
    s = S()
    s.z_strike, s.drift, s.heel_strikes = jnp.zeros(9), jnp.zeros(2), jnp.zeros(2, jnp.int32)
    for z, hit in zip(zs, strikes):
        z = np.asarray(z, np.float32)
        qpos = np.zeros(9, np.float32); qvel = np.zeros(9, np.float32)
        qvel[0], qpos[2], qvel[2], qpos[3:9] = z[0], z[1], z[2], z[3:9]
        out = _drift_update(_St(skip), s, jnp.asarray(hit), jnp.asarray(qpos), jnp.asarray(qvel))
        s.z_strike, s.drift = out["z_strike"], out["drift"]
        s.heel_strikes = s.heel_strikes + jnp.asarray([int(hit), 0], jnp.int32)
    return np.asarray(s.drift)


def test_drift_counts_consecutive_strikes_after_the_skipped_ones():
    rng = np.random.default_rng(1)
    zs = rng.standard_normal((9, 9)) * 0.1
    strikes = np.array([1, 0, 1, 1, 0, 0, 1, 1, 0], bool)   # 5 strikes: steps 0, 2, 3, 6, 7
    w = 1.0 / np.asarray(DRIFT_SCALES)
    k = np.flatnonzero(strikes)
    for skip in (0, 1, 2, 3, 4):
        pairs = [(k[i - 1], k[i]) for i in range(1, len(k)) if i > skip]   # strike i+1, i > skip
        want = sum(np.sum((w * (zs[b] - zs[a])) ** 2) for a, b in pairs)
        got = _run(zs, strikes, skip)
        assert got[1] == len(pairs), skip
        np.testing.assert_allclose(got[0], want, rtol=1e-5)
    # a state that repeats at every strike (a limit cycle) has no drift, whatever happens between
    periodic = np.where(strikes[:, None], zs[0], zs)
    assert _run(periodic, strikes, 0)[0] == 0.0


# That switching the term on observes the rollout without changing it is tested together with
# the tracking term's, in one pair of rollouts (tests/test_track.py).


@pytest.mark.parametrize("table, needle", [({"lam_drift": -1.0}, "lam_drift"),
                                           ({"drift_skip": -1}, "drift_skip"),
                                           ({"drift_skip": 1.5}, "drift_skip")])
def test_bad_drift_settings_are_refused(table, needle):
    with pytest.raises(jconfig.ConfigError, match=needle):
        jconfig.build_config(overrides={"cost": table})
