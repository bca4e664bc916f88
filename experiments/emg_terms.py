"""The three EMG cost terms of saved runs, beside their EMG agreement: the EMG-timing term
(``[cost] lam_emg``: activation outside Perry 1992's bursts), the burst contrast
(``lam_emg_burst``: each muscle's mean activation outside its bursts against inside) and the
soft agreement (``lam_emg_agree``: 1 - the agreement of the phase-binned activations), from one
nominal rollout of each run's best genome with the terms switched on (they observe the rollout
without changing it), to calibrate their weights against a run's cost.

    python experiments/emg_terms.py RUN_DIR [RUN_DIR ...] [--seconds T]

Prints one line per run (T s, default 16: the robust searches' horizon): emg_off, emg_burst,
emg_disagree,
and the EMG agreement and per-muscle scores of the run's recorded metrics (``result.json``).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PROG = "emg_terms"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="directories written by jaxgait.train")
    ap.add_argument("--seconds", type=float, default=16.0, help="rollout length (s), default 16")
    a = ap.parse_args(argv)
    if not a.seconds > 0:
        print(f"{PROG}: error: --seconds must be > 0, got {a.seconds}", file=sys.stderr)
        return 2

    import jax.numpy as jnp

    from jaxgait import evaluate as ev

    for run in a.runs:
        r, genome, cfg = ev.read_run(PROG, run)                   # exit 2 on a bad run
        m = r.get("metrics") or {}
        cfg = dataclasses.replace(cfg, cost=dataclasses.replace(cfg.cost, lam_emg=1.0, lam_emg_burst=1.0,
                                                                  lam_emg_agree=1.0))
        sim = ev.build_simulator(cfg, ev.load_gait_data(cfg.run.data), t_final=a.seconds)
        s = sim.evaluate(jnp.asarray(genome, jnp.float32)[None])
        per = " ".join(f"{k[:4]} {v:.2f}" for k, v in m.get("emg_agreement_per_muscle", {}).items())
        fall = float(s.fall_time[0])
        print(f"{run}: {a.seconds:g} s (fall {fall:.2f} s): emg_off {float(s.emg_off[0]):.4f}, "
              f"emg_burst {float(s.emg_burst[0]):.4f}, emg_disagree {float(s.emg_disagree[0]):.4f} "
              f"(agreement {1 - float(s.emg_disagree[0]):.3f}); EMG agreement {m.get('emg_agreement', float('nan')):.3f} ({per})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
