"""The stride-time band of the cost (CostParams.lam_stride, jaxgait.cost.stride_band), on
summaries whose strides are known: walking 8 s with 6 strides a foot is a 1.33 s stride, above
the 1.14 s edge by 0.19 s; 8 strides (1.0 s) is inside the band and costs nothing; a body that
never steps is charged its whole walking time as one stride; and a bad band is refused."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgait import config as jconfig
from jaxgait.cost import cost, stride_band
from jaxgait.params import CostParams
from jaxgait.summary import Summary


def _summary(fall_time, strikes):
    n = len(fall_time)
    z = jnp.zeros(n, jnp.float32)
    return Summary(x_final=z + 9.0, y_min=z + 0.9, y_max=z + 1.0, y_init=z + 0.95, x_init=z,
                   barrier_mean=z + 0.1, fall_time=jnp.asarray(fall_time, jnp.float32),
                   fallen=jnp.zeros(n, bool), diverged=jnp.zeros(n, bool),
                   heel_strikes=jnp.asarray(strikes, jnp.int32), reserve_rms=z, muscle_rms=z + 40.0,
                   mean_speed=z + 1.2, t_final=z + 8.0, effort=z + 0.01, grf_excess=z, limit_sq=z)


def test_stride_band_charges_only_strides_outside_the_band():
    s = _summary([8.0, 8.0, 8.0, 4.0, 8.0], [[6, 6], [8, 8], [0, 0], [2, 2], [20, 20]])
    band = np.asarray(stride_band(s, CostParams(stride_min=0.84, stride_max=1.14)))
    t_hat = np.array([8 / 6, 1.0, 8.0, 2.0, 0.4])                 # s per stride, by hand
    want = np.maximum(t_hat - 1.14, 0) ** 2 + np.maximum(0.84 - t_hat, 0) ** 2
    np.testing.assert_allclose(band, want, rtol=1e-6)
    assert band[1] == 0.0 and band[0] > 0 and band[2] > band[3] > band[0] and band[4] > 0
    # the term enters the cost with its weight, and only when switched on
    off, on = (np.asarray(cost(s, 8.6, CostParams(lam_stride=w))) for w in (0.0, 200.0))
    np.testing.assert_allclose(on - off, 200.0 * want, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("cost_table, needle", [({"lam_stride": -1.0}, "lam_stride"),
                                                ({"stride_min": 1.2, "stride_max": 1.1}, "stride_min")])
def test_bad_stride_band_is_refused(cost_table, needle):
    with pytest.raises(jconfig.ConfigError, match=needle):
        jconfig.validate(jconfig.build_config(file_values={"cost": cost_table}))


@pytest.mark.parametrize("changes, needle", [({"lam_grf": -1.0}, "cost.lam_grf"),
                                             ({"lam1": float("nan")}, "cost.lam1"),
                                             ({"alpha": 0.0}, "cost.alpha"),
                                             ({"y_down": 0.2}, "cost.y_down"),
                                             ({"stride_min": 0.0}, "cost.stride_min")])
def test_cost_params_check_names_the_bad_field_and_the_config_refuses_it(changes, needle):
    """CostParams.check is where the cost's ranges live (weights >= 0, alpha > 0, y_d < y_u, a
    positive stride band); the config's validation raises its one-line message, and the
    defaults and the default run's cost pass."""
    assert CostParams().check() == CostParams()
    assert CostParams(**jconfig.REFLEX_ROBUST_COST).check().lam_grf == 50.0
    with pytest.raises(ValueError, match=needle):
        CostParams(**changes).check()
    with pytest.raises(jconfig.ConfigError, match=needle):
        jconfig.build_config(file_values={"cost": changes})


def test_drift_term_adds_its_weight_times_the_summarys_drift():
    """C(λ_d) − C(0) = λ_d · drift for every individual, and a drift of 0 costs nothing."""
    import dataclasses
    base = _summary([8.0] * 3, [[8, 8]] * 3)
    s = dataclasses.replace(base, drift=jnp.asarray([0.0, 0.5, 3.0], jnp.float32))
    c0 = np.asarray(cost(s, 10.0, CostParams()), np.float64)
    c2 = np.asarray(cost(s, 10.0, CostParams(lam_drift=2.0)), np.float64)
    np.testing.assert_allclose(c2 - c0, [0.0, 1.0, 6.0], rtol=1e-5, atol=1e-6)
