"""Shared fixtures and the --slow switch."""

from __future__ import annotations

import os
import tempfile

import matplotlib
import pytest
from hypothesis import settings

from ergocover.control import _kernels

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")
# the free-space basis's eigenpairs are cached on disk: the suite's cache is its own
os.environ.setdefault("ERGOCOVER_CACHE_DIR", tempfile.mkdtemp(prefix="ergocover-test-cache-"))
# the kernels compile as the command line compiles them (NUMBA_OPT=1 unless set): the suite
# tests the code that `ergocover run` runs, and a fresh machine compiles it 3-4 times faster
_kernels.prefer_fast_compile()

# HYPOTHESIS_PROFILE=ci (set by .ci/run): the same examples on every run, so that a CI result
# is reproducible; the default profile draws new examples each run, to keep finding cases.
settings.register_profile("ci", derandomize=True)
settings.register_profile("dev")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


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
