"""Panagou's navigation vector fields around an obstacle (eq. 22-23) and their Jacobians.

For the relative position ``r = x - r_o`` and the orientation ``p`` (a unit vector),

.. math:: F(r) = \\lambda (p^T r) r - p (r^T r),
   \\qquad \\lambda = 1 \\text{ if } p^T r \\ge 0 \\text{ else } 0.

With ``p = B_j / |B_j|`` this field satisfies ``p^T F <= 0`` (eq. 26) by Cauchy-Schwarz. For
``lambda = 1`` it is ``-|r|^2`` times the part of ``p`` tangent to the sphere through ``x``; for
``lambda = 0`` it is ``-|r|^2 p``. So it vanishes only for a head-on approach (``p`` parallel to
``r`` with ``p^T r > 0``), where :func:`unit_field` substitutes a deterministic tangent.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ergocover.core._linalg import all_true, any_true, dot_first, dot_last, select
from ergocover.core._tolerances import CANCEL_TOL, HEAD_ON_TOL

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------- primitives (both backends)
# The *_components functions take component-first arrays: r[i] is the i-th coordinate of every
# relative position, shape (n, ...). Per-point quantities (p^T r, |r|^2, ...) then broadcast over
# the components by themselves. Numpy passes (n, P) arrays of pairs (contiguous rows: every
# operation runs along the pairs); the compiled backend (ergocover.control._kernels) compiles the
# same functions and passes one pair, (n,), where every per-point quantity is a scalar. Keep
# them to the numpy subset numba compiles.


def panagou_field_components(r: FloatArray, p: FloatArray) -> FloatArray:
    """Eq. 22 with the switch of eq. 23 for component-first arrays.

    Parameters
    ----------
    r
        Relative positions ``x - r_o``, shape ``(n, ...)``.
    p
        Unit orientations, the shape of ``r`` (or ``(n,)`` against ``(n,)``).

    Returns
    -------
    numpy.ndarray
        ``F = max(p^T r, 0) r - p |r|^2``, shape ``(n, ...)``.
    """
    # lambda (p^T r) with lambda = [p^T r >= 0] is max(p^T r, 0)
    return np.maximum(dot_first(r, p), 0.0) * r - p * dot_first(r, r)


def head_on_tangent_components(r: FloatArray) -> FloatArray:
    """:func:`head_on_tangent` for component-first ``r``.

    Parameters
    ----------
    r
        Relative positions, shape ``(n, ...)``; ``r = 0`` is treated as the first axis.

    Returns
    -------
    numpy.ndarray
        Unit tangents, shape ``(n, ...)``.
    """
    n = r.shape[0]
    norm = np.sqrt(dot_first(r, r))
    pos = norm > 0
    rh = r / select(pos, norm, 1.0)
    if not all_true(pos):
        for i in range(n):  # r = 0 has no direction: use the first axis
            rh[i] = select(pos, rh[i], 1.0 if i == 0 else 0.0)
    if n == 2:
        t = np.empty_like(rh)
        t[0] = -rh[1]
        t[1] = rh[0]
        return t
    # the coordinate axis least aligned with r (the first one on ties), made orthogonal to r
    axis = np.argmin(np.abs(rh), axis=0)
    e = np.empty_like(rh)
    for i in range(n):
        e[i] = select(axis == i, 1.0, 0.0)
    t = e - dot_first(e, rh) * rh
    return t / np.sqrt(dot_first(t, t))


def unit_field_components(r: FloatArray, p: FloatArray, reciprocal: bool = False) -> FloatArray:
    """:func:`unit_field_flat` for component-first ``r`` and ``p``, shape ``(n, ...)``.

    Far from head-on (``|F| > CANCEL_TOL |r|^2``, almost always) this is ``F / |F|``, or with
    ``reciprocal`` ``F * (1 / |F|)`` (one division per point; the last bit can differ, and the
    long pair lists of the blend and the compiled backend have always normalised so). Closer
    to head-on the radial part of ``(p^T r) r - p |r|^2`` is lost to cancellation, so there the
    direction is computed as ``-p_t / |p_t|`` with ``p_t`` the part of ``p`` tangent to the
    sphere through ``x`` (projected twice, so it is tangent to rounding). Within the head-on
    band (``|F| <= HEAD_ON_TOL |r|^2``) the deterministic tangent, oriented so that
    ``p^T t <= 0``, is used.

    Parameters
    ----------
    r
        Relative positions, shape ``(n, ...)``.
    p
        Unit orientations, the shape of ``r``.
    reciprocal
        Normalise by multiplying with ``1 / |F|`` instead of dividing by ``|F|``.

    Returns
    -------
    numpy.ndarray
        Unit field directions, shape ``(n, ...)``.
    """
    pr = dot_first(r, p)
    rr = dot_first(r, r)
    f = np.maximum(pr, 0.0) * r - p * rr
    fn = np.sqrt(dot_first(f, f))
    fine = fn > CANCEL_TOL * rr
    if all_true(fine):
        return f * (1.0 / fn) if reciprocal else f / fn
    # rare: near head-on entries (every branch is evaluated for all entries and selected)
    ok = fn > HEAD_ON_TOL * rr
    unit = f / select(ok, fn, 1.0)
    near = ok & ~fine & (pr >= 0)
    if any_true(near):
        rs = select(near, rr, 1.0)
        pt = p - (pr / rs) * r
        pt = pt - (dot_first(pt, r) / rs) * r
        nt = np.sqrt(dot_first(pt, pt))
        unit = select(near, -pt / select(near, nt, 1.0), unit)
    bad = ~ok
    if any_true(bad):
        t = head_on_tangent_components(r)
        unit = select(bad, select(dot_first(t, p) > 0, -t, t), unit)
    return unit


# ---------------------------------------------------------------- row layout (numpy API)
# Points in rows, shape (..., n): the same primitives on the components moved to the front.


def _front(a: FloatArray) -> FloatArray:
    return a.transpose((a.ndim - 1, *range(a.ndim - 1)))


def _back(a: FloatArray) -> FloatArray:
    return a.transpose((*range(1, a.ndim), 0))


def panagou_field(r: FloatArray, p: FloatArray) -> FloatArray:
    """Eq. 22 with the switch of eq. 23.

    Parameters
    ----------
    r
        Relative positions, shape ``(..., M, n)``.
    p
        Orientations, shape ``(..., n)`` (broadcast over ``M``).

    Returns
    -------
    numpy.ndarray
        ``F``, the shape of ``r``.
    """
    pe = p[..., None, :]
    return panagou_field_flat(r, np.broadcast_to(pe, r.shape))


def panagou_field_flat(r: FloatArray, p: FloatArray) -> FloatArray:
    """Eq. 22-23 for matching arrays ``r`` and ``p`` of the same shape ``(..., n)``.

    This is :func:`panagou_field` without the broadcast over obstacles: one orientation per
    relative position, as the pair lists of the blend use it.

    Parameters
    ----------
    r
        Relative positions, shape ``(..., n)``.
    p
        Orientations, the shape of ``r``.

    Returns
    -------
    numpy.ndarray
        ``F``, the shape of ``r``.
    """
    return _back(panagou_field_components(_front(r), _front(p)))


def head_on_tangent(r: FloatArray) -> FloatArray:
    """A deterministic unit tangent to the sphere through ``r`` (shape ``(..., n)``).

    In 2-D it is ``r`` rotated by +90 degrees. In 3-D it is the coordinate axis least aligned
    with ``r``, made orthogonal to ``r``.

    Parameters
    ----------
    r
        Relative positions, shape ``(..., n)``; ``r = 0`` is treated as the first axis.

    Returns
    -------
    numpy.ndarray
        Unit tangents, the shape of ``r``.
    """
    return _back(head_on_tangent_components(_front(r)))


def unit_field(r: FloatArray, p: FloatArray) -> FloatArray:
    """The field of eq. 23 normalised to unit length, as the authors blend it.

    Where it vanishes (head-on), :func:`head_on_tangent` is used; there ``p^T t = 0`` so eq. 26
    still holds.

    Parameters
    ----------
    r
        Relative positions, shape ``(..., M, n)``.
    p
        Orientations, shape ``(..., n)`` (broadcast over ``M``).

    Returns
    -------
    numpy.ndarray
        Unit vectors, the shape of ``r``.
    """
    return unit_field_flat(r, np.broadcast_to(p[..., None, :], r.shape))


def unit_field_flat(r: FloatArray, p: FloatArray) -> FloatArray:
    """:func:`unit_field` for matching arrays ``r`` and ``p`` of the same shape ``(..., n)``.

    See :func:`unit_field_components` for the treatment near head-on.

    Parameters
    ----------
    r
        Relative positions, shape ``(..., n)``.
    p
        Orientations, the shape of ``r``.

    Returns
    -------
    numpy.ndarray
        Unit vectors, the shape of ``r``.
    """
    return _back(unit_field_components(_front(r), _front(p)))


def panagou_jacobian(r: FloatArray, p: FloatArray) -> FloatArray:
    """``D_x F`` of eq. 22-23 for fixed ``p``, shape ``(..., n, n)``.

    ``D F = lambda (r p^T + (p^T r) I) - 2 p r^T`` (used by the tracking law, eq. 30-31).

    Parameters
    ----------
    r
        Relative positions, shape ``(..., n)``.
    p
        Orientations, broadcastable to the shape of ``r``.

    Returns
    -------
    numpy.ndarray
        Shape ``(..., n, n)``; entry ``[..., i, j]`` is ``dF_i / dx_j``.
    """
    n = r.shape[-1]
    pr = np.einsum("...i,...i->...", r, np.broadcast_to(p, r.shape))
    lam = (pr >= 0).astype(float)
    eye = np.eye(n)
    outer_rp = r[..., :, None] * p[..., None, :]
    outer_pr = p[..., :, None] * r[..., None, :]
    return np.asarray(
        lam[..., None, None] * (outer_rp + pr[..., None, None] * eye) - 2.0 * outer_pr
    )


def unit_field_jacobian(r: FloatArray, p: FloatArray) -> FloatArray:
    """``D_x (F / |F|) = (I - F_hat F_hat^T) D_x F / |F|``, shape ``(..., n, n)``.

    Zero where the field vanishes (the head-on tangent is locally constant by convention).

    Parameters
    ----------
    r
        Relative positions, shape ``(..., n)``.
    p
        Orientations, the shape of ``r``.

    Returns
    -------
    numpy.ndarray
        Shape ``(..., n, n)``.
    """
    f = panagou_field(r[..., None, :], p)[..., 0, :]
    fn = np.sqrt(dot_last(f, f))
    rr = dot_last(r, r)
    ok = fn > HEAD_ON_TOL * rr
    safe = np.where(ok, fn, 1.0)
    fh = f / safe[..., None]
    n = r.shape[-1]
    proj = np.eye(n) - fh[..., :, None] * fh[..., None, :]
    jac = proj @ panagou_jacobian(r, p) / safe[..., None, None]
    return np.where(ok[..., None, None], jac, 0.0)
