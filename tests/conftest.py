"""Session set-up: one JAX persistent compilation cache per pytest run.

Many tests build a Simulator of the same configuration (the default reflex run, the paper's
quick preset) and some start ``python -m jaxgait.train`` in subprocesses; each would compile the
same rollout again (20–30 s on 2 cores). The cache keys an executable on its HLO, compile
options and devices, so a hit is the very program a fresh compile would give: results do not
change, only the compile time goes. The directory is new and empty for every session and removed
at its end, so no test ever runs a program compiled by an earlier session or by other code.
Subprocess tests and pytest-xdist workers inherit it through the environment.
"""
from __future__ import annotations

import os
import shutil
import tempfile

#: Made by the first process of the run (pytest itself, or the controller under pytest-xdist);
#: workers and subprocesses inherit it through the environment.
_OWNER = "JAXGAIT_TEST_JIT_CACHE" not in os.environ
if _OWNER:
    os.environ["JAXGAIT_TEST_JIT_CACHE"] = tempfile.mkdtemp(prefix="jaxgait-test-jit-cache-")
_CACHE = os.environ["JAXGAIT_TEST_JIT_CACHE"]
# JAX reads these at its import, which comes after this file (no plugin imports jax first), so
# they set the cache for this process, the xdist workers and the subprocesses alike.
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"

#: The suite is compile-bound (docs/simulation.md, "Test cost"), so its XLA CPU programs are
#: built with LLVM's backend optimisation off, as a debug build of a C project's tests would be:
#: 10 min 57 s -> 8 min 49 s for ``pytest -n 2 tests`` on a 2-core AMD EPYC (2026-12-22). The
#: HLO and XLA's own passes are unchanged; the float32 round-off moves (a 0.5 s rollout of the
#: default controller: costs within 1e-5 relative of the optimised build), which every
#: tolerance of the suite absorbs (the whole suite passes both ways). ``disable_expensive_passes``
#: alone changes no bit and adds a little. ``JAXGAIT_TEST_FULL_OPT=1`` runs the suite with the
#: optimised build that users get. Subprocess tests append their own flags to these.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
if _OWNER and os.environ.get("JAXGAIT_TEST_FULL_OPT") != "1":
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

#: One CPU device per test process: ``train.main`` called in-process splits the CPU into one
#: device per core when it is the first JAX work of the process (jaxgait.sharding
#: .expose_cpu_cores), which would leave the tests that follow it in that process (an xdist
#: worker's order varies) on two devices, whose split batches move the float32 round-off. The
#: tests of the split set the count they test explicitly.
os.environ["JAXGAIT_CPU_DEVICES"] = "1"


def pytest_unconfigure(config):
    """The owner removes the cache when the whole run ends (workers leave it to the owner)."""
    if _OWNER:
        shutil.rmtree(_CACHE, ignore_errors=True)


#: Test files that compile the most (measured with --durations), run first: under pytest-xdist
#: the long ones then overlap the many short ones instead of running alone at the end. Whole
#: files move, so module-scoped fixtures are still set up once per worker.
SLOW_FIRST = ("test_sharding.py", "test_train_cli.py", "test_simulation.py", "test_step_exact.py",
              "test_outputs.py", "test_reserve.py")


def pytest_collection_modifyitems(config, items):
    """Order only (a stable sort by file): which tests run, and what they assert, is unchanged."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_FIRST)))
