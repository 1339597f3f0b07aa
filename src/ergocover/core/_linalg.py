"""Small array helpers of the numerical primitives, shared by both backends.

The primitives (bumps, fields, the safety filter, the spectral sums, ...) are plain functions
over numpy arrays. Numpy runs them on batches: points in rows ``(..., n)``, one row per agent or
pair. The compiled backend (:mod:`ergocover.control._kernels`) compiles the *same* functions and
calls them on one agent or pair at a time, where a row is a vector ``(n,)`` and every per-row
quantity is a scalar. Numba lacks a few numpy features those functions need (reductions with
``axis``, ``[..., None]`` on scalars), and compiles ``where`` slowly; the helpers below are the
numpy implementations of exactly those operations, and ``_numba`` registers an equivalent
compiled implementation for each (a loop, or a branch on a scalar condition). Nothing else
differs between the backends.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def dot_last(a: FloatArray, b: FloatArray) -> FloatArray:
    """``sum_i a[..., i] b[..., i]`` for arrays of the same shape.

    With ``n`` = 2 or 3 components this is faster than ``einsum`` on small arrays and makes no
    broadcasting copies.
    """
    x = a * b
    if x.shape[-1] == 1:
        return x[..., 0].copy()
    out = x[..., 0] + x[..., 1]
    for i in range(2, x.shape[-1]):
        out += x[..., i]
    return out


def dot_first(a: FloatArray, b: FloatArray) -> FloatArray:
    """``sum_i a[i] b[i]`` over the leading axis (component-first arrays ``(n, ...)``).

    The same products and the same order of additions as :func:`dot_last`, so the same bits.
    Plain indexing: numba compiles it as it is (``a[i]`` is a scalar for a single point).
    """
    out = a[0] * b[0]
    for i in range(1, a.shape[0]):
        out = out + a[i] * b[i]
    return out


def expand_last(s: NDArray[Any]) -> NDArray[Any]:
    """``s[..., None]``: a per-row quantity broadcast over the components of its rows."""
    return s[..., None]


def select(cond: NDArray[np.bool_], a: Any, b: Any) -> Any:
    """``np.where(cond, a, b)``."""
    return np.where(cond, a, b)


def unit_clip(s: FloatArray) -> FloatArray:
    """``s`` clipped to ``[0, 1]`` (the values of ``np.clip(s, 0, 1)``, with less overhead)."""
    return np.minimum(np.maximum(s, 0.0), 1.0)


def any_true(mask: NDArray[np.bool_]) -> bool:
    """Whether any entry of ``mask`` is true (``count_nonzero`` is the cheapest numpy test)."""
    return bool(np.count_nonzero(mask) > 0)


def all_true(mask: NDArray[np.bool_]) -> bool:
    """Whether every entry of ``mask`` is true."""
    return bool(np.count_nonzero(mask) == mask.size)


def count_true(mask: NDArray[np.bool_]) -> int:
    """The number of true entries of ``mask``."""
    return int(np.count_nonzero(mask))


def any_last(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``mask.any(axis=-1)``."""
    return np.any(mask, axis=-1)


def all_last(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``mask.all(axis=-1)``."""
    return np.all(mask, axis=-1)


def min_last(a: FloatArray) -> FloatArray:
    """``a.min(axis=-1)``."""
    return np.asarray(a.min(axis=-1))


def pick(a: FloatArray, index: NDArray[np.intp]) -> FloatArray:
    """``a[j, index[j]]`` for every row ``j``: ``(B, M, n)`` and ``(B,)`` give ``(B, n)``."""
    return a[np.arange(index.shape[0]), index]
