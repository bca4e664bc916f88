"""The compacted early-exit rollout (``SimParams.compact_tile``, issue 12 §2) against the
whole-batch one on the populations a search really evaluated, side by side in one process.

``record``: runs ``python -m jaxgait.train`` (its arguments after ``--``) with every population
the search's cost is called on saved, per stage, to ``OUT/populations.npz`` (arrays ``s_K``:
(generations, P, D) of stage K = 1, 2, ...; the train run itself goes to ``OUT/run``). The
saving is a host callback, so the run takes no program from JAX's persistent cache
(``JAXGAIT_COMPILE_CACHE=off`` is set).

``replay``: for each stage (its config from ``OUT/run[/stageK]/result.json``), the cost of every
recorded population with ``compact_tile = 0`` and with ``--tile B --tiles T``, the two timed in
turn population by population after one compilation each; reports the seconds of each, their
ratio, the compilation times, how many costs agree bit for bit (float32: the batch a row is
stepped in moves its round-off, so a chaotic rollout may end elsewhere), and the work share
Σ fall_time / (P · max fall_time) of the whole-batch loop (``--work-share``).

``devices``: for each stage, the cost of every recorded population with the run's own settings
(its compaction included) split over 1 device and over ``--devices N`` devices of the CPU
(:func:`jaxgait.sharding.shard_evaluate`, as ``train`` runs it; the process makes N CPU devices,
:func:`jaxgait.sharding.expose_cpu_cores`), timed in turn population by population after one
compilation each; the same report.

    python experiments/compact_replay.py record OUT -- [train args]
    python experiments/compact_replay.py replay OUT [--tile 4 --tiles 4] [--json FILE]
    python experiments/compact_replay.py devices OUT [--devices 2] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def record(out: Path, train_args: list[str]) -> None:
    os.environ["JAXGAIT_COMPILE_CACHE"] = "off"
    import jax
    import numpy as np

    from jaxgait import simulation as S
    from jaxgait import train
    pops: list[list[np.ndarray]] = []
    original = S.Simulator._cost_impl

    def cost_impl(self, s_batch, early_exit=False, with_horizon=False):
        if early_exit and with_horizon:            # the search's generations (train.run_ga)
            jax.debug.callback(lambda s, tf: pops[-1].append(np.asarray(s)), s_batch, self.t_final)
        return original(self, s_batch, early_exit, with_horizon)

    S.Simulator._cost_impl = cost_impl
    original_stage = train.run_ga

    def run_ga(*a, **kw):
        pops.append([])
        return original_stage(*a, **kw)

    train.run_ga = run_ga
    out.mkdir(parents=True, exist_ok=True)
    try:
        train.main(train_args + ["--out", str(out / "run")])
    finally:
        np.savez(out / "populations.npz", **{f"s_{k + 1}": np.stack(p) for k, p in enumerate(pops) if p})


def _stage_dirs(run: Path) -> list[Path]:
    stages = sorted(run.glob("stage*"), key=lambda p: int(p.name[5:]))
    return stages + [run]


def _race(fns: dict, gens, k: int, each=None) -> tuple[dict, int]:
    """The two compiled costs ``fns`` (label -> function) of every population of stage k's
    ``gens`` (G, P, D), in turn population by population, timed: (seconds per label, how many
    costs the two agree on bit for bit). ``each(s)`` runs after each population, untimed."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    a, b = fns
    secs, equal = dict.fromkeys(fns, 0.0), 0
    for i, g in enumerate(gens):
        s = jnp.asarray(g, jnp.float32)
        costs, took = {}, {}
        for name, fn in fns.items():
            t0 = time.perf_counter()
            costs[name] = np.asarray(jax.block_until_ready(fn(s)))
            took[name] = time.perf_counter() - t0
            secs[name] += took[name]
        print(f"stage {k} generation {i + 1}: " + ", ".join(f"{n} {took[n]:.3f} s" for n in fns),
              file=sys.stderr, flush=True)
        equal += int(np.sum(costs[a] == costs[b]))
        if each is not None:
            each(s)
    return secs, equal


def _compiled(fn, x) -> tuple[object, float]:
    """(jax.jit(fn) compiled for x, its compilation time in s)."""
    import jax
    t0 = time.perf_counter()
    c = jax.jit(fn).lower(x).compile()
    return c, time.perf_counter() - t0


def _stages(out: Path):
    """(stage number, its config, its recorded populations (G, P, D)) of a recorded run."""
    import numpy as np

    from jaxgait.evaluate import read_result
    pops = np.load(out / "populations.npz")
    for k, d in enumerate(_stage_dirs(out / "run"), start=1):
        if f"s_{k}" not in pops:
            break
        yield k, read_result(d)[2], pops[f"s_{k}"]


def _report(res: dict, json_out: Path | None) -> dict:
    import jax
    res.update(jax=jax.__version__, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
    print(json.dumps({k: v for k, v in res.items() if k != "stages"}))
    if json_out:
        from jaxgait.io import atomic_write_text
        atomic_write_text(json_out, json.dumps(res, indent=2) + "\n")
    return res


def replay(out: Path, tile: int, tiles: int, json_out: Path | None, work_share: bool = False) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxgait.evaluate import build_simulator
    rows = []
    for k, cfg, gens in _stages(out):
        fns, compile_s = {}, {}
        x = jnp.asarray(gens[0], jnp.float32)
        for b, name in ((0, "whole batch"), (tile, "compacted")):
            sim = build_simulator(cfg, sim_overrides={"compact_tile": b, "compact_tiles": tiles})
            fns[name], compile_s[name] = _compiled(sim.cost_fn(early_exit=True), x)
        ev = jax.jit(lambda s: sim.evaluate(s).fall_time)
        work = []

        def share(s):                            # one more (uncompacted) evaluation
            ft = np.asarray(ev(s))
            work.append(float(ft.sum() / (ft.size * ft.max())))
        secs, equal = _race(fns, gens, k, share if work_share else None)
        rows.append({"stage": k, "t_final": cfg.sim.t_final, "generations": int(gens.shape[0]),
                     "population": int(gens.shape[1]), "whole_batch_s": secs["whole batch"],
                     "compacted_s": secs["compacted"], "ratio": secs["whole batch"] / secs["compacted"],
                     "compile_whole_s": compile_s["whole batch"], "compile_compacted_s": compile_s["compacted"],
                     "costs_bitwise_equal": equal, "costs": int(gens.shape[0] * gens.shape[1]),
                     "mean_work_share": float(np.mean(work)) if work else None})
        print(json.dumps(rows[-1]), flush=True)
    tot0 = sum(r["whole_batch_s"] for r in rows)
    tot1 = sum(r["compacted_s"] for r in rows)
    return _report({"tile": tile, "tiles": tiles, "stages": rows, "whole_batch_s": tot0, "compacted_s": tot1,
                    "ratio": tot0 / tot1}, json_out)


def replay_devices(out: Path, n: int, json_out: Path | None) -> dict:
    import jax
    import jax.numpy as jnp

    from jaxgait.evaluate import build_simulator
    from jaxgait.sharding import shard_evaluate
    assert len(jax.devices()) >= n, jax.devices()
    rows = []
    one, split = "1 device", f"{n} devices"
    for k, cfg, gens in _stages(out):
        sim = build_simulator(cfg)
        x = jnp.asarray(gens[0], jnp.float32)
        fns, compile_s = {}, {}
        for m, name in ((1, one), (n, split)):
            fns[name], compile_s[name] = _compiled(shard_evaluate(sim.cost_fn(early_exit=True), m), x)
        secs, equal = _race(fns, gens, k)
        rows.append({"stage": k, "t_final": cfg.sim.t_final, "generations": int(gens.shape[0]),
                     "population": int(gens.shape[1]), "one_device_s": secs[one], "split_s": secs[split],
                     "ratio": secs[one] / secs[split], "compile_one_s": compile_s[one],
                     "compile_split_s": compile_s[split], "costs_bitwise_equal": equal,
                     "costs": int(gens.shape[0] * gens.shape[1])})
        print(json.dumps(rows[-1]), flush=True)
    tot1 = sum(r["one_device_s"] for r in rows)
    totn = sum(r["split_s"] for r in rows)
    return _report({"devices": n, "stages": rows, "one_device_s": tot1, "split_s": totn, "ratio": tot1 / totn},
                   json_out)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    train_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, train_args = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", choices=("record", "replay", "devices"))
    p.add_argument("out", type=Path)
    p.add_argument("--tile", type=int, default=4)
    p.add_argument("--tiles", type=int, default=4)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--devices", type=int, default=2, help="devices: the CPU device count to split over")
    p.add_argument("--work-share", action="store_true", help="also the whole-batch loop's work share (one more evaluation per population)")
    a = p.parse_args(argv)
    if a.mode == "record":
        record(a.out, train_args)
    else:
        if not (a.out / "populations.npz").is_file():
            print(f"compact_replay.py: {a.out / 'populations.npz'}: no such file (run record first)", file=sys.stderr)
            return 2
        if a.mode == "devices":
            from jaxgait.sharding import expose_cpu_cores
            expose_cpu_cores(a.devices)          # before JAX's first operation
            replay_devices(a.out, a.devices, a.json)
        else:
            replay(a.out, a.tile, a.tiles, a.json, a.work_share)
    return 0


if __name__ == "__main__":
    sys.exit(main())
