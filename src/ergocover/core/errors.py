"""Exception types raised by ergocover.

Every error a user can cause by their input is an :class:`ErgocoverError`. The CLI prints its
message (which says what is wrong, where, and how to fix it) and exits with code 2, never a
traceback.
"""

from __future__ import annotations

import sys
from pathlib import Path


class ErgocoverError(Exception):
    """Base class for all errors caused by user input or configuration."""


class ScenarioError(ErgocoverError):
    """A scenario file or dictionary is invalid (syntax, schema, geometry or safety)."""


class DensityError(ErgocoverError):
    """A target density cannot be built (zero on the free space, negative, unreadable)."""


class ConfigurationError(ErgocoverError):
    """Objects were combined in a way that cannot work (e.g. controller/dynamics mismatch)."""


class ArgumentError(ConfigurationError, TypeError, ValueError):
    """An argument of the Python API has the wrong type or content (a list where an
    :class:`~ergocover.geometry.obstacles.ObstacleSet` goes, obstacles where the target goes, a
    state dictionary without its keys); the message names the argument and what to pass.

    Also a ``TypeError`` and a ``ValueError``, what Python raises for such arguments.
    """


class OutputError(ErgocoverError):
    """Results cannot be written (directory not writable, result exists without --force)."""


class UnsafeStateError(ErgocoverError):
    """A controller was given a state, or settings, it cannot keep safe.

    Raised by the online controllers for an agent inside an obstacle or outside the domain, a
    non-finite obstacle centre, a control period too long for the obstacles' bands, or a
    second-order agent faster than it can brake from. The message names the agents and the fix.
    """


class UnsafeStateWarning(UserWarning):
    """A controller met a measured state it repaired itself: two agents closer than their
    keep-out distance are pushed apart (and counted in ``stats.recoveries``)."""


class UnprovenStepWarning(UnsafeStateWarning):
    """A controller returned controls it could not prove safe for one step.

    Among moving obstacles an agent can be *cornered* (no candidate control is clear of where
    the obstacles may be; it takes the one with the most room, ``stats.cornered``), and two
    agents can form a pair the pair filter cannot keep apart without sending one into an
    obstacle's path (``stats.pair_conflicts``). Both are the documented limits of the
    guarantee; the step says so instead of passing silently. A robot team can make them fatal
    with ``warnings.simplefilter("error", ergocover.UnprovenStepWarning)``.
    """


class NoAgentsLeftWarning(UserWarning):
    """Every agent has failed and none joins later: ``phi(t)`` stays where it was from then on.

    The run goes on to its duration (moving obstacles still move), but nothing covers the target
    any more; the message gives the time the last agent failed.
    """


class NonFiniteStateError(UnsafeStateError, ValueError):
    """Measured positions or velocities with a NaN or an infinity.

    Also a ``ValueError``, which is what earlier versions raised.
    """


def user_stacklevel() -> int:
    """The ``stacklevel`` for :func:`warnings.warn` of the first frame outside this package.

    A warning raised deep inside (a controller's ``step`` through its helpers, or the engine
    through :func:`ergocover.run`) then points at the user's line, however deep the call.

    Returns
    -------
    int
        The level, counted from the caller of this function's caller (``warnings.warn``'s
        ``stacklevel=1`` is the function that calls it).
    """
    package = str(Path(__file__).resolve().parents[1])
    frame = sys._getframe(1)  # the function about to warn: stacklevel 1
    level = 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(package):
        frame = frame.f_back  # type: ignore[assignment]
        level += 1
    return level
