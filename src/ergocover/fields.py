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

FloatArray = NDArray[np.float64]

# |F| below this fraction of |r|^2 counts as a head-on approach.
HEAD_ON_TOL = 1e-9


def panagou_field(r: FloatArray, p: FloatArray) -> FloatArray:
    """Eq. 22 with the switch of eq. 23.

    Parameters
    ----------
    r
        Relative positions, shape ``(..., M, n)``.
    p
        Orientations, shape ``(..., n)`` (broadcast over ``M``).
    """
    pe = p[..., None, :]
    pr = np.einsum("...mi,...mi->...m", r, np.broadcast_to(pe, r.shape))
    rr = np.einsum("...mi,...mi->...m", r, r)
    lam = (pr >= 0).astype(float)
    return np.asarray((lam * pr)[..., None] * r - pe * rr[..., None])


def head_on_tangent(r: FloatArray) -> FloatArray:
    """A deterministic unit tangent to the sphere through ``r`` (shape ``(..., n)``).

    In 2-D it is ``r`` rotated by +90 degrees. In 3-D it is the coordinate axis least aligned
    with ``r``, made orthogonal to ``r``.
    """
    n = r.shape[-1]
    norm = np.sqrt(np.einsum("...i,...i->...", r, r))
    safe = np.where(norm > 0, norm, 1.0)[..., None]
    rh = np.where(norm[..., None] > 0, r / safe, np.eye(n)[0])
    if n == 2:
        return np.stack([-rh[..., 1], rh[..., 0]], axis=-1)
    axis = np.argmin(np.abs(rh), axis=-1)
    e = np.eye(n)[axis]
    t = e - np.einsum("...i,...i->...", e, rh)[..., None] * rh
    return np.asarray(t / np.sqrt(np.einsum("...i,...i->...", t, t))[..., None])


def unit_field(r: FloatArray, p: FloatArray) -> FloatArray:
    """The field of eq. 23 normalised to unit length, as the authors blend it.

    Where it vanishes (head-on), :func:`head_on_tangent` is used; there ``p^T t = 0`` so eq. 26
    still holds.
    """
    f = panagou_field(r, p)
    fn = np.sqrt(np.einsum("...i,...i->...", f, f))
    rr = np.einsum("...i,...i->...", r, r)
    ok = fn > HEAD_ON_TOL * rr
    unit = f / np.where(ok, fn, 1.0)[..., None]
    return np.where(ok[..., None], unit, head_on_tangent(r))


def panagou_jacobian(r: FloatArray, p: FloatArray) -> FloatArray:
    """``D_x F`` of eq. 22-23 for fixed ``p``, shape ``(..., n, n)``.

    ``D F = lambda (r p^T + (p^T r) I) - 2 p r^T``.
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
    """
    f = panagou_field(r[..., None, :], p)[..., 0, :]
    fn = np.sqrt(np.einsum("...i,...i->...", f, f))
    rr = np.einsum("...i,...i->...", r, r)
    ok = fn > HEAD_ON_TOL * rr
    safe = np.where(ok, fn, 1.0)
    fh = f / safe[..., None]
    n = r.shape[-1]
    proj = np.eye(n) - fh[..., :, None] * fh[..., None, :]
    jac = proj @ panagou_jacobian(r, p) / safe[..., None, None]
    return np.where(ok[..., None, None], jac, 0.0)
