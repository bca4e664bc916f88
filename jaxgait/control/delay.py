"""Pure ring-buffer delay lines for the neural transmission delays Δt of reflex controllers.

A :class:`DelayLine` holds the last n samples of a signal (any pytree of arrays) and a head
index; each control step reads the oldest sample, then overwrites it with the newest::

    y = read(buf)        # x(t - n dt)
    buf = push(buf, x)   # x(t) goes in; head advances

so ``y`` at step k is the ``x`` pushed at step k - n: exactly n steps of delay (and x0, the
fill value, for the first n steps). :func:`step` does both. Everything is a pure function of a
pytree, so it runs under ``jit``, ``vmap`` (a batch of buffers, one head each) and
``lax.scan`` without Python loops over time. Memory: n × (size of x) values plus one int32.

Several delays of one signal share a line: :func:`step_taps` reads x(t - d dt) for each d ≤ n
(:func:`read_at`) and then pushes x(t), so signals with delays of 5, 10 and 20 ms stored side by
side in one line of n = 20 ms / dt samples cost one write per step, not three. On a GPU each
write of a batch of lines is a scatter kernel (the heads are per individual), and both steps hold
the samples they read behind an ``optimization_barrier`` before the write, so that XLA writes the
line in place instead of copying it first for a read it scheduled later (docs/benchmarks.md,
"The delay lines on the GPU").

The delays of [GH10] (Geyer & Herr 2010, IEEE TNSRE 18(3):263-273; the same values in Geyer's
``ControlParams.m``: ``ShortDelay = 0.005``, ``MidDelay = 0.010``, ``LongDelay = 0.020`` s)
are 5 ms (hip), 10 ms (knee) and 20 ms (ankle); at dt = 0.25 ms that is n = 20, 40, 80.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class DelayLine:
    """A ring buffer of the last n samples.

    Attributes:
      data: pytree like x whose leaves have shape (n, *x_leaf.shape): the stored samples.
      head: () int32, the slot of the oldest sample (the one :func:`read` returns).
    """

    data: Any
    head: jax.Array

    @property
    def n(self) -> int:
        """The delay in steps (static: the leading axis of the stored leaves)."""
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]


def n_steps(delay: float, dt: float) -> int:
    """Steps of a delay Δt at time step dt: n = round(Δt / dt), at least 1.

    A controller that reads its sensors at step k can only act from step k + 1 in a discrete
    loop, hence n ≥ 1."""
    if dt <= 0.0 or delay < 0.0:
        raise ValueError(f"need dt > 0 and delay >= 0, got dt={dt}, delay={delay}")
    return max(1, int(round(delay / dt)))


def init(x0: Any, n: int) -> DelayLine:
    """A delay line of n ≥ 1 steps filled with x0 (pytree of arrays): reads give x0 until the
    first pushed sample comes out, n steps later."""
    if int(n) < 1:
        raise ValueError(f"a delay line needs n >= 1 steps, got {n}")
    data = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a), (int(n),) + jnp.shape(a)), x0)
    return DelayLine(data=data, head=jnp.zeros((), jnp.int32))


def read(buf: DelayLine) -> Any:
    """x(t - n dt): the oldest stored sample (call before :func:`push` of x(t))."""
    return jax.tree_util.tree_map(
        lambda d: jax.lax.dynamic_index_in_dim(d, buf.head, axis=0, keepdims=False), buf.data)


def push(buf: DelayLine, x: Any) -> DelayLine:
    """Store x(t) over the oldest sample and advance the head (mod n)."""
    data = jax.tree_util.tree_map(
        lambda d, v: jax.lax.dynamic_update_index_in_dim(d, jnp.asarray(v, d.dtype), buf.head, 0),
        buf.data, x)
    return DelayLine(data=data, head=(buf.head + 1) % buf.n)


def read_at(buf: DelayLine, d: int) -> Any:
    """x(t - d dt) for a static 1 ≤ d ≤ n (call before :func:`push` of x(t)): the sample d steps
    back sits d slots behind the head's next write, i.e. at (head + n - d) mod n; d = n is
    :func:`read`. Before d samples have been pushed it is x0, the fill value."""
    n = buf.n
    if not 1 <= int(d) <= n:
        raise ValueError(f"a delay line of n = {n} steps reads delays 1..{n}, got {d}")
    slot = (buf.head + (n - int(d))) % n
    return jax.tree_util.tree_map(lambda a: jax.lax.dynamic_index_in_dim(a, slot, axis=0, keepdims=False),
                                  buf.data)


def _held(ys, buf: DelayLine):
    """(ys, buf) through an ``optimization_barrier``: the reads are done before the write that
    follows, so the write needs no copy of the line (the values are unchanged)."""
    if jax.default_backend() != "gpu":
        return ys, buf
    ys, data = jax.lax.optimization_barrier((ys, buf.data))
    return ys, DelayLine(data=data, head=buf.head)


def step(buf: DelayLine, x: Any) -> tuple[DelayLine, Any]:
    """One step: (buffer with x(t) stored, x(t - n dt))."""
    y, buf = _held(read(buf), buf)
    return push(buf, x), y


def step_taps(buf: DelayLine, x: Any, delays: tuple[int, ...]) -> tuple[DelayLine, tuple]:
    """One step of a line read at several delays: (buffer with x(t) stored,
    (x(t - d dt) for d in ``delays``)), each d static in 1..n."""
    ys, buf = _held(tuple(read_at(buf, d) for d in delays), buf)
    return push(buf, x), ys
