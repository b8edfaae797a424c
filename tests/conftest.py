"""Test options: ``--run-slow`` also runs the validation cases marked ``slow`` (CI runs them)."""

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
