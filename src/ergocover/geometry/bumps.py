"""Bump functions ``alpha(d)`` that blend the ergodic direction with the avoidance field (eq. 25).

Every bump is 0 for ``d <= inner`` (the keep-out radius, ``radius + margin``), 1 for
``d >= outer`` (the influence radius, ``inner + band``) and non-decreasing in between. They differ
in the variable they are built on and in smoothness:

===============  =====================================================  ==========================
name             alpha on the band                                      source
===============  =====================================================  ==========================
``linear_b``     ``s_B = (d^2 - inner^2) / (outer^2 - inner^2)``:        the authors' code
                 linear in ``B = r_o^2 - d^2``                          (default)
``linear``       ``s = (d - inner) / (outer - inner)``                  linear in distance
``quadratic``    ``s^2``                                                 quadratic in distance
``cubic``        ``3 s_B^2 - 2 s_B^3`` (C1 at both ends)                 Panagou (2014), cubic in B
``exponential``  ``e(s) / (e(s) + e(1 - s))``, ``e(s) = exp(-1/s)``      Lindemann & LaValle (2007)
===============  =====================================================  ==========================
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.core._linalg import select, unit_clip

FloatArray = NDArray[np.float64]

BUMP_NAMES = ("linear_b", "linear", "quadratic", "cubic", "exponential")
#: The integer code of each bump, as :func:`bump_alpha` takes it (the position in BUMP_NAMES).
BUMP_CODES = {name: code for code, name in enumerate(BUMP_NAMES)}
_LINEAR_B, _LINEAR, _QUADRATIC, _CUBIC, _EXPONENTIAL = range(5)


# A bump table holds, per obstacle, the constants every bump needs: it is built once per set of
# radii, so that the step loop only gathers columns of it (one indexing call per step).
_INNER, _OUTER, _INNER_SQ, _DEN_SQ, _SPAN = range(5)


def bump_table(inner: ArrayLike, outer: ArrayLike) -> FloatArray:
    """Per-obstacle constants of the bumps.

    Parameters
    ----------
    inner, outer
        Keep-out and influence radii per obstacle, shape ``(M,)`` (broadcast against each
        other).

    Returns
    -------
    numpy.ndarray
        Shape ``(5, M)``. Rows: ``inner``, ``outer``, ``inner^2``, ``outer^2 - inner^2`` and
        ``outer - inner``, each computed exactly as :func:`bump` computes it, so
        :func:`bump_from_table` gives the same bits.
    """
    i = np.asarray(inner, dtype=float)
    o = np.asarray(outer, dtype=float)
    i, o = np.broadcast_arrays(i, o)
    return np.stack([i, o, i * i, o * o - i * i, o - i])


# ---------------------------------------------------------------- primitives (both backends)
# The functions below are elementwise: numpy calls them on arrays of distances, the compiled
# backend (ergocover.control._kernels) compiles them and calls them on one distance and one
# column of the table at a time. Keep them to the numpy subset numba compiles.


def exp_step(s: FloatArray) -> FloatArray:
    """The smooth step ``e(s) / (e(s) + e(1 - s))``, ``e(s) = exp(-1/s)`` (0 for ``s <= 0``).

    Every division is guarded, and ``exp`` of a negative number can only underflow (to 0), so
    no floating-point warning is raised for ``s`` in ``[0, 1]``.

    Parameters
    ----------
    s
        Position on the band, in ``[0, 1]``.

    Returns
    -------
    numpy.ndarray
        The step, the shape of ``s``: 0 at ``s = 0``, 1 at ``s = 1``, smooth in between.
    """
    a = select(s > 0, np.exp(-1.0 / select(s > 0, s, 1.0)), 0.0)
    b = select(s < 1, np.exp(-1.0 / select(s < 1, 1.0 - s, 1.0)), 0.0)
    return a / (a + b)


def bump_alpha(code: int, d: FloatArray, table: FloatArray) -> FloatArray:
    """The bump with code ``code`` (see :data:`BUMP_CODES`) at distances ``d`` (eq. 25).

    Parameters
    ----------
    code
        Index of the bump in :data:`BUMP_NAMES`.
    d
        Distances to the obstacle centres.
    table
        Constants of :func:`bump_table`, shape ``(5,) + d.shape`` (or broadcasting to it).

    Returns
    -------
    numpy.ndarray
        ``alpha`` in ``[0, 1]``, the shape of ``d``.
    """
    if code == _LINEAR_B or code == _CUBIC:
        # built on B = r_o^2 - d^2: s_B = (d^2 - inner^2) / (outer^2 - inner^2)
        sb = unit_clip((d * d - table[_INNER_SQ]) / table[_DEN_SQ])
        if code == _LINEAR_B:
            return sb
        # 3 s^2 - 2 s^3 can round to just above 1 near s = 1; clip back into [0, 1]
        return unit_clip(3 * sb**2 - 2 * sb**3)
    s = unit_clip((d - table[_INNER]) / table[_SPAN])
    if code == _LINEAR:
        return s
    if code == _QUADRATIC:
        return s * s
    return exp_step(s)


# ---------------------------------------------------------------- numpy API


def _lookup(name: str) -> int:
    try:
        return BUMP_CODES[name]
    except KeyError:
        raise ValueError(f"unknown bump {name!r}; choose one of {', '.join(BUMP_NAMES)}") from None


def bump(name: str, d: ArrayLike, inner: ArrayLike, outer: ArrayLike) -> FloatArray:
    """Evaluate the bump ``name`` at distances ``d`` from obstacle centres.

    Parameters
    ----------
    name
        One of :data:`BUMP_NAMES`.
    d
        Distances to the obstacle centre (any shape).
    inner, outer
        Keep-out and influence radii, broadcastable against ``d``.

    Returns
    -------
    numpy.ndarray
        ``alpha`` in ``[0, 1]``, the same shape as ``d``.

    Raises
    ------
    ValueError
        For an unknown ``name``.
    """
    code = _lookup(name)
    dd = np.asarray(d, dtype=float)
    table = bump_table(inner, outer)
    return np.asarray(bump_alpha(code, dd, table))


def bump_from_table(name: str, d: FloatArray, table: FloatArray) -> FloatArray:
    """:func:`bump` with the constants of :func:`bump_table` already gathered per entry of ``d``.

    Parameters
    ----------
    name
        One of :data:`BUMP_NAMES`.
    d
        Distances to the obstacle centres.
    table
        Constants of :func:`bump_table` of shape ``(5,) + d.shape`` (or broadcasting to it),
        e.g. ``bump_table(...)[:, idx]`` for a list of (agent, obstacle) pairs.

    Returns
    -------
    numpy.ndarray
        ``alpha`` in ``[0, 1]``, the shape of ``d``.

    Raises
    ------
    ValueError
        For an unknown ``name``.
    """
    return np.asarray(bump_alpha(_lookup(name), d, table))
