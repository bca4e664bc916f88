"""Gradient refinement of the scale vector s through the differentiable rollout (issue 4 §3).

Adam with global-norm gradient clipping (optax), each step projected back onto the box
[lo, hi]. The result keeps the best s seen (the start included), so refinement never makes the
GA's answer worse. A step whose gradient is not finite is skipped (s unchanged).
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax


class RefineResult(NamedTuple):
    s_best: np.ndarray       # (D,) the best s seen (the start included)
    cost_before: float       # cost of s0
    cost_after: float        # cost of s_best (<= cost_before)
    history: np.ndarray      # (steps + 1,) cost of each iterate, s0 first


def refine(cost_fn: Callable, s0, lo, hi, steps: int, lr: float = 0.05, clip: float = 1.0,
           callback: Callable | None = None) -> RefineResult:
    """Minimise ``cost_fn`` ((D,) -> scalar, differentiable) from ``s0`` within [lo, hi].

    Args:
      cost_fn: differentiable scalar cost of one s.
      s0: (D,) start (clipped to the bounds).
      lo, hi: scalars or (D,) bounds.
      steps: number of Adam steps (0 only evaluates s0).
      lr: Adam learning rate (units of s).
      clip: global-norm clip of the gradient.
      callback: optional ``callback(step, cost)`` called on the host after each step.
    """
    s = jnp.asarray(s0, jnp.float32)
    lo = jnp.broadcast_to(jnp.asarray(lo, jnp.float32), s.shape)
    hi = jnp.broadcast_to(jnp.asarray(hi, jnp.float32), s.shape)
    s = jnp.clip(s, lo, hi)
    opt = optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr))
    value_and_grad = jax.value_and_grad(lambda x: jnp.asarray(cost_fn(x), jnp.float32))

    @jax.jit
    def update(s, opt_state):
        val, g = value_and_grad(s)
        ok = jnp.all(jnp.isfinite(g))
        g = jnp.where(ok, g, 0.0)
        upd, new_state = opt.update(g, opt_state, s)
        s_new = jnp.clip(optax.apply_updates(s, upd), lo, hi)
        s_new = jnp.where(ok, s_new, s)
        new_state = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new_state, opt_state)
        return s_new, new_state, val

    final_cost = jax.jit(cost_fn)
    opt_state = opt.init(s)
    hist, s_best, c_best = [], np.asarray(s), np.inf
    for i in range(int(steps)):
        s_prev = s
        s, opt_state, val = update(s, opt_state)
        val = float(val)
        hist.append(val)
        if np.isfinite(val) and val < c_best:
            s_best, c_best = np.asarray(s_prev), val
        if callback is not None:
            callback(i, val)
    last = float(final_cost(s))
    hist.append(last)
    if np.isfinite(last) and last < c_best:
        s_best, c_best = np.asarray(s), last
    before = hist[0]
    if not np.isfinite(c_best):      # nothing finite seen: keep the start
        s_best, c_best = np.asarray(jnp.clip(jnp.asarray(s0, jnp.float32), lo, hi)), before
    return RefineResult(np.asarray(s_best, np.float32), float(before), float(c_best),
                        np.asarray(hist, np.float64))
