"""``python -m jaxgait.train`` / ``jaxgait.evaluate``: bad input, outputs, checkpoint/resume.

The bad-input tests run the CLI in-process (``main(argv)``) and need no simulator: each case
exits with code 2, prints one line on stderr and writes nothing (the directory tree, sizes and
mtimes are compared before and after). The end-to-end tests (a tiny train: population 4,
2 generations, t_f = 0.3 s; a killed run resumed equals an uninterrupted one) need
``jaxgait.simulation``.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from jaxgait import config as jconfig
from jaxgait import evaluate as jeval
from jaxgait import io as jio
from jaxgait import opensim_io
from jaxgait import train as jtrain



from _util import snapshot  # noqa: E402


def run_bad(capsys, tmp_path, argv, main=jtrain.main):
    before = snapshot(tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "error" in lines[0]
    assert snapshot(tmp_path) == before, "bad input must not write anything"
    return lines[0]


# ---------------------------------------------------------------------------------------------
# Bad input: exit 2, one line, nothing written
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, needle", [
    (["--population", "1"], "population"),
    (["--generations", "0"], "generations"),
    (["--t-final", "0"], "t_final"),
    (["--t-final", "-1.5"], "t_final"),
    (["--preset", "nope"], "preset"),
    (["--population", "abc"], "population"),
    (["--refine-steps", "-1"], "refine_steps"),
])
def test_bad_flags(capsys, tmp_path, argv, needle):
    out = tmp_path / "run"
    msg = run_bad(capsys, tmp_path, argv + ["--out", str(out)])
    assert needle in msg
    assert not out.exists()


@pytest.mark.parametrize("name, text, needle", [
    ("inverted.toml", 'preset = "quick"\nlo = 5.0\nhi = [8, 8, 8, 8, 4, 8, 8, 8, 8]\n',
     "inverted bounds"),
    ("inverted.json", '{"preset": "quick", "lo": [1,1,1,1,1,1,1,1,9], "hi": 8}', "inverted bounds"),
    ("inverted_default.toml", "lo = 3.0\nhi = 2.5\n", "inverted bounds"),
    ("short_bounds.toml", "hi = [8, 8, 8, 8, 8, 8, 8, 8, 8]\n", "18 numbers"),
    ("unknown.toml", "population = 8\npopulaton = 9\n", "populaton"),
    ("unknown.json", '{"generations": 3, "colour": "red"}', "colour"),
    ("unknown_nested.toml", "[cost]\nlam9 = 1.0\n", "cost.lam9"),
    ("bad_dt.toml", "dt = 0.5\n", "dt"),
    ("bad_type.json", '{"population": "many"}', "population"),
    ("bad_syntax.toml", "population = = 3\n", "parse"),
    ("unknown_preset.toml", 'preset = "huge"\n', "preset"),
    ("config.yaml", "population: 3\n", "format"),
])
def test_bad_config_files(capsys, tmp_path, name, text, needle):
    cfg = tmp_path / name
    cfg.write_text(text)
    out = tmp_path / "run"
    msg = run_bad(capsys, tmp_path, ["--config", str(cfg), "--out", str(out)])
    assert needle in msg
    assert not out.exists()


def test_missing_config_file(capsys, tmp_path):
    msg = run_bad(capsys, tmp_path, ["--config", str(tmp_path / "none.toml"),
                                     "--out", str(tmp_path / "run")])
    assert "no such file" in msg


def test_missing_data_file(capsys, tmp_path):
    msg = run_bad(capsys, tmp_path, ["--data", str(tmp_path / "nope.csv"),
                                     "--out", str(tmp_path / "run")])
    assert "nope.csv" in msg


@pytest.mark.parametrize("content", ["pct,foo\n0,1\n1,2\n", "garbage\x00\x01,,\n", ""])
def test_malformed_data_file(capsys, tmp_path, content):
    pytest.importorskip("jaxgait.gaitdata")
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    msg = run_bad(capsys, tmp_path, ["--data", str(bad), "--out", str(tmp_path / "run")])
    assert "bad.csv" in msg


def test_resume_without_checkpoint(capsys, tmp_path):
    out = tmp_path / "run"
    msg = run_bad(capsys, tmp_path, ["--resume", "--out", str(out)])
    assert "checkpoint" in msg
    out.mkdir()
    msg = run_bad(capsys, tmp_path, ["--resume", "--out", str(out)])
    assert "checkpoint" in msg


def test_resume_with_corrupt_checkpoint(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoint.npz").write_bytes(b"PK\x03\x04 truncated")
    msg = run_bad(capsys, tmp_path, ["--resume", "--out", str(out)])
    assert "checkpoint" in msg


@pytest.mark.parametrize("marker", ["result.json", "checkpoint.npz"])
def test_existing_run_refused_without_overwrite(capsys, tmp_path, marker):
    out = tmp_path / "run"
    out.mkdir()
    (out / marker).write_text('{"best_s": [1]}')
    msg = run_bad(capsys, tmp_path, ["--out", str(out), "--population", "4"])
    assert "--overwrite" in msg


def test_resume_and_overwrite_exclusive(capsys, tmp_path):
    run_bad(capsys, tmp_path, ["--resume", "--overwrite", "--out", str(tmp_path / "run")])


def test_evaluate_bad_dirs(capsys, tmp_path):
    run_bad(capsys, tmp_path, [str(tmp_path / "missing")], main=jeval.main)
    d = tmp_path / "run"
    d.mkdir()
    run_bad(capsys, tmp_path, [str(d)], main=jeval.main)                  # no result.json
    (d / "result.json").write_text('{"best_s": [1, 2')                     # truncated
    run_bad(capsys, tmp_path, [str(d)], main=jeval.main)
    (d / "result.json").write_text('{"best_s": [1, 2], "config": {}}')    # wrong length
    run_bad(capsys, tmp_path, [str(d)], main=jeval.main)
    (d / "result.json").write_text(json.dumps({"best_s": [1] * 9, "config": {"bogus": 1}}))
    run_bad(capsys, tmp_path, [str(d)], main=jeval.main)
    (d / "result.json").write_text(json.dumps({"best_s": [1] * 9, "config": {}}))
    run_bad(capsys, tmp_path, [str(d), "--seconds", "-2"], main=jeval.main)


# ---------------------------------------------------------------------------------------------
# Config precedence and presets (no simulator)
# ---------------------------------------------------------------------------------------------

def test_config_precedence(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('preset = "paper"\ngenerations = 7\nhi = 9.0\n[cost]\nalpha = 20.0\n')
    vals = jconfig.load_config_file(f)
    cfg = jconfig.build_config(file_values=vals, overrides={"generations": 3})
    assert cfg.preset == "paper" and cfg.population == 4096      # from the preset
    assert cfg.generations == 3                                  # flag beats file
    assert cfg.hi == (9.0,) * 9 and cfg.cost_params().alpha == 20.0
    cfg2 = jconfig.build_config(preset="quick", file_values=vals)
    assert cfg2.preset == "quick" and cfg2.population == jconfig.PRESETS["quick"]["population"]
    assert cfg2.generations == 7                                 # file beats preset
    assert jconfig.TrainConfig.from_dict(cfg.to_dict()) == cfg   # round trip


def test_saved_config_does_not_depend_on_presets():
    # A run saved when "default" meant the paper's controller (9 genes, no reserves) must load
    # as that run, not as today's default preset (the walking extension, 18 genes).
    saved = jconfig.build_config(preset="quick").to_dict() | {"preset": "default"}
    cfg = jconfig.TrainConfig.from_dict(saved)
    assert cfg.to_dict() == saved
    assert not cfg.controller_params().reserve and cfg.genome_dim == 9
    assert cfg != jconfig.build_config(preset="default")


def test_presets_valid_and_paper_numbers():
    for name in jconfig.PRESETS:
        jconfig.build_config(preset=name)
    p = jconfig.build_config(preset="paper")
    assert (p.population, p.generations, p.t_final) == (4096, 30, 10.0)
    # No flags = the walking extension (the paper-faithful controller does not walk) ...
    d = jconfig.build_config()
    w = jconfig.build_config(preset="walk")
    assert d.preset == "default" and d.controller_params().reserve
    assert d.to_dict() | {"preset": "walk"} == w.to_dict()
    assert len(d.lo) == len(d.hi) == 9 + len(jconfig.WALK_TUNED)
    # ... and `quick` / `paper` are the paper's controller, with the paper's s inside the bounds.
    for name in ("quick", "paper"):
        q = jconfig.build_config(preset=name)
        c = q.controller_params()
        assert not (c.reserve or c.phase_sync or q.phase_reset or q.stance_weighted) and not c.tuned
        assert q.lo == (0.5,) * 9 and q.hi == (8.0,) * 9
        assert all(lo <= s <= hi for lo, s, hi in zip(q.lo, jconfig.PAPER_S, q.hi))


# ---------------------------------------------------------------------------------------------
# OpenSim storage
# ---------------------------------------------------------------------------------------------

def test_sto_round_trip(tmp_path):
    T = 7
    t = np.linspace(0, 0.6, T)
    qpos = np.random.default_rng(0).normal(size=(T, 9)) * 0.3
    act = np.random.default_rng(1).uniform(size=(T, 2, 9))
    cols = opensim_io.qpos_to_opensim(qpos)
    cols.update(opensim_io.activation_columns(act))
    path = tmp_path / "traj.sto"
    opensim_io.write_sto(path, t, cols, name="test")
    text = path.read_text().splitlines()
    assert text[:6] == ["test", "version=1", f"nRows={T}", f"nColumns={1 + 9 + 18}",
                        "inDegrees=yes", "endheader"]
    header, t2, cols2 = opensim_io.read_sto(path)
    np.testing.assert_allclose(t2, t)
    assert list(cols2) == list(cols)
    for k in cols:
        np.testing.assert_allclose(cols2[k], cols[k], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(cols2["knee_angle_r"], -np.degrees(qpos[:, 4]), rtol=1e-7)
    np.testing.assert_allclose(cols2["pelvis_tilt"], -np.degrees(qpos[:, 2]), rtol=1e-7)
    np.testing.assert_allclose(cols2["pelvis_tx"], qpos[:, 0], rtol=1e-7)
    np.testing.assert_allclose(cols2["soleus_l/activation"], act[:, 1, 5], rtol=1e-7)


# ---------------------------------------------------------------------------------------------
# End to end (needs the simulator)
# ---------------------------------------------------------------------------------------------

TINY = ["--population", "4", "--generations", "2", "--t-final", "0.3", "--seed", "3",
        "--no-progress"]
OUTPUT_FILES = {"result.json", "metrics.json", "cost_history.csv", "fig3_cost.png",
                "fig4_activations.png", "fig5_stick.png", "trajectory.sto", "checkpoint.npz"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e") / "run"
    rc = jtrain.main(TINY + ["--out", str(out)])
    assert rc == 0
    return out


def test_tiny_train_outputs(tiny_run):
    names = {p.name for p in tiny_run.iterdir()}
    assert OUTPUT_FILES <= names, names
    assert not any(n.endswith(".tmp") for n in names)
    res = jio.read_json(tiny_run / "result.json")
    # The default (walking) genome: 9 scales + the tuned controller gains, within the bounds.
    cfg = jconfig.build_config()
    assert len(res["best_s"]) == len(cfg.lo) == 9 + len(jconfig.WALK_TUNED)
    assert all(lo <= x <= hi for lo, x, hi in zip(cfg.lo, res["best_s"], cfg.hi))
    assert res["config"]["controller"]["reserve"] is True
    assert res["paper_s"] == list(jconfig.PAPER_S) and res["paper_cost"] is not None
    assert res["config"]["population"] == 4 and res["devices"] >= 1
    assert res["warnings"] == []         # every figure was written
    assert set(res["versions"]) >= {"python", "jax", "jaxlib", "mujoco", "mujoco-mjx", "optax",
                                    "numpy", "jaxgait"}
    best = res["cost_history"]["best_ever"]
    assert len(best) == 2 and best[1] <= best[0]
    mean = res["cost_history"]["mean"]
    assert mean[1] < mean[0]             # the GA lowers the cost on a short rollout
    assert res["best_cost"] == pytest.approx(best[-1])
    metrics = jio.read_json(tiny_run / "metrics.json")
    assert set(metrics) >= set(jeval.METRIC_KEYS) - {"t_final_s"}
    assert len(metrics["heel_strikes"]) == 2
    header, t, cols = opensim_io.read_sto(tiny_run / "trajectory.sto")
    assert header["inDegrees"] == "yes" and "hip_flexion_r" in cols and len(t) > 1
    lines = (tiny_run / "cost_history.csv").read_text().splitlines()
    assert lines[0].startswith("generation,best_cost,mean_cost") and len(lines) == 3


def test_rerun_refused_then_overwrite(tiny_run, capsys):
    before = snapshot(tiny_run)
    assert jtrain.main(TINY + ["--out", str(tiny_run)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert snapshot(tiny_run) == before


def test_evaluate_cli(tiny_run, capsys):
    assert jeval.main([str(tiny_run)]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(printed) >= set(jeval.METRIC_KEYS)
    saved = jio.read_json(tiny_run / "metrics.json")
    assert printed["heel_strikes"] == saved["heel_strikes"]
    assert printed["distance_m"] == pytest.approx(saved["distance_m"], rel=1e-3, abs=1e-4)
    assert printed["cost"] == pytest.approx(saved["cost"], rel=1e-3, abs=1e-5)


def test_killed_run_resumes_identically(tiny_run, tmp_path, monkeypatch):
    out = tmp_path / "run"
    real_save = jtrain.save_ga_checkpoint
    calls = {"n": 0}

    def save_then_die(*a, **kw):
        real_save(*a, **kw)
        calls["n"] += 1
        if calls["n"] == 1:
            raise KeyboardInterrupt   # killed right after the first generation's checkpoint

    monkeypatch.setattr(jtrain, "save_ga_checkpoint", save_then_die)
    assert jtrain.main(TINY + ["--out", str(out)]) == 130
    assert (out / "checkpoint.npz").exists() and not (out / "result.json").exists()
    assert jio.load_checkpoint(out / "checkpoint.npz").meta["generation"] == 1
    monkeypatch.setattr(jtrain, "save_ga_checkpoint", real_save)
    assert jtrain.main(["--resume", "--out", str(out), "--no-progress"]) == 0

    a = jio.read_json(tiny_run / "result.json")
    b = jio.read_json(out / "result.json")
    assert a["best_s"] == b["best_s"] and a["best_cost"] == b["best_cost"]
    assert a["cost_history"] == b["cost_history"]
    ca = jio.load_checkpoint(tiny_run / "checkpoint.npz").arrays
    cb = jio.load_checkpoint(out / "checkpoint.npz").arrays
    assert set(ca) == set(cb)
    for k in ca:
        assert np.array_equal(ca[k], cb[k], equal_nan=True), k
