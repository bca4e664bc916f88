"""The CLIs' persistent compilation cache (jaxgait.compile_cache): where it lives, that a second
process loads the program instead of compiling it, and that the loaded program computes bitwise
what the compiled one did."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from jaxgait import compile_cache

ROOT = Path(__file__).resolve().parents[1]

# A program with real float32 round-off (a chaotic map iterated 2,000 times: any change in the
# executable's arithmetic shows in the last bits), compiled in a fresh process with the cache on;
# it prints its result's bytes and the cache hits JAX counted.
SCRIPT = r"""
import json, sys
from jaxgait import compile_cache
path = compile_cache.enable()
import jax, jax.numpy as jnp
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
hits = []
jax.monitoring.register_event_listener(
    lambda event, **kw: hits.append(event) if event == "/jax/compilation_cache/cache_hits" else None)

@jax.jit
def chaos(x):
    def body(i, x):
        return jnp.clip(3.9 * x * (1.0 - x) + 1e-3 * jnp.sin(x @ x.T), 0.0, 1.0)
    return jax.lax.fori_loop(0, 2000, body, x)

y = chaos(jnp.linspace(0.1, 0.9, 64, dtype=jnp.float32).reshape(8, 8))
print(json.dumps({"path": None if path is None else str(path), "bytes": y.tobytes().hex(),
                  "hits": len(hits)}))
"""


def _run(env: dict) -> dict:
    env = {k: v for k, v in env.items() if k != "JAX_COMPILATION_CACHE_DIR"} | {"JAX_PLATFORMS": "cpu"}
    p = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_cache_dir_resolution():
    """JAX's own setting wins (left to JAX), then JAXGAIT_COMPILE_CACHE (a path, or off), then
    $XDG_CACHE_HOME/jaxgait/xla, then ~/.cache/jaxgait/xla."""
    assert compile_cache.cache_dir({"JAX_COMPILATION_CACHE_DIR": "/x",
                                    "JAXGAIT_COMPILE_CACHE": "/y"}) is None
    assert compile_cache.cache_dir({"JAXGAIT_COMPILE_CACHE": "/y/z"}) == Path("/y/z")
    for off in ("off", "OFF", "0", "", " none "):
        assert compile_cache.cache_dir({"JAXGAIT_COMPILE_CACHE": off, "XDG_CACHE_HOME": "/c"}) is None
    assert compile_cache.cache_dir({"XDG_CACHE_HOME": "/c"}) == Path("/c/jaxgait/xla")
    assert compile_cache.cache_dir({}) == Path("~/.cache").expanduser() / "jaxgait" / "xla"


def test_unusable_directory_warns_and_runs_without_cache(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert compile_cache.enable("prog", {"JAXGAIT_COMPILE_CACHE": str(blocker / "xla")}) is None
    err = capsys.readouterr().err
    assert err.startswith("prog: warning: no compilation cache") and err.count("\n") == 1


def test_second_process_loads_the_program_and_computes_the_same_bits(tmp_path):
    """Process 1 compiles and stores; process 2 hits the cache (JAX counts the hit) and its
    result is bitwise process 1's; with the cache off nothing is stored and nothing hit."""
    cache = tmp_path / "xla"
    env = dict(os.environ, JAXGAIT_COMPILE_CACHE=str(cache))
    first = _run(env)
    assert first["path"] == str(cache) and first["hits"] == 0
    stored = sorted(p.name for p in cache.iterdir())
    assert stored, "the first process stored nothing"
    second = _run(env)
    assert second["hits"] >= 1
    assert second["bytes"] == first["bytes"]
    assert sorted(p.name for p in cache.iterdir()) == stored       # nothing compiled anew
    off = _run(dict(os.environ, JAXGAIT_COMPILE_CACHE="off"))
    assert off["path"] is None and off["hits"] == 0 and off["bytes"] == first["bytes"]
