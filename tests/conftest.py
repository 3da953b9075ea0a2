"""Shared pytest set-up: long runs are opt-in with ``--slow``."""

import pytest


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False, help="also run the long tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="long run: pass --slow to include it")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
