"""Time-step convergence of the rollout (issue 3 §3): halve dt, compare trajectories.

The same scale vectors (the paper's s and s = 1, the estimated activations unscaled) are
simulated for ``--t-final`` seconds with the default "implicit" integrator at dt = 2, 1, 0.5,
0.25 and 0.125 ms, and with plain ``mjx.step`` ("mjx_euler") at 0.25 and 0.1 ms. Trajectories are recorded
every 2 ms and compared with the finest implicit run: the largest distance of the trunk COM
(mm) and the largest joint-angle difference (pitch and the 6 joints, deg) over the time before
either run falls.

    python experiments/convergence_dt.py                    # prints a markdown table
    python experiments/convergence_dt.py --write-docs       # also into docs/simulation.md
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

REC = 2e-3          # recording interval (s), common to every dt
BEGIN, END = "<!-- convergence_dt:begin -->", "<!-- convergence_dt:end -->"


def run(integrator: str, dt: float, s_batch: np.ndarray, t_final: float) -> dict:
    from jaxgait import simulation as S
    from jaxgait.params import SimParams

    dec = int(round(REC / dt))
    assert abs(dec * dt - REC) < 1e-12, (dt, REC)
    sim = S.Simulator(sim_params=SimParams(t_final=t_final, dt=dt, integrator=integrator, decimation=dec))
    t0 = time.perf_counter()
    out = sim.evaluate(jnp.asarray(s_batch), record=True)
    tr = out.trajectory
    res = {
        "integrator": integrator, "dt": dt,
        "time": np.asarray(tr["time"]), "com": np.asarray(tr["trunk_com"], np.float64),
        "q": np.asarray(tr["qpos"], np.float64)[..., 2:], "alive": np.asarray(tr["alive"]),
        "fall_time": np.asarray(out.fall_time), "fallen": np.asarray(out.fallen),
        "diverged": np.asarray(out.diverged), "strikes": np.asarray(out.heel_strikes),
        "x_final": np.asarray(out.x_final),
    }
    res["seconds"] = time.perf_counter() - t0
    return res


def compare(r: dict, ref: dict, i: int, t_max: float = np.inf) -> dict:
    n = min(r["com"].shape[1], ref["com"].shape[1])
    t_cmp = min(float(r["fall_time"][i]), float(ref["fall_time"][i]), t_max + 1e-9)
    # frames strictly before either run fell (both alive), on the common 2 ms grid
    ok = r["alive"][i, :n] & ref["alive"][i, :n] & (ref["time"][i, :n] <= t_cmp - 1e-9)
    if not ok.any():
        return {"t_cmp": 0.0, "com_mm": float("nan"), "ang_deg": float("nan")}
    dcom = np.linalg.norm(r["com"][i, :n] - ref["com"][i, :n], axis=-1)[ok]
    dang = np.abs(r["q"][i, :n] - ref["q"][i, :n]).max(axis=-1)[ok]
    return {"t_cmp": float(ref["time"][i, :n][ok].max()), "com_mm": 1e3 * float(dcom.max()),
            "ang_deg": float(np.rad2deg(dang.max()))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-final", type=float, default=0.5)
    ap.add_argument("--dts", type=float, nargs="+", default=[2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4],
                    help="implicit-integrator steps (s); the last (smallest) is the reference")
    ap.add_argument("--euler-dts", type=float, nargs="*", default=[2.5e-4, 1e-4],
                    help="plain mjx.step (mjx_euler) steps (s)")
    ap.add_argument("--t-early", type=float, default=0.2,
                    help="also report the deviations up to this time (before the falls begin)")
    ap.add_argument("--write-docs", action="store_true", help="write the table into docs/simulation.md")
    args = ap.parse_args(argv)

    from jaxgait.simulation import PAPER_S

    names = ["paper s", "s = 1"]
    s_batch = np.stack([np.asarray(PAPER_S, np.float32), np.ones(9, np.float32)])
    dts = sorted(args.dts, reverse=True)
    runs = [run("implicit", dt, s_batch, args.t_final) for dt in dts]
    runs += [run("mjx_euler", dt, s_batch, args.t_final) for dt in sorted(args.euler_dts, reverse=True)]
    ref = runs[len(dts) - 1]

    lines = [
        f"Reference: implicit, dt = {ref['dt'] * 1e3:g} ms; horizon {args.t_final:g} s; trajectories "
        f"compared every {REC * 1e3:g} ms up to the earlier fall of the two runs (t_cmp), and "
        f"up to t = {args.t_early:g} s (early).",
        "",
        "| integrator | dt (ms) | s | t_cmp (s) | max Δ trunk COM (mm) | max Δ angle (deg) "
        "| early Δ COM (mm) | early Δ angle (deg) | fall time (s) | heel strikes R/L | x_final (m) |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in runs:
        for i, name in enumerate(names):
            c = compare(r, ref, i)
            e = compare(r, ref, i, args.t_early)
            status = "diverged" if r["diverged"][i] else (f"{r['fall_time'][i]:.3f}" if r["fallen"][i] else "—")
            dcom = "ref" if r is ref else f"{c['com_mm']:.2f}"
            dang = "ref" if r is ref else f"{c['ang_deg']:.2f}"
            ecom = "ref" if r is ref else f"{e['com_mm']:.2f}"
            eang = "ref" if r is ref else f"{e['ang_deg']:.2f}"
            lines.append(
                f"| {r['integrator']} | {r['dt'] * 1e3:g} | {name} | {c['t_cmp']:.3f} | {dcom} | {dang} | {ecom} | {eang} | "
                f"{status} | {r['strikes'][i][0]}/{r['strikes'][i][1]} | {r['x_final'][i]:.3f} |")
    table = "\n".join(lines)
    print(table)
    if args.write_docs:
        doc = ROOT / "docs" / "simulation.md"
        text = doc.read_text()
        block = f"{BEGIN}\n{table}\n{END}"
        if BEGIN in text and END in text:
            text = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, text, flags=re.S)
        else:
            text += "\n" + block + "\n"
        doc.write_text(text)
        print(f"wrote {doc}")
    return runs


if __name__ == "__main__":
    main()
