"""A persistent cache of compiled XLA programs for the command-line tools (JAX's own cache).

The default run compiles about ten large programs (each generation's rollout per stage, the
selection's and the result's re-simulations, the activation QP): about 90 s of XLA compilation
in its 7 minutes on a 2-core CPU (docs/benchmarks.md, "Compilation"). JAX can keep compiled
executables on disk, keyed by the program's HLO, the compile options, the devices, the backend
and ``XLA_FLAGS`` (``jax._src.cache_key``); a later process that compiles the same program loads
the executable instead. A loaded executable is the one that was compiled, so every result is
bitwise that of a fresh compile (tests/test_compile_cache.py); only the compile time goes. A new
seed, population member or initial genome is an argument of the programs, not part of them, so
a second run of a config (another seed, a resume, ``evaluate`` of its result) hits the cache.

Where (:func:`cache_dir`), first match:

* ``JAX_COMPILATION_CACHE_DIR`` set: JAX's own setting is left as it is (the test suite's
  per-session cache, tests/conftest.py, or a user's);
* ``JAXGAIT_COMPILE_CACHE``: a directory, or ``off`` / ``0`` / empty for no cache;
* ``$XDG_CACHE_HOME/jaxgait/xla``, else ``~/.cache/jaxgait/xla``.

Programs that compile in under ``MIN_COMPILE_S`` are not stored (the many one-operation programs
of eager array code). JAX does not bound the directory's size here (its bound needs the
``filelock`` package, which is not a dependency): each stored program is a few MB, and deleting
the directory at any time is safe. Processes may share it (the draws of
``experiments/gpu_draws.sh`` run seven at once): an entry is written once under its key, and one
that cannot be read (half written by another process) is a warning and a fresh compile in JAX,
not an error. A directory that cannot be created costs a one-line warning and no cache, never
the run.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

#: Compile time (s) below which a program is not written to the cache (JAX's default is 1 s).
MIN_COMPILE_S = 1.0
OFF = ("", "0", "off", "none", "false")
#: One line for the CLIs' --help.
EPILOG = ("Compiled programs are kept in ~/.cache/jaxgait/xla and reused by later runs "
          "(JAXGAIT_COMPILE_CACHE=DIR moves the cache, JAXGAIT_COMPILE_CACHE=off turns it off).")


def cache_dir(environ=None) -> Path | None:
    """The directory this process's CLIs cache compiled programs in, or None (no cache, or JAX's
    own ``JAX_COMPILATION_CACHE_DIR``, which is then left to JAX)."""
    env = os.environ if environ is None else environ
    if env.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    if "JAXGAIT_COMPILE_CACHE" in env:
        value = env["JAXGAIT_COMPILE_CACHE"].strip()
        return None if value.lower() in OFF else Path(value).expanduser()
    base = env.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base) / "jaxgait" / "xla"


def enable(prog: str = "jaxgait", environ=None) -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir` (before the first compile of
    the process: JAX opens its cache once). Returns the directory, or None when there is none."""
    path = cache_dir(environ)
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"{prog}: warning: no compilation cache ({path}: {e.strerror or e})", file=sys.stderr)
        return None
    import jax
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return path
