"""Population evaluation sharded over devices (one host or many), with JAX's own sharding.

:func:`shard_evaluate` wraps a batched fitness ``(P, D) -> (P,)`` so that, inside the jitted
generation step, the population axis is split over a 1-D ``jax.sharding.Mesh`` of devices
(``NamedSharding(mesh, PartitionSpec("pop"))``): XLA partitions the vmapped rollout, each device
simulating its slice. A population that does not divide by the device count is padded with
copies of its first individual; the padded results are dropped before the GA sees them, so
padding can never win selection. The costs come back replicated, so the GA state (small) stays
replicated on every device and every process.

On a CPU, :func:`expose_cpu_cores` (called by ``python -m jaxgait.train`` before JAX starts)
splits the host into one XLA device per usable core, so that the same split runs the population
over the cores: XLA's CPU backend runs one device's rollout loop on about one core (1.3 cores
busy on a 2-core EPYC), two devices run two halves side by side (docs/benchmarks.md, "Both
cores of a CPU").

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


#: Environment variable that sets the CPU device count of :func:`expose_cpu_cores` (an integer
#: >= 1; 1 is one device for the whole host, as before 2026-12-25).
CPU_DEVICES_ENV = "JAXGAIT_CPU_DEVICES"


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where the
    platform has none)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                   # macOS, Windows
        return max(1, os.cpu_count() or 1)


def cpu_device_count(requested: int | None = None) -> int:
    """The CPU device count of :func:`expose_cpu_cores`: ``requested`` (``--devices N``,
    ``[run] devices``), else ``$JAXGAIT_CPU_DEVICES``, else :func:`usable_cores`. ValueError
    (one line) on a count that is not an integer >= 1."""
    if requested is not None:
        n, where = requested, "devices"
    elif os.environ.get(CPU_DEVICES_ENV, "").strip():
        n, where = os.environ[CPU_DEVICES_ENV].strip(), CPU_DEVICES_ENV
    else:
        return usable_cores()
    try:
        n = int(n)
    except ValueError:
        raise ValueError(f"{where}={n!r}: expected an integer >= 1") from None
    if n < 1:
        raise ValueError(f"{where}={n}: expected an integer >= 1")
    return n


def expose_cpu_cores(requested: int | None = None) -> int | None:
    """Give JAX's CPU backend :func:`cpu_device_count` devices (``jax_num_cpu_devices``), so
    that :func:`shard_evaluate` splits a CPU run's population over the cores. Must run before
    JAX's first operation; returns the count set, or None where it leaves JAX as it is: the
    backends already run (a caller that has used JAX), or ``XLA_FLAGS`` sets
    ``--xla_force_host_platform_device_count`` itself. On a GPU host it sets the CPU backend
    only, which the run does not use.

    The split changes the float32 round-off of the rollouts (XLA vectorises a per-device batch
    of 16 differently from one of 32), so a search on N devices is reproduced bit for bit on N
    devices (``--devices N``, recorded as ``devices`` in result.json), not on another count.
    """
    import jax
    from jax._src import xla_bridge
    n = cpu_device_count(requested)
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return None
    if xla_bridge.backends_are_initialized():
        return None
    jax.config.update("jax_num_cpu_devices", n)
    return n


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


def _padded(x, n_devices: int):
    """x (P, ...) with copies of its first row appended up to :func:`padded_size` rows."""
    p = x.shape[0]
    pp = padded_size(p, n_devices)
    return x if pp == p else jnp.concatenate([x, jnp.broadcast_to(x[:1], (pp - p,) + x.shape[1:])])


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
        pop = jax.lax.with_sharding_constraint(_padded(pop, n), split)
        out = evaluate_fn(pop)
        cost, aux = (out[0], tuple(out[1:])) if isinstance(out, tuple) else (out, ())
        cost = jax.lax.with_sharding_constraint(cost, whole)[:p]
        return (cost, *aux) if aux else cost

    sharded.n_devices = n
    return sharded


def split_rows(x, n_devices: int | None = None):
    """(x (P, ...) split over the population mesh along its first axis, P): ``x`` padded to a
    multiple of the device count with copies of its first row and placed so that a jitted
    function of it runs each device's rows on that device (JAX's sharding propagation; slice
    the outputs to ``[:P]``). With one device, or in a multi-process run, x as it is."""
    x = jnp.asarray(x)
    p = int(x.shape[0])
    n = len(jax.devices()) if n_devices is None else int(n_devices)
    if n == 1 or jax.process_count() > 1:
        return x, p
    return jax.device_put(_padded(x, n), NamedSharding(population_mesh(n), PartitionSpec("pop"))), p
