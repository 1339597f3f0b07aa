"""What a Ctrl-C (or SIGTERM) means before a command has said more; the standard library only.

Shared by :mod:`ergocover._startup` (a signal while the command line is imported) and
:func:`ergocover.cli.main` (a signal before the command sets its own message), so that the
command line never imports its entry point (no import cycle).
"""

from __future__ import annotations

from collections.abc import Sequence


def first_message(argv: Sequence[str]) -> str:
    """What a signal before the command has said more means, for the command line ``argv``.

    Parameters
    ----------
    argv
        ``sys.argv``.

    Returns
    -------
    str
        ``"interrupted before the run started; nothing written"`` for ``run``, else
        ``"interrupted; nothing written"``.
    """
    if list(argv[1:2]) == ["run"]:
        return "interrupted before the run started; nothing written"
    return "interrupted; nothing written"
