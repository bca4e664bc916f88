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

    python experiments/compact_replay.py record OUT -- [train args]
    python experiments/compact_replay.py replay OUT [--tile 4 --tiles 4] [--json FILE]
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


def replay(out: Path, tile: int, tiles: int, json_out: Path | None, work_share: bool = False) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxgait.evaluate import build_simulator, read_result
    pops = np.load(out / "populations.npz")
    rows = []
    for k, d in enumerate(_stage_dirs(out / "run"), start=1):
        if f"s_{k}" not in pops:
            break
        _, _, cfg = read_result(d)
        gens = pops[f"s_{k}"]
        fns, compile_s = {}, {}
        for b in (0, tile):
            sim = build_simulator(cfg, sim_overrides={"compact_tile": b, "compact_tiles": tiles})
            t0 = time.perf_counter()
            fns[b] = jax.jit(sim.cost_fn(early_exit=True)).lower(jnp.asarray(gens[0], jnp.float32)).compile()
            compile_s[b] = time.perf_counter() - t0
        ev = jax.jit(lambda s: sim.evaluate(s).fall_time) if work_share else None
        secs = {0: 0.0, tile: 0.0}
        equal, work = 0, []
        for i, g in enumerate(gens):
            s = jnp.asarray(g, jnp.float32)
            costs, took = {}, {}
            for b in (0, tile):
                t0 = time.perf_counter()
                costs[b] = np.asarray(jax.block_until_ready(fns[b](s)))
                took[b] = time.perf_counter() - t0
                secs[b] += took[b]
            print(f"stage {k} generation {i + 1}: whole batch {took[0]:.3f} s, compacted {took[tile]:.3f} s",
                  file=sys.stderr, flush=True)
            equal += int(np.sum(costs[0] == costs[tile]))
            if work_share:                       # one more (uncompacted) evaluation
                ft = np.asarray(ev(s))
                work.append(float(ft.sum() / (ft.size * ft.max())))
        rows.append({"stage": k, "t_final": cfg.sim.t_final, "generations": int(gens.shape[0]),
                     "population": int(gens.shape[1]), "whole_batch_s": secs[0], "compacted_s": secs[tile],
                     "ratio": secs[0] / secs[tile], "compile_whole_s": compile_s[0],
                     "compile_compacted_s": compile_s[tile], "costs_bitwise_equal": equal,
                     "costs": int(gens.shape[0] * gens.shape[1]), "mean_work_share": float(np.mean(work)) if work else None})
        print(json.dumps(rows[-1]), flush=True)
    tot0 = sum(r["whole_batch_s"] for r in rows)
    tot1 = sum(r["compacted_s"] for r in rows)
    res = {"tile": tile, "tiles": tiles, "stages": rows, "whole_batch_s": tot0, "compacted_s": tot1,
           "ratio": tot0 / tot1, "jax": jax.__version__, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print(json.dumps({k: v for k, v in res.items() if k != "stages"}))
    if json_out:
        from jaxgait.io import atomic_write_text
        atomic_write_text(json_out, json.dumps(res, indent=2) + "\n")
    return res


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    train_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, train_args = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", choices=("record", "replay"))
    p.add_argument("out", type=Path)
    p.add_argument("--tile", type=int, default=4)
    p.add_argument("--tiles", type=int, default=4)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--work-share", action="store_true", help="also the whole-batch loop's work share (one more evaluation per population)")
    a = p.parse_args(argv)
    if a.mode == "record":
        record(a.out, train_args)
    else:
        if not (a.out / "populations.npz").is_file():
            print(f"compact_replay.py: {a.out / 'populations.npz'}: no such file (run record first)", file=sys.stderr)
            return 2
        replay(a.out, a.tile, a.tiles, a.json, a.work_share)
    return 0


if __name__ == "__main__":
    sys.exit(main())
