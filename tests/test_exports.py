"""One export list for ``ergocover``: ``_EXPORTS``, ``__all__`` and the type checkers' imports."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import ergocover
from ergocover.core import errors
from ergocover.sim import records

INIT = Path(ergocover.__file__)


def _type_checking_names() -> set[str]:
    tree = ast.parse(INIT.read_text())
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            return {
                alias.asname or alias.name
                for stmt in node.body
                if isinstance(stmt, ast.ImportFrom)
                for alias in stmt.names
            }
    raise AssertionError("no TYPE_CHECKING block in ergocover/__init__.py")


def test_all_follows_the_export_list() -> None:
    exports = set(ergocover._EXPORTS)
    assert set(ergocover.__all__) == exports | {"__version__"}
    assert len(ergocover.__all__) == len(set(ergocover.__all__))


def test_type_checkers_see_the_same_names() -> None:
    assert _type_checking_names() == set(ergocover._EXPORTS)


def test_every_name_resolves_to_its_module() -> None:
    for name, module in ergocover._EXPORTS.items():
        value = getattr(ergocover, name)
        assert getattr(value, "__module__", module) == module, name


def test_every_error_and_warning_is_exported() -> None:
    kinds = [
        name
        for mod in (errors, records)
        for name, obj in vars(mod).items()
        if inspect.isclass(obj)
        and issubclass(obj, (Exception, Warning))
        and obj.__module__ == mod.__name__
    ]
    assert kinds and not set(kinds) - set(ergocover._EXPORTS)
