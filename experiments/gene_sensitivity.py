"""Which genes move a walker's cadence, speed and heel-strike load? (issue 10 §4)

Re-simulates a run's best genome together with one-gene variations of it, all in one batched
rollout: each gene g_i moved by d × (hi_i − lo_i) for every d of ``--steps`` (clipped to the
gene's bounds), the other genes as saved. For every variant it reports the fall time, mean
speed, the stride time and the vertical GRF peak per step over the last strides
(:func:`jaxgait.gaitmetrics.gait_metrics`, the rule of ``evaluate``), the joint-angle
correlations and the nominal cost, so the genes that move the stride towards the data's 0.99 s
without a fall can be read off one table.

    python experiments/gene_sensitivity.py RUN_DIR [--seconds 8] [--steps -0.1 -0.05 0.05 0.1]
        [--genes NAME ...] [--out FILE]

``--random N --sigma S [--seed K]`` instead samples N genomes about the saved one, every gene
g_i + S (hi_i − lo_i) z (z ~ N(0, 1), clipped to the bounds; with ``--genes``, only those genes
move; the first row is the saved genome),
and lists the walkers (no fall) by stride time: how far the cadence is from the saved gait's
in a whole neighbourhood, not along one gene at a time.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

KEYS = ("fall_time_s", "mean_speed_mps", "stride_time_s", "grf_vertical_peak_bw", "cost_nominal")


def variants(genome: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps, index) -> tuple:
    """(V, D) genomes: the saved one first, then gene i moved by d (hi_i − lo_i) for each
    (i, d) of ``index`` × ``steps``; and the (i, d) label of each row (None for the first)."""
    rows, labels = [genome.copy()], [None]
    for i in index:
        for d in steps:
            g = genome.copy()
            g[i] = np.clip(g[i] + d * (hi[i] - lo[i]), lo[i], hi[i])
            rows.append(g)
            labels.append((int(i), float(d)))
    return np.stack(rows), labels


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a train --out directory")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--steps", type=float, nargs="+", default=[-0.1, -0.05, 0.05, 0.1],
                    help="moves, as fractions of each gene's range")
    ap.add_argument("--genes", nargs="*", default=None, help="only these genes (default: all)")
    ap.add_argument("--random", type=int, default=0, metavar="N", help="N random genomes instead")
    ap.add_argument("--sigma", type=float, default=0.05, help="--random: spread, fraction of range")
    ap.add_argument("--seed", type=int, default=0, help="--random: sampling seed")
    ap.add_argument("--out", default=None, help="write the rows as JSON here (atomically)")
    a = ap.parse_args(argv)
    if a.random < 0 or a.sigma <= 0 or a.seconds <= 0:
        print("gene_sensitivity: --random must be >= 0, --sigma and --seconds > 0", file=sys.stderr)
        return 2

    from jaxgait import evaluate as ev
    from jaxgait.io import atomic_write_json

    _, genome, cfg = ev.read_run("gene_sensitivity", a.run)        # exit 2 on a bad run
    names = gene_labels(cfg)
    lo = np.broadcast_to(np.asarray(cfg.search.lo, np.float64), genome.shape)
    hi = np.broadcast_to(np.asarray(cfg.search.hi, np.float64), genome.shape)
    unknown = sorted(set(a.genes or ()) - set(names))
    if unknown:
        print(f"gene_sensitivity: unknown gene(s) {unknown}; the run has {names}", file=sys.stderr)
        return 2
    index = [i for i, n in enumerate(names) if a.genes is None or n in a.genes]
    if a.random:
        genomes = sampled(np.asarray(genome, np.float64), lo, hi, a.random, a.sigma, a.seed, index)
        labels = [None] + [("random", k) for k in range(1, a.random)]
    else:
        genomes, labels = variants(np.asarray(genome, np.float64), lo, hi, a.steps, index)
    sim = ev.build_simulator(cfg, ev.load_gait_data(cfg.run.data), t_final=a.seconds)
    t0 = time.perf_counter()
    summary = ev.recorded_rollout(sim, genomes)
    wall = time.perf_counter() - t0
    rows = []
    for k, lab in enumerate(labels):
        m = ev.run_metrics(summary, sim, k)
        one = lab is not None and lab[0] != "random"
        row = {"gene": names[lab[0]] if one else (lab[0] if lab else None),
               "move": lab[1] if lab else None,
               "value": float(genomes[k, lab[0]]) if one else None,
               **{key: m.get(key) for key in KEYS},
               "joint_angle_corr": m.get("joint_angle_corr")}
        rows.append(row)
    base = rows[0]
    print(f"{len(rows)} rollouts of {a.seconds} s in {wall:.1f} s (compile included)")
    print(f"saved genome: fall {base['fall_time_s']}, speed {base['mean_speed_mps']:.3f}, "
          f"stride {base['stride_time_s']}, GRF {base['grf_vertical_peak_bw']}")
    fmt = lambda x: "—" if x is None else f"{x:.3f}"           # noqa: E731
    if a.random:
        walk = sorted((r for r in rows[1:] if r["fall_time_s"] is None and r["stride_time_s"]),
                      key=lambda r: r["stride_time_s"])
        print(f"{len(walk)} of {a.random - 1} samples walk {a.seconds} s; the 10 shortest strides:")
        for r in walk[:10]:
            c = r["joint_angle_corr"] or {}
            print(f"  #{r['move']:<5d} stride {fmt(r['stride_time_s'])} s, speed "
                  f"{fmt(r['mean_speed_mps'])} m/s, GRF {fmt(r['grf_vertical_peak_bw'])} BW, "
                  f"corr {'/'.join(fmt(c.get(j)) for j in ('hip', 'knee', 'ankle'))}")
    else:
        print_table(rows, fmt)
    if a.out:
        atomic_write_json(a.out, {"run": str(a.run), "seconds": a.seconds, "steps": a.steps,
                                  "random": a.random, "sigma": a.sigma, "seed": a.seed,
                                  "genes": [names[i] for i in index],
                                  "wall_s": wall, "rows": rows})
    return 0


def print_table(rows, fmt) -> None:
    print(f"{'gene':14s} {'move':>6s} {'value':>7s} {'fall':>6s} {'speed':>6s} {'stride':>6s} {'GRF':>6s}")
    for r in rows[1:]:
        print(f"{r['gene']:14s} {r['move']:+6.2f} {r['value']:7.3f} {fmt(r['fall_time_s']):>6s} "
              f"{fmt(r['mean_speed_mps']):>6s} {fmt(r['stride_time_s']):>6s} "
              f"{fmt(r['grf_vertical_peak_bw']):>6s}")


def sampled(genome, lo, hi, n: int, sigma: float, seed: int, index=None) -> np.ndarray:
    """(n, D): the saved genome, then n − 1 samples g + sigma (hi − lo) z, clipped to [lo, hi];
    z is zero outside the genes of ``index`` (None: all genes move)."""
    z = np.random.default_rng(seed).standard_normal((n, genome.size))
    if index is not None:
        z[:, np.setdiff1d(np.arange(genome.size), index)] = 0.0
    out = np.clip(genome[None] + sigma * (hi - lo) * z, lo, hi)
    out[0] = genome
    return out


def gene_labels(cfg) -> list[str]:
    """One name per genome element: a gene of size n > 1 gives NAME[0] … NAME[n-1]."""
    out = []
    for name, n, _, _ in cfg.controller.layout():
        out += [name] if n == 1 else [f"{name}[{j}]" for j in range(n)]
    return out


if __name__ == "__main__":
    sys.exit(main())
