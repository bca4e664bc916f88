"""Tests of jaxgait.gaitdata: the embedded Winter (2009) cycle, loaders, writer and EMG table.

Only the project's own data/ and files written into tmp_path are read.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from jaxgait import gaitdata as gd
from jaxgait.gaitdata import (
    GaitData, GaitDataError, emg_on_mask, load_emg_timing, load_gait, write_gait_csv,
)
from jaxgait.params import MUSCLE_NAMES


@pytest.fixture(scope="module")
def gait() -> GaitData:
    return load_gait()


# --------------------------------------------------------------------------------------------
# Default data
# --------------------------------------------------------------------------------------------

def test_default_loads_with_metadata(gait):
    assert gait.pct.shape == (101,)
    np.testing.assert_array_equal(gait.pct, np.arange(101.0))
    for name in ("angles", "moments", "velocities"):
        assert getattr(gait, name).shape == (101, 3)
        assert np.isfinite(getattr(gait, name)).all()
    assert gait.grf.shape == (101, 2)
    assert gait.body_mass == 56.7
    assert gait.speed == 1.43
    assert gait.stride_time == 0.987
    assert gait.toe_off_pct == 60.9
    assert gait.stride_frequency == pytest.approx(1 / 0.987)
    assert "Winter" in gait.source
    np.testing.assert_allclose(gait.torques, gait.moments * 56.7)
    # periodic: the last row (100 %) is the first (0 %)
    np.testing.assert_allclose(gait.angles[-1], gait.angles[0], atol=1e-12)
    np.testing.assert_allclose(gait.moments[-1], gait.moments[0], atol=1e-12)
    assert not gait.angles.flags.writeable


def test_default_plausible_ranges(gait):
    deg = np.degrees(gait.angles)
    swing = gait.pct > gait.toe_off_pct
    knee_peak = deg[:, 1].max()
    assert 60 <= knee_peak <= 70
    assert swing[int(np.argmax(deg[:, 1]))]
    # ankle plantarflexor moment (negative, angle-aligned) peaks ~1.5 N·m/kg in late stance
    ankle_min = gait.moments[:, 2].min()
    assert -1.7 < ankle_min < -1.4
    assert 40 <= gait.pct[int(np.argmin(gait.moments[:, 2]))] <= 55
    # knee extensor moment (negative) in loading response, hip flexor (positive) at push-off
    assert gait.moments[5:20, 1].min() < -0.5
    assert gait.moments[45:60, 0].max() > 0.5
    # hip: flexed at heel strike, extended before toe-off (thigh re trunk)
    assert 5 < deg[0, 0] < 20 and deg[:, 0].min() < -4
    # ankle plantarflexed ~20° just after toe-off
    assert -25 < deg[:, 2].min() < -15
    # vertical GRF ~1.1 BW in stance, ~0 in swing
    assert 1.0 < gait.grf[:, 0].max() < 1.2
    assert np.abs(gait.grf[70:95, 0]).max() < 0.05


def _header_fits(path):
    fits = {}
    for line in path.read_text().splitlines():
        m = re.match(r"# fit_(\w+): (.*)", line)
        if m:
            fits[m.group(1)] = {k: v for k, v in (kv.split("=") for kv in m.group(2).split())}
    return fits


# A few rows of the raw Winter (2009) appendix trial (normal_sagittal.csv of the reference
# folder, angle-aligned moments) to check the fit against: pct -> values.
_RAW = {
    10: dict(hip_angle_deg=11.59, knee_angle_deg=13.81, ankle_angle_deg=-6.12,
             hip_moment_Nm_per_kg=0.073898, knee_moment_Nm_per_kg=-0.54533, ankle_moment_Nm_per_kg=0.050088,
             grf_vert_BW=1.0375, grf_ap_BW=-0.20465),
    30: dict(hip_angle_deg=0.52, knee_angle_deg=8.38, ankle_angle_deg=5.18,
             hip_moment_Nm_per_kg=0.30688, knee_moment_Nm_per_kg=-0.10988, ankle_moment_Nm_per_kg=-0.5739,
             grf_vert_BW=0.68815, grf_ap_BW=-0.027309),
    47: dict(hip_angle_deg=-5.372, knee_angle_deg=9.76, ankle_angle_deg=5.427,
             hip_moment_Nm_per_kg=0.55744, knee_moment_Nm_per_kg=0.081023, ankle_moment_Nm_per_kg=-1.5828,
             grf_vert_BW=1.0929, grf_ap_BW=0.17151),
    71: dict(hip_angle_deg=15.276, knee_angle_deg=66.599, ankle_angle_deg=-9.919,
             hip_moment_Nm_per_kg=0.12039, knee_moment_Nm_per_kg=-0.053139, ankle_moment_Nm_per_kg=0.0106,
             grf_vert_BW=0.0, grf_ap_BW=0.0),
    85: dict(hip_angle_deg=22.305, knee_angle_deg=30.665, ankle_angle_deg=-1.17,
             hip_moment_Nm_per_kg=-0.10459, knee_moment_Nm_per_kg=0.090741, ankle_moment_Nm_per_kg=0.012963,
             grf_vert_BW=0.0, grf_ap_BW=0.0),
}


def test_fourier_residuals_match_header(gait):
    fits = _header_fits(gd.DEFAULT_GAIT_PATH)
    assert set(fits) == set(gd.QUANTITIES)
    for q, f in fits.items():
        rms, mx, mi = float(f["rms"]), float(f["max"]), float(f["max_interior"])
        assert 0 < rms <= mi <= mx
        assert int(f["harmonics"]) == gait.harmonics[q]
        limit_rms = {"deg": 0.5, "N*m/kg": 0.1, "BW": 0.05}[f["unit"]]
        assert rms < limit_rms, q
    # the loaded series reproduces the raw table within the stored interior max residual
    for p, row in _RAW.items():
        for q, v in row.items():
            j = gd.QUANTITIES.index(q)
            if j < 3:
                got = math.degrees(gait.angles[p, j])
            elif j < 6:
                got = gait.moments[p, j - 3]
            else:
                got = gait.grf[p, j - 6]
            assert abs(got - v) <= float(fits[q]["max_interior"]) + 1e-6, (q, p, got, v)


def test_fourier_fit_eval_exact_on_bandlimited():
    p = np.arange(101.0)
    y = 1.0 + 2 * np.cos(2 * np.pi * 3 * p / 100) - 0.5 * np.sin(2 * np.pi * 7 * p / 100)
    c = gd.fourier_fit(p, y, 10)
    assert c.shape == (11, 2)
    assert c[0, 0] == pytest.approx(1.0) and c[3, 0] == pytest.approx(2.0) and c[7, 1] == pytest.approx(-0.5)
    np.testing.assert_allclose(gd.fourier_eval(c, p), y, atol=1e-12)
    dy = -2 * 2 * np.pi * 3 / 100 * np.sin(2 * np.pi * 3 * p / 100) \
        - 0.5 * 2 * np.pi * 7 / 100 * np.cos(2 * np.pi * 7 * p / 100)
    np.testing.assert_allclose(gd.fourier_eval(c, p, derivative=1), dy, atol=1e-12)


def test_velocities_equal_finite_differences(gait):
    h = gait.stride_time / 100.0                      # s per grid step
    a = gait.angles[:100]                             # one period without the duplicate row
    fd = (np.roll(a, -1, axis=0) - np.roll(a, 1, axis=0)) / (2 * h)
    v = gait.velocities[:100]
    assert np.abs(fd - v).max() < 0.03 * np.abs(v).max()
    # and tightly with a small step through sample()
    ph = np.linspace(0, 1, 37, endpoint=False)
    eps = 1e-6
    fd2 = (gait.sample(ph + eps).angles - gait.sample(ph - eps).angles) / (2 * eps * gait.stride_time)
    np.testing.assert_allclose(gait.sample(ph).velocities, fd2, atol=1e-5)


def test_sample_matches_grid_and_wraps(gait):
    s = gait.sample(gait.pct / 100.0)
    np.testing.assert_allclose(s.angles, gait.angles, atol=1e-12)
    np.testing.assert_allclose(s.velocities, gait.velocities, atol=1e-12)
    np.testing.assert_allclose(s.moments, gait.moments, atol=1e-12)
    np.testing.assert_allclose(s.torques, gait.torques, atol=1e-12)
    np.testing.assert_allclose(gait.sample(1.25).angles, gait.sample(0.25).angles, atol=1e-12)
    assert gait.sample(np.zeros((4, 5))).angles.shape == (4, 5, 3)
    assert gait.sample(0.3).angles.shape == (3,)


def test_both_legs_half_cycle_shift(gait):
    b = gait.both_legs()
    for name in ("angles", "velocities", "torques", "moments"):
        arr = getattr(b, name)
        assert arr.shape == (2, 101, 3)
    assert b.grf.shape == (2, 101, 2)
    np.testing.assert_array_equal(b.angles[0], gait.angles)
    idx = (np.arange(101) - 50) % 100                 # left(p) = right(p - 50 %)
    for name, right in (("angles", gait.angles), ("velocities", gait.velocities),
                        ("torques", gait.torques), ("moments", gait.moments)):
        np.testing.assert_allclose(getattr(b, name)[1], right[idx], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(b.grf[1], gait.grf[idx], atol=1e-12)


def test_with_metadata(gait):
    g2 = gait.with_metadata(body_mass=70.0, stride_time=1.2, source="x")
    assert g2.body_mass == 70.0 and g2.source == "x" and gait.body_mass == 56.7
    np.testing.assert_allclose(g2.torques, gait.moments * 70.0)
    np.testing.assert_allclose(g2.velocities, gait.velocities * 0.987 / 1.2)
    np.testing.assert_allclose(g2.sample(0.4).velocities, gait.sample(0.4).velocities * 0.987 / 1.2)
    np.testing.assert_array_equal(g2.angles, gait.angles)
    with pytest.raises(TypeError):
        gait.with_metadata(height=1.7)
    with pytest.raises(ValueError):
        gait.with_metadata(body_mass=-1)


def test_keyword_metadata_overrides_file():
    g = load_gait(body_mass=80.0, speed=1.2)
    assert g.body_mass == 80.0 and g.speed == 1.2 and g.stride_time == 0.987


# --------------------------------------------------------------------------------------------
# Round trip and user CSVs
# --------------------------------------------------------------------------------------------

def test_roundtrip_write_load(gait, tmp_path):
    out = write_gait_csv(gait, tmp_path / "cycle.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cycle.csv"]  # no temp file left
    g2 = load_gait(out)
    for name in ("pct", "angles", "moments", "velocities", "grf", "torques"):
        np.testing.assert_allclose(getattr(g2, name), getattr(gait, name), rtol=0, atol=1e-10, err_msg=name)
    for name in ("body_mass", "speed", "stride_time", "toe_off_pct", "source"):
        assert getattr(g2, name) == getattr(gait, name)
    # overwrite in place, also atomic
    write_gait_csv(g2.with_metadata(speed=1.0), out)
    assert load_gait(out).speed == 1.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cycle.csv"]


def _plain_csv(gait, rows=None, meta=True, pct=None, extra=""):
    cols = ["pct", *gd.ANGLE_COLUMNS, *gd.MOMENT_COLUMNS]
    p = gait.pct if pct is None else pct
    s = gait.sample(p / 100.0)
    lines = []
    if meta:
        lines += ["# body_mass_kg: 60", "# speed_mps: 1.3", "# stride_time_s: 1.05", "# toe_off_pct: 62"]
    lines.append(",".join(cols))
    data = np.column_stack([p, np.degrees(s.angles), s.moments])
    lines += [",".join(f"{v:.10g}" for v in r) for r in data]
    if rows is not None:
        lines = lines[: len(lines) - len(data) + rows]
    return "\n".join(lines) + "\n" + extra


def test_plain_csv_metadata_and_kwargs(gait, tmp_path):
    f = tmp_path / "mine.csv"
    f.write_text(_plain_csv(gait, meta=False, pct=np.arange(0.0, 100.0, 2.0)))
    with pytest.raises(GaitDataError) as e:
        load_gait(f)
    msg = str(e.value)
    assert str(f) in msg and "missing metadata" in msg and "'speed'" in msg and "'body_mass'" in msg
    g = load_gait(f, body_mass=60, speed=1.3, stride_time=1.05, toe_off_pct=62)
    assert g.grf is None and g.body_mass == 60 and g.stride_time == 1.05
    np.testing.assert_allclose(g.angles, gait.angles, atol=2e-3)
    np.testing.assert_allclose(g.moments, gait.moments, atol=2e-3)
    with pytest.raises(GaitDataError, match="moments= is only for OpenSim"):
        load_gait(f, moments=f, body_mass=60, speed=1.3, stride_time=1.05, toe_off_pct=62)


def test_time_indexed_csv(gait, tmp_path):
    t = np.linspace(0.3, 1.5, 121)                    # 1.2 s file, the cycle is 0.4-1.4 s
    s = gait.sample((t - 0.4) / 1.0)
    lines = ["# body_mass_kg: 60", "# speed_mps: 1.3", "# toe_off_pct: 61",
             ",".join(["time_s", *gd.ANGLE_COLUMNS, *gd.MOMENT_COLUMNS])]
    lines += [",".join(f"{v:.10g}" for v in r) for r in np.column_stack([t, np.degrees(s.angles), s.moments])]
    f = tmp_path / "timed.csv"
    f.write_text("\n".join(lines) + "\n")
    g = load_gait(f, t_start=0.4, t_end=1.4)
    assert g.stride_time == pytest.approx(1.0)
    np.testing.assert_allclose(g.angles, gait.angles, atol=2e-3)
    np.testing.assert_allclose(g.velocities, gait.velocities * 0.987, atol=0.05)


# --------------------------------------------------------------------------------------------
# OpenSim
# --------------------------------------------------------------------------------------------

def _write_storage(path, title, labels, data, in_degrees):
    lines = [title, "version=1", f"nRows={len(data)}", f"nColumns={len(labels)}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "", "Units are S.I. units", "endheader",
             "\t".join(labels)]
    lines += ["\t".join(f"{v:16.8f}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")


def _opensim_pair(gait, tmp_path, in_degrees=True, t0=0.6, T=1.2, mass=70.0):
    t = np.arange(0.0, 2.5 + 1e-9, 0.01)
    s = gait.sample((t - t0) / T)
    ang = np.degrees(s.angles) if in_degrees else s.angles.copy()
    ang[:, 1] *= -1                                   # OpenSim knee: negative in flexion
    ik = np.column_stack([t, np.full_like(t, 5.0), ang, -ang])  # + dummy pelvis, left leg
    _write_storage(tmp_path / "walk_IK.mot", "Coordinates",
                   ["time", "pelvis_tilt", "hip_flexion_r", "knee_angle_r", "ankle_angle_r",
                    "hip_flexion_l", "knee_angle_l", "ankle_angle_l"], ik, in_degrees)
    mom = s.moments * mass
    mom[:, 1] *= -1                                   # OpenSim knee moment: + = extensor
    idd = np.column_stack([t - 5e-7, mom, np.zeros_like(t)])
    _write_storage(tmp_path / "walk_ID.sto", "Inverse Dynamics Generalized Forces",
                   ["time", "hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment",
                    "lumbar_extension_moment"], idd, False)
    return tmp_path / "walk_IK.mot", tmp_path / "walk_ID.sto"


def test_opensim_pair_signs_and_cycle(gait, tmp_path):
    ik, idf = _opensim_pair(gait, tmp_path)
    g = load_gait(ik, moments=idf, body_mass=70.0, speed=1.2, toe_off_pct=62, t_start=0.6, t_end=1.8)
    assert g.stride_time == pytest.approx(1.2) and g.body_mass == 70.0
    deg = np.degrees(g.angles)
    assert 60 < deg[:, 1].max() < 70                  # knee flexion positive again
    assert g.moments[:, 2].min() < -1.4               # plantarflexor moment negative
    assert g.moments[5:20, 1].min() < -0.5            # knee extensor moment negative
    np.testing.assert_allclose(g.angles, gait.angles, atol=math.radians(0.3))
    np.testing.assert_allclose(g.moments, gait.moments, atol=0.03)
    np.testing.assert_allclose(g.torques, gait.moments * 70.0, atol=0.03 * 70)
    np.testing.assert_allclose(g.velocities, gait.velocities * 0.987 / 1.2, atol=0.1)
    assert "walk_IK.mot" in g.source


def test_opensim_radians_whole_file_is_one_cycle(gait, tmp_path):
    t0, T = 0.0, 2.5
    ik, idf = _opensim_pair(gait, tmp_path, in_degrees=False, t0=t0, T=T)
    g = load_gait(ik, moments=idf, body_mass=70.0, speed=1.0, toe_off_pct=62)
    assert g.stride_time == pytest.approx(2.5)
    np.testing.assert_allclose(g.angles, gait.angles, atol=math.radians(0.3))
    np.testing.assert_allclose(g.moments, gait.moments, atol=0.03)


# --------------------------------------------------------------------------------------------
# EMG
# --------------------------------------------------------------------------------------------

def test_emg_table_and_mask():
    t = load_emg_timing()
    assert tuple(t) == MUSCLE_NAMES
    assert t["vasti"] == [(0.0, 20.0), (87.0, 100.0)]
    assert t["hamstrings"] == [(0.0, 5.0), (79.0, 100.0)]
    assert t["gluteus"] == [(0.0, 24.0), (94.0, 100.0)]
    assert t["iliopsoas"] == [(60.0, 72.0)]
    assert t["soleus"] == [(3.0, 52.0)] and t["gastrocnemius"] == [(6.0, 48.0)]
    pct = np.arange(101.0)
    m = emg_on_mask(t, pct)
    assert m.shape == (9, 101) and m.dtype == bool
    i = MUSCLE_NAMES.index
    assert m[i("gluteus"), 0] and m[i("gluteus"), 100] and not m[i("gluteus"), 50]
    assert m[i("soleus"), 30] and not m[i("soleus"), 70]
    assert m[i("tibialis_anterior"), 80] and not m[i("tibialis_anterior"), 30]
    assert m.sum(axis=1)[i("rectus_femoris")] == 12   # 55..66 inclusive
    assert not emg_on_mask({}, pct).any()


# --------------------------------------------------------------------------------------------
# Bad files
# --------------------------------------------------------------------------------------------

def _csv_rows(n=20, bad=None):
    """A valid plain CSV with n rows (pct 0..100) and metadata; bad(row_fields, i) may edit."""
    head = ["# body_mass_kg: 60", "# speed_mps: 1.3", "# stride_time_s: 1", "# toe_off_pct: 60",
            ",".join(["pct", *gd.ANGLE_COLUMNS, *gd.MOMENT_COLUMNS])]
    rows = []
    for i, p in enumerate(np.linspace(0, 100, n)):
        f = [f"{p:g}", "10", "20", "-5", "0.1", "-0.2", "-0.5"]
        if bad:
            f = bad(f, i)
        rows.append(",".join(f))
    return "\n".join(head + rows) + "\n"


def _set(col, row, value):
    def bad(f, i):
        if i == row - 1:
            f[col] = value
        return f
    return bad


BAD_CSV = {
    "empty": (b"", "file is empty"),
    "blank": (b"\n  \n", "file is empty"),
    "comments_only": (b"# body_mass_kg: 3\n# nothing else\n", "file is empty"),
    "header_only": (_csv_rows(0).encode(), "file is empty"),
    "nul": (b"pct,hip\x00\n1,2\n", "not a text file"),
    "latin1": ("pct,hip_angle_deg\n# caf\u00e9\n".encode("latin-1"), "not a text file"),
    "missing_column": (_csv_rows().replace(",knee_moment_Nm_per_kg", "").replace(",-0.2,", ","),
                       "missing column 'knee_moment_Nm_per_kg'"),
    "missing_pct": (_csv_rows().replace("pct,", "percent,"), "missing column 'pct'"),
    "nan": (_csv_rows(bad=_set(1, 12, "nan")), "NaN in column 'hip_angle_deg' (row 12"),
    "inf": (_csv_rows(bad=_set(6, 3, "-inf")), "infinite value in column 'ankle_moment_Nm_per_kg' (row 3"),
    "malformed": (_csv_rows(bad=_set(2, 4, "1.2.3")), "malformed number '1.2.3' in column 'knee_angle_deg' (row 4"),
    "empty_cell": (_csv_rows(bad=_set(3, 7, "")), "malformed number '' in column 'ankle_angle_deg' (row 7"),
    "not_increasing": (_csv_rows(bad=_set(0, 5, "1")), "pct is not increasing at row 5"),
    "too_few": (_csv_rows(5), "too few rows: 5 data rows"),
    "field_count": (_csv_rows(bad=lambda f, i: f + ["9"] if i == 2 else f), "row 3 (line 8) has 8 fields"),
    "pct_range": (_csv_rows(bad=_set(0, 20, "120")), "pct must lie in [0, 100]"),
    "partial_cycle": ("\n".join(l for l in _csv_rows(40).splitlines()
                                if l.startswith(("#", "pct")) or float(l.split(",")[0]) <= 60) + "\n",
                      "does not cover one full cycle"),
    "bad_meta": (_csv_rows().replace("speed_mps: 1.3", "speed_mps: fast"), "malformed metadata 'speed_mps: fast'"),
    "bad_meta_value": (_csv_rows().replace("toe_off_pct: 60", "toe_off_pct: 160"), "toe_off_pct must be in (0, 100)"),
    "duplicate_column": (_csv_rows().replace("ankle_moment_Nm_per_kg", "hip_angle_deg"), "duplicate column 'hip_angle_deg'"),
}


def _assert_one_line(err, path, problem):
    msg = str(err.value)
    assert "\n" not in msg
    assert str(path) in msg, msg
    assert problem in msg, msg


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv(case, tmp_path):
    content, problem = BAD_CSV[case]
    f = tmp_path / f"{case}.csv"
    f.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(GaitDataError) as e:
        load_gait(f)
    _assert_one_line(e, f, problem)


def test_good_csv_template_loads(tmp_path):
    f = tmp_path / "ok.csv"
    f.write_text(_csv_rows())
    g = load_gait(f)
    np.testing.assert_allclose(np.degrees(g.angles), np.tile([10, 20, -5], (101, 1)), atol=1e-9)


def test_missing_file_and_directory(tmp_path):
    f = tmp_path / "nope.csv"
    with pytest.raises(GaitDataError) as e:
        load_gait(f)
    _assert_one_line(e, f, "file not found")
    with pytest.raises(GaitDataError) as e:
        load_gait(tmp_path)
    _assert_one_line(e, tmp_path, "not a regular file")
    with pytest.raises(GaitDataError) as e:
        load_emg_timing(f)
    _assert_one_line(e, f, "file not found")
    assert isinstance(e.value, ValueError)


def test_time_not_increasing(tmp_path):
    lines = ["# body_mass_kg: 60", "# speed_mps: 1.3", "# toe_off_pct: 60",
             ",".join(["time_s", *gd.ANGLE_COLUMNS, *gd.MOMENT_COLUMNS])]
    ts = [0.0, 0.1, 0.2, 0.3, 0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    lines += [f"{t},1,2,3,4,5,6" for t in ts]
    f = tmp_path / "t.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(GaitDataError) as e:
        load_gait(f)
    _assert_one_line(e, f, "time_s is not increasing at row 5")


def test_bad_opensim(gait, tmp_path):
    ik, idf = _opensim_pair(gait, tmp_path)
    kw = dict(speed=1.2, toe_off_pct=62)
    with pytest.raises(GaitDataError) as e:
        load_gait(ik, body_mass=70, **kw)
    _assert_one_line(e, ik, "no joint moments")
    with pytest.raises(GaitDataError) as e:
        load_gait(ik, moments=idf, **kw)
    _assert_one_line(e, idf, "pass body_mass=")
    with pytest.raises(GaitDataError) as e:
        load_gait(ik, moments=idf, body_mass=70, speed=1.2)
    _assert_one_line(e, ik, "missing metadata 'toe_off_pct'")
    with pytest.raises(GaitDataError) as e:
        load_gait(ik, moments=idf, body_mass=70, t_start=0.5, t_end=3.0, **kw)
    _assert_one_line(e, ik, "outside the file's time range")
    with pytest.raises(GaitDataError) as e:
        load_gait(ik, moments=idf, body_mass=70, t_start=0.5, t_end=0.55, **kw)
    _assert_one_line(e, ik, "too few rows")
    # no inDegrees line
    f = tmp_path / "nodeg.mot"
    f.write_text(ik.read_text().replace("inDegrees=yes\n", ""))
    with pytest.raises(GaitDataError) as e:
        load_gait(f, moments=idf, body_mass=70, **kw)
    _assert_one_line(e, f, "inDegrees")
    # missing coordinate column
    f = tmp_path / "noknee.mot"
    f.write_text(ik.read_text().replace("knee_angle_r", "knee_angle_x"))
    with pytest.raises(GaitDataError) as e:
        load_gait(f, moments=idf, body_mass=70, **kw)
    _assert_one_line(e, f, "missing column 'knee_angle_r'")
    # missing moment column in the ID file
    f = tmp_path / "bad_ID.sto"
    f.write_text(idf.read_text().replace("ankle_angle_r_moment", "ankle_moment"))
    with pytest.raises(GaitDataError) as e:
        load_gait(ik, moments=f, body_mass=70, **kw)
    _assert_one_line(e, f, "missing column 'ankle_angle_r_moment'")
    # NaN and malformed numbers in the data block
    lines = ik.read_text().splitlines()
    hdr = lines.index("endheader") + 1
    row = lines[hdr + 3].split("\t")
    for value, problem in (("nan", "NaN in column 'knee_angle_r' (row 3"),
                           ("x1", "malformed number 'x1' in column 'knee_angle_r' (row 3")):
        row2 = list(row)
        row2[3] = value
        f = tmp_path / f"bad_{value}.mot"
        f.write_text("\n".join(lines[: hdr + 3] + ["\t".join(row2)] + lines[hdr + 4:]) + "\n")
        with pytest.raises(GaitDataError) as e:
            load_gait(f, moments=idf, body_mass=70, **kw)
        _assert_one_line(e, f, problem)
    # time not increasing
    f = tmp_path / "back.mot"
    rows = lines[hdr + 1:]
    f.write_text("\n".join(lines[: hdr + 1] + [rows[1], rows[0]] + rows[2:]) + "\n")
    with pytest.raises(GaitDataError) as e:
        load_gait(f, moments=idf, body_mass=70, **kw)
    _assert_one_line(e, f, "time is not increasing at row 2")


def _fourier_text():
    return gd.DEFAULT_GAIT_PATH.read_text()


def test_bad_fourier_files(tmp_path):
    text = _fourier_text()
    cases = {
        "noquantity": ("\n".join(l for l in text.splitlines() if not l.startswith("knee_moment_Nm_per_kg,")),
                       "missing quantity 'knee_moment_Nm_per_kg'"),
        "gap": ("\n".join(l for l in text.splitlines() if not l.startswith("hip_angle_deg,3,")),
                "quantity 'hip_angle_deg' has no coefficient for k=3"),
        "dup": (text + "hip_angle_deg,3,0,0\n", "duplicate coefficient hip_angle_deg k=3"),
        "badk": (text.replace("ankle_angle_deg,2,", "ankle_angle_deg,2.5,"), "k must be a non-negative integer"),
        "nan": (re.sub(r"(?m)^hip_moment_Nm_per_kg,1,.*$", "hip_moment_Nm_per_kg,1,nan,0", text),
                "NaN in column 'cos'"),
        "nomass": (text.replace("# body_mass_kg: 56.7\n", ""), "missing metadata 'body_mass'"),
    }
    for name, (content, problem) in cases.items():
        f = tmp_path / f"{name}.csv"
        f.write_text(content)
        with pytest.raises(GaitDataError) as e:
            load_gait(f)
        _assert_one_line(e, f, problem)
    # metadata given as keywords fixes the missing one
    assert load_gait(tmp_path / "nomass.csv", body_mass=50).body_mass == 50


def test_bad_emg_files(tmp_path):
    good = gd.DEFAULT_EMG_PATH.read_text()
    cases = {
        "unknown": (good.replace("soleus,1,", "solius,1,"), "unknown muscle 'solius'"),
        "missing": ("\n".join(l for l in good.splitlines() if not l.startswith("iliopsoas,")),
                    "no bursts for muscle 'iliopsoas'"),
        "order": (good.replace("soleus,1,3,52", "soleus,1,52,3"), "0 <= on_pct <= off_pct <= 100"),
        "malformed": (good.replace("soleus,1,3,52", "soleus,1,3,5x"), "malformed number '5x' in column 'off_pct'"),
        "nocol": (good.replace("off_pct", "off"), "missing column 'off_pct'"),
        "empty": ("", "file is empty"),
    }
    for name, (content, problem) in cases.items():
        f = tmp_path / f"{name}.csv"
        f.write_text(content)
        with pytest.raises(GaitDataError) as e:
            load_emg_timing(f)
        _assert_one_line(e, f, problem)


def test_direct_construction_fits_series(gait):
    g = GaitData(pct=gait.pct, angles=gait.angles, moments=gait.moments, velocities=gait.velocities,
                 grf=None, body_mass=60.0, speed=1.0, stride_time=gait.stride_time, toe_off_pct=60.0)
    assert g.harmonics["knee_angle_deg"] == gd.DEFAULT_HARMONICS["angle"]
    np.testing.assert_allclose(g.sample(gait.pct / 100).angles, gait.angles, atol=1e-10)
    assert g.both_legs().grf is None
    with pytest.raises(ValueError):
        GaitData(pct=gait.pct, angles=gait.angles[:, :2], moments=gait.moments, velocities=gait.velocities,
                 grf=None, body_mass=60.0, speed=1.0, stride_time=1.0, toe_off_pct=60.0)
