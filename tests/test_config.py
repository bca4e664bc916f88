"""The config as a composition of stage objects (jaxgait.config): every field of every stage is
settable under its own table and arrives in its object; the flat layout of older files and the
``[ga]`` table give the same configs; a key given twice is refused; a saved config round-trips;
a committed result.json in the flat layout loads to the values it records. No simulator."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from jaxgait import config as jconfig
from jaxgait import ga
from jaxgait import train as jtrain

ROOT = Path(__file__).resolve().parent.parent
#: Stage tables whose fields are plain values (the controller's lists and tables are covered by
#: tests/test_controller.py and tests/test_train_cli.py).
SCALAR_TABLES = ("search", "sim", "cost", "contact", "selection", "refine", "run")
#: Strings tried for a string field (the first one valid and unlike the default is used).
STRINGS = ("cmaes", "blx", "mjx_euler", "body", "gauss", "ce", "mean", "axes", "hunt_crossley",
           "elsewhere/run", "gait.csv")


#: Other fields of the same table that a field needs (the quick preset runs the GA).
NEEDS = {("search", "cma_sigma_genes"): {"optimizer": "cmaes"},
         ("selection", "robustness"): {"seconds": 30.0}}   # the test's push ends at 5.2 s


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return json.dumps(value)


def _candidates(default):
    """Values unlike ``default`` (the quick preset's: plain step, GA, 9 genes) of its type."""
    if isinstance(default, bool):
        return [not default]
    if isinstance(default, int):
        return [default + 1, default + 2, 1, 100]     # 100: generations_max (0 or >= generations)
    if isinstance(default, float):
        return [default * 1.001, 0.5] if default else [0.5]
    if isinstance(default, str):
        return [s for s in STRINGS if s != default]
    # None, bounds or a vector: devices, data, lo, hi, cost.track_weights
    return [1, 0.25, 9.0, "gait.csv", [0.5, 1.5, 2.5]]


def _expected(table, name, value):
    if (table, name) in (("search", "lo"), ("search", "hi"), ("search", "cma_sigma_genes")):
        return (float(value),) * 9
    if isinstance(value, list):
        return tuple(value)
    return value


def _settings():
    """(table, field, value) for every field of the scalar stage tables, each value one that
    the quick preset accepts; a field for which no candidate builds is returned with None."""
    out, quick = [], jconfig.build_config(preset="quick")
    for table in SCALAR_TABLES:
        for f in dataclasses.fields(jconfig.TABLES[table]):
            for v in _candidates(getattr(getattr(quick, table), f.name)):
                try:
                    jconfig.build_config(preset="quick", file_values={
                        table: {**NEEDS.get((table, f.name), {}), f.name: v}})
                except jconfig.ConfigError:
                    continue
                out.append((table, f.name, v))
                break
            else:
                out.append((table, f.name, None))
    return out


SETTINGS = _settings()


def test_tables_are_the_train_config_stages():
    fields = {f.name for f in dataclasses.fields(jconfig.TrainConfig)}
    assert set(jconfig.TABLES) <= fields
    assert {f.name for f in dataclasses.fields(jconfig.SearchConfig)} >= \
        {f.name for f in dataclasses.fields(ga.GAParams)} - {"dim"}


@pytest.mark.parametrize("table, name, value", SETTINGS, ids=[f"{t}.{n}" for t, n, _ in SETTINGS])
def test_every_field_is_settable_under_its_table(tmp_path, table, name, value):
    """(a) A TOML file's ``[table] field = value`` arrives in cfg.<table>.<field>; (b) the flat
    layout of older files (and ``[ga]`` for the search) builds the same config."""
    assert value is not None, f"no value of {table}.{name} is accepted"
    f = tmp_path / "c.toml"
    needs = NEEDS.get((table, name), {})
    extra = "".join(f"{k} = {_toml(v)}\n" for k, v in needs.items())
    f.write_text(f'preset = "quick"\n[{table}]\n{extra}{name} = {_toml(value)}\n')
    cfg = jconfig.build_config(file_values=jconfig.load_config_file(f))
    assert getattr(getattr(cfg, table), name) == _expected(table, name, value)
    below = jconfig.build_config(preset="quick", file_values={table: dict(needs)} if needs else None)
    assert getattr(cfg, table) != getattr(below, table)
    assert jconfig.TrainConfig.from_dict(cfg.to_dict()) == cfg
    flat = [k for k, path in jconfig.FLAT.items() if path == (table, name)]
    flat_key = {path: k for k, path in jconfig.FLAT.items()}                 # a needed field's flat key
    extra = "".join(f"{flat_key[(table, k)]} = {_toml(v)}\n" for k, v in needs.items())
    for k in flat:
        f.write_text(f'preset = "quick"\n{extra}{k} = {_toml(value)}\n')
        assert jconfig.build_config(file_values=jconfig.load_config_file(f)) == cfg, k
        assert jconfig.config_value(cfg, k) == _expected(table, name, value)
    if table == "search" or table == "selection":
        for k in flat:
            f.write_text(f'preset = "quick"\n[ga]\n{extra}{k} = {_toml(value)}\n')
            assert jconfig.build_config(file_values=jconfig.load_config_file(f)) == cfg, k


def test_flat_file_and_table_file_build_the_same_config(tmp_path):
    """(b) One file in the flat layout, one with the same values in tables."""
    flat = tmp_path / "flat.toml"
    flat.write_text('preset = "quick"\npopulation = 12\ngenerations = 3\nseed = 5\nelite = 3\n'
                    'mutation_rate = 0.3\ncma_sigma = 0.2\nhi = 7.0\nt_final = 2.0\ndt = 0.0005\n'
                    'robust_samples = 2\nselect_seconds = 4.0\nselect_candidates = 3\n'
                    'refine_steps = 1\nrefine_lr = 0.01\nout = "x/y"\nprogress = false\ndevices = 1\n'
                    '[sim]\ndecimation = 4\n')
    tables = tmp_path / "tables.toml"
    tables.write_text('preset = "quick"\n[search]\npopulation = 12\ngenerations = 3\nseed = 5\n'
                      'elite = 3\nmutation_rate = 0.3\ncma_sigma = 0.2\nhi = 7.0\n'
                      '[sim]\nt_final = 2.0\ndt = 0.0005\nrobust_samples = 2\ndecimation = 4\n'
                      '[selection]\nseconds = 4.0\ncandidates = 3\n[refine]\nsteps = 1\nlr = 0.01\n'
                      '[run]\nout = "x/y"\nprogress = false\ndevices = 1\n')
    a, b = (jconfig.build_config(file_values=jconfig.load_config_file(p)) for p in (flat, tables))
    assert a == b
    assert (b.search.population, b.sim.t_final, b.selection.candidates, b.refine.lr, b.run.out) == \
        (12, 2.0, 3, 0.01, "x/y")


@pytest.mark.parametrize("text", ['population = 8\n[search]\npopulation = 9\n',
                                  'population = 8\n[ga]\npopulation = 9\n',
                                  '[ga]\nseed = 1\n[search]\nseed = 2\n',
                                  't_final = 2.0\n[sim]\nt_final = 3.0\n',
                                  'select_seconds = 1.0\n[selection]\nseconds = 2.0\n',
                                  'out = "a"\n[run]\nout = "b"\n'])
def test_a_key_given_twice_is_refused_by_the_cli(capsys, tmp_path, text):
    """(c) The same key at top level and in its table (or in [ga] and [search]): exit 2, one
    line naming both places."""
    f = tmp_path / "twice.toml"
    f.write_text(text)
    assert jtrain.main(["--config", str(f), "--out", str(tmp_path / "run")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "given both" in err[0], err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name", sorted(jconfig.PRESETS))
def test_every_preset_round_trips(name):
    """(d) from_dict(to_dict(cfg)) == cfg for every preset and each of its later stages, and
    to_dict writes one table per stage."""
    cfg = jconfig.build_config(preset=name)
    while True:
        d = cfg.to_dict()
        assert set(jconfig.TABLES) <= set(d) and "population" not in d
        assert jconfig.TrainConfig.from_dict(json.loads(json.dumps(d))) == cfg
        if not cfg.stages:
            break
        cfg = jconfig.stage_config(cfg)


#: (flat key of a saved config, where the loaded config holds it)
FLAT_SAVED = [("optimizer", "search.optimizer"), ("population", "search.population"),
              ("generations", "search.generations"), ("seed", "search.seed"), ("lo", "search.lo"),
              ("hi", "search.hi"), ("elite", "search.elite"), ("tournament", "search.tournament"),
              ("crossover", "search.crossover"), ("crossover_rate", "search.crossover_rate"),
              ("sbx_eta", "search.sbx_eta"), ("blx_alpha", "search.blx_alpha"),
              ("mutation_sigma", "search.mutation_sigma"), ("mutation_rate", "search.mutation_rate"),
              ("cma_sigma", "search.cma_sigma"), ("init_default", "search.init_default"),
              ("init_paper_s", "search.init_paper_s"), ("t_final", "sim.t_final"), ("dt", "sim.dt"),
              ("robust_samples", "sim.robust_samples"), ("select_seconds", "selection.seconds"),
              ("select_candidates", "selection.candidates"), ("refine_steps", "refine.steps"),
              ("refine_lr", "refine.lr"), ("refine_clip", "refine.clip"), ("out", "run.out"),
              ("progress", "run.progress"), ("devices", "run.devices"), ("data", "run.data")]


@pytest.mark.parametrize("run", ["cpu_reflex_default", "cpu_default_robust3", "reflex_gpu_h100_3j"])
def test_committed_flat_result_loads_to_its_recorded_values(run):
    """(e) A result.json written in the flat layout loads to the values it records."""
    saved = json.loads((ROOT / "experiments/results" / run / "result.json").read_text())["config"]
    assert "search" not in saved and "population" in saved
    cfg = jconfig.TrainConfig.from_dict(saved)
    seen = 0
    for key, path in FLAT_SAVED:
        if key in saved:
            got = jconfig.config_value(cfg, path)
            assert (list(got) if isinstance(got, tuple) else got) == saved[key], key
            seen += 1
    assert seen >= 25
    for k, v in saved["sim"].items():
        assert getattr(cfg.sim, k) == v, k
    for k, v in saved["cost"].items():
        assert getattr(cfg.cost, k) == v, k


@pytest.mark.parametrize("text, needle", [
    ('[ga]\npopulation = 1\n', "ga.population must be >= 2"),
    ('[search]\npopulation = 1\n', "search.population must be >= 2"),
    ('population = 1\n', "population must be >= 2"),
    ('[search]\nelite = 40\n', "search.elite must be in"),
    ('[selection]\ncandidates = 0\n', "selection.candidates must be in 1..4096"),
    ('[refine]\nsteps = -1\n', "refine.steps must be >= 0"),
    ('[run]\ndevices = 0\n', "run.devices must be >= 1"),
    ('[sim]\nrobust_samples = 65\n', "sim.robust_samples must be in 1..64"),
    ('robust_samples = 65\n', "robust_samples must be in 1..64"),
    ('[sim]\nrobust_replicas = 0\n', "sim.robust_replicas must be an integer in 1..64"),
    ('[sim]\nrobust_replica_jitter = -1e-6\n', "sim.robust_replica_jitter must be in [0, 0.1]"),
    ('[search]\noptimizer = "pso"\n', "search.optimizer must be one of"),
    ('[search]\npopulation = "many"\n', "search.population must be an integer"),
    ('[muscle]\nce_bisection_steps = 0\n', "muscle.ce_bisection_steps must be an integer from 1 to 64"),
    ('[muscle]\nce_bisection_steps = 12.5\n', "muscle.ce_bisection_steps must be an integer"),
    ('[muscle]\nce_clip_polish = 1\n', "muscle.ce_clip_polish must be true or false"),
])
def test_errors_name_the_key_as_written(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(jconfig.ConfigError) as e:
        jconfig.build_config(file_values=jconfig.load_config_file(f))
    assert needle in str(e.value) and "\n" not in str(e.value)
    if needle.startswith("population"):
        assert "ga." not in str(e.value) and "search." not in str(e.value)


def test_the_ce_step_keys_of_the_muscle_table_reach_the_muscle_set(tmp_path):
    """``[muscle] ce_bisection_steps`` / ``ce_clip_polish`` arrive in the set's MuscleParams with
    their types; a config without them keeps the step of every saved run (16, unclipped)."""
    f = tmp_path / "ce.toml"
    f.write_text('[muscle]\nce_bisection_steps = 12\nce_clip_polish = true\n')
    mp = jconfig.build_config(file_values=jconfig.load_config_file(f)).muscle_params()
    assert (mp.ce_bisection_steps, mp.ce_clip_polish) == (12, True)
    assert isinstance(mp.ce_bisection_steps, int) and mp.ce_solver == "backward_euler"
    plain = jconfig.build_config().muscle_params()
    assert (plain.ce_bisection_steps, plain.ce_clip_polish) == (16, False)
