"""Test options: ``--run-slow`` also runs the validation cases marked ``slow`` (CI runs them).

After each test module the compiled-program caches of JAX are cleared: one pytest process compiles hundreds of
distinct step programs, and their executables (each with its own memory mappings) otherwise accumulate for the
whole run; the slow run once ended in a segmentation fault inside a compiled chunk after about 250 tests.
"""

import jax
import pytest


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", default=False, help="run slow validation tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow validation: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True, scope="module")
def _fresh_compile_caches():
    """Drop JAX's compiled programs once a module's tests are done."""
    yield
    jax.clear_caches()
