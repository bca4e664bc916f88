"""Re-express a reflex run's best genome with per-muscle pre-stimulations (SCONE's C0 per muscle
and gait state) in place of [GH10]'s shared S_0, as a start for ``train --init-from``.

The reflex controller of [GH10] gives SOL, GAS, TA, BFSH and RF one pre-stimulation in stance
(``s0_stance``) and every muscle one in swing (``s0_swing``). So a search cannot keep the
soleus' stance tone without also driving the rectus femoris and the short-head biceps through
the whole stance, against Perry's bursts (55-66 % and 62-81 % of the cycle). This script writes
a run directory DST whose controller is SRC's plus the ``prestim`` part on the nine muscles,
with ``s0_stance`` and ``s0_swing`` fixed at 0 and their values moved onto the constants
``c0_stance_m`` (m in SOL GAS TA BFSH RF) and ``c0_swing_m`` (all nine), which become genes:
the same excitations, so the same gait up to round-off (check it with ``python -m
jaxgait.evaluate DST``). ``--zero`` then sets chosen constants to 0 (for example
``c0_stance_RF c0_stance_BFSH``), and ``--set GENE=VALUE`` any gene of the new layout. DST
holds only ``result.json`` (``best_s``, ``config``, ``derived_from``), no search history.

    python experiments/prestim_layout.py SRC DST [--zero GENE ...] [--set GENE=VALUE ...]
"""
from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from jaxgait.control.prestim import C0_MAX  # noqa: E402

PROG = "prestim_layout"
STANCE = ("SOL", "GAS", "TA", "BFSH", "RF")       # the muscles of s0_stance ([GH10] stance laws)
SWING = ("HFL", "GLU", "BFSH", "VAS", "TA", "SOL", "RF", "HAM", "GAS")   # every muscle's s0_swing
SHARED = ("s0_stance", "s0_swing")


def new_genes() -> list[str]:
    """The constants that replace the shared S_0, in genome order."""
    return [f"c0_stance_{m}" for m in STANCE] + [f"c0_swing_{m}" for m in SWING]


def relayout(cfg_dict: dict, values: dict, zero=(), set_values=None) -> tuple[dict, list[float]]:
    """(config dict, genome) of the re-expressed controller, given SRC's config dict and its
    gene values (name -> float); ``zero`` names constants set to 0, ``set_values`` (name ->
    float) any new gene's value. ValueError (one line) if SRC's controller is not a reflex one
    with both shared pre-stimulations as genes, or already has the prestim part, or a name is
    not a gene of the new layout."""
    d = copy.deepcopy(cfg_dict)
    c = d["controller"]
    if "reflex" not in c["parts"] or "prestim" in c["parts"]:
        raise ValueError(f"the controller must have the reflex part and no prestim part, got {c['parts']}")
    genes = list(c["genes"])
    if not all(g in genes for g in SHARED):
        raise ValueError(f"the genes must include {list(SHARED)}")
    added = new_genes()
    bad = [g for g in zero if g not in added]
    if bad:
        raise ValueError(f"--zero names {bad}, not among {added}")
    keep = [g for g in genes if g not in SHARED]
    c["parts"] = [*c["parts"], "prestim"]
    c["options"] = {**(c.get("options") or {}), "prestim": {"muscles": list(SWING)}}
    c["genes"] = keep + added
    c["values"] = {**(c.get("values") or {}), **{g: 0.0 for g in SHARED}}
    start = {**{g: values[g] for g in keep},
             **{g: (0.0 if g in zero else values["s0_stance" if "stance" in g else "s0_swing"])
                for g in added}}
    unknown = [g for g in (set_values or {}) if g not in start]
    if unknown:
        raise ValueError(f"--set names {unknown}, not genes of the new layout")
    start.update({g: float(v) for g, v in (set_values or {}).items()})
    s = d["search"]
    for key in ("lo", "hi"):                  # search bounds are per gene when they are a list
        if isinstance(s.get(key), list):
            old = dict(zip(genes, s[key]))
            s[key] = [old[g] for g in keep] + [0.0 if key == "lo" else C0_MAX] * len(added)
    return d, [float(start[g]) for g in c["genes"]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", help="a reflex run directory written by jaxgait.train")
    ap.add_argument("dst", help="the directory to write (must not hold a result.json)")
    ap.add_argument("--zero", nargs="*", default=[], metavar="GENE", help="constants set to 0")
    ap.add_argument("--set", nargs="*", default=[], metavar="GENE=VALUE", help="genes set to a value")
    a = ap.parse_args(argv)
    from jaxgait import evaluate as ev
    from jaxgait.config import TrainConfig
    from jaxgait.io import atomic_write_json

    r, genome, cfg = ev.read_run(PROG, a.src)
    dst = Path(a.dst)
    if (dst / "result.json").exists():
        print(f"{PROG}: error: {dst / 'result.json'} exists (choose another DST)", file=sys.stderr)
        return 2
    try:
        sets = {}
        for item in a.set:
            name, sep, v = item.partition("=")
            if not sep:
                raise ValueError(f"--set {item!r} is not GENE=VALUE")
            sets[name] = float(v)
        d, g = relayout(cfg.to_dict(), dict(zip(cfg.genes, map(float, genome))), a.zero, sets)
        new = TrainConfig.from_dict(d, source="re-expressed config")
        lo, hi = new.search.lo, new.search.hi                  # the search's bounds
        out = [n for n, x, l, h in zip(new.genes, g, lo, hi) if not l <= x <= h]
        if out:
            raise ValueError(f"genes outside their bounds: {out}")
    except ValueError as e:
        print(f"{PROG}: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    dst.mkdir(parents=True, exist_ok=True)
    atomic_write_json(dst / "result.json", {"best_s": g, "config": new.to_dict(),
                                     "derived_from": {"run": str(a.src), "zero": list(a.zero), "set": sets,
                                                      "script": "experiments/prestim_layout.py"}})
    print(f"{PROG}: wrote {dst / 'result.json'} ({len(g)} genes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
