"""Population evaluation sharded over devices (one host or many), with JAX's own sharding.

:func:`shard_evaluate` wraps a batched fitness ``(P, D) -> (P,)`` so that, inside the jitted
generation step, the population axis is split over a 1-D ``jax.sharding.Mesh`` of devices
(``NamedSharding(mesh, PartitionSpec("pop"))``): XLA partitions the vmapped rollout, each device
simulating its slice. A population that does not divide by the device count is padded with
copies of its first individual; the padded results are dropped before the GA sees them, so
padding can never win selection. The costs come back replicated, so the GA state (small) stays
replicated on every device and every process.

Multi-host: :func:`maybe_initialize_distributed` calls ``jax.distributed.initialize()`` when a
coordinator is configured (``JAX_COORDINATOR_ADDRESS``, or SLURM with more than one task); then
``jax.devices()`` lists the devices of all processes, every process runs the same jitted program
(same seed, same GA state), and each evaluates the shard on its own devices.
"""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def maybe_initialize_distributed() -> bool:
    """``jax.distributed.initialize()`` if the environment names a multi-process job."""
    multi_slurm = int(os.environ.get("SLURM_NTASKS", "1") or 1) > 1
    if os.environ.get("JAX_COORDINATOR_ADDRESS") or multi_slurm:
        if not jax.distributed.is_initialized():
            jax.distributed.initialize()
        return True
    return False


def population_mesh(n_devices: int | None = None) -> Mesh:
    """A 1-D mesh with axis ``"pop"`` over the first ``n_devices`` devices (default: all)."""
    devs = jax.devices()
    n = len(devs) if n_devices is None else int(n_devices)
    if not 1 <= n <= len(devs):
        raise ValueError(f"n_devices must be in 1..{len(devs)}, got {n}")
    return Mesh(np.asarray(devs[:n]), ("pop",))


def padded_size(population: int, n_devices: int) -> int:
    """The smallest multiple of ``n_devices`` that holds ``population``."""
    return -(-population // n_devices) * n_devices


def shard_evaluate(evaluate_fn, n_devices: int | None = None):
    """Wrap ``evaluate_fn: (P, D) -> (P,)`` to run sharded over ``n_devices`` devices.

    With one device the function is returned unchanged. The wrapper is traceable (use it inside
    ``jax.jit``); it pads P up to a multiple of the device count and returns exactly P costs.
    An ``evaluate_fn`` that returns a tuple (costs (P,), *aux) gets (P costs, *aux) back: aux
    values are of the padded batch (the padding repeats individual 0, so a max or min over it
    is the population's).
    """
    mesh = population_mesh(n_devices)
    n = mesh.devices.size
    if n == 1:
        return evaluate_fn
    split = NamedSharding(mesh, PartitionSpec("pop"))
    whole = NamedSharding(mesh, PartitionSpec())

    def sharded(pop):
        p = pop.shape[0]
        pp = padded_size(p, n)
        if pp > p:
            pop = jnp.concatenate([pop, jnp.broadcast_to(pop[:1], (pp - p,) + pop.shape[1:])])
        pop = jax.lax.with_sharding_constraint(pop, split)
        out = evaluate_fn(pop)
        cost, aux = (out[0], tuple(out[1:])) if isinstance(out, tuple) else (out, ())
        cost = jax.lax.with_sharding_constraint(cost, whole)[:p]
        return (cost, *aux) if aux else cost

    sharded.n_devices = n
    return sharded
