"""Benchmark: rollout steps/s against batch size, next to bare ``mjx.step`` (issue 3 §10).

For each batch size P:

* full: ``Simulator.evaluate`` of P individuals (the controller's default genome × U(0.8, 1.2);
  ``--preset``: a config preset's controller and muscles, else ``Simulator()``'s defaults) for
  ``--steps`` steps: contact, 18 muscles, controller, the implicit integrator, safety;
* bare: ``mjx.step`` on the same MJCF (``body.build_model``; constraints and contacts disabled
  in the MJCF) with zero applied forces, ``vmap`` over P, ``lax.scan`` over the same number of
  steps, starting from the same standing posture.

Both are jitted, timed after compilation with ``block_until_ready``, best of ``--repeats``.
steps/s counts model steps: P x steps / seconds. Memory per individual: the bytes of one
``SimState`` plus one MJX ``Data`` (what a rollout carries per individual), and on a GPU the
peak device memory (``device.memory_stats()``) divided by P.

    python experiments/benchmark_rollout.py              # CPU: P = 1, 64, 1024
    python experiments/benchmark_rollout.py --quick      # CPU: P = 64 only (< 2 min)
    python experiments/benchmark_rollout.py --gpu        # GPU: P = 1024, 8192, 65536
    python experiments/benchmark_rollout.py --json       # one JSON object per batch size
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxgait.io import machine_name  # noqa: E402

CPU_BATCHES = (1, 64, 1024)
GPU_BATCHES = (1024, 8192, 65536)


def _nbytes(tree) -> int:
    return int(sum(np.dtype(x.dtype).itemsize * int(np.prod(x.shape)) for x in jax.tree_util.tree_leaves(tree)))


def _best(fn, arg, repeats: int) -> tuple[float, float]:
    """(compile+first-run seconds, best-of-repeats seconds)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(arg))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        best = min(best, time.perf_counter() - t0)
    return first, best


def make_bare(mj_model, n_steps: int):
    """jitted (P, 9) qpos -> final (qpos, qvel): bare mjx.step, zero forces, scan over steps."""
    from mujoco import mjx

    mx = mjx.put_model(mj_model)
    d0 = mjx.make_data(mx)

    def one(qpos):
        d = d0.replace(qpos=qpos, qfrc_applied=jnp.zeros_like(d0.qfrc_applied))

        def body(d, _):
            return mjx.step(mx, d), None

        d, _ = jax.lax.scan(body, d, None, length=n_steps)
        return d.qpos, d.qvel

    return jax.jit(jax.vmap(one)), d0


def substep_overrides(substeps: int) -> dict:
    """SimParams overrides for ``substeps``: the recording interval and the early-exit chunk
    made multiples of it (SimParams.check)."""
    import math
    return {"substeps": substeps, "decimation": math.lcm(10, substeps), "chunk": math.lcm(400, substeps)}


def _simulator(n_steps: int, dt: float, preset: str | None, substeps: int = 1):
    from jaxgait import simulation as S
    from jaxgait.params import SimParams

    over = substep_overrides(substeps)
    if preset is None:
        return S.Simulator(sim_params=SimParams(t_final=n_steps * dt, dt=dt, **over))
    from jaxgait.config import build_config
    from jaxgait.evaluate import build_simulator
    return build_simulator(build_config(preset=preset, overrides={"dt": dt}), None, t_final=n_steps * dt,
                           sim_overrides=over)


def bench(batches, n_steps: int, repeats: int, dt: float, seed: int = 0, preset: str | None = None,
          substeps=(1,)):
    """One row per batch size and ``SimParams.substeps`` value (multi-rate stepping: MJX once
    per that many steps), all against the same bare ``mjx.step``."""
    from jaxgait import simulation as S

    sims = {n: _simulator(n_steps, dt, preset, n) for n in substeps}
    sim = sims[substeps[0]]
    assert sim.n_steps == n_steps
    dev = jax.devices()[0]
    bare_fn, d0 = make_bare(sim.mj_model, n_steps)
    # memory carried per individual
    state = jax.eval_shape(lambda g: S.initial_state(sim.statics, sim.statics.spec.param_dict(g), sim.tables,
                                                     sim._q0, sim._qd0, jnp.asarray(sim.gait.speed, sim.dtype)),
                           jnp.asarray(sim.spec.default_genome(), sim.dtype))
    state_bytes, data_bytes = _nbytes(state), _nbytes(d0)
    rng = np.random.default_rng(seed)
    rows = []
    for P in batches:
        g = np.asarray(sim.spec.default_genome(), np.float32)
        s = g[None] * rng.uniform(0.8, 1.2, (P, g.size)).astype(np.float32)
        s = jax.device_put(jnp.asarray(s), dev)
        q = jax.device_put(jnp.zeros((P, 9), jnp.float32), dev)   # standing, legs straight
        bare_first, bare_t = _best(bare_fn, q, repeats)
        bare = P * n_steps / bare_t
        for n, sim_n in sims.items():
            full_first, full_t = _best(lambda x: sim_n.evaluate(x).x_final, s, repeats)
            full = P * n_steps / full_t
            row = {
                "batch": P, "substeps": n, "full_steps_per_s": full, "bare_mjx_steps_per_s": bare,
                "ratio": full / bare, "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
                "horizon": n_steps, "dt_s": dt, "full_s": full_t, "bare_s": bare_t,
                "full_compile_s": full_first - full_t, "bare_compile_s": bare_first - bare_t,
                "repeats": repeats, "state_bytes_per_individual": state_bytes,
                "mjx_data_bytes_per_individual": data_bytes,
            }
            try:
                stats = dev.memory_stats()
            except Exception:  # noqa: BLE001 - CPU backends may not implement it
                stats = None
            if stats and "peak_bytes_in_use" in stats:
                row["peak_device_bytes"] = int(stats["peak_bytes_in_use"])
                row["peak_device_bytes_per_individual"] = stats["peak_bytes_in_use"] / P
            rows.append(row)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gpu", action="store_true", help="GPU batch sizes 1024, 8192, 65536")
    ap.add_argument("--quick", action="store_true", help="CPU batch 64 only, short horizon")
    ap.add_argument("--json", action="store_true", help="one JSON object per batch size")
    ap.add_argument("--batches", type=int, nargs="+", help="override the batch sizes")
    ap.add_argument("--steps", type=int, help="steps per rollout (default 200 CPU, 1000 GPU, 100 quick)")
    ap.add_argument("--repeats", type=int, help="timed repeats after compilation (best of)")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--preset", default=None, help="config preset (controller, muscles); default: Simulator()")
    ap.add_argument("--substeps", type=int, nargs="+", default=[1],
                    help="SimParams.substeps values to time side by side (multi-rate stepping)")
    args = ap.parse_args(argv)
    if args.preset is not None:
        from jaxgait.config import PRESETS
        if args.preset not in PRESETS:
            ap.error(f"unknown preset {args.preset!r} (choose from {', '.join(sorted(PRESETS))})")

    if args.gpu:
        if jax.default_backend() != "gpu":
            raise SystemExit(f"--gpu: no GPU backend (jax.default_backend() = {jax.default_backend()})")
        batches, steps, repeats = GPU_BATCHES, 1000, 3
    elif args.quick:
        batches, steps, repeats = (64,), 100, 2
    else:
        batches, steps, repeats = CPU_BATCHES, 200, 3
    batches = tuple(args.batches or batches)
    steps = args.steps or steps
    repeats = args.repeats or repeats

    rows = bench(batches, steps, repeats, args.dt, preset=args.preset, substeps=tuple(args.substeps))
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return rows
    dev = rows[0]["device"]
    print(f"# rollout benchmark: {dev} ({machine_name()}, {jax.local_device_count()} device(s)), "
          f"{steps} steps of {args.dt * 1e3:g} ms, best of {repeats}, jax {jax.__version__}")
    print("| batch | substeps | full steps/s | bare mjx.step steps/s | ratio full/bare | full s | bare s | compile full / bare s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['batch']} | {r['substeps']} | {r['full_steps_per_s']:.3g} | {r['bare_mjx_steps_per_s']:.3g} "
              f"| {r['ratio']:.2f} | {r['full_s']:.3f} | {r['bare_s']:.3f} "
              f"| {r['full_compile_s']:.0f} / {r['bare_compile_s']:.0f} |")
    r = rows[0]
    print(f"memory per individual: SimState {r['state_bytes_per_individual']} B + MJX Data "
          f"{r['mjx_data_bytes_per_individual']} B = "
          f"{r['state_bytes_per_individual'] + r['mjx_data_bytes_per_individual']} B")
    for r in rows:
        if "peak_device_bytes" in r:
            print(f"  batch {r['batch']}: peak device memory {r['peak_device_bytes'] / 2**20:.1f} MiB "
                  f"= {r['peak_device_bytes_per_individual'] / 1024:.1f} KiB per individual")
    return rows


if __name__ == "__main__":
    main()
