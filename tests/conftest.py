"""Shared fixtures and the --slow switch."""

from __future__ import annotations

import os

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--slow", action="store_true", default=False, help="run the deep tests too")


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("--slow"):
        os.environ["ERGOCOVER_SLOW"] = "1"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="deep run: use --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
