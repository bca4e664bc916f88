"""Outputs of train / evaluate: gait metrics, OpenSim files, model.xml, gait.gif, resume, versions.

The gait-metric functions (:mod:`jaxgait.gaitmetrics`) are checked on constructed signals with
known answers (strike times of linear ramps, a cycle shifted by a known phase). The OpenSim
export is checked against gait10dof18musc's own conventions (every coordinate a rotation about
+z, x forward, y up: ``Models/Gait10dof18musc/gait10dof18musc.osim`` of opensim-models) through
MuJoCo C's forward kinematics of the simulated MJCF, and read back through the project's own
OpenSim importer. One tiny training run (paper's controller, population 4, 2 generations,
t_f = 0.3 s: `_util.TINY_TRAIN`, the same flags as test_train_cli.py's) and one re-simulation
feed the end-to-end checks.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math

import mujoco
import numpy as np
import pytest

from jaxgait import body, gaitdata, gaitmetrics, opensim_io, plotting
from jaxgait import config as jconfig
from jaxgait import evaluate as jeval
from jaxgait import ga
from jaxgait import io as jio
from jaxgait import train as jtrain
from jaxgait.params import MUSCLE_NAMES

from _util import TINY_TRAIN, snapshot


# ---------------------------------------------------------------------------------------------
# Gait metrics on constructed signals
# ---------------------------------------------------------------------------------------------

DT = 0.0025            # frame spacing of a recorded trajectory (decimation 10 x 0.25 ms)


def _ramp_load(t, strikes, stance, peak, ramp):
    """Trapezoid load pulses: 0 -> peak in `ramp` s from each strike, down again after `stance`."""
    f = np.zeros_like(t)
    for s in strikes:
        up = np.clip((t - s) / ramp, 0.0, 1.0)
        down = np.clip((s + stance - t) / ramp, 0.0, 1.0)
        f = np.maximum(f, peak * np.minimum(up, down))
    return f


def test_heel_strikes_exact_times_hysteresis_and_bounce():
    t = np.arange(1, 2601) * DT                          # 0.0025 .. 6.5 s
    T, t0, peak, ramp = 1.05, 0.2, 700.0, 0.02
    onsets = t0 + T * np.arange(6)
    load = _ramp_load(t, onsets, 0.6 * T, peak, ramp)
    # a bounce in mid-swing of stride 2 (off for 30 ms < min_swing) and a hover between the
    # thresholds in the swing of stride 3: neither is a heel strike
    bounce = (t > onsets[2] + 0.63 * T) & (t < onsets[2] + 0.66 * T)
    load = np.where(bounce, peak, load)
    hover = (t > onsets[3] + 0.7 * T) & (t < onsets[3] + 0.8 * T)
    load = np.where(hover, 20.0, load)                  # between off (7 N) and on (35 N)
    on, off = 0.05 * peak, 0.01 * peak
    strikes = gaitmetrics.heel_strike_times(t, load, on=on, off=off, min_swing=0.2 * T)
    # the load crosses `on` at onset + ramp * on / peak (a linear ramp: interpolation is exact);
    # the first onset (0.2 s) comes after less than min_swing = 0.21 s off the ground: no strike
    expected = onsets + ramp * on / peak
    np.testing.assert_allclose(strikes, expected[1:], rtol=0, atol=1e-9)
    strides = gaitmetrics.last_strides(strikes, t_end=t[-1], n=3)
    assert strides.shape == (3, 2)
    np.testing.assert_allclose(strides[:, 1] - strides[:, 0], T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(strides[-1], expected[-2:], atol=1e-9)


def test_contact_flag_hysteresis():
    load = np.array([0, 50, 20, 8, 5, 20, 40, 10, 6])
    flag = gaitmetrics.contact_flag(load, on=35.0, off=7.0, initially_on=False)
    assert flag.tolist() == [False, True, True, True, False, False, True, True, False]


def _cycle(pct):
    """Three periodic 'joint angles' (deg) over pct (% of the cycle)."""
    p = 2 * np.pi * np.asarray(pct) / 100.0
    return np.stack([20 * np.cos(p) + 5, 30 * np.sin(2 * p) + 25 * np.cos(p) + 30,
                     10 * np.sin(p) - 6 * np.cos(3 * p)], axis=1)


@pytest.mark.parametrize("shift", [0, 7, 43, 99])
def test_compare_cycles_finds_the_common_shift(shift):
    pct = np.linspace(0, 100, 101)
    ref = _cycle(pct)
    sim = _cycle(pct - shift)                 # sim(p + shift) = ref(p)
    sim[:, 1] += 4.0                          # a constant knee offset: corr 1, RMS exactly 4
    out = gaitmetrics.compare_cycles(sim, ref)
    assert out["shift_pct"] == pytest.approx(shift)
    np.testing.assert_allclose(out["corr"], 1.0, atol=1e-12)
    np.testing.assert_allclose(out["rms"], [0.0, 4.0, 0.0], atol=1e-9)


def test_compare_cycles_one_shift_for_all_joints():
    # cos lags of 10, 10 and 30 %: corr_j(k) = cos(2 pi (k - lag_j) / 100), whose sum peaks where
    # the phasor sum 2 e^(i 10 w) + e^(i 30 w) points (w = 2 pi / 100): one shift for all joints,
    # not each joint's own best
    pct = np.linspace(0, 100, 101)
    w = 2 * np.pi / 100
    lags = np.array([10.0, 10.0, 30.0])
    ref = np.cos(w * pct)[:, None] * np.ones(3)
    sim = np.cos(w * (pct[:, None] - lags[None, :]))
    best = np.angle(2 * np.exp(1j * 10 * w) + np.exp(1j * 30 * w)) / w     # 16.2 %
    out = gaitmetrics.compare_cycles(sim, ref)
    assert out["shift_pct"] == pytest.approx(round(best))
    np.testing.assert_allclose(out["corr"], np.cos(w * (round(best) - lags)), atol=1e-12)


def test_cycle_average_normalises_strides_of_different_length():
    t = np.arange(0, 4.0, 1e-3)
    bounds = np.array([0.1, 1.0, 2.2, 3.0, 3.9])       # strides of 0.9, 1.2, 0.8, 0.9 s
    k = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, 3)
    pct = 100 * (t - bounds[k]) / (bounds[k + 1] - bounds[k])
    x = _cycle(pct)
    avg = gaitmetrics.cycle_average(t, x, np.stack([bounds[:-1], bounds[1:]], 1))
    np.testing.assert_allclose(avg, _cycle(np.linspace(0, 100, 101)), atol=0.05)


def _walker(T=1.05, t_end=7.0, shift=7.0, fall_at=None, emg_like=True):
    """A constructed recorded trajectory: right-leg angles of the data cycle lagging `shift` %,
    right-foot load pulses from each heel strike, activations on exactly where EMG is on."""
    gait = gaitdata.load_gait()
    emg = gaitdata.load_emg_timing()
    t = np.arange(1, int(round(t_end / DT)) + 1) * DT
    onsets = 0.2 + T * np.arange(int(t_end / T) + 1)
    load = _ramp_load(t, onsets, 0.6 * T, 700.0, 0.02)
    strike0 = onsets + 0.02 * 0.05                       # where the load crosses 0.05 x 700 N
    k = np.clip(np.searchsorted(strike0, t, side="right") - 1, 0, None)
    pct = np.mod(100 * (t - strike0[k]) / T, 100.0)
    qpos = np.zeros((t.size, 9))
    qpos[:, 3:6] = gait.sample((pct - shift) / 100.0).angles
    on = gaitdata.emg_on_mask(emg, pct).T                # (T, 9)
    act = np.zeros((t.size, 2, 9))
    act[:, 0] = np.where(on if emg_like else ~on, 0.8, 0.05)
    grf = np.zeros((t.size, 4, 2))
    grf[:, 0, 1] = load
    alive = np.ones(t.size, bool) if fall_at is None else t < fall_at
    return dict(time=t, qpos=qpos, act=act, grf=grf, alive=alive), gait, emg, strike0


def _metrics(traj, gait, emg):
    return gaitmetrics.gait_metrics(**traj, body_weight=700.0, ref_angles=gait.angles,
                                    on=35.0, off=7.0, min_swing=0.2, emg_timing=emg)


def test_gait_metrics_of_a_constructed_walker():
    traj, gait, emg, strikes = _walker()
    m = _metrics(traj, gait, emg)
    assert m["strides_used"] == gaitmetrics.N_STRIDES
    assert m["stride_time_s"] == pytest.approx(1.05, abs=1e-9)
    assert m["grf_vertical_peak_bw"] == pytest.approx(1.0)
    assert m["joint_angle_phase_shift_pct"] == pytest.approx(7.0)
    for j in ("hip", "knee", "ankle"):
        assert m["joint_angle_corr"][j] > 0.999
        assert m["joint_angle_rms_deg"][j] < 0.5
    assert m["emg_agreement"] > 0.97
    anti = _metrics(_walker(emg_like=False)[0], gait, emg)
    assert anti["emg_agreement"] < 0.3                 # the opposite pattern disagrees


def test_grf_peak_taken_from_the_per_step_peaks():
    """With ``load_peak`` (each frame's largest load over its steps), the GRF peak is the largest
    of those inside the last 10 s, not the frames' sampled loads; a spike before the window does
    not count."""
    traj, gait, emg, _ = _walker(t_end=14.0)
    t = traj["time"]
    loads = np.stack([traj["grf"][:, 0, 1], traj["grf"][:, 2, 1]], 1)
    peak = loads.copy()
    peak[np.argmin(np.abs(t - (t[-1] - 3.0))), 1] = 2.5 * 700.0      # inside the window
    peak[np.argmin(np.abs(t - (t[-1] - 10.5))), 0] = 9.0 * 700.0     # before it
    m = gaitmetrics.gait_metrics(**traj, body_weight=700.0, ref_angles=gait.angles, on=35.0,
                                 off=7.0, min_swing=0.2, emg_timing=emg, load_peak=peak)
    assert m["grf_vertical_peak_bw"] == pytest.approx(2.5)
    assert _metrics(traj, gait, emg)["grf_vertical_peak_bw"] == pytest.approx(1.0)


def test_gait_metrics_null_with_fewer_than_two_strides():
    traj, gait, emg, strikes = _walker(fall_at=2.0)     # strikes at 1.251 and 2.301 s: one before
    m = _metrics(traj, gait, emg)
    assert m["strides_used"] <= 1
    for k in ("stride_time_s", "joint_angle_corr", "joint_angle_rms_deg", "emg_agreement"):
        assert m[k] is None
    assert m["grf_vertical_peak_bw"] == pytest.approx(1.0)   # defined without strides


# ---------------------------------------------------------------------------------------------
# OpenSim conventions (gait10dof18musc) against MuJoCo C's kinematics of our MJCF
# ---------------------------------------------------------------------------------------------

def _rot_z(phi, v):
    """OpenSim: rotation about +z (to the subject's right) of an (x forward, y up) vector."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], axis=-1)


def _mujoco_frames(model, qpos):
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data


def test_sto_coordinates_follow_gait10dof18musc_conventions():
    """pelvis_tilt, hip_flexion_r, knee_angle_r, ankle_angle_r composed as gait10dof18musc's
    chain of rotations about +z give the trunk, thigh, shank and foot directions that MuJoCo C
    computes for the same qpos; pelvis_tx / pelvis_ty are the hip joint's position."""
    model = body.build_model()
    g = body.geometry()
    hip_height = g.l_thigh + g.l_shank + g.ankle_height
    rng = np.random.default_rng(4)
    qpos = np.zeros((6, 9))
    qpos[:, 0] = rng.uniform(-1, 3, 6)
    qpos[:, 1] = rng.uniform(-0.2, 0.05, 6)
    qpos[:, 2] = rng.uniform(-0.4, 0.4, 6)
    qpos[:, 3:] = rng.uniform(-0.9, 0.9, (6, 6)) + np.array([0, 0.9, 0, 0, 0.9, 0])
    cols = opensim_io.qpos_to_opensim(qpos, hip_height=hip_height)
    assert np.all(cols["lumbar_extension"] == 0)
    for i, q in enumerate(qpos):
        d = _mujoco_frames(model, q)
        xz = lambda v: np.array([v[0], v[2]])            # noqa: E731 MuJoCo (x, z) = OpenSim (x, y)
        axis = lambda name, k: xz(d.xmat[model.body(name).id].reshape(3, 3)[:, k])  # noqa: E731
        rad = {k: math.radians(v[i]) for k, v in cols.items() if k not in ("pelvis_tx", "pelvis_ty")}
        for side in ("r", "l"):
            pel = rad["pelvis_tilt"]
            femur = pel + rad[f"hip_flexion_{side}"]
            tibia = femur + rad[f"knee_angle_{side}"]
            foot = tibia + rad[f"ankle_angle_{side}"]
            np.testing.assert_allclose(_rot_z(pel, (0.0, 1.0)), axis("hat", 2), atol=1e-6)
            np.testing.assert_allclose(_rot_z(femur, (0.0, -1.0)), -axis(f"thigh_{side}", 2), atol=1e-6)
            np.testing.assert_allclose(_rot_z(tibia, (0.0, -1.0)), -axis(f"shank_{side}", 2), atol=1e-6)
            np.testing.assert_allclose(_rot_z(foot, (1.0, 0.0)), axis(f"foot_{side}", 0), atol=1e-6)
        hip = d.xpos[model.body("thigh_r").id]
        assert cols["pelvis_tx"][i] == pytest.approx(hip[0], abs=1e-9)
        assert cols["pelvis_ty"][i] == pytest.approx(hip[2], abs=1e-9)   # height above the ground
    np.testing.assert_allclose(cols["knee_angle_r"], -np.degrees(qpos[:, 4]), rtol=1e-12)


def test_sto_read_back_through_the_opensim_importer(tmp_path):
    """One data cycle written as trajectory.sto loads through jaxgait.gaitdata's OpenSim IK
    importer (OpenSim signs) as the same hip/knee/ankle angles."""
    gait = gaitdata.load_gait()
    T = 1.0
    t = np.linspace(0.0, T, 201)
    ang = gait.sample(t / T).angles                     # rad, project convention
    qpos = np.zeros((t.size, 9))
    qpos[:, 3:6] = ang
    act = np.full((t.size, 2, 9), 0.1)
    traj = {"time": t, "qpos": qpos, "act": act}
    tt, cols = opensim_io.trajectory_columns(traj, hip_height=0.9)
    opensim_io.write_sto(tmp_path / "trajectory.sto", tt, cols)
    moments = {f"{c}_moment": np.zeros_like(t) for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r")}
    opensim_io.write_sto(tmp_path / "id.sto", t, moments, in_degrees=False)
    back = gaitdata.load_gait(tmp_path / "trajectory.sto", moments=tmp_path / "id.sto",
                              body_mass=70.0, speed=1.3, toe_off_pct=60.0)
    np.testing.assert_allclose(np.degrees(back.angles), np.degrees(gait.angles), atol=0.05)
    assert back.stride_time == pytest.approx(T)
    assert cols["/forceset/soleus_r/activation"].shape == t.shape
    assert {f"/forceset/{m}_{s}/activation" for m in opensim_io.OPENSIM_MUSCLES.values()
            for s in "rl"} <= set(cols)


def test_activation_columns_gait10dof18musc_names():
    a = np.arange(2 * 9 * 3, dtype=float).reshape(3, 2, 9)
    cols = opensim_io.activation_columns(a)
    # each OpenSim muscle gets the activation of the jaxgait muscle with the same action
    pairs = {"glut_max": "gluteus", "iliopsoas": "iliopsoas", "hamstrings": "hamstrings",
             "rect_fem": "rectus_femoris", "vasti": "vasti", "bifemsh": "biceps_femoris_sh",
             "gastroc": "gastrocnemius", "soleus": "soleus", "tib_ant": "tibialis_anterior"}
    for osim, ours in pairs.items():
        i = MUSCLE_NAMES.index(ours)
        np.testing.assert_array_equal(cols[f"/forceset/{osim}_r/activation"], a[:, 0, i])
        np.testing.assert_array_equal(cols[f"/forceset/{osim}_l/activation"], a[:, 1, i])
    assert len(cols) == 18


def test_grf_columns_equivalent_to_point_forces():
    """(F at the centre of pressure, T_z) of each foot has the force and the moment about the
    origin of its heel and ball forces; the COP lies between the loaded points."""
    rng = np.random.default_rng(1)
    T = 50
    pts = np.zeros((T, 4, 2))
    pts[:, :, 0] = rng.uniform(-0.2, 1.5, (T, 4))
    pts[:, :, 1] = rng.uniform(-0.003, 0.0, (T, 4))     # slightly in the ground
    grf = np.zeros((T, 4, 2))
    grf[:, :, 1] = rng.uniform(0, 500, (T, 4)) * (rng.uniform(size=(T, 4)) > 0.3)
    grf[:, :, 0] = rng.uniform(-0.5, 0.5, (T, 4)) * grf[:, :, 1]
    cols = opensim_io.grf_columns(grf, pts, lateral=(0.1, -0.1))
    for foot, pre in ((0, ""), (1, "1_")):
        f, r = grf[:, 2 * foot:2 * foot + 2], pts[:, 2 * foot:2 * foot + 2]
        F = np.stack([cols[pre + "ground_force_vx"], cols[pre + "ground_force_vy"]], 1)
        np.testing.assert_allclose(F, f.sum(axis=1), atol=1e-9)
        p = np.stack([cols[pre + "ground_force_px"], cols[pre + "ground_force_py"]], 1)
        m_points = (r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]).sum(axis=1)
        m_cop = p[:, 0] * F[:, 1] - p[:, 1] * F[:, 0] + cols[pre + "ground_torque_z"]
        np.testing.assert_allclose(m_cop, m_points, atol=1e-8)
        loaded = F[:, 1] > 0
        lo, hi = r[..., 0].min(axis=1), r[..., 0].max(axis=1)
        assert np.all((p[loaded, 0] >= lo[loaded] - 1e-12) & (p[loaded, 0] <= hi[loaded] + 1e-12))
        assert np.all(cols[pre + "ground_force_py"] == 0)
    assert np.all(cols["ground_force_pz"] == 0.1) and np.all(cols["1_ground_force_pz"] == -0.1)


def test_animation_frames_real_time():
    t = np.arange(1, 1201) * DT                          # 0.0025 .. 3.0 s
    idx, targets = plotting.animation_frames(t, fps=25)
    assert targets.size == int(np.floor((t[-1] - t[0]) * 25)) + 1
    np.testing.assert_allclose(np.diff(targets), 0.04)
    assert np.max(np.abs(t[idx] - targets)) <= DT / 2 + 1e-12


# ---------------------------------------------------------------------------------------------
# Resume with a changed preset; multi-process writes (no simulation)
# ---------------------------------------------------------------------------------------------

def _checkpointed_run(tmp_path, argv):
    """A run directory holding the checkpoint a first run would write (config + GA state)."""
    args = jtrain.build_parser().parse_args(argv)
    cfg, _ = jtrain.prepare(args)
    params = cfg.search_params()
    state, hist, _ = jtrain.initial_state(cfg, params, None)
    out = tmp_path / "run"
    out.mkdir()
    jtrain.save_ga_checkpoint(out, state, hist, cfg, 1)
    return cfg, out


def _capture_train(monkeypatch):
    got = {}

    def fake(cfg, gait, ckpt, **kw):
        got.update(cfg=cfg, ckpt=ckpt, **kw)
        return 0
    monkeypatch.setattr(jtrain, "train", fake)
    return got


def test_resume_uses_the_saved_config_when_the_preset_changed(tmp_path, monkeypatch):
    data = tmp_path / "gait.csv"
    gaitdata.write_gait_csv(gaitdata.load_gait(), data)
    cfg, out = _checkpointed_run(tmp_path, ["--preset", "quick", "--population", "4",
                                            "--generations", "3", "--data", str(data),
                                            "--out", str(tmp_path / "run")])
    assert cfg.run.data == str(data.resolve())
    # the preset changes after the first run: other sizes, and tables the saved config lacks
    changed = {**jconfig.PRESETS["quick"], "population": 99, "t_final": 9.0,
               "cost": {"lam_reserve": 1.0}, "muscle": {"width": 0.3}}
    monkeypatch.setitem(jconfig.PRESETS, "quick", changed)
    assert jconfig.build_config(preset="quick").cost.lam_reserve == 1.0
    got = _capture_train(monkeypatch)
    for extra in ([], ["--data", str(data)]):
        assert jtrain.main(["--resume", "--out", str(out), "--no-progress"] + extra) == 0
        assert got["cfg"] == jtrain._with_run(cfg, progress=False)
        assert got["ckpt"] is not None


def test_processes_other_than_0_skip_the_check_and_write_nothing(tmp_path, monkeypatch):
    out = tmp_path / "run"
    out.mkdir()
    (out / "result.json").write_text("{}")               # process 0 already wrote a run
    argv = ["--preset", "quick", "--population", "4", "--generations", "1", "--out", str(out),
            "--no-progress"]
    before = snapshot(tmp_path)
    seen = {}

    def fake_run_ga(sim, cfg, params, state, hist, out_, n, *, writer, warm=None):
        seen["writer"] = writer
        return state, hist, {"seconds": [], "compile_s": 0.0}
    monkeypatch.setattr(jtrain, "build_simulator", lambda cfg, gait: None)
    monkeypatch.setattr(jtrain, "run_ga", fake_run_ga)
    monkeypatch.setattr(jtrain, "_process_index", lambda: 1)
    assert jtrain.main(argv + ["--overwrite"]) == 0      # --overwrite: process 0's business
    assert seen["writer"] is False
    assert jtrain.main(argv) == 0                        # no "already holds a run" error
    assert snapshot(tmp_path) == before
    monkeypatch.setattr(jtrain, "_process_index", lambda: 0)
    assert jtrain.main(argv) == 2                        # process 0 does check


# ---------------------------------------------------------------------------------------------
# evaluate: bad input, version warning (no simulation)
# ---------------------------------------------------------------------------------------------

@pytest.fixture
def saved_run(tmp_path):
    cfg = jconfig.build_config(preset="quick", overrides={"t_final": 2.0})
    d = tmp_path / "run"
    d.mkdir()
    jio.atomic_write_json(d / "result.json", {"best_s": list(cfg.paper_genome()),
                                              "config": cfg.to_dict(), "versions": jio.versions()})
    return d


@pytest.mark.parametrize("extra, needle", [
    (["--push", "50,5"], "--push"),
    (["--push", "a,b,c"], "--push"),
    (["--push", "50,-1,0.2"], "T0"),
    (["--push", "50,1,0"], "DURATION"),
    (["--push", "50,2.5,0.2"], "end of the run"),
    (["--init-speed-factor", "0"], "--init-speed-factor"),
    (["--init-speed-factor", "nan"], "--init-speed-factor"),
    (["--init-dpitch", "inf"], "--init-dpitch"),
    (["--seconds", "-1"], "--seconds"),
    (["--frame", "5"], "--frame"),
    (["--replicas", "-1"], "--replicas"),
])
def test_evaluate_bad_options(capsys, tmp_path, saved_run, extra, needle):
    before = snapshot(tmp_path)
    assert jeval.main([str(saved_run)] + extra) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "error" in err[0] and needle in err[0], err
    assert snapshot(tmp_path) == before


def test_evaluate_out_dir_must_differ_from_the_run(capsys, tmp_path, saved_run):
    before = snapshot(tmp_path)
    assert jeval.main([str(saved_run), "--out-dir", str(saved_run)]) == 2
    assert "--out-dir" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_cycle_params_warning_names_a_changed_parameter():
    """A run trained with feedforward = "cycle" records its CycleEstimationParams; evaluate warns
    when the installed ones differ (re-simulation would use another feed-forward)."""
    import dataclasses

    from jaxgait.params import CycleEstimationParams
    now = dataclasses.asdict(CycleEstimationParams())
    assert jeval.cycle_params_warning({"cycle_estimation": now}) is None
    assert jeval.cycle_params_warning({"cycle_estimation": None}) is None
    msg = jeval.cycle_params_warning({"cycle_estimation": {**now, "iterations": 3}})
    assert "iterations" in msg and "result: 3" in msg and "\n" not in msg


def test_version_warning_names_the_differences():
    now = jio.versions()
    result = {"versions": {**now, "mujoco-mjx": "0.0.1", "numpy": "0.0.0"}}
    msg = jeval.version_warning(result, installed=now)
    assert msg is not None and "\n" not in msg and "mujoco-mjx" in msg and "0.0.1" in msg
    assert "numpy" not in msg                           # only jax / mujoco / mujoco-mjx count
    assert jeval.version_warning({"versions": now}, installed=now) is None
    assert jeval.version_warning({}, installed=now) is None


def test_push_reaches_the_simulators_sim_params(monkeypatch):
    from jaxgait import simulation
    seen = {}

    class Fake:
        def __init__(self, gait=None, **kw):
            seen.update(kw)
    monkeypatch.setattr(simulation, "Simulator", Fake)
    cfg = jconfig.build_config(preset="quick")
    jeval.build_simulator(cfg, None, t_final=3.0, sim_overrides=jeval.parse_push("50,1,0.2"))
    sp = seen["sim_params"]
    assert (sp.push_force, sp.push_t0, sp.push_duration) == (50.0, 1.0, 0.2)
    assert sp.t_final == 3.0 and sp.dt == cfg.sim.dt and sp.robust_samples == cfg.sim.robust_samples
    jeval.build_simulator(cfg, None)
    assert seen["sim_params"].push_force == 0.0 and seen["sim_params"].t_final == cfg.sim.t_final


def test_parse_push():
    assert jeval.parse_push("-50,5,0.2") == {"push_force": -50.0, "push_t0": 5.0, "push_duration": 0.2}


# ---------------------------------------------------------------------------------------------
# End to end: one tiny training run and one re-simulation
# ---------------------------------------------------------------------------------------------

TINY = TINY_TRAIN


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("outputs") / "run"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = jtrain.main(TINY + ["--out", str(out)])
    assert rc == 0, err.getvalue()
    return out, err.getvalue()


@pytest.fixture(scope="module")
def resim(tiny):
    """evaluate_result of the tiny run for 0.15 s: (metrics, sim, summary)."""
    return jeval.evaluate_result(tiny[0], seconds=0.15)


def test_train_writes_opensim_files_model_and_metrics(tiny):
    out, _ = tiny
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.sto", "grf.mot", "model.xml", "metrics.json", "result.json"} <= names
    res = jio.read_json(out / "result.json")
    metrics = jio.read_json(out / "metrics.json")
    assert set(metrics) == set(jeval.METRIC_KEYS)
    assert res["best_cost"] == res["cost_history"]["best_ever"][-1]      # the search's figure
    assert res["cost_robust"] == metrics["cost_robust"]                  # the re-simulated one
    assert res["cost_nominal"] == metrics["cost_nominal"]
    # robust_samples = 1 (quick): the robust cost is the nominal rollout's
    assert metrics["cost_robust"] == pytest.approx(metrics["cost_nominal"])
    assert metrics["cost_nominal"] == pytest.approx(res["best_cost"], rel=1e-4)
    # evaluate re-simulates the genome alone, as train did for cost_robust / cost_nominal
    again, _, _ = jeval.evaluate_result(out)
    assert (again["cost_nominal"], again["cost_robust"]) == (res["cost_nominal"], res["cost_robust"])
    assert metrics["stride_time_s"] is None and metrics["strides_used"] == 0   # 0.1 s: no stride
    _, t, cols = opensim_io.read_sto(out / "grf.mot")
    assert list(cols)[:6] == ["ground_force_vx", "ground_force_vy", "ground_force_vz",
                              "ground_force_px", "ground_force_py", "ground_force_pz"]
    assert len(cols) == 18 and t.size > 1


def test_train_prints_one_timing_line(tiny):
    out, err = tiny
    res = jio.read_json(out / "result.json")
    lines = [line for line in err.splitlines() if "s per generation" in line]
    assert len(lines) == 1
    per_gen = float(lines[0].split(": ", 1)[1].split(" s per generation")[0])
    assert per_gen == pytest.approx(res["timing"]["generation_seconds"][0], abs=0.006)
    compile_s = float(lines[0].split("compilation ")[1].split(" s")[0])
    assert compile_s == pytest.approx(res["timing"]["compile_seconds"], abs=0.06)
    # one share of the horizon per generation, each the longest rollout / t_f, in (0, 1]
    fr = res["timing"]["horizon_fractions"]
    assert len(fr) == len(res["timing"]["generation_seconds"]) and all(0 < x <= 1 for x in fr)


def test_timing_line_gives_a_range_when_the_early_exit_cut_the_generation():
    full = jtrain.timing_line(2.0, 10.0, 0, 11)
    assert "32.0 s" in full and "about 20.0 s left" in full and "up to" not in full
    cut = jtrain.timing_line(2.0, 10.0, 0, 11, horizon_fraction=0.25)
    # at this pace 10 + 11 x 2 = 32 s; at the whole horizon 10 + 2 + 10 x 8 = 92 s
    assert "32.0 s" in cut and "up to 1 min 32 s" in cut and "25 %" in cut


def test_trajectory_sto_is_the_simulated_qpos(resim, tmp_path):
    metrics, sim, summary = resim
    jeval.write_opensim(tmp_path, sim, summary)
    header, t, cols = opensim_io.read_sto(tmp_path / "trajectory.sto")
    traj = {k: np.asarray(v)[0] for k, v in summary.trajectory.items()}
    q = traj["qpos"].astype(np.float64)
    assert header["inDegrees"] == "yes"
    np.testing.assert_allclose(t, traj["time"], rtol=1e-7)
    np.testing.assert_allclose(cols["knee_angle_r"], -np.degrees(q[:, 4]), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(cols["hip_flexion_l"], np.degrees(q[:, 6]), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(cols["pelvis_tilt"], -np.degrees(q[:, 2]), rtol=1e-6, atol=1e-5)
    for k in range(0, q.shape[0], 7):                   # hip height from MuJoCo C
        d = _mujoco_frames(sim.mj_model, q[k])
        assert cols["pelvis_ty"][k] == pytest.approx(d.xpos[sim.mj_model.body("thigh_r").id][2], abs=1e-6)
    np.testing.assert_allclose(cols["/forceset/tib_ant_l/activation"],
                               traj["act"][:, 1, MUSCLE_NAMES.index("tibialis_anterior")], rtol=1e-6)


def test_grf_mot_is_equivalent_to_the_simulated_contact_forces(resim, tmp_path):
    metrics, sim, summary = resim
    jeval.write_opensim(tmp_path, sim, summary)
    _, t, cols = opensim_io.read_sto(tmp_path / "grf.mot")
    traj = {k: np.asarray(v)[0].astype(np.float64) for k, v in summary.trajectory.items()}
    m = sim.mj_model
    loads = np.maximum(cols["ground_force_vy"], cols["1_ground_force_vy"])
    assert loads.max() > 0.5 * sim.statics.body_weight          # a loaded foot
    for k in range(0, t.size, 5):
        d = _mujoco_frames(m, traj["qpos"][k])
        for foot, pre, side in ((0, "", "r"), (1, "1_", "l")):
            r = np.stack([d.site_xpos[m.site(f"{n}_{side}").id][[0, 2]] for n in ("heel", "ball")])
            f = traj["grf"][k, 2 * foot:2 * foot + 2]
            Fx, Fy = cols[pre + "ground_force_vx"][k], cols[pre + "ground_force_vy"][k]
            scale = 1e-6 * max(1.0, np.abs(f).sum())
            assert Fx == pytest.approx(f[:, 0].sum(), abs=1e-3 + scale)
            assert Fy == pytest.approx(f[:, 1].sum(), abs=1e-3 + scale)
            m_points = float((r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]).sum())
            m_mot = cols[pre + "ground_force_px"][k] * Fy + cols[pre + "ground_torque_z"][k]
            assert m_mot == pytest.approx(m_points, abs=1e-3 * max(1.0, np.abs(f).sum()))
        assert cols["ground_force_pz"][k] == pytest.approx(-m.body("thigh_r").pos[1])


def test_model_xml_is_the_simulated_model(resim, tmp_path):
    _, sim, _ = resim
    jeval.write_model_xml(tmp_path / "model.xml", sim)
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "model.xml"))
    ref = sim.mj_model
    assert m.nq == ref.nq == 9
    for name in ("body_mass", "body_inertia", "body_pos", "body_ipos", "jnt_axis", "jnt_type",
                 "site_pos"):
        np.testing.assert_array_equal(getattr(m, name), getattr(ref, name), err_msg=name)
    assert m.opt.timestep == ref.opt.timestep
    assert m.body_mass.sum() == pytest.approx(sim.geom.total_mass, rel=1e-5)


def test_gif_runs_at_real_time(resim, tmp_path):
    from PIL import Image
    _, sim, summary = resim
    jeval.write_gif(tmp_path / "gait.gif", sim, summary)
    t = np.asarray(summary.trajectory["time"])[0]
    with Image.open(tmp_path / "gait.gif") as im:
        n, duration = im.n_frames, im.info["duration"]
        assert im.size[0] > 100 and im.size[1] > 50
    assert n == int(np.floor((t[-1] - t[0]) * plotting.GIF_FPS + 1e-9)) + 1
    assert n * duration / 1000.0 == pytest.approx(t[-1] - t[0], abs=1.0 / plotting.GIF_FPS)


def test_evaluate_cli_outputs(resim, tiny, tmp_path, monkeypatch, capsys):
    """The CLI passes its options to evaluate_result and writes its files from what comes back
    (the simulation itself is the fixture's)."""
    seen = {}

    def fake(out_dir, seconds=None, **kw):
        seen.update(out_dir=out_dir, seconds=seconds, **kw)
        return resim
    monkeypatch.setattr(jeval, "evaluate_result", fake)
    run = tiny[0]
    before = snapshot(run)
    d = tmp_path / "eval"
    assert jeval.main([str(run), "--seconds", "0.15", "--animate", "--frame", "0.1", "--out-dir", str(d),
                       "--push", "50,0.05,0.1", "--init-speed-factor", "0.9",
                       "--init-dpitch", "0.05"]) == 0
    cap = capsys.readouterr()
    assert seen["push"] == {"push_force": 50.0, "push_t0": 0.05, "push_duration": 0.1}
    assert seen["speed_factor"] == 0.9 and seen["dpitch"] == 0.05 and seen["seconds"] == 0.15
    assert seen["replicas"] == 0
    printed = json.loads(cap.out.strip().splitlines()[-1])
    assert set(printed) >= set(jeval.METRIC_KEYS)
    assert {p.name for p in d.iterdir()} == {"evaluate.json", "trajectory.sto", "grf.mot",
                                             "model.xml", "gait.gif", "gait_frame.png"}
    assert jio.read_json(d / "evaluate.json") == printed
    assert snapshot(run) == before                    # the run's own files are left alone
    assert "warning" not in cap.err                   # same versions as the run


def test_evaluate_warns_once_on_other_versions(resim, tiny, tmp_path, monkeypatch, capsys):
    run = tmp_path / "old"
    run.mkdir()
    res = jio.read_json(tiny[0] / "result.json")
    res["versions"]["jax"] = "0.0.1"
    jio.atomic_write_json(run / "result.json", res)
    monkeypatch.setattr(jeval, "evaluate_result", lambda *a, **kw: resim)
    assert jeval.main([str(run)]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(err) == 1 and "jax" in err[0] and "0.0.1" in err[0]
    assert (run / "model.xml").exists()               # without --out-dir: into OUT_DIR


def test_replicas_identical_lanes_agree_and_jitter_reaches_them(resim):
    """``--replicas``: copies without jitter are identical lanes of one batch and fall (or not)
    at the same time; with jitter each lane simulates its own genome (a 10 % jitter of the
    paper's s changes the fall times of this 0.6 s run)."""
    _, sim, _ = resim
    s = np.asarray(sim.spec.default_genome(), np.float64)
    import jaxgait.simulation as S
    sim6 = S.Simulator(sim_params=dataclasses.replace(sim.sim_params, t_final=0.6), controller=sim.spec,
                       muscle_params=sim.muscle_params, cost_params=sim.cost_params)
    same = jeval.replica_fall_times(sim6, s, 3, rel_jitter=0.0)
    assert same["n"] == 3 and len(set(same["fall_times_s"])) == 1, same
    varied = jeval.replica_fall_times(sim6, s, 3, rel_jitter=0.1)
    assert len(set(varied["fall_times_s"])) > 1, varied
