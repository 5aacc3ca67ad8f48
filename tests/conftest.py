"""Test configuration: float64 everywhere, a non-interactive matplotlib backend, one compilation cache per run.

The suite is compile-bound: many tests build programs that are identical to
ones another test (or another xdist worker, or a ``pendjax`` subprocess)
has compiled. JAX's persistent compilation cache, in a fresh folder per
test session shared by the workers and the subprocesses they start
(``PENDJAX_COMPILATION_CACHE``), compiles each of them once. The folder is
removed when the session ends; set ``PENDJAX_TEST_NO_CACHE=1`` to run
without it.
"""

import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")

_USE_CACHE = os.environ.get("PENDJAX_TEST_NO_CACHE", "") in ("", "0")
if _USE_CACHE and "PENDJAX_TEST_CACHE_DIR" not in os.environ:
    # The controlling process makes the folder; xdist workers inherit the variables.
    os.environ["PENDJAX_TEST_CACHE_DIR"] = tempfile.mkdtemp(prefix="pendjax-test-cache-")
    os.environ["PENDJAX_COMPILATION_CACHE"] = os.environ["PENDJAX_TEST_CACHE_DIR"]
    _OWNER = True
else:
    _OWNER = False

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
if _USE_CACHE:
    from pendjax.compilation_cache import enable_compilation_cache  # noqa: E402

    enable_compilation_cache(os.environ["PENDJAX_TEST_CACHE_DIR"], min_compile_seconds=0.2)

import matplotlib  # noqa: E402

matplotlib.use("Agg")


def pytest_sessionfinish(session, exitstatus):
    if _OWNER and not hasattr(session.config, "workerinput"):
        shutil.rmtree(os.environ.get("PENDJAX_TEST_CACHE_DIR", ""), ignore_errors=True)
