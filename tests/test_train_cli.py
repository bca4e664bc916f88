"""``python -m jaxgait.train`` / ``jaxgait.evaluate``: bad input, outputs, checkpoint/resume.

The bad-input tests run the CLI in-process (``main(argv)``) and need no simulator: each case
exits with code 2, prints one line on stderr and writes nothing (the directory tree, sizes and
mtimes are compared before and after). The end-to-end tests (a tiny train: population 4,
2 generations, t_f = 0.3 s; a killed run resumed equals an uninterrupted one) need
``jaxgait.simulation``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxgait import config as jconfig
from jaxgait import evaluate as jeval
from jaxgait import io as jio
from jaxgait import opensim_io
from jaxgait import train as jtrain



from _util import TINY_TRAIN, snapshot, train_memos  # noqa: E402

#: Genome length of the default preset (the bad-bounds case gives 8 numbers, never it).
DEFAULT_DIM = jconfig.build_config().genome_dim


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
    (["--feedforward", "window"], "feedforward"),
    (["--select-seconds", "-1"], "select_seconds"),
    (["--select-seconds", "nan"], "select_seconds"),
    (["--select-seconds", "1e-5"], "select_seconds: dt"),        # shorter than one step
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
    ("short_bounds.toml", "hi = [8, 8, 8, 8, 8, 8, 8, 8]\n", f"{DEFAULT_DIM} numbers"),
    ("unknown.toml", "population = 8\npopulaton = 9\n", "populaton"),
    ("unknown.json", '{"generations": 3, "colour": "red"}', "colour"),
    ("unknown_nested.toml", "[cost]\nlam9 = 1.0\n", "cost.lam9"),
    ("bad_dt.toml", "dt = 0.5\n", "dt"),
    ("bad_type.json", '{"population": "many"}', "population"),
    ("bad_syntax.toml", "population = = 3\n", "parse"),
    ("unknown_preset.toml", 'preset = "huge"\n', "preset"),
    ("config.yaml", "population: 3\n", "format"),
    ("substeps.toml", "[sim]\nsubsteps = 4\ndecimation = 10\n", "decimation = 10"),
    ("substeps_plain.toml", "preset = \"quick\"\n[sim]\nsubsteps = 4\n", "decimation = 10"),
    ("substeps_tf.toml", "t_final = 1.0005\n[sim]\nsubsteps = 4\ndecimation = 20\n", "t_final / dt = 4002"),
    ("substeps_euler.toml", "[sim]\nsubsteps = 2\nintegrator = \"mjx_euler\"\n", "implicit"),
    ("robust_design.toml", "[sim]\nrobust_design = \"axis\"\n", "robust_design"),
    ("bookkeeping.toml", "[sim]\nsubsteps = 4\ndecimation = 20\nbookkeeping = \"sometimes\"\n",
     "sim.bookkeeping"),
    ("unroll.toml", "[sim]\nunroll = \"everything\"\n", "sim.unroll"),
    ("unroll_body.toml", "[sim]\nunroll_body = 0\n", "sim.unroll_body"),
    ("remat_negative.toml", "[sim]\nremat_chunk = -400\n", "remat_chunk"),
    ("compact_tile.toml", "[sim]\ncompact_tile = -4\n", "sim.compact_tile"),
    ("compact_tiles.toml", "[sim]\ncompact_tile = 4\ncompact_tiles = 0\n", "sim.compact_tiles"),
    ("remat_substeps.toml", "[sim]\nsubsteps = 4\ndecimation = 20\nremat_chunk = 402\n",
     "remat_chunk = 402"),
    ("contact_key.toml", "[contact]\nky = 100.0\n", "contact.ky"),
    ("contact_negative.toml", "[contact]\nky_per_bw = -100.0\n", "contact.ky_per_bw"),
    ("contact_friction.toml", "[contact]\nmu_slide = 1.2\n", "mu_slide"),
    ("contact_law.toml", "[contact]\nnormal_law = \"hunt-crossley\"\n", "contact.normal_law"),
    ("contact_law_number.toml", "[contact]\nnormal_law = 1.0\n", "contact.normal_law"),
    ("ga_elite.toml", "[ga]\nelite = 40\n", "ga.elite"),
    ("ga_sbx_nan.toml", "sbx_eta = nan\n", "sbx_eta must be finite"),            # as the file spells it
    ("dt_over_tf.toml", "t_final = 0.0001\ndt = 0.001\n", "must not exceed t_final"),
    ("contact_hc_stiffness.toml", "[contact]\nnormal_law = \"hunt_crossley\"\nhc_stiffness = 0.0\n",
     "contact.hc_stiffness"),
    ("stage_key.toml", "[[stages]]\nmuscles = \"kimjo\"\n", "stages[0]: 'muscles' cannot change"),
    ("stage_contact.toml", "[[stages]]\ncontact = {normal_law = \"gh10\"}\n",
     "stages[0]: 'contact.normal_law' cannot change"),
    ("stage_cost_key.toml", "[[stages]]\ncost = {lam_nope = 1.0}\n", "stages[0]: unknown"),
    ("stage_value.toml", "[[stages]]\nt_final = 5.0\n[[stages]]\ngenerations = 0\n",
     "stages[1]: search.generations must be >= 1"),
    ("stage_table.toml", "stages = [1, 2]\n", "list of tables"),
    ("select_candidates.toml", "select_candidates = 0\n", "select_candidates"),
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


def test_read_run_exits_2_with_one_line_naming_the_tool(capsys, tmp_path):
    """evaluate.read_run, the experiments scripts' way of reading a run: a missing directory
    and a truncated result.json each give SystemExit(2) and one stderr line "PROG: error: ..."
    that names the file."""
    d = tmp_path / "run"
    for make in (lambda: None, lambda: (d.mkdir(), (d / "result.json").write_text('{"best_s": [1'))):
        make()
        with pytest.raises(SystemExit) as e:
            jeval.read_run("probe", d)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("probe: error: ") and str(d) in err[0], err


# ---------------------------------------------------------------------------------------------
# Config precedence and presets (no simulator)
# ---------------------------------------------------------------------------------------------

def test_config_precedence(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('preset = "paper"\ngenerations = 7\nhi = 9.0\n[cost]\nalpha = 20.0\n')
    vals = jconfig.load_config_file(f)
    cfg = jconfig.build_config(file_values=vals, overrides={"generations": 3})
    assert cfg.preset == "paper" and cfg.search.population == 4096      # from the preset
    assert cfg.search.generations == 3                                  # flag beats file
    assert cfg.search.hi == (9.0,) * 9 and cfg.cost.alpha == 20.0
    cfg2 = jconfig.build_config(preset="quick", file_values=vals)
    assert cfg2.preset == "quick" and cfg2.search.population == jconfig.PRESETS["quick"]["population"]
    assert cfg2.search.generations == 7                                 # file beats preset
    assert jconfig.TrainConfig.from_dict(cfg.to_dict()) == cfg   # round trip


def test_one_default_and_tables():
    """The TrainConfig field defaults are the default run; [ga] and [sim] set the top-level search
    and horizon fields, and a key given twice (top level and table) is refused."""
    d, t = jconfig.build_config(), jconfig.TrainConfig()
    for f in jconfig.dataclasses.fields(t):
        if f.name != "search":
            assert getattr(d, f.name) == getattr(t, f.name), f.name
    assert jconfig.dataclasses.replace(d.search, lo=None, hi=None) == t.search
    cfg = jconfig.build_config(preset="quick", file_values={
        "ga": {"population": 8, "mutation_rate": 0.5}, "sim": {"t_final": 2.0, "decimation": 5},
        "cost": {"alpha": 20.0}})
    assert (cfg.search.population, cfg.search.mutation_rate, cfg.sim.t_final) == (8, 0.5, 2.0)
    assert cfg.sim_params().decimation == 5 and cfg.sim_params().t_final == 2.0
    assert cfg.cost.alpha == 20.0 and cfg.search.optimizer == "ga"      # quick's, kept
    r = jconfig.build_config(file_values={"cost": {"lam_grf": 3.0}})       # default + one term
    assert r.cost.lam_grf == 3.0 and r.cost.lam_speed == 100.0
    with pytest.raises(jconfig.ConfigError, match="both"):
        jconfig.build_config(file_values={"population": 8, "ga": {"population": 9}})
    with pytest.raises(jconfig.ConfigError, match="ga.popsize"):
        jconfig.build_config(file_values={"ga": {"popsize": 9}})


def test_config_base_chain(tmp_path):
    """``base = FILE`` (relative to the naming file, not the working directory): the child's
    values laid over its base's, tables merged key by key at every depth, a [sim] t_final
    replacing the base's top-level one; the result is the config of the flattened file."""
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "a.toml").write_text(
        'preset = "quick"\npopulation = 12\nt_final = 3.0\n[cost]\nalpha = 20.0\ny_up = 0.2\n'
        '[controller.bounds]\ns = [0.5, 4.0]\n')
    (tmp_path / "sub" / "b.toml").write_text(
        'base = "a.toml"\ngenerations = 4\n[sim]\nt_final = 2.0\n[cost]\nalpha = 30.0\n')
    (tmp_path / "c.toml").write_text('base = "sub/b.toml"\npopulation = 6\n[ga]\nseed = 5\n')
    chained = jconfig.build_config(file_values=jconfig.load_config_file(tmp_path / "c.toml"))
    flat = jconfig.build_config(file_values={
        "preset": "quick", "population": 6, "generations": 4, "t_final": 2.0, "seed": 5,
        "cost": {"alpha": 30.0, "y_up": 0.2}, "controller": {"bounds": {"s": [0.5, 4.0]}}})
    assert chained == flat
    assert (chained.search.population, chained.sim.t_final, chained.search.hi[0]) == (6, 2.0, 4.0)
    assert chained.cost.y_up == 0.2 and chained.cost.alpha == 30.0


def test_config_base_errors(tmp_path):
    (tmp_path / "x.toml").write_text('base = "y.toml"\n')
    (tmp_path / "y.toml").write_text('base = "x.toml"\n')
    with pytest.raises(jconfig.ConfigError, match="cycle"):
        jconfig.load_config_file(tmp_path / "x.toml")
    (tmp_path / "z.toml").write_text('base = "missing.toml"\npopulation = 3\n')
    with pytest.raises(jconfig.ConfigError, match="missing.toml.*no such file"):
        jconfig.load_config_file(tmp_path / "z.toml")
    (tmp_path / "w.toml").write_text('base = 3\n')
    with pytest.raises(jconfig.ConfigError, match="'base' must be the path"):
        jconfig.load_config_file(tmp_path / "w.toml")


def test_committed_stage_config_resolves_through_its_bases():
    """Stage 3e's config names only what it changes; through its four bases it is the search
    that docs/results.md §0.20 states (16 x 15, 12 s, mean over the 8 samples, speed floor)."""
    f = Path(__file__).resolve().parent.parent / "experiments/configs/reflex_seed3_stride_vmin_axes_mean12.toml"
    cfg = jconfig.build_config(file_values=jconfig.load_config_file(f))
    sp, cp = cfg.sim_params(), cfg.cost
    assert (cfg.search.population, cfg.search.generations, cfg.sim.t_final, cfg.search.cma_sigma) == (16, 15, 12.0, 0.02)
    assert (sp.robust_samples, sp.robust_design, sp.robust_reduce, sp.substeps) == (8, "axes", "mean", 4)
    assert (sp.robust_dv, sp.robust_dpitch, sp.robust_push) == (0.10, 0.05, 50.0)
    assert (cp.lam_stride, cp.lam_speed, cp.v_min) == (200.0, 1000.0, 1.25)


def test_saved_config_does_not_depend_on_presets():
    # A run saved under the label "default" with the paper's controller (9 genes) must load as
    # that run, not as today's default preset (the reflex controller, 27 genes).
    saved = jconfig.build_config(preset="quick").to_dict() | {"preset": "default"}
    cfg = jconfig.TrainConfig.from_dict(saved)
    assert cfg.to_dict() == saved
    assert cfg.controller.parts == ("feedforward", "trunk") and cfg.genome_dim == 9
    assert cfg != jconfig.build_config(preset="default")


def test_contact_constants_follow_the_run():
    """New configs get [GC06]'s contact constants (k_y = m g / 0.01 m per point; the default run
    with SCONE's Hunt–Crossley vertical law, every other preset with [GH10]'s); a ``[contact]``
    table overrides it and survives the save; a run saved before the table existed loads with the
    stiffnesses it was trained with (twice [GC06]'s), so it re-simulates unchanged."""
    from jaxgait.params import LEGACY_CONTACT, ContactParams
    new = jconfig.build_config()
    assert new.contact == ContactParams(normal_law="hunt_crossley") and ContactParams().ky_per_bw == 100.0
    assert jconfig.build_config(preset="quick").contact == ContactParams()
    soft = jconfig.build_config(overrides={"contact": {"ky_per_bw": 50.0}})
    back = jconfig.TrainConfig.from_dict(soft.to_dict())
    assert back == soft and back.contact.ky_per_bw == 50.0
    old = {k: v for k, v in new.to_dict().items() if k != "contact"}
    legacy = jconfig.TrainConfig.from_dict(old).contact
    assert (legacy.ky_per_bw, legacy.kx_per_bw) == (200.0, 20.0)
    assert legacy == ContactParams(**LEGACY_CONTACT)
    assert legacy.vmax_y == ContactParams().vmax_y
    sim = jeval.build_simulator(soft, t_final=0.01)
    assert sim.statics.cp.ky_per_bw == 50.0


def test_presets_valid_and_paper_numbers():
    for name in jconfig.PRESETS:
        jconfig.build_config(preset=name)
    p = jconfig.build_config(preset="paper")
    assert (p.search.population, p.search.generations, p.sim.t_final) == (4096, 30, 10.0)
    # No flags = the muscles alone: the reflex controller, no part with joint-torque outputs ...
    d = jconfig.build_config()
    r = jconfig.build_config(preset="reflex")
    assert d.preset == "default" and d.to_dict() | {"preset": "reflex"} == r.to_dict()
    parts = d.controller.build().parts
    assert not any(getattr(q, "torque_output", False) for q in parts)
    assert "reserve" not in d.controller.parts and d.muscles == "gh10"
    # ... the reserve fallback keeps its 18 genes (9 scales, θ_des, 8 reserve gains) ...
    w = jconfig.build_config(preset="walk")
    assert len(w.search.lo) == len(w.search.hi) == 9 + len(jconfig.WALK_TUNED) and "reserve" in w.controller.parts
    # ... and `quick` / `paper` are the paper's controller, with the paper's s inside the bounds.
    for name in ("quick", "paper"):
        q = jconfig.build_config(preset=name)
        spec = q.controller
        assert spec.parts == ("feedforward", "trunk") and spec.genes == ("s",) and spec.clock == "free"
        assert q.search.lo == (0.5,) * 9 and q.search.hi == (8.0,) * 9
        assert all(lo <= s <= hi for lo, s, hi in zip(q.search.lo, jconfig.PAPER_S, q.search.hi))


def test_the_default_run_lands_on_hunt_crossley_with_the_landing_part_and_the_other_presets_keep_gh10():
    """The default run (and ``reflex``, its name) stands on SCONE's Hunt–Crossley contact with the
    reflex controller plus the late-swing part, and its 20 s stage weighs the GRF 300 × (walk_cost
    900 there); every other preset keeps [GH10]'s contact and its own controller; a run saved
    with [GH10]'s contact, or from before the contact was recorded, re-simulates with it."""
    for name in ("default", "reflex"):
        cfg = jconfig.build_config(preset=name)
        assert cfg.contact.normal_law == "hunt_crossley" and cfg.controller.parts == ("reflex", "landing")
        stages = [cfg, jconfig.stage_config(cfg)]
        stages.append(jconfig.stage_config(stages[-1]))
        assert [c.cost.lam_grf for c in stages] == [10.0, 10.0, 3000.0]
        assert [c.search.walk_cost for c in stages] == [100.0, 100.0, 900.0]
        assert [c.selection.robustness for c in stages] == [False, False, True]
        assert all(c.contact.normal_law == "hunt_crossley" for c in stages)
    # the flag reaches the stages whose tables do not set it; moot where a stage does not select
    flagged = jconfig.build_config(overrides={"select_robustness": True})
    assert (flagged.selection.seconds, flagged.selection.robustness) == (0.0, True)
    assert jconfig.stage_config(flagged).selection.robustness
    for name in ("quick", "paper", "walk", "walk-gpu", "walk-track", "reflex-5s", "reflex-gpu", "hybrid"):
        cfg = jconfig.build_config(preset=name)
        assert cfg.contact == jconfig.ContactParams(), name
        assert "landing" not in cfg.controller.parts, name
    assert jconfig.build_config(preset="reflex-5s").controller.parts == ("reflex",)
    saved = jconfig.build_config(preset="reflex-5s").to_dict() | {"preset": "default"}
    assert jconfig.TrainConfig.from_dict(saved).contact.normal_law == "gh10"
    del saved["contact"]
    assert jconfig.TrainConfig.from_dict(saved).contact == jconfig.ContactParams(**jconfig.LEGACY_CONTACT)


def test_gpu_presets_solve_by_gauss_jordan_and_saved_runs_keep_their_solver():
    """The GPU presets' step solves (M - dt D) q̈ = Q by Gauss–Jordan with its loops unrolled;
    the default run's step is multi-rate (4 sub-steps, body-rate bookkeeping, Gauss–Jordan,
    loops rolled); the other CPU presets keep the plain step (LU, MJX at every step). Every
    config records those choices, and a run saved before they were recorded (its ``sim`` table
    without them) re-simulates with the plain step it was trained with, whatever the presets or
    the SimParams defaults say now."""
    for name in ("paper", "reflex-gpu", "walk-gpu"):
        sp = jconfig.build_config(preset=name).sim_params()
        assert (sp.solver, sp.unroll, sp.substeps) == ("gauss", "all", 1), name
    for name in ("default", "reflex"):
        sp = jconfig.build_config(preset=name).sim_params()
        assert (sp.solver, sp.unroll, sp.substeps, sp.bookkeeping, sp.decimation, sp.compact_tile) == \
            ("gauss", "none", 4, "body", 20, 4), name
    for name in ("quick", "walk", "walk-track", "hybrid", "reflex-5s", "paper"):
        sp = jconfig.build_config(preset=name).sim_params()
        assert sp.compact_tile == 0, name
    for name in ("quick", "walk", "walk-track", "hybrid", "reflex-5s"):
        sp = jconfig.build_config(preset=name).sim_params()
        assert (sp.solver, sp.unroll, sp.substeps, sp.bookkeeping) == ("lu", "none", 1, "substep"), name
    saved = jconfig.build_config(preset="reflex-gpu").to_dict()
    assert {"solver", "unroll", "unroll_body", "substeps", "bookkeeping"} <= set(saved["sim"])
    default_run = jconfig.build_config(preset="default").to_dict()
    assert (default_run["sim"]["solver"], default_run["sim"]["substeps"]) == ("gauss", 4)
    del saved["sim"]["solver"], saved["sim"]["unroll"]
    back = jconfig.TrainConfig.from_dict(saved)
    assert (back.sim_params().solver, back.sim_params().unroll) == ("lu", "none")
    assert back.sim.robust_dpitch == 0.05
    # a default-preset run saved before 2026-12-22 (sim table without substeps or bookkeeping)
    # keeps the plain step, though today's default run is multi-rate
    old = jconfig.build_config(preset="reflex-5s").to_dict() | {"preset": "default"}
    del old["sim"]["substeps"], old["sim"]["bookkeeping"]
    sp = jconfig.TrainConfig.from_dict(old).sim_params()
    assert (sp.substeps, sp.bookkeeping, sp.solver) == (1, "substep", "lu")
    # one saved before the compaction (2026-12-24 night) keeps the whole-batch early exit
    before = dict(default_run, sim={k: v for k, v in default_run["sim"].items() if not k.startswith("compact")})
    assert default_run["sim"]["compact_tile"] == 4
    assert jconfig.TrainConfig.from_dict(before).sim_params().compact_tile == 0
    # a recorded choice survives a change of the default
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(jconfig, "DEFAULT_SIM", {**jconfig.DEFAULT_SIM, "solver": "lu", "substeps": 2})
        now = jconfig.build_config(preset="default").sim_params()
        assert (now.solver, now.substeps) == ("lu", 2)
        kept = jconfig.TrainConfig.from_dict(default_run)
    assert (kept.sim_params().solver, kept.sim_params().substeps) == ("gauss", 4)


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
    assert text[:6] == ["test", "version=1", f"nRows={T}", f"nColumns={1 + len(cols)}",
                        "inDegrees=yes", "endheader"]
    assert sum(k.endswith("/activation") for k in cols) == 18
    header, t2, cols2 = opensim_io.read_sto(path)
    np.testing.assert_allclose(t2, t)
    assert list(cols2) == list(cols)
    for k in cols:
        np.testing.assert_allclose(cols2[k], cols[k], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(cols2["knee_angle_r"], -np.degrees(qpos[:, 4]), rtol=1e-7)
    np.testing.assert_allclose(cols2["pelvis_tilt"], -np.degrees(qpos[:, 2]), rtol=1e-7)
    np.testing.assert_allclose(cols2["pelvis_tx"], qpos[:, 0], rtol=1e-7)
    np.testing.assert_allclose(cols2["/forceset/soleus_l/activation"], act[:, 1, 5], rtol=1e-7)


# ---------------------------------------------------------------------------------------------
# End to end (needs the simulator)
# ---------------------------------------------------------------------------------------------

#: The paper's controller (``quick``): the cheapest preset to compile; the CLI's mechanics
#: (outputs, refusal, --overwrite, --config, --refine-steps, resume) do not depend on it.
TINY = TINY_TRAIN
OUTPUT_FILES = {"result.json", "metrics.json", "cost_history.csv", "fig3_cost.png",
                "fig4_activations.png", "fig5_stick.png", "trajectory.sto", "checkpoint.npz"}


@pytest.fixture(scope="module", autouse=True)
def one_simulator_per_config():
    """The train runs of this module share one Simulator per simulation config and, for each,
    one compiled GA generation (``_util.train_memos``): its recorded best/paper rollout and its
    generation are traced and compiled once, not once per run. A run whose config differs in
    anything the simulator reads (a resume that rebuilt another config, a --config that
    changes the body or the controller) still gets its own simulator and programs."""
    patches, sims = train_memos(jtrain)
    with pytest.MonkeyPatch.context() as mp:
        for name, fn in patches.items():
            mp.setattr(jtrain, name, fn)
        yield sims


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
    # The paper's genome: the 9 scales s, within the preset's bounds.
    cfg = jconfig.build_config(preset="quick")
    lo, hi = cfg.search.lo, cfg.search.hi
    assert len(res["best_s"]) == len(lo) == cfg.genome_dim == 9
    assert all(a <= x <= b for a, x, b in zip(lo, res["best_s"], hi))
    assert res["paper_s"] == list(jconfig.PAPER_S) and res["paper_cost"] is not None
    assert res["config"]["search"]["population"] == 4 and res["devices"] >= 1
    assert res["warnings"] == []         # every figure was written
    assert set(res["versions"]) >= {"python", "jax", "jaxlib", "mujoco", "mujoco-mjx", "optax",
                                    "numpy", "jaxgait"}
    best = res["cost_history"]["best_ever"]
    assert len(best) == 2 and best[1] <= best[0]
    assert res["best_cost"] == pytest.approx(best[-1])
    metrics = jio.read_json(tiny_run / "metrics.json")
    assert set(metrics) >= set(jeval.METRIC_KEYS) - {"t_final_s"}
    assert len(metrics["heel_strikes"]) == 2
    header, t, cols = opensim_io.read_sto(tiny_run / "trajectory.sto")
    assert header["inDegrees"] == "yes" and "hip_flexion_r" in cols and len(t) > 1
    lines = (tiny_run / "cost_history.csv").read_text().splitlines()
    assert lines[0].startswith("generation,best_cost,mean_cost") and len(lines) == 3


def test_init_from_starts_at_the_saved_genome(tiny_run, tmp_path, capsys):
    """--init-from: the new search's start genome holds the saved run's best genes (clipped into
    the new bounds), the other genes keep their defaults; a directory without a run, or a run
    that shares no gene with the new controller, is refused (exit 2, one line, nothing written)."""
    best = np.asarray(jio.read_json(tiny_run / "result.json")["best_s"])
    args = jtrain.build_parser().parse_args(["--preset", "hybrid", "--init-from", str(tiny_run),
                                             "--out", str(tmp_path / "new")])
    cfg, _ = jtrain.prepare(args)
    same_contact = capsys.readouterr().err
    assert cfg.search.init_default
    spec = cfg.controller
    start = np.asarray(cfg.start_genome())
    lo, hi = np.asarray(cfg.search.lo), np.asarray(cfg.search.hi)
    i = 0
    for name, n, _, _ in spec.layout():
        want = np.clip(best, lo[i:i + n], hi[i:i + n]) if name == "s" else \
            np.clip(spec.param_table()[name].default_array(), lo[i:i + n], hi[i:i + n])
        np.testing.assert_allclose(start[i:i + n], want, rtol=1e-6, err_msg=name)
        i += n
    assert not (start[:9] == 0).all()       # the hybrid preset's own s = 0 is replaced
    # a start from a run on another ground contact says so (a warning line), the same does not
    assert "contact" not in same_contact
    soft = tmp_path / "soft.toml"
    soft.write_text('preset = "hybrid"\n[contact]\nky_per_bw = 50.0\n')
    jtrain.prepare(jtrain.build_parser().parse_args(["--config", str(soft), "--init-from", str(tiny_run),
                                                     "--out", str(tmp_path / "new2")]))
    err = capsys.readouterr().err
    assert "warning" in err and "contact" in err and "'ky_per_bw': 50.0" in err
    assert "'ky_per_bw': 100.0" in err and "kx_per_bw" not in err     # only the field that differs
    assert "init-from" in run_bad(capsys, tmp_path, ["--init-from", str(tmp_path / "none"),
                                                     "--out", str(tmp_path / "r")])
    # the reflexes with one gene (sol_gf) share only the fixed theta_des with the paper's
    # controller: nothing of the search would start from the saved run, so it is refused
    conf = tmp_path / "one_gene.toml"
    conf.write_text('preset = "reflex"\n[controller]\ngenes = ["sol_gf"]\n')
    assert "shares no gene" in run_bad(capsys, tmp_path, ["--config", str(conf), "--init-from",
                                                          str(tiny_run), "--out", str(tmp_path / "r")])


def test_rerun_refused_then_overwrite_with_config_and_refine(tiny_run, tmp_path, capsys, monkeypatch):
    """On a copy of a finished run: without --overwrite the rerun is refused and nothing is
    touched. With --overwrite and a TOML ``--config`` (seed 11, 2 refinement steps; a flag
    shortens the run to 1 generation):

    * the old run is replaced as a whole: when the new run writes its first checkpoint no file
      of the old run is left (an overwrite killed there leaves no old result.json beside the
      new checkpoint), and afterwards every old file is gone or rewritten, no temporary file;
    * the file's values reach the run: result.json's config and the new checkpoint have them,
      the GA history is the new run's (1 generation, not 2) and its best genome another;
    * ``refine_steps`` refines the GA best through the differentiable rollout over the tiny
      run's 0.3 s (1200 steps, float32, checkpointed in 3 segments of ``remat_chunk = 400``, as
      a long horizon runs): a small Adam step from a GA best of one generation goes downhill, so
      the refined s is kept, its cost below the GA's; the refinement's first cost and the
      recorded rollout of the kept s (separately compiled programs) give the GA's costs.

    The horizon ends before any individual falls. Over 1 s the paper's controller falls (at
    ~0.6 s), and the costs of one genome from three programs (the GA's batch of 4 with early
    exit, the refinement's plain checkpointed scan, the recorded rollout) then differed by
    1.1e-3 relative on a 2-core AMD EPYC (1e-5 on the Xeon), the fall's timing amplifying
    round-off, while 2 Adam steps moved the cost by 1e-4: neither agreement nor descent was a
    fact there. Over 0.3 s the three agree to 2e-5 and the two steps lower the cost by 1 %."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(tiny_run, out)                      # copy2: sizes and mtimes kept
    before = snapshot(out)
    old = jio.read_json(out / "result.json")
    assert jtrain.main(TINY + ["--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert snapshot(out) == before

    cfg = tmp_path / "c.toml"
    cfg.write_text('preset = "quick"\nseed = 11\nrefine_steps = 2\nrefine_lr = 0.01\n'
                   '[sim]\nremat_chunk = 400\n')
    present = []
    real_save = jtrain.save_ga_checkpoint

    def spy(out_dir, *a, **kw):
        present.append({p.name for p in Path(out_dir).iterdir()})
        real_save(out_dir, *a, **kw)

    monkeypatch.setattr(jtrain, "save_ga_checkpoint", spy)
    # the tiny run's population and horizon, so that its GA and rollout programs are cached
    argv = ["--config", str(cfg), "--population", "4", "--generations", "1", "--t-final", "0.3",
            "--no-progress", "--out", str(out), "--overwrite"]
    assert jtrain.main(argv) == 0
    old_files = {k for k, (size, _) in before.items() if size >= 0}
    assert len(present) == 1 and not (present[0] & old_files), present
    after = snapshot(out)
    assert all(after.get(k) != v for k, v in before.items() if k in old_files), "an old file survived"
    assert not any(k.endswith(".tmp") or k.startswith(".") for k in after)

    new = jio.read_json(out / "result.json")
    assert new["config"]["search"]["seed"] == 11 and new["config"]["refine"]["steps"] == 2
    assert new["config"]["sim"]["remat_chunk"] == 400 and new["config"]["sim"]["t_final"] == 0.3
    assert jio.load_checkpoint(out / "checkpoint.npz").meta["config"]["search"]["seed"] == 11
    assert new["config"]["search"]["generations"] == 1 and old["config"]["search"]["seed"] == 3
    assert len(new["cost_history"]["best"]) == 1 and len(old["cost_history"]["best"]) == 2
    assert new["ga_best_s"] != old["ga_best_s"]

    r = new["refine"]
    assert r["steps"] == 2 and len(r["history"]) == 3
    assert r["cost_before"] == pytest.approx(new["ga_best_cost"], rel=1e-5)
    assert r["used"] and r["cost_after"] < r["cost_before"]
    assert new["best_cost"] == r["cost_after"] < new["ga_best_cost"]
    assert new["best_s"] == pytest.approx(r["s_refined"]) and new["best_s"] != new["ga_best_s"]
    assert new["metrics"]["cost_nominal"] == pytest.approx(new["best_cost"], rel=1e-4)


def test_refinement_is_kept_only_when_it_is_better():
    """train.maybe_refine on a known cost (a quadratic in place of the rollout): a step size
    that overshoots leaves the GA's s and cost untouched; a small one returns the refined s
    with its lower cost. Either way the returned cost is that of the returned s."""
    import jax.numpy as jnp

    c = np.linspace(1.0, 2.0, 9)

    class Quadratic:
        def cost_fn(self, early_exit=False):
            assert not early_exit                # refine differentiates it: the plain scan
            return lambda S: jnp.sum((S - jnp.asarray(c, S.dtype)) ** 2, axis=1)

    ga_s = c + 0.05
    ga_cost = float(np.sum((ga_s - c) ** 2))
    for lr, used in ((5.0, False), (0.01, True)):
        cfg = jconfig.build_config(preset="quick", overrides={"refine_steps": 3, "refine_lr": lr})
        s, cost, info = jtrain.maybe_refine(Quadratic(), cfg, ga_s, ga_cost)
        assert info["used"] is used and cost <= ga_cost
        assert cost == pytest.approx(float(np.sum((np.asarray(s, np.float64) - c) ** 2)), rel=1e-5)
        if not used:
            np.testing.assert_array_equal(s, ga_s)
            assert cost == ga_cost


def test_evaluate_cli(tiny_run, capsys):
    assert jeval.main([str(tiny_run)]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(printed) >= set(jeval.METRIC_KEYS)
    saved = jio.read_json(tiny_run / "metrics.json")
    assert printed["heel_strikes"] == saved["heel_strikes"]
    assert printed["distance_m"] == pytest.approx(saved["distance_m"], rel=1e-3, abs=1e-4)
    assert printed["cost_nominal"] == pytest.approx(saved["cost_nominal"], rel=1e-3, abs=1e-5)


def _killed_after_first_checkpoint(monkeypatch, argv, after: int = 1) -> None:
    """Run train with argv, killed (KeyboardInterrupt) right after its first (or ``after``-th)
    checkpoint."""
    real_save = jtrain.save_ga_checkpoint
    calls = {"n": 0}

    def save_then_die(*a, **kw):
        real_save(*a, **kw)
        calls["n"] += 1
        if calls["n"] == after:
            raise KeyboardInterrupt

    monkeypatch.setattr(jtrain, "save_ga_checkpoint", save_then_die)
    assert jtrain.main(argv) == 130
    monkeypatch.setattr(jtrain, "save_ga_checkpoint", real_save)


def test_killed_run_resumes_identically(tiny_run, tmp_path, monkeypatch):
    out = tmp_path / "run"
    _killed_after_first_checkpoint(monkeypatch, TINY + ["--out", str(out)])
    assert (out / "checkpoint.npz").exists() and not (out / "result.json").exists()
    assert jio.load_checkpoint(out / "checkpoint.npz").meta["generation"] == 1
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


def test_archive_holds_each_generations_best_and_selection_picks_the_lowest_long_cost(tiny_run):
    """The checkpoint's archive holds, per generation, an individual whose search cost is that
    generation's best (cost_history.csv); the selection re-simulates the archive's best over
    select_seconds and returns the candidate of lowest cost there, and each recorded cost is
    that of a rollout over select_seconds (a batch-of-one re-simulation agrees to round-off)."""
    import jax.numpy as jnp
    arrays = jio.load_checkpoint(tiny_run / "checkpoint.npz").arrays
    res = jio.read_json(tiny_run / "result.json")
    assert res["selection"] is None                      # off unless asked for
    arch = jtrain._archive_from_arrays(arrays)
    assert arch["generation"] == [1, 2]
    np.testing.assert_array_equal(np.float32(arch["f"]), np.float32(res["cost_history"]["best"]))
    cfg = jconfig.build_config(preset="quick", file_values=res["config"], overrides={"select_seconds": 0.6})
    x, f, info = jtrain.maybe_select(cfg, None, arch, np.asarray(res["ga_best_s"]),
                                     res["ga_best_cost"], 2)
    rows = info["candidates"]
    assert 1 <= len(rows) <= 3 and [r["search_cost"] for r in rows] == sorted(r["search_cost"] for r in rows)
    k = int(np.argmin([r["cost"] for r in rows]))
    assert info["chosen"] == k and f == rows[k]["search_cost"]
    X = np.asarray([arch["x"][arch["generation"].index(r["generation"])] for r in rows])
    np.testing.assert_array_equal(x, X[k])
    # Simulator.cost over 0.6 s, the jitted search cost (not the summary's): the same numbers to
    # the round-off of two programs (~1e-5 here; a fall near the horizon moves by whole steps)
    again = np.asarray(jeval.build_simulator(cfg, t_final=0.6).cost(jnp.asarray(X, jnp.float32)))
    np.testing.assert_allclose(again, [r["cost"] for r in rows], rtol=1e-3)
    assert all(0 < r["fall_time_s"] <= 0.6 for r in rows)


def test_stage_config_lays_each_stage_over_the_one_before():
    """The default's stages: each later stage takes its table's fields over the config before it
    (and nothing else), counts its index, and holds the stages still to come; a flag given for
    the first stage (here the seed) reaches every stage whose table does not set it."""
    first = jconfig.build_config(overrides={"seed": 7, "population": 16})
    assert first.stage == 0 and len(first.stages) == 2 and first.selection.seconds == 0
    second = jconfig.stage_config(first)
    third = jconfig.stage_config(second)
    for cfg, table in ((second, jconfig.DEFAULT_STAGES[0]), (third, jconfig.DEFAULT_STAGES[1])):
        for path, v in _paths(table).items():
            assert jconfig.config_value(cfg, path) == v, path
        assert (cfg.search.seed, cfg.search.population) == (7, 16)
    assert (second.stage, len(second.stages), third.stage, third.stages) == (1, 1, 2, ())
    a, b = _paths(first.to_dict()), _paths(third.to_dict())
    assert {k for k in a if b[k] != a[k]} == {"sim.t_final", "sim.robust_replicas", "search.generations",
                                              "search.generations_max", "search.walk_cost", "cost.lam_grf",
                                              "selection.seconds", "selection.robustness", "stage", "stages"}
    with pytest.raises(jconfig.ConfigError, match="no stage follows"):
        jconfig.stage_config(third)


def test_a_stage_may_change_the_cost_and_only_what_it_sets():
    """A stage's cost table (a curriculum in the objective, docs/results.md §0.41) lays its
    fields over the cost before it; every other cost field, the contact and the controller stay."""
    first = jconfig.build_config(overrides={"stages": [{"cost": {"lam_grf": 3000.0}, "t_final": 10.0}],
                                            "contact": {"normal_law": "hunt_crossley"}})
    second = jconfig.stage_config(first)
    assert first.cost.lam_grf == jconfig.REFLEX_COST["lam_grf"] and second.cost.lam_grf == 3000.0
    a, b = _paths(first.to_dict()), _paths(second.to_dict())
    assert {k for k in a if b[k] != a[k]} == {"cost.lam_grf", "sim.t_final", "stage", "stages"}
    assert second.contact.normal_law == "hunt_crossley"


def test_a_stage_may_change_the_round_off_replicas():
    """A robust first stage and single-rollout later ones (docs/results.md §0.42): a stage's
    ``sim.robust_replicas`` replaces the one before; the body's step (dt, substeps) stays."""
    first = jconfig.build_config(overrides={"sim": {"robust_replicas": 2},
                                            "stages": [{"sim": {"robust_replicas": 1}}]})
    second = jconfig.stage_config(first)
    assert (first.sim.robust_replicas, second.sim.robust_replicas) == (2, 1)
    a, b = _paths(first.to_dict()), _paths(second.to_dict())
    assert {k for k in a if b[k] != a[k]} == {"sim.robust_replicas", "stage", "stages"}
    with pytest.raises(jconfig.ConfigError, match="cannot change between stages"):
        jconfig.build_config(overrides={"stages": [{"sim": {"substeps": 2}}]})


def test_the_arrow_solver_with_a_joint_torque_part_is_refused(capsys, tmp_path):
    """[sim] solver = "arrow" (uncoupled legs) with the reserve part (whose ∂τ/∂q̇ may couple
    them): exit 2, one line naming the solver, nothing written."""
    conf = tmp_path / "arrow.toml"
    conf.write_text('preset = "walk"\n[sim]\nsolver = "arrow"\n')
    line = run_bad(capsys, tmp_path, ["--config", str(conf), "--out", str(tmp_path / "run")])
    assert "arrow" in line and "joint-torque" in line


def _paths(d: dict) -> dict:
    """A config dict's values by table.field (a table's dict-valued fields whole)."""
    return {f"{k}.{kk}" if isinstance(v, dict) else k: vv for k, v in d.items()
            for kk, vv in (v.items() if isinstance(v, dict) else [(k, v)])}


#: A second stage that changes the seed and the generations only: its programs (population,
#: horizon) are the tiny run's, found in the session's compilation cache.
STAGED = "[[stages]]\ngenerations = 1\nseed = 4\n"



def test_staged_run_killed_in_and_between_stages_resumes_and_starts_the_next_from_its_result(
        tiny_run, tmp_path, monkeypatch, capsys):
    """A config with [[stages]], killed right after its first checkpoint, resumed with
    ``--resume --out OUT`` and killed again between its stages: the first stage (OUT/stage1)
    ends as the tiny run that was never interrupted (the same genome and cost history, bit for
    bit); a second resume refuses a flag that would change the next stage (--seed) and applies
    one that may (--generations); the second stage (OUT) is the stage's table laid over the
    first stage's saved config, started from its best genome. --overwrite then removes every
    stage's files before its first stage starts."""
    conf = tmp_path / "staged.toml"
    conf.write_text(STAGED)
    out = tmp_path / "staged"
    _killed_after_first_checkpoint(monkeypatch, TINY + ["--config", str(conf), "--out", str(out)])
    assert not (out / "checkpoint.npz").exists() and (out / "stage1" / "checkpoint.npz").exists()
    assert not (out / "stage1" / "result.json").exists()
    # a stage's directory copied elsewhere: its later stages would run in the copy's parent
    import shutil
    lone = tmp_path / "elsewhere" / "copy_of_stage1"
    shutil.copytree(out / "stage1", lone)
    assert jtrain.main(["--resume", "--out", str(lone), "--no-progress"]) == 2
    assert "stage 1 of a staged run" in capsys.readouterr().err
    assert sorted(p.name for p in lone.parent.iterdir()) == ["copy_of_stage1"]

    def die(*a, **k):
        raise KeyboardInterrupt                   # stage 1 done, stage 2 not yet started
    with monkeypatch.context() as m:
        m.setattr(jtrain, "_next_stage", die)
        assert jtrain.main(["--resume", "--out", str(out), "--no-progress"]) == 130
    assert (out / "stage1" / "result.json").exists() and not (out / "checkpoint.npz").exists()
    assert jtrain.main(["--resume", "--out", str(out), "--seed", "9"]) == 2
    assert "seed" in capsys.readouterr().err and not (out / "checkpoint.npz").exists()
    assert jtrain.main(["--resume", "--out", str(out), "--no-progress", "--generations", "2"]) == 0

    first, last = (jio.read_json(d / "result.json") for d in (out / "stage1", out))
    base = jio.read_json(tiny_run / "result.json")
    assert first["best_s"] == base["best_s"] and first["cost_history"] == base["cost_history"]
    assert first["config"]["stage"] == 0
    assert first["config"]["stages"] == [{"search": {"generations": 1, "seed": 4}}]
    want = _paths(jconfig.stage_config(jconfig.TrainConfig.from_dict(first["config"])).to_dict())
    cl = last["config"]
    assert (cl["stage"], cl["stages"], cl["search"]["generations"], cl["search"]["seed"]) == (1, [], 2, 4)
    # only where it runs, where it starts (the first stage's genome, seeded: init_default) and
    # the generations of the resume's flag
    got = _paths(cl)
    assert {k for k in want if got[k] != want[k]} == {"run.out", "controller.values", "search.init_default",
                                                      "search.generations"}
    np.testing.assert_array_equal(np.float32(cl["controller"]["values"]["s"]), np.float32(first["best_s"]))
    assert len(last["cost_history"]["best"]) == 2

    _killed_after_first_checkpoint(monkeypatch, TINY + ["--config", str(conf), "--out", str(out),
                                                        "--overwrite"])
    assert (out / "stage1" / "checkpoint.npz").exists()
    assert not any((out / d / f).exists() for d in (".", "stage1") for f in ("result.json", "metrics.json"))
    assert not (out / "checkpoint.npz").exists()


def test_selection_keeps_the_start_genome_when_the_search_found_nothing_better():
    """A stage must not end on a worse gait than the one it started from: with an archive whose
    only entry falls sooner over select_seconds than the start genome (s = 0.5 against s = 8
    under the paper's controller, 0.48 s against 0.59 s), the selection returns the start
    genome, with no search cost (the search never evaluated it), and each candidate's recorded
    cost ranks the later fall lower."""
    base = jconfig.build_config(preset="quick")
    ctrl = base.controller.to_dict()
    cfg = jconfig.build_config(preset="quick", overrides={
        "t_final": 0.3, "init_default": True, "select_seconds": 0.6,
        "controller": {**ctrl, "values": {**ctrl["values"], "s": [8.0] * 9}}})
    archive = {"x": [[0.5] * 9], "f": [1.0], "generation": [1]}
    x, f, info = jtrain.maybe_select(cfg, None, archive, np.full(9, 0.5), 1.0, 1)
    rows = info["candidates"]
    assert [r["generation"] for r in rows] == [1, 0] and rows[1]["search_cost"] is None
    assert rows[0]["fall_time_s"] < rows[1]["fall_time_s"] < 0.6 and rows[0]["cost"] > rows[1]["cost"]
    assert info["chosen"] == 1 and f is None
    np.testing.assert_array_equal(x, np.full(9, 8.0))


@pytest.mark.parametrize("config_file, result_dir, skip", [
    ("reflex_seed3_stride", "cpu_reflex_seed3_stride", ()),
    ("reflex_seed3_stride_vmin_axes_mean16", "cpu_reflex_seed3_stride_vmin_axes_mean16", ()),
    ("reflex_gpu_3j", "reflex_gpu_h100_3j", ()),
    ("reflex_seed3_3k_cpu", "cpu_reflex_seed3_3k", ()),
    ("reflex_gpu_r0", "reflex_gpu_h100_r0", ()),
    # searched on the CPU with the reflex-gpu preset before its loops were unrolled (2026-12-21):
    # the preset now names unroll = "all", which the CPU backend ignores (simulation._unroll)
    ("reflex_cpu_axes_hc", "cpu_reflex_axes_hc", ("unroll",)),
    # preset "default", searched before the default run's early exit was compacted (2026-12-24)
    ("default_landing", "cpu_default_landing_s0", ()),
    ("default_hc_landing", "cpu_default_hc_landing_s0", ()),
    ("default_whole_batch", "cpu_reflex_staged_fast", ()),
    # preset "default" before its stages went on and its 20 s stage took 2 replicas (2026-12-25)
    ("default_compact", "cpu_reflex_staged_compact", ()),
    # preset "default" before its contact, controller and 20 s stage's GRF weight (2026-12-25)
    ("default_gh10_staged_robust", "cpu_reflex_staged_robust", ()),
    # preset "default" before its 20 s stage's selection had the robustness round (2026-12-25)
    ("default_hc_landing_robust", "cpu_default_hc_robust", ()),
    # the default run since 2026-12-25 (§0.48), written out
    ("default_hc_robust_select", "cpu_default_hc_select", ()),
    # the default run's 20 s stage alone, re-run with --init-from RUN/stage2 (§0.49)
    ("default_stage3", "cpu_default_hc_select", ()),
    # the same default run on one CPU device per core (§0.50): the split is not in the config
    ("default_hc_robust_select", "cpu_default_cores", ()),
])
def test_committed_configs_still_build_the_step_their_results_were_trained_with(config_file, result_dir, skip):
    """A config file in experiments/configs, loaded today, gives, stage by stage, the numerical
    step (sub-steps, bookkeeping, solver, loops, decimation, dt, compaction), the round-off
    replicas of the cost and the search's extension (generations_max, walk_cost), the ground
    contact, the controller, the cost and the selection's robustness round that the committed
    result it made recorded (OUT/stage1,
    OUT/stage2, ..., OUT), so the documented command re-runs that search whatever the default run
    has become."""
    root = Path(__file__).resolve().parent.parent / "experiments"
    cfgs = [jconfig.build_config(file_values=jconfig.load_config_file(root / "configs" / f"{config_file}.toml"))]
    while cfgs[-1].stages:
        cfgs.append(jconfig.stage_config(cfgs[-1]))
    out = root / "results" / result_dir
    dirs = [out / f"stage{i + 1}" for i in range(len(cfgs) - 1)] + [out]
    if not all((d / "result.json").exists() for d in dirs):     # a one-stage run of a staged config
        cfgs, dirs = cfgs[-1:], [out]
    for cfg, d in zip(cfgs, dirs):
        saved_cfg = jconfig.TrainConfig.from_dict(json.loads((d / "result.json").read_text())["config"])
        trained, now = saved_cfg.sim_params(), cfg.sim_params()
        for k in ("substeps", "bookkeeping", "solver", "unroll", "unroll_body", "decimation", "dt",
                  "compact_tile", "robust_replicas"):
            if k not in skip:
                assert getattr(now, k) == getattr(trained, k), (d.name, k)
        for k in ("generations_max", "walk_cost"):
            assert getattr(cfg.search, k) == getattr(saved_cfg.search, k), (d.name, k)
        assert cfg.contact == saved_cfg.contact, d.name
        assert cfg.controller.parts == saved_cfg.controller.parts, d.name
        assert cfg.controller.gene_names() == saved_cfg.controller.gene_names(), d.name
        assert cfg.cost == saved_cfg.cost, d.name
        assert cfg.selection.robustness == saved_cfg.selection.robustness, d.name


def test_cma_sigma_genes_scale_the_first_generation_spread_of_the_named_genes(capsys, tmp_path):
    """``[search] cma_sigma_genes`` (gene-name patterns -> factor): the first CMA-ES generation's
    samples of the matched genes spread with σ0 · f · (hi − lo), the others with σ0 · (hi − lo);
    the saved config holds the resolved factors and rebuilds the same search; a pattern that
    matches no gene, or the setting with the GA, is refused with exit 2 and one line."""
    import jax
    from jaxgait import cmaes
    ctrl = {"parts": ["reflex", "landing"], "genes": "ALL"}
    cfg = jconfig.build_config(overrides={"controller": ctrl, "search": {
        "population": 4000, "cma_sigma_genes": {"c0_land_*": 0.1, "land_pos": 0.25}}})
    names = cfg.controller.gene_names()
    f = np.ones(len(names))
    f[[i for i, g in enumerate(names) if g.startswith("c0_land_")]] = 0.1
    f[names.index("land_pos")] = 0.25
    assert cfg.search.cma_sigma_genes == tuple(f)
    assert jconfig.TrainConfig.from_dict(cfg.to_dict()).search == cfg.search
    p = cfg.search_params()
    pop, _ = cmaes.ask(cmaes.init(jax.random.PRNGKey(3), p, cfg.start_genome()), p)
    spread = np.std(np.asarray(pop, np.float64), axis=0)
    lo, hi = np.asarray(cfg.search.lo), np.asarray(cfg.search.hi)
    for g in ("c0_land_HAM", "c0_land_VAS", "land_pos", "trunk_kp"):   # starts inside the box
        i = names.index(g)
        assert spread[i] == pytest.approx(cfg.search.cma_sigma * f[i] * (hi[i] - lo[i]), rel=0.06), g
    # a later pattern wins, also over a base file's table, which the file's replaces whole
    (tmp_path / "base.toml").write_text('[controller]\nparts = ["reflex", "landing"]\ngenes = "ALL"\n'
                                        '[search]\ncma_sigma_genes = {c0_land_HAM = 0.5, land_pos = 0.5}\n')
    (tmp_path / "over.toml").write_text('base = "base.toml"\n[search]\n'
                                        'cma_sigma_genes = {"*_land_*" = 0.2, c0_land_HAM = 0.3}\n')
    over = jconfig.build_config(file_values=jconfig.load_config_file(tmp_path / "over.toml"))
    got = dict(zip(names, over.search.cma_sigma_genes))
    assert (got["c0_land_HAM"], got["c0_land_VAS"], got["land_pos"], got["trunk_kp"]) == (0.3, 0.2, 1.0, 1.0)
    assert jconfig.build_config(overrides={"search": {"cma_sigma_genes": {}}}).search_params().std0 is None
    for text, needle in (('[search]\ncma_sigma_genes = {"c0_lnd_*" = 0.1}\n', "c0_lnd_*"),
                         ('[search]\ncma_sigma_genes = {"ta_*" = 0}\n', "ta_gl"),
                         ('[search]\ncma_sigma_genes = {"ta_*" = "small"}\n', "ta_*"),
                         ('preset = "quick"\n[search]\ncma_sigma_genes = {"s*" = 0.1}\n', "cmaes")):
        conf = tmp_path / "sig.toml"
        conf.write_text(text)
        line = run_bad(capsys, tmp_path, ["--config", str(conf), "--out", str(tmp_path / "run")])
        assert "cma_sigma_genes" in line and needle in line


def _extended_run(tmp_path, name: str, walk_cost: float, monkeypatch=None) -> list[float]:
    """The best-ever costs of a TINY run with ``generations_max = 5`` and ``walk_cost`` (with
    ``monkeypatch``: killed after its second checkpoint, where the extension's first decision
    comes next, then resumed)."""
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(f"[search]\ngenerations_max = 5\nwalk_cost = {walk_cost!r}\n")
    out = tmp_path / name
    argv = TINY + ["--config", str(cfg), "--out", str(out)]
    if monkeypatch is None:
        assert jtrain.main(argv) == 0
    else:
        _killed_after_first_checkpoint(monkeypatch, argv, after=2)
        assert jtrain.main(["--resume", "--out", str(out), "--no-progress"]) == 0
    res = jio.read_json(out / "result.json")
    assert res["generations_done"] == len(res["cost_history"]["best_ever"])
    return res["cost_history"]["best_ever"]


def test_a_search_without_a_walker_goes_on_until_one_generation_is_below_walk_cost(tmp_path, capsys,
                                                                                   monkeypatch):
    """``search.generations_max``: after ``generations`` (2) the search takes one more generation
    while its best-ever cost is ≥ ``walk_cost``, up to generations_max (5). A walk_cost no cost
    reaches runs all 5, the same search as far as the 2-generation one goes; one that the
    second generation's best-ever already meets stops at 2; one between two best-ever costs of
    the 5-generation run stops at the first generation whose best-ever is below it, also when
    killed at generation 2 and resumed (the decision reads the saved history)."""
    full = _extended_run(tmp_path, "never", 1e-9)
    assert len(full) == 5 and "going on, up to search.generations_max = 5" in capsys.readouterr().err
    assert _extended_run(tmp_path, "met", 1e9) == full[:2]
    later = [g for g in range(2, 5) if full[g] < full[g - 1]]      # an improvement after generation 2
    assert later, full
    g = later[0]
    assert _extended_run(tmp_path, "between", (full[g] + full[g - 1]) / 2, monkeypatch) == full[:g + 1]


@pytest.mark.parametrize("table, message", [
    ("[search]\ngenerations_max = 1\n", "search.generations_max must be 0 (off) or an integer >= "),
    ("[search]\nwalk_cost = 0.0\n", "search.walk_cost must be > 0"),
    ("[selection]\nreplicas = 0\n", "selection.replicas must be an integer in 1..64"),
    ("[selection]\nrobustness = 1\n", "selection.robustness must be true or false"),
    ("[selection]\nseconds = 5.0\nrobustness = true\n", "selection.robustness needs selection.seconds > 5.2"),
])
def test_bad_extension_or_selection_replicas_exit_2_with_one_line(tmp_path, capsys, table, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(table)
    assert jtrain.main(TINY + ["--config", str(cfg), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_selection_replicas_rank_each_candidate_by_the_reduce_of_its_copies_alone():
    """``selection.replicas`` = R: a candidate's selection cost is the stage's ``robust_reduce``
    (max) of the costs of its R copies s ⊙ (1 + offsets_r) (row 0 the genome itself), each here
    simulated alone; the record names R; the choice is the lowest."""
    import jax.numpy as jnp
    base = jconfig.build_config(preset="quick")
    cfg = jconfig.build_config(preset="quick", overrides={
        "t_final": 0.3, "init_default": True, "select_seconds": 0.5, "select_replicas": 3,
        "sim": {"robust_replica_jitter": 0.05}})
    archive = {"x": [[0.5] * 9, [1.5] * 9], "f": [1.0, 2.0], "generation": [1, 2]}
    x, f, info = jtrain.maybe_select(cfg, None, archive, np.full(9, 0.5), 1.0, 1)
    assert info["replicas"] == 3 and base.selection.replicas == 1
    rows = info["candidates"]
    sim1 = jeval.build_simulator(cfg, t_final=0.5)          # one rollout per genome
    sim3 = jeval.build_simulator(cfg, t_final=0.5, sim_overrides={"robust_replicas": 3})
    rel = 1.0 + sim3.replica_offsets()
    X = [np.full(9, 0.5), np.full(9, 1.5), np.asarray(cfg.start_genome())]
    for row, s in zip(rows, X):
        alone = [float(sim1.cost(jnp.asarray((s * r)[None], jnp.float32))[0]) for r in rel]
        assert len(set(alone)) == 3                          # the copies are different rollouts
        assert row["cost"] == pytest.approx(max(alone), rel=1e-3)
    assert info["chosen"] == int(np.argmin([r["cost"] for r in rows]))


def test_selection_robustness_round_simulates_the_walkers_under_the_seven_runs():
    """``[selection] robustness``: ``train.select_robust`` takes the first round's walkers only
    (here candidates 0 and 2), simulates each under the robustness test's seven runs and records
    per walker which it walked and when it fell in the others; the paper's controller falls in
    every run, within the first second, whatever the start. Fewer than two walkers: no round."""
    from jaxgait.params import ROBUSTNESS_TEST_SAMPLES
    cfg = jconfig.build_config(preset="quick", overrides={"t_final": 0.3, "init_default": True,
                                                          "select_seconds": 5.5, "select_robustness": True})
    X = np.stack([np.full(9, 0.5), np.full(9, 1.0), np.full(9, 1.5)])
    info = {"candidates": [{"fallen": False, "cost": 1.0}, {"fallen": True, "cost": 9.0},
                           {"fallen": False, "cost": 2.0}], "chosen": 0}
    k, rec = jtrain.select_robust(cfg, None, X, 0, info)
    r = rec["robustness"]
    assert k in (0, 2) and rec["chosen"] == k and rec["chosen_by_cost"] == 0
    assert [c["candidate"] for c in r["candidates"]] == [0, 2] and r["samples"] == list(ROBUSTNESS_TEST_SAMPLES)
    for c in r["candidates"]:
        assert c["walked"] == [] and set(c["fall_time_s"]) == set(ROBUSTNESS_TEST_SAMPLES)
        assert all(0.0 < t < 1.5 for t in c["fall_time_s"].values()), c
    assert k == 0                          # neither walks a run: the first round's choice stands
    one = {"candidates": [{"fallen": False}, {"fallen": True}, {"fallen": True}], "chosen": 0}
    assert jtrain.select_robust(cfg, None, X, 0, one) == (0, dict(one, robustness=None))
    with pytest.raises(jeval.UsageError, match="--select-robustness: invalid choice"):
        jtrain.build_parser().parse_args(["--select-robustness", "yes"])
