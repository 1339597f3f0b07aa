"""The Typer application and the two helpers every command uses (one clear error, exit 2).

The commands live in :mod:`ergocover.cli` (``run``, ``validate``, ``plot``, ...) and
:mod:`ergocover.cli.studies` (``sweep``, ``report``, ``view``); both import the application
from here, so that neither imports the other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import typer

from ergocover.core.errors import ErgocoverError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Multi-agent ergodic coverage with guaranteed obstacle avoidance.",
    pretty_exceptions_enable=False,
)
# Help texts go through rich markup, where "[video]" or "[default: x]" would be read as tags
# and vanish: write a literal "[" as "\\[" (see tests/cli/test_cli.py::test_every_help_text).
# A command's help ends at the "\f" of its docstring: the numpydoc sections after it document
# the function for readers of the code and stay out of --help.

T = TypeVar("T")


def _fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on stderr and exit with ``code`` (2: a bad input)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _guard(fn: Callable[[], T]) -> T:
    """``fn()``, with an :class:`~ergocover.core.errors.ErgocoverError` turned into one line."""
    try:
        return fn()
    except ErgocoverError as err:
        _fail(str(err))
    raise AssertionError("unreachable")
