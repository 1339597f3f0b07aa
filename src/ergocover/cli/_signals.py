"""What Ctrl-C (SIGINT) and SIGTERM do, phase by phase of a command.

The command line owns the signals; library code never catches ``KeyboardInterrupt``.
:func:`install` replaces Python's default handler (which raises ``KeyboardInterrupt`` wherever
the program happens to be, and prints a traceback) as the very first thing ``main`` does (and
:mod:`ergocover._startup` has a minimal handler in place while this package is imported). From
then each phase of a command (:func:`on_interrupt`, :func:`stop_with`, :func:`defer`) decides:

``abort`` (the default: building, drawing, reading)
    raise :class:`Interrupted` carrying a message that says what was and was not written;
    ``main`` prints it and exits with ``128 + signal number`` (130 for Ctrl-C). Temporary files
    are removed on the way out (:func:`~ergocover.sim.results.atomic_write`), so no file is
    left half-written.
``stop`` (the simulation loop)
    set a :class:`~ergocover.sim.engine.StopFlag`: the run ends after the current step and
    writes a valid partial result and a checkpoint (exit code 1).
``defer`` (writing the result files)
    remember the signal and act on it once the files are complete.
"""

from __future__ import annotations

import functools
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType
from typing import Any, TypeVar, cast

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """A signal ended a command; ``str()`` is the message for the user.

    A ``BaseException`` (like ``KeyboardInterrupt``), so that no ``except Exception`` in
    library code swallows it.
    """

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """``128 + signal number``, the shell's convention (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


@dataclass
class _State:
    mode: str = "abort"
    message: str = "interrupted; nothing written"
    flag: Any = None
    pending: int | None = None
    count: int = 0
    raised: Interrupted | None = None  # the last Interrupted the handler raised (abort mode)


_state = _State()


def _handler(signum: int, _frame: FrameType | None) -> None:  # signal.signal's signature
    if _state.mode == "stop" and _state.flag is not None:
        _state.flag.stop = True
        _state.pending, _state.count = signum, _state.count + 1
    elif _state.mode == "defer":
        _state.pending, _state.count = signum, _state.count + 1
    else:
        # remembered too: C code (matplotlib's converters) can turn the exception raised here
        # into another one; the command then still knows that a signal ended it
        _state.pending, _state.count = signum, _state.count + 1
        _state.raised = Interrupted(signum, _state.message)
        raise _state.raised


def install() -> None:
    """Handle SIGINT and SIGTERM from now on (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, _handler)


def on_interrupt(message: str) -> None:
    """From now on a signal aborts the command with ``message`` (``abort`` mode)."""
    _state.mode, _state.message, _state.flag = "abort", message, None
    _state.pending, _state.count, _state.raised = None, 0, None


def stop_with(flag: Any) -> None:
    """From now on a signal sets ``flag.stop`` (``stop`` mode: the run ends after its step)."""
    _state.mode, _state.flag, _state.pending, _state.count = "stop", flag, None, 0
    _state.raised = None


def defer() -> None:
    """From now on a signal is only remembered (``defer`` mode), see :func:`pending`."""
    _state.mode, _state.flag = "defer", None


def pending() -> tuple[int | None, int]:
    """The last signal received since :func:`stop_with` or :func:`on_interrupt` (``None`` if
    none) and how many."""
    return _state.pending, _state.count


def interrupted() -> Interrupted | None:
    """The interruption the handler raised in ``abort`` mode since the phase began, if any.

    C code can turn the :class:`Interrupted` raised by the handler into an exception of its
    own: pybind11 modules make it ``ImportError: initialization failed`` when the signal comes
    while they are imported (a lazy import of scipy or matplotlib), matplotlib's converters a
    ``ValueError``. The command then still ends as interrupted (see :func:`handled` and
    :func:`ergocover.cli.main`).

    Returns
    -------
    Interrupted or None
        With the signal and the message of the phase it came in.
    """
    return _state.raised


def reraise_if_interrupted(message: str) -> None:
    """Inside ``except``: if a signal arrived in abort mode, raise :class:`Interrupted` instead.

    For code that calls into C extensions, which may turn the :class:`Interrupted` raised by
    the handler into an exception of their own (matplotlib: ``ValueError: Invalid affine
    transformation matrix`` while drawing).

    Parameters
    ----------
    message
        The message of the interruption.
    """
    if _state.pending is not None:
        raise Interrupted(_state.pending, message) from None


@contextmanager
def handled() -> Iterator[None]:
    """Around a whole command: the modes above apply inside, even when the command runs
    in-process without :func:`install` (e.g. under a test runner); the previous handlers and
    mode come back afterwards. Modes change by the calls above, never by leaving a block, so
    there is no moment between two phases where a signal finds a stale message. An exception
    that leaves the block after the handler raised :class:`Interrupted` (C code made another
    one of it, see :func:`interrupted`) leaves it as that :class:`Interrupted`."""
    saved = (_state.mode, _state.message, _state.flag, _state.pending, _state.count, _state.raised)
    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, _handler) for s in SIGNALS} if main else {}
    try:
        yield
    except Exception:
        stop = interrupted()
        if stop is not None:  # the signal, turned into another exception by C code
            raise Interrupted(stop.signum, str(stop)) from None
        raise
    finally:
        (_state.mode, _state.message, _state.flag, _state.pending, _state.count) = saved[:5]
        _state.raised = saved[5]
        for s, h in old.items():
            signal.signal(s, h)


F = TypeVar("F", bound=Callable[..., Any])


def handling(fn: F) -> F:
    """Decorate a command to run inside :func:`handled`."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with handled():
            return fn(*args, **kwargs)

    return cast(F, wrapper)
