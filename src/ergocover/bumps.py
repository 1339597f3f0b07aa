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

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

BUMP_NAMES = ("linear_b", "linear", "quadratic", "cubic", "exponential")


def _s_distance(d: FloatArray, inner: FloatArray, outer: FloatArray) -> FloatArray:
    return np.clip((d - inner) / (outer - inner), 0.0, 1.0)


def _s_b(d: FloatArray, inner: FloatArray, outer: FloatArray) -> FloatArray:
    return np.clip((d * d - inner * inner) / (outer * outer - inner * inner), 0.0, 1.0)


def _exp_step(s: FloatArray) -> FloatArray:
    with np.errstate(divide="ignore", over="ignore"):
        a = np.where(s > 0, np.exp(-1.0 / np.where(s > 0, s, 1.0)), 0.0)
        b = np.where(s < 1, np.exp(-1.0 / np.where(s < 1, 1.0 - s, 1.0)), 0.0)
    return np.asarray(a / (a + b))


_BUMPS: dict[str, Callable[[FloatArray, FloatArray, FloatArray], FloatArray]] = {
    "linear_b": _s_b,
    "linear": _s_distance,
    "quadratic": lambda d, i, o: _s_distance(d, i, o) ** 2,
    "cubic": lambda d, i, o: (lambda s: 3 * s**2 - 2 * s**3)(_s_b(d, i, o)),
    "exponential": lambda d, i, o: _exp_step(_s_distance(d, i, o)),
}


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
    """
    try:
        fn = _BUMPS[name]
    except KeyError:
        raise ValueError(f"unknown bump {name!r}; choose one of {', '.join(BUMP_NAMES)}") from None
    dd = np.asarray(d, dtype=float)
    return np.asarray(fn(dd, np.asarray(inner, dtype=float), np.asarray(outer, dtype=float)))
