"""Collect draws of a staged search (experiments/cpu_draws.sh or xeon_draws.sh) into one JSON.

For each DIR/sN: the wall and bare ``mjx.step`` rate from DIR/log.txt (and DIR/bare.txt), each
stage's generations, best-ever cost and selection (OUT/stage1, OUT/stage2, ..., OUT), and the
30 s alone evaluation with its round-off replicas (DIR/sN/eval30.json). A draw cut off before
its result was written is listed with the last stage it finished.

Usage: python experiments/collect_draws.py --label TEXT --machine TEXT DIR [DIR ...] > FILE.json
"""
import argparse
import json
import re
import sys
from pathlib import Path

EVAL_KEYS = ("fall_time_s", "mean_speed_mps", "stride_time_s", "grf_vertical_peak_bw",
             "joint_angle_corr", "emg_agreement", "reserve_rms_nm")


def _bare(text: str, default=None):
    """The batch-64 rate of the first gpu_bare_step.py JSON in ``text`` (``default`` if none)."""
    m = re.search(r"\{.*\}", text)
    return json.loads(m.group(0))["bare_mjx_step_steps_per_s"]["64"] if m else default


def _log(dir_: Path) -> dict:
    """seed -> {"rc", "wall_s", "calls", "bare"} from DIR/log.txt (and one DIR/bare.txt for all).
    A draw cut off and resumed (xeon_draws.sh) has a line per call: its wall is their sum, its rc
    the last call's."""
    bare_all = _bare((dir_ / "bare.txt").read_text()) if (dir_ / "bare.txt").exists() else None
    rows = {}
    for line in (dir_ / "log.txt").read_text().splitlines() if (dir_ / "log.txt").exists() else []:
        m = re.match(r"seed (\d+) rc=(\d+) wall=(\d+)s", line)
        if not m:
            continue
        seed = int(m.group(1))
        before = rows.get(seed, {"wall_s": 0, "calls": 0})
        rows[seed] = {"rc": int(m.group(2)), "wall_s": before["wall_s"] + int(m.group(3)),
                      "calls": before["calls"] + 1, "bare_64": _bare(line, bare_all)}
    return rows


def _stages(run: Path) -> list:
    """Each finished stage's generations, best-ever cost and chosen candidate, in order."""
    dirs = sorted(run.glob("stage*"), key=lambda p: int(p.name[5:])) + [run]
    out = []
    for d in dirs:
        f = d / "result.json"
        if not f.exists():
            continue
        r = json.loads(f.read_text())
        sel = r.get("selection") or {}
        chosen = sel.get("candidates", [{}])[sel["chosen"]] if "chosen" in sel else {}
        out.append({"stage": d.name if d != run else "last", "generations": r["generations_done"],
                    "best_ever": min(r["cost_history"]["best_ever"]),
                    "chosen_generation": chosen.get("generation"), "chosen_cost": chosen.get("cost")})
    return out


def draw(dir_: Path, seed: int, log: dict) -> dict:
    run = dir_ / f"s{seed}"
    row = {"seed": seed, **log.get(seed, {}), "stages": _stages(run)}
    ev = run / "eval30.json"
    text = ev.read_text() if ev.exists() else ""
    if text.strip():
        e = json.loads(text[text.index("{"):])
        row.update({k: e.get(k) for k in EVAL_KEYS})
        row["replicas_walked_30s"] = e["replicas"]["walked_full_horizon"]
        row["replica_fall_times_s"] = e["replicas"]["fall_times_s"]
    else:
        row["cut_off"] = True
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--label", required=True)
    p.add_argument("--machine", required=True)
    p.add_argument("--command", default="")
    p.add_argument("dirs", nargs="+", type=Path)
    a = p.parse_args(argv)
    draws = []
    for d in a.dirs:
        if not d.is_dir():
            print(f"collect_draws: {d} is not a directory", file=sys.stderr)
            return 2
        log = _log(d)
        seeds = sorted({int(s.name[1:]) for s in d.glob("s*") if s.is_dir() and s.name[1:].isdigit()})
        draws += [{"dir": d.name, **draw(d, s, log)} for s in seeds]
    json.dump({"label": a.label, "machine": a.machine, "command": a.command, "draws": draws},
              sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
