"""Test options: ``--run-slow`` also runs the tests marked ``slow``.

Two tiers. The default, ``python3 -m pytest -q -n 2`` (the README's command and CI's, on two pytest-xdist
workers; about 9 minutes on 2 cores, docs/benchmarks.md): the unit tests and a coarse run of every validation
case with its figures checked (tests/test_validation_smoke.py).
The slow tier, ``--run-slow``: the validation cases at their own settings (tests/test_validation.py), the notebooks,
the command-line reports, the picture script, multi-process and long fitting runs; ``jcmps validate all --json
--out DIR`` runs every validation case and keeps its results (docs/validation/results.md).

After each test module the compiled-program caches of JAX are cleared: one pytest process compiles hundreds of
distinct step programs, and their executables (each with its own memory mappings) otherwise accumulate for the
whole run; the slow run once ended in a segmentation fault inside a compiled chunk after about 250 tests.
"""

import os
import tempfile

import jax
import pytest

CACHE_MIN_COMPILE_S = 0.5  # programs that compile faster are not worth a disk entry


def pytest_configure(config):
    """One on-disk compilation cache for the test session (an empty temporary folder, so CI starts cold).

    Tests in different modules, and the command-line runs some of them start as subprocesses, build the same step
    programs (same scene, shapes and scheme); with the in-memory caches cleared per module, the disk cache keeps
    each compiled program once for the whole session, and with it the exported chunks of ``jcmps.compile_cache``
    (traced and lowered once per session).
    """
    # the workers of ``-n 2`` (pytest-xdist) inherit the folder from the process that started them
    cache = os.environ.get("JCMPS_TEST_XLA_CACHE") or tempfile.mkdtemp(prefix="jcmps-test-xla-")
    os.environ["JCMPS_TEST_XLA_CACHE"] = cache
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)
    # the command-line runs the tests start as subprocesses share it
    os.environ["JAX_COMPILATION_CACHE_DIR"] = cache
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(CACHE_MIN_COMPILE_S)


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", default=False, help="run slow validation tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow tier: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True, scope="module")
def _fresh_compile_caches():
    """Drop JAX's compiled programs once a module's tests are done."""
    yield
    jax.clear_caches()
