"""``python -m jaxgait.evaluate OUT_DIR [--seconds T]``: re-simulate a saved result.

Reads ``OUT_DIR/result.json`` (``best_s`` and ``config``), simulates the best s for T seconds
(default: the config's t_final) and prints one JSON object with the keys of ``metrics.json``:

* ``distance_m``          forward travel of the trunk COM up to t_f or the fall (m);
* ``mean_speed_mps``      its mean forward speed (m/s);
* ``heel_strikes``        [right, left] heel strikes;
* ``fall_time_s``         time of the fall (s), null when it did not fall;
* ``trunk_height_min_m``, ``trunk_height_max_m``  extremes of the trunk COM height (m);
* ``cost``                the GA cost C of the run (:mod:`jaxgait.cost`);
* ``t_final_s``           the simulated horizon (s);
* ``reserve_rms_nm``, ``muscle_rms_nm``  RMS (over time and the 6 leg joints) of the reserve
  actuators' torques (0 unless ControllerParams.reserve) and of the muscles' torques (N·m).

A missing or corrupt OUT_DIR gives a one-line error on stderr and exit code 2.
This module also holds the helpers shared with :mod:`jaxgait.train`: :func:`load_gait_data`,
:func:`build_simulator` and :func:`metrics_from_summary`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from .config import N_S, ConfigError, TrainConfig
from .io import read_json

PROG = "jaxgait.evaluate"

METRIC_KEYS = ("distance_m", "mean_speed_mps", "heel_strikes", "fall_time_s",
               "trunk_height_min_m", "trunk_height_max_m", "cost", "t_final_s",
               "reserve_rms_nm", "muscle_rms_nm")


class DataError(ValueError):
    """A gait data file that cannot be used (one-line message)."""


class UsageError(ValueError):
    """Bad command-line input (one-line message, exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors as one line (exit code 2 via UsageError)."""

    def error(self, message):  # noqa: D401
        raise UsageError(message.splitlines()[0])


# --------------------------------------------------------------------------------------------
# Shared helpers
# --------------------------------------------------------------------------------------------

def load_gait_data(path):
    """The GaitData of ``path`` (None: None, i.e. the simulator's embedded default).

    Raises DataError (one line) for a missing, unreadable or malformed file.
    """
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        raise DataError(f"gait data file {p}: no such file")
    from . import gaitdata
    try:
        return gaitdata.load_gait(p)
    except (gaitdata.GaitDataError, ValueError, OSError, KeyError, IndexError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise DataError(msg if str(p) in msg else f"gait data file {p}: {msg}") from None


def build_simulator(cfg: TrainConfig, gait=None, *, t_final: float | None = None):
    """The Simulator of a config (gait None: the embedded default data)."""
    from .simulation import Simulator
    return Simulator(gait, sim_params=cfg.sim_params(t_final), controller=cfg.controller_params(),
                     cost_params=cfg.cost_params(), muscle_params=cfg.muscle_params())


def _item(x, index: int):
    a = np.asarray(x)
    return a[index] if a.ndim > 0 else a


def metrics_from_summary(summary, sim, index: int = 0) -> dict:
    """The metrics of individual ``index`` of a (batched) Summary, as plain JSON-able values."""
    from .cost import cost as cost_of

    t_f = float(_item(summary.t_final, index))
    fell = bool(_item(summary.fallen, index)) or bool(_item(summary.diverged, index))
    t_end = float(_item(summary.fall_time, index))
    speed = float(_item(summary.mean_speed, index))
    x_init = getattr(summary, "x_init", None)
    if x_init is not None:
        distance = float(_item(summary.x_final, index)) - float(_item(x_init, index))
    else:        # mean_speed is (x_final - x_init) / (time run, up to the fall)
        distance = speed * min(t_end, t_f)
    summary_costs = cost_of(summary, sim.l_dist, getattr(sim, "cost_params", None) or _default_cp())
    strikes = np.asarray(_item(summary.heel_strikes, index)).astype(int).tolist()

    def f(x):
        x = float(x)
        return x if math.isfinite(x) else None

    return {
        "distance_m": f(distance),
        "mean_speed_mps": f(speed),
        "heel_strikes": strikes,
        "fall_time_s": f(t_end) if fell else None,
        "trunk_height_min_m": f(_item(summary.y_min, index)),
        "trunk_height_max_m": f(_item(summary.y_max, index)),
        "cost": f(_item(summary_costs, index)),
        "t_final_s": f(t_f),
        "reserve_rms_nm": f(_item(summary.reserve_rms, index)),
        "muscle_rms_nm": f(_item(summary.muscle_rms, index)),
    }


def _default_cp():
    from .params import CostParams
    return CostParams()


# --------------------------------------------------------------------------------------------
# Reading a saved result
# --------------------------------------------------------------------------------------------

def read_result(out_dir) -> tuple[dict, np.ndarray, TrainConfig]:
    """(result dict, best genome (9 + tuned,), config) of a run directory; ValueError (one line)."""
    d = Path(out_dir)
    if not d.is_dir():
        raise ValueError(f"{d}: no such directory")
    result = read_json(d / "result.json")
    if not isinstance(result, dict) or "best_s" not in result or "config" not in result:
        raise ValueError(f"{d / 'result.json'}: not a jaxgait result (needs best_s and config)")
    try:
        s = np.asarray(result["best_s"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{d / 'result.json'}: best_s is not a list of numbers") from None
    if not isinstance(result["config"], dict):
        raise ValueError(f"{d / 'result.json'}: config must be an object")
    cfg = TrainConfig.from_dict(result["config"], source=f"{d / 'result.json'} config")
    if s.shape != (cfg.genome_dim,) or not np.all(np.isfinite(s)):
        raise ValueError(f"{d / 'result.json'}: best_s must be {cfg.genome_dim} finite numbers "
                         f"(9 scales + {len(cfg.tuned)} tuned gains)")
    return result, s, cfg


def evaluate_result(out_dir, seconds: float | None = None) -> dict:
    """Re-simulate the best s of a run directory and return its metrics."""
    import jax.numpy as jnp

    _, s, cfg = read_result(out_dir)
    t = cfg.t_final if seconds is None else float(seconds)
    gait = load_gait_data(cfg.data)
    sim = build_simulator(cfg, gait, t_final=t)
    summary = sim.evaluate(jnp.asarray(s, jnp.float32)[None])
    return metrics_from_summary(summary, sim)


def main(argv=None) -> int:
    parser = _Parser(prog=f"python -m {PROG}", description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", metavar="OUT_DIR", help="a directory written by jaxgait.train")
    parser.add_argument("--seconds", type=float, default=None,
                        help="simulated time (s); default: the run's t_final")
    try:
        args = parser.parse_args(argv)
        if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
            raise UsageError(f"--seconds must be > 0, got {args.seconds}")
        read_result(args.out_dir)                           # validate before any heavy import
    except SystemExit as e:                                  # --help
        return int(e.code or 0)
    except (UsageError, ConfigError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    try:
        metrics = evaluate_result(args.out_dir, args.seconds)
    except DataError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(metrics))
    return 0


if __name__ == "__main__":
    sys.exit(main())
