"""The entry point of ``ergocover`` and ``python -m ergocover``: signals handled from line one.

Importing the command line (typer, click, rich) takes 0.1-0.3 s, longer on a busy machine. Until
its own handlers are in place (:func:`ergocover.cli._signals.install`, the first line of
:func:`ergocover.cli.main`), Python's default handler would turn a Ctrl-C into a
``KeyboardInterrupt`` traceback wherever the import happens to be (found by signalling a run
20-50 ms after its start). So :func:`main` installs a minimal handler first, with the standard
library only, and a signal during the import ends the command like one a moment later: the
message of :func:`ergocover._interrupt.first_message` and exit code ``128 + signal number``.
Only the interpreter's own start-up, before this module runs, keeps Python's default handler.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType

from ergocover._interrupt import first_message

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []


class _EarlyInterrupt(BaseException):
    """A signal while the command line was being imported."""


def _early(signum: int, _frame: FrameType | None) -> None:  # signal.signal's signature
    _received.append(signum)
    raise _EarlyInterrupt(signum)


def _interrupted() -> None:
    sys.stderr.write(f"error: {first_message(sys.argv)}\n")
    sys.stderr.flush()
    sys.exit(128 + _received[0])


def main() -> None:
    """Run the command line of ``sys.argv``, with SIGINT and SIGTERM handled from the start."""
    for s in _SIGNALS:
        signal.signal(s, _early)
    try:
        from ergocover.cli import main as cli_main
    except BaseException:
        if _received:  # the signal, or what an extension module's import made of it
            _interrupted()
        raise
    try:
        if _received:  # a signal that the import swallowed (e.g. an optional import)
            _interrupted()
        cli_main()  # its first line installs the command line's own handlers
    except _EarlyInterrupt:
        _interrupted()
