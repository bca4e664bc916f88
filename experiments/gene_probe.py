"""Probe a saved run's best genome by changing a few genes at a time: for each variant, the robust
cost the search would see (``Simulator.cost``, all of the config's rollouts) and, from one nominal
recorded rollout, the gait metrics of ``jaxgait.evaluate`` (speed, stride, GRF peak, joint-angle
correlations, EMG agreement per muscle). All variants run in one batch.

    python experiments/gene_probe.py RUN_DIR [--config FILE] [--seconds T] [--out FILE.json] \\
        VARIANT [VARIANT ...]

A VARIANT is ``base`` (the run's genome) or comma-separated ``GENE=VALUE`` / ``GENE*=FACTOR``
changes, e.g. ``c0_stance_RF=0,c0_stance_BFSH=0`` or ``c0_swing_GAS*=0.5``. ``--config`` scores
the genome under another config (its cost and rollouts; e.g. a search's config before it is
run); where that config's genes differ from the run's, the genome is laid out as ``train
--init-from RUN_DIR`` would start it (the run's values by name, the other genes at the config's
values or defaults), so a new controller part can be probed from a saved walker; ``--seconds``
sets the nominal rollout's length (default: the config's t_final). One line per variant on
stdout; ``--out`` writes them all as JSON; ``--write DIR`` (one variant only) also writes
DIR/result.json with that variant's genome as ``best_s`` and the scored config, a start for
``train --init-from`` or a run for ``evaluate`` / ``experiments/robustness.sh``
(``derived_from`` names RUN_DIR and the variant).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PROG = "gene_probe"


def parse_variant(text: str, genes, genome) -> np.ndarray:
    """The genome of one VARIANT (module docstring); ValueError (one line) on a bad one."""
    g = np.array(genome, dtype=np.float64)
    if text == "base":
        return g
    index = {n: i for i, n in enumerate(genes)}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        scale = name.endswith("*")
        name = name.rstrip("*")
        if not sep or name not in index:
            raise ValueError(f"variant {text!r}: {item!r} is not GENE=VALUE or GENE*=FACTOR "
                             f"with GENE one of the run's genes")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"variant {text!r}: {value!r} is not a number") from None
        g[index[name]] = g[index[name]] * v if scale else v
    return g


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a directory written by jaxgait.train")
    ap.add_argument("variants", nargs="+", help="base, or GENE=VALUE,GENE*=FACTOR,...")
    ap.add_argument("--config", default=None, help="score under this config file (same genes)")
    ap.add_argument("--seconds", type=float, default=None, help="nominal rollout length (s)")
    ap.add_argument("--out", default=None, help="also write the results as JSON")
    ap.add_argument("--write", default=None, metavar="DIR",
                    help="with one variant: write DIR/result.json holding its genome")
    a = ap.parse_args(argv)

    import jax.numpy as jnp

    from jaxgait import evaluate as ev
    from jaxgait.config import ConfigError, build_config, load_config_file
    from jaxgait.io import atomic_write_json
    from jaxgait.train import UsageError, seeded_from

    _, genome, cfg = ev.read_run(PROG, a.run)
    try:
        if a.config is not None:
            other = build_config(file_values=load_config_file(a.config), source=a.config)
            if other.genes != cfg.genes:            # the run's values by name, the rest the config's
                other = seeded_from(other, Path(a.run))
                genome = other.controller.default_genome()
            cfg = other
        if a.write is not None and (len(a.variants) != 1 or (Path(a.write) / "result.json").exists()):
            raise ValueError("--write needs exactly one variant and a DIR without a result.json")
        if a.seconds is not None and not a.seconds > 0:
            raise ValueError(f"--seconds must be > 0, got {a.seconds}")
        lo, hi = np.asarray(cfg.search.lo), np.asarray(cfg.search.hi)     # the search's bounds
        genomes = np.stack([parse_variant(v, cfg.genes, genome) for v in a.variants])
        out = np.flatnonzero(np.any((genomes < lo) | (genomes > hi), axis=1))
        if out.size:
            raise ValueError(f"variant {a.variants[out[0]]!r} leaves the genes' bounds")
    except (ValueError, ConfigError, OSError, UsageError) as e:
        print(f"{PROG}: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    gait = ev.load_gait_data(cfg.run.data)
    g32 = jnp.asarray(genomes, jnp.float32)
    sim = ev.build_simulator(cfg, gait)
    robust = np.asarray(sim.cost(g32))
    if a.seconds is not None:                     # the nominal rollout's own horizon
        sim = ev.build_simulator(cfg, gait, t_final=a.seconds)
    summary = ev.recorded_rollout(sim, genomes)
    rows = []
    for i, v in enumerate(a.variants):
        m = ev.run_metrics(summary, sim, i, cost_robust=float(robust[i]))
        rows.append({"variant": v, **m})
        jc = m.get("joint_angle_corr") or {}
        per = m.get("emg_agreement_per_muscle") or {}
        f = lambda x, p=2: "-" if x is None else f"{x:.{p}f}"          # noqa: E731
        print(f"{v}: robust {robust[i]:.3f} | fall {f(m['fall_time_s'])} v {f(m['mean_speed_mps'])} "
              f"stride {f(m.get('stride_time_s'))} grf {f(m.get('grf_vertical_peak_bw'))} "
              f"corr {'/'.join(f(x) for x in jc.values()) or '-'} EMG {f(m.get('emg_agreement'), 3)} "
              f"[{' '.join(f'{k[:4]} {x:.2f}' for k, x in per.items())}]", flush=True)
    if a.write:
        Path(a.write).mkdir(parents=True, exist_ok=True)
        atomic_write_json(Path(a.write) / "result.json",
                          {"best_s": [float(x) for x in genomes[0]], "config": cfg.to_dict(),
                           "derived_from": {"run": a.run, "variant": a.variants[0], "config": a.config,
                                            "script": "experiments/gene_probe.py"}})
    if a.out:
        atomic_write_json(a.out, {"run": a.run, "config": a.config, "seconds": sim.sim_params.t_final,
                                  "variants": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
