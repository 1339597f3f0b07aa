"""Every ``Examples`` section in ergocover's docstrings runs and prints what it shows."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import ergocover

# Modules that need an optional extra to import at all; without it their examples are skipped.
OPTIONAL = {"ergocover.control._kernels.first_order": "numba"}

# The entry points a newcomer meets first each show a runnable example.
ENTRY_POINTS = (
    "ergocover.api.run",
    "ergocover.control.first_order.FirstOrderController",
    "ergocover.control.second_order.SecondOrderController",
    "ergocover.core.basis.FourierBasis",
    "ergocover.core.domain.Domain",
    "ergocover.core.metric.ErgodicMetric",
    "ergocover.core.densities.mu_coefficients",
    "ergocover.geometry.masking.masked_mu",
    "ergocover.sim.results.load_result",
)


def all_modules() -> list[str]:
    """Every module of ergocover, private ones included, except ``__main__`` (runs the CLI)."""
    names = [ergocover.__name__]
    for info in pkgutil.walk_packages(ergocover.__path__, prefix="ergocover."):
        if not info.name.endswith(".__main__"):
            names.append(info.name)
    return sorted(names)


@pytest.mark.parametrize("name", all_modules())
def test_examples_run(name: str) -> None:
    if name in OPTIONAL:
        pytest.importorskip(OPTIONAL[name])
    module = importlib.import_module(name)
    tests = [t for t in doctest.DocTestFinder().find(module) if t.examples]
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for test in tests:
        runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)


@pytest.mark.parametrize("qualname", ENTRY_POINTS)
def test_entry_point_has_an_example(qualname: str) -> None:
    module_name, _, attr = qualname.rpartition(".")
    obj = getattr(importlib.import_module(module_name), attr)
    doc = obj.__doc__ or ""
    assert "Examples\n" in doc and ">>> " in doc, f"{qualname} has no Examples section"
    found = doctest.DocTestFinder().find(obj, attr, globs={})
    assert sum(len(t.examples) for t in found) >= 2
