"""The ``obstacles`` and ``mu`` arguments of the controllers, in the forms people pass them.

``obstacles`` may be an :class:`~ergocover.geometry.obstacles.ObstacleSet`, ``None`` or a
sequence of :class:`~ergocover.geometry.obstacles.CircularObstacle` (packed here); ``mu`` may be
the coefficients ``mu_k`` or a :class:`~ergocover.core.densities.Density` (projected here).
Anything else is an :class:`~ergocover.core.errors.ArgumentError` that says what to pass,
instead of an ``AttributeError`` or a ``TypeError`` of numpy deep inside.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.core.basis import SpectralBasis
from ergocover.core.densities import Density
from ergocover.core.errors import ArgumentError
from ergocover.geometry.masking import masked_mu
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet

FloatArray = NDArray[np.float64]

#: Cells per axis of the grid on which a density given as ``mu`` is projected (at least
#: ``basis.modes``): 200 in 2-D, as ``masked_mu`` and a scenario's ``target.resolution``; 64 in
#: 3-D (262,144 cells).
DENSITY_RESOLUTION = {2: 200, 3: 64}


def _what(value: Any) -> str:
    """``value`` in a few words: its type, and for a sequence the type of its items."""
    name = type(value).__name__
    article = "an" if name[0].lower() in "aeiou" else "a"
    if isinstance(value, (list, tuple)):
        kinds = sorted({type(v).__name__ for v in value})
        return f"{article} {name} of {', '.join(kinds)}" if kinds else f"an empty {name}"
    return f"{article} {name}"


def _is_obstacles(value: Any) -> bool:
    if isinstance(value, (ObstacleSet, CircularObstacle)):
        return True
    return (
        isinstance(value, (list, tuple))
        and bool(value)
        and all(isinstance(v, CircularObstacle) for v in value)
    )


def obstacle_set(obstacles: Any, ndim: int, who: str) -> ObstacleSet:
    """The ``obstacles`` argument of a controller as an :class:`ObstacleSet`.

    Parameters
    ----------
    obstacles
        An :class:`ObstacleSet`, ``None`` (no obstacles), one
        :class:`CircularObstacle` or a sequence of them.
    ndim
        The dimension of the domain.
    who
        The controller's name, for the message.

    Returns
    -------
    ObstacleSet
        The obstacles (the same object when one was given).

    Raises
    ------
    ArgumentError
        For anything else, or centres of another dimension.
    """
    if obstacles is None:
        return ObstacleSet.from_obstacles([], ndim)
    if isinstance(obstacles, ObstacleSet):
        return obstacles
    items: Sequence[Any] = [obstacles] if isinstance(obstacles, CircularObstacle) else obstacles
    if isinstance(items, (list, tuple)) and all(isinstance(o, CircularObstacle) for o in items):
        bad = [i for i, o in enumerate(items) if len(o.center) != ndim]
        if bad:
            raise ArgumentError(
                f"{who}: obstacles[{bad[0]}] has a {len(items[bad[0]].center)}-D centre, but "
                f"the domain is {ndim}-D"
            )
        return ObstacleSet.from_obstacles(list(items), ndim)
    raise ArgumentError(
        f"{who}: obstacles must be an ObstacleSet, a list of CircularObstacle or None, got "
        f"{_what(obstacles)}; other shapes go to shapes= (a ShapeSet)"
    )


def target_coefficients(mu: Any, basis: SpectralBasis, obstacles: ObstacleSet, who: str) -> Any:
    """The ``mu`` argument of a controller: coefficients as given, or a density projected.

    A :class:`~ergocover.core.densities.Density` (e.g. ``ergocover.Uniform()``) becomes its
    ``mu_k`` zeroed inside ``obstacles`` (eq. 33, as :func:`~ergocover.geometry.masking.masked_mu`
    and a scenario's default ``target.mask_obstacles: true``), sampled on
    :data:`DENSITY_RESOLUTION` cells per axis.

    Parameters
    ----------
    mu
        Coefficients (anything ``numpy.asarray`` reads as numbers) or a density.
    basis
        The controller's basis.
    obstacles
        The controller's obstacles (masked out of a density).
    who
        The controller's name, for the message.

    Returns
    -------
    Any
        ``mu`` itself, or the projected coefficients (their shape is checked by the metric).

    Raises
    ------
    ArgumentError
        For obstacles, or anything else that is neither numbers nor a density.
    """
    if isinstance(mu, Density):
        res = max(basis.modes, DENSITY_RESOLUTION.get(basis.ndim, 64))
        return masked_mu(mu, basis, obstacles if len(obstacles) else None, resolution=res)
    hint = (
        f"mu is the target: the coefficients mu_k, shape {basis.shape} (e.g. "
        "ergocover.masked_mu(ergocover.Uniform(), basis, obstacles)), or a density such as "
        "ergocover.Uniform()"
    )
    if _is_obstacles(mu):
        raise ArgumentError(
            f"{who}: mu got obstacles ({_what(mu)}); {hint}; the obstacles go to obstacles="
        )
    try:
        np.asarray(mu, dtype=float)
    except (TypeError, ValueError):
        raise ArgumentError(f"{who}: mu got {_what(mu)}; {hint}") from None
    return mu
