"""Fit Fourier series to the Winter (2009) appendix gait cycle and write the project's data file.

Usage::

    python experiments/fit_gait_data.py REFERENCE_CSV [--harmonics K]
        [--angle-harmonics K] [--moment-harmonics K] [--grf-harmonics K]
        [--out data/winter2009_gait_fourier.csv]

REFERENCE_CSV is the derived Winter table (``normal_sagittal.csv``: columns ``pct`` 0..100 in
steps of 1, angles in deg, angle-aligned internal moments in N·m/kg, GRF in BW). Each quantity is
fitted over one cycle (period 100 %) by least squares over all 101 rows, with rows 0 % and
100 % weighted 1/2 each: they are the same instant of a periodic series, and the raw trial is
not exactly periodic (e.g. hip moment -0.96 at 0 %, the heel-strike transient, and -0.05 at
100 %), so the series at 0 % is aimed at the mean of the two. Residuals (fit - data) are
reported over all 101 rows (RMS, max) and over the interior rows 1..99 % (max), printed and
written into the output header.

The metadata (body mass, speed, stride time, toe-off) are not in the table; the defaults are the
values of the reference folder's README (Winter 2009 appendix: 56.7 kg; stride 1.415 m in
0.987 s, 1.43 m/s; right toe-off at frame 70 = 60.9 %) and can be changed with options.
"""
from __future__ import annotations

import argparse
import hashlib
import shlex
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jaxgait.gaitdata import (  # noqa: E402
    ANGLE_COLUMNS, GRF_COLUMNS, MOMENT_COLUMNS, QUANTITIES, GaitDataError,
    fourier_eval, fourier_fit, read_csv_columns,
)

UNITS = {**{q: "deg" for q in ANGLE_COLUMNS}, **{q: "N*m/kg" for q in MOMENT_COLUMNS},
         **{q: "BW" for q in GRF_COLUMNS}}


def fit(pct: np.ndarray, data: dict, harmonics: dict) -> tuple[dict, dict]:
    coeffs, res = {}, {}
    for q in QUANTITIES:
        y = data[q]
        c = fourier_fit(pct, y, harmonics[q])
        r = fourier_eval(c, pct) - y
        interior = (pct > 0) & (pct < 100)
        i_max = int(np.argmax(np.abs(r)))
        res[q] = dict(harmonics=c.shape[0] - 1, rms=float(np.sqrt(np.mean(r ** 2))),
                      max=float(np.abs(r).max()), max_at=float(pct[i_max]),
                      max_interior=float(np.abs(r[interior]).max()), unit=UNITS[q])
        coeffs[q] = c
    return coeffs, res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("reference_csv", help="Winter (2009) appendix cycle, e.g. normal_sagittal.csv")
    ap.add_argument("--harmonics", type=int, default=None, help="K for every quantity (overrides the three below)")
    ap.add_argument("--angle-harmonics", type=int, default=8)
    ap.add_argument("--moment-harmonics", type=int, default=12)
    ap.add_argument("--grf-harmonics", type=int, default=12)
    ap.add_argument("--out", default="data/winter2009_gait_fourier.csv")
    ap.add_argument("--body-mass", type=float, default=56.7, help="kg (Winter appendix subject)")
    ap.add_argument("--speed", type=float, default=1.43, help="m/s (stride 1.415 m / 0.987 s)")
    ap.add_argument("--stride-time", type=float, default=0.987, help="s (HCR frame 28 -> 97)")
    ap.add_argument("--toe-off-pct", type=float, default=60.9, help="%% of the cycle (TOR frame 70)")
    args = ap.parse_args(argv)

    src = Path(args.reference_csv)
    try:
        _, data = read_csv_columns(src, ("pct",) + QUANTITIES, index_column="pct")
    except GaitDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    pct = data["pct"]
    if pct[0] != 0 or pct[-1] != 100:
        print(f"error: {src}: pct must run from 0 to 100", file=sys.stderr)
        return 2

    harm = {}
    for q in QUANTITIES:
        group = args.angle_harmonics if q in ANGLE_COLUMNS else (
            args.moment_harmonics if q in MOMENT_COLUMNS else args.grf_harmonics)
        harm[q] = args.harmonics if args.harmonics is not None else group
    coeffs, res = fit(pct, data, harm)

    print(f"Fourier fit of {src} ({len(pct)} rows, period 100 %, rows 0 and 100 weighted 1/2)")
    print(f"{'quantity':26s} {'K':>3s} {'RMS':>9s} {'max':>9s} {'at %':>5s} {'max 1-99%':>10s}  unit")
    for q in QUANTITIES:
        r = res[q]
        print(f"{q:26s} {r['harmonics']:3d} {r['rms']:9.4f} {r['max']:9.4f} {r['max_at']:5.0f} "
              f"{r['max_interior']:10.4f}  {r['unit']}")

    sha = hashlib.sha256(src.read_bytes()).hexdigest()
    cmd = "python experiments/fit_gait_data.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    header = [
        "# jaxgait default gait cycle: Fourier series fitted to one trial of normal walking",
        "# source: Winter D.A. (2009) Biomechanics and Motor Control of Human Movement, 4th ed., Wiley,"
        " Appendix A, Tables A.4 (joint angles) and A.5 (reaction forces and moments); one trial of one adult,"
        " right heel strike (frame 28) to the next right heel strike (frame 97)",
        f"# input: {src.name} (sha256 {sha})",
        "# conventions: right leg; pct 0 = right heel strike, 100 = next right heel strike; angles deg,"
        " hip flexion +, knee flexion +, ankle dorsiflexion +, hip = thigh relative to trunk (HAT);"
        " moments internal, N*m/kg, angle-aligned (+ = hip flexor, knee flexor, ankle dorsiflexor);"
        " GRF ground on right foot, BW (body weight = 56.7 kg * 9.81 m/s^2), vertical +up, AP +anterior",
        "# series: value(p) = sum_k cos_k*cos(2*pi*k*p/100) + sin_k*sin(2*pi*k*p/100), k = 0..K, p in % of the cycle",
        "# fit: least squares over pct = 0..100 (101 rows), rows 0 and 100 weighted 1/2 (same instant of the"
        " periodic series; the trial is not exactly periodic); residual = fit - data;"
        " max_interior = max over pct 1..99",
        "# GRF: force plate only in stance (0 after toe-off, 0.157 BW already at 0 %): not periodic-friendly,"
        " fitted for comparison plots only",
        f"# body_mass_kg: {args.body_mass:g}",
        f"# speed_mps: {args.speed:g}",
        f"# stride_time_s: {args.stride_time:g}",
        f"# toe_off_pct: {args.toe_off_pct:g}",
    ]
    for q in QUANTITIES:
        r = res[q]
        header.append(f"# fit_{q}: harmonics={r['harmonics']} rms={r['rms']:.4g} max={r['max']:.4g}"
                      f" max_at_pct={r['max_at']:g} max_interior={r['max_interior']:.4g} unit={r['unit']}")
    header.append(f"# command: {cmd}")
    lines = header + ["quantity,k,cos,sin"]
    for q in QUANTITIES:
        for k, (c, s) in enumerate(coeffs[q]):
            lines.append(f"{q},{k},{c:.12g},{s:.12g}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
