"""Obstacles of arbitrary shape: signed distance, outward normal, curvature and segment contact.

Every shape answers, vectorised over points ``x`` of shape ``(P, n)``:

* :meth:`~Shape.distance_normal`: the signed distance ``d(x)`` (negative inside) and its
  gradient, the unit outward normal of the nearest boundary point (where the nearest point is
  unique);
* :meth:`~Shape.hessian`: ``D_x n = Hess d``, which the second-order tracking law needs for the
  Jacobian of the generalised field (eq. 30);
* :meth:`~Shape.first_contact`: for segments ``x + s w``, ``s in [0, 1]``, the largest ``s``
  such that ``d >= level`` on the whole prefix ``[0, s]``; the safety filters use it to check
  each step's *segment*, not only its end point.

Distances are exact where a closed form exists (balls, boxes, rectangles, polygons) and come
from a robust closest-point iteration for ellipses and ellipsoids (Eberly's bisection, which
converges for every point, inside or outside, including points on the axes).

The contact search relies on convexity: the signed distance of a convex set is convex, so along
a segment its tangent line lies below it. From a point where ``f = d - level > 0`` and the slope
``f' = n . w < 0``, the Newton step ``-f / f'`` never passes the first root, and neither does the
sphere-tracing step ``f / |w|`` (``d`` is 1-Lipschitz); the larger of the two is taken. Where
``f' >= 0`` the rest of the segment is clear. A non-convex polygon is the union of its edges as
far as the exterior distance goes (``d = min_e dist(x, e)`` outside), and the distance to one
edge is convex, so the same search runs per edge.

``rho`` of a shape is the smallest radius of curvature of its convex boundary parts (a ball's
radius, ``b^2/a`` for an ellipse, 0 for shapes with corners). The avoidance law uses
``d + rho`` where the circle law uses the centre distance ``|x - c|``, so a ball as a shape
gives the circle law exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.core.errors import ErgocoverError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

#: Kinds of shapes, as scenario files name them.
SHAPE_KINDS = ("circle", "sphere", "ellipse", "ellipsoid", "rectangle", "box", "polygon")

# A contact is reached when d - level falls below this (relative to the shape's size + 1).
_CONTACT_TOL = 1e-12
# Newton / sphere-tracing iterations of the contact search (it converges in a few).
_CONTACT_ITERS = 60
# Iterations of the ellipse/ellipsoid closest-point root (safeguarded Newton; a few suffice).
_BISECT_ITERS = 200


class ShapeError(ErgocoverError, ValueError):
    """A shape's parameters are invalid (non-positive axes, a self-intersecting polygon, ...)."""


@runtime_checkable
class Shape(Protocol):
    """What the avoidance law, the safety filters and the density mask need of an obstacle."""

    @property
    def ndim(self) -> int:
        """Spatial dimension."""
        ...

    @property
    def kind(self) -> str:
        """One of :data:`SHAPE_KINDS` (or ``"map"``)."""
        ...

    @property
    def center(self) -> FloatArray:
        """Reference point ``(n,)``; a moving shape is translated with it."""
        ...

    @property
    def bound_radius(self) -> float:
        """Every point of the shape lies within this distance of :attr:`center`."""
        ...

    @property
    def rho(self) -> float:
        """Smallest radius of curvature of the convex boundary parts (0 with corners)."""
        ...

    @property
    def convex(self) -> bool:
        """Whether the shape is convex."""
        ...

    def distance_normal(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Signed distance ``(P,)`` and unit outward normal ``(P, n)`` at points ``(P, n)``.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        tuple
            ``(P,)`` signed distances and ``(P, n)`` unit normals.
        """
        ...

    def distance(self, x: FloatArray) -> FloatArray:
        """Signed distance ``(P,)``, negative inside.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` signed distances.
        """
        ...

    def hessian(self, x: FloatArray) -> FloatArray:
        """``Hess d = D_x n`` at points ``(P, n)``, shape ``(P, n, n)``.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P, n, n)`` Hessians.
        """
        ...

    def first_contact(self, x: FloatArray, w: FloatArray, level: float | FloatArray) -> FloatArray:
        """Largest ``s in [0, 1]`` with ``d(x + s' w) >= level`` for all ``s' <= s``, ``(P,)``.

        Parameters
        ----------
        x, w
            ``(P, n)`` segment starts and displacements.
        level
            The level (the keep-out margin), scalar or ``(P,)``.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` certified prefixes, 1 for a clear segment.
        """
        ...

    def contains(self, x: FloatArray) -> BoolArray:
        """Whether each point lies inside (``d < 0``).

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` booleans.
        """
        ...


def _rows(x: ArrayLike, n: int) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != n:
        raise ValueError(f"points must have shape (P, {n}), got {a.shape}")
    return a


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("...i,...i->...", a, b))


def _unit(v: FloatArray, fallback: FloatArray) -> FloatArray:
    """Rows of ``v`` normalised; rows of zero length become ``fallback``."""
    norm = np.sqrt(_dot(v, v))
    ok = norm > 0
    out = v / np.where(ok, norm, 1.0)[..., None]
    return np.asarray(np.where(ok[..., None], out, fallback))


def rotation_2d(angle: float) -> FloatArray:
    """The rotation matrix of ``angle`` radians (counter-clockwise).

    Parameters
    ----------
    angle
        The angle in radians.

    Returns
    -------
    numpy.ndarray
        The ``2 x 2`` matrix.
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def convex_first_contact(
    fn: Callable[[FloatArray, NDArray[np.intp]], tuple[FloatArray, FloatArray]],
    x: FloatArray,
    w: FloatArray,
    level: float | FloatArray,
    tol: float,
) -> FloatArray:
    """First contact of segments with the level set of a *convex* function (see the module).

    Parameters
    ----------
    fn
        ``fn(points, rows) -> (value, gradient)`` at ``points`` ``(K, n)``, which are points of
        the segments ``rows`` ``(K,)``; convex along lines and 1-Lipschitz.
    x, w
        ``(P, n)`` segment starts and displacements.
    level
        Scalar or ``(P,)`` levels.
    tol
        A value within ``tol`` above the level counts as contact.

    Returns
    -------
    numpy.ndarray
        ``(P,)``: 1 where the segment stays at or above ``level - tol``, else the certified
        prefix (0 for a start below ``level - tol``). Never past the first root: every step
        is a lower bound of it.
    """
    n_pts = x.shape[0]
    lev = np.broadcast_to(np.asarray(level, dtype=float), (n_pts,))
    out = np.ones(n_pts)
    s = np.zeros(n_pts)
    wl = np.sqrt(_dot(w, w))
    idx = np.arange(n_pts)
    for _ in range(_CONTACT_ITERS):
        if idx.size == 0:
            break
        si = s[idx]
        val, grad = fn(x[idx] + si[:, None] * w[idx], idx)
        f = val - lev[idx]
        slope = _dot(grad, w[idx])
        below = f < -tol  # only possible at the start: no safe prefix
        # convex along the segment: f(s') >= f + slope (s' - s), so if that tangent line stays
        # above -tol up to s' = 1 the rest is clear (this also passes tangential slides)
        clear = ~below & (f + np.minimum(slope, 0.0) * (1.0 - si) >= -tol)
        contact = ~below & ~clear & (f <= tol)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = np.where(slope < 0.0, -f / np.where(slope < 0.0, slope, -1.0), 0.0)
            wi = wl[idx]
            trace = np.where(wi > 0, f / np.where(wi > 0, wi, 1.0), np.inf)
        s_new = si + np.maximum(newton, trace)
        through = ~(below | clear | contact) & (s_new >= 1.0)
        out[idx[below]] = 0.0
        out[idx[contact]] = si[contact]
        keep = ~(below | clear | contact | through)
        s[idx[keep]] = s_new[keep]
        idx = idx[keep]
    out[idx] = s[idx]  # not converged: the certified prefix
    return out


class _Base:
    """Shared behaviour; subclasses define ``distance_normal`` and the attributes."""

    ndim: int
    convex: bool
    bound_radius: float

    def distance_normal(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        raise NotImplementedError

    def distance(self, x: FloatArray) -> FloatArray:
        """Signed distance ``(P,)``, negative inside."""
        return self.distance_normal(x)[0]

    def contains(self, x: FloatArray) -> BoolArray:
        """Whether each point lies inside (``d < 0``)."""
        return np.asarray(self.distance(_rows(x, self.ndim)) < 0.0)

    def _tol(self) -> float:
        return _CONTACT_TOL * (1.0 + self.bound_radius)

    def first_contact(self, x: FloatArray, w: FloatArray, level: float | FloatArray) -> FloatArray:
        """Largest ``s in [0, 1]`` with ``d(x + s' w) >= level`` for all ``s' <= s``, ``(P,)``.

        Exact to the contact tolerance for convex shapes (Newton and sphere tracing on the
        convex signed distance); subclasses that are not convex override it.
        """
        x = _rows(x, self.ndim)
        w = _rows(w, self.ndim)
        return convex_first_contact(lambda y, _: self.distance_normal(y), x, w, level, self._tol())

    def hessian(self, x: FloatArray) -> FloatArray:
        """``Hess d`` by central differences of the normal (subclasses give it in closed form)."""
        x = _rows(x, self.ndim)
        h = 1e-6 * (1.0 + self.bound_radius)
        n = self.ndim
        out = np.empty((x.shape[0], n, n))
        for i in range(n):
            e = np.zeros(n)
            e[i] = h
            _, n_plus = self.distance_normal(x + e)
            _, n_minus = self.distance_normal(x - e)
            out[:, :, i] = (n_plus - n_minus) / (2 * h)
        return np.asarray(0.5 * (out + np.swapaxes(out, 1, 2)))


def _check_center(center: ArrayLike, ndim: int | None = None) -> FloatArray:
    c = np.asarray(center, dtype=float).ravel()
    if c.size not in (2, 3) or (ndim is not None and c.size != ndim):
        want = f"{ndim}" if ndim is not None else "2 or 3"
        raise ShapeError(f"the centre must have {want} coordinates, got {c.size}")
    if not np.all(np.isfinite(c)):
        raise ShapeError(f"the centre must be finite, got {c.tolist()}")
    return c


def _check_angle(angle: float) -> float:
    if not np.isfinite(angle):
        raise ShapeError(f"the angle must be finite, got {angle}")
    return float(angle)


@dataclass(frozen=True, eq=False)
class Ball(_Base):
    """A disk (2-D) or ball (3-D): ``d = |x - c| - R``.

    Parameters
    ----------
    center
        Centre ``c``.
    radius
        Radius ``R > 0``.
    """

    center: FloatArray
    radius: float
    convex: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _check_center(self.center))
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ShapeError(f"the radius must be > 0, got {self.radius}")
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def ndim(self) -> int:  # type: ignore[override]
        """Spatial dimension."""
        return int(self.center.size)

    @property
    def kind(self) -> str:
        """``"circle"`` or ``"sphere"``."""
        return "circle" if self.ndim == 2 else "sphere"

    @property
    def bound_radius(self) -> float:  # type: ignore[override]
        """The radius."""
        return self.radius

    @property
    def rho(self) -> float:
        """The radius (``d + rho`` is the centre distance)."""
        return self.radius

    def distance_normal(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``|x - c| - R`` and ``(x - c)/|x - c|`` (the first axis at the centre).

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        tuple
            ``(P,)`` signed distances and ``(P, n)`` unit normals.
        """
        r = _rows(x, self.ndim) - self.center
        dist = np.sqrt(_dot(r, r))
        return dist - self.radius, _unit(r, np.eye(self.ndim)[0])

    def hessian(self, x: FloatArray) -> FloatArray:
        """``(I - n n^T) / |x - c|``.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P, n, n)`` Hessians.
        """
        r = _rows(x, self.ndim) - self.center
        dist = np.sqrt(_dot(r, r))
        n = _unit(r, np.eye(self.ndim)[0])
        proj = np.eye(self.ndim) - n[:, :, None] * n[:, None, :]
        return np.asarray(proj / np.maximum(dist, 1e-300)[:, None, None])


@dataclass(frozen=True, eq=False)
class Box(_Base):
    """A rectangle (2-D, rotated by ``angle``) or an axis-aligned box (3-D).

    Parameters
    ----------
    center
        Centre.
    size
        Side lengths ``[w, h]`` or ``[w, h, d]``, each ``> 0``.
    angle
        Counter-clockwise rotation in radians (2-D only).
    """

    center: FloatArray
    size: FloatArray
    angle: float = 0.0
    convex: bool = field(default=True, init=False)
    rotation: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = _check_center(self.center)
        size = np.asarray(self.size, dtype=float).ravel()
        if size.size != c.size:
            raise ShapeError(f"size needs {c.size} side lengths, got {size.size}")
        if not np.all(np.isfinite(size) & (size > 0)):
            raise ShapeError(f"side lengths must be > 0, got {size.tolist()}")
        angle = _check_angle(self.angle)
        if c.size == 3 and angle != 0.0:
            raise ShapeError("a 3-D box is axis-aligned; 'angle' applies to rectangles only")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "angle", angle)
        rot = rotation_2d(angle) if c.size == 2 else np.eye(3)
        object.__setattr__(self, "rotation", rot)

    @property
    def ndim(self) -> int:  # type: ignore[override]
        """Spatial dimension."""
        return int(self.center.size)

    @property
    def kind(self) -> str:
        """``"rectangle"`` or ``"box"``."""
        return "rectangle" if self.ndim == 2 else "box"

    @property
    def bound_radius(self) -> float:  # type: ignore[override]
        """Half the diagonal."""
        return float(0.5 * np.linalg.norm(self.size))

    @property
    def rho(self) -> float:
        """0 (corners)."""
        return 0.0

    @property
    def corners(self) -> FloatArray:
        """The corners in world coordinates (counter-clockwise for a rectangle)."""
        half = 0.5 * self.size
        if self.ndim == 2:
            local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        else:
            g = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij"))
            local = g.reshape(3, -1).T * half
        return np.asarray(local @ self.rotation.T + self.center)

    def _local(self, x: FloatArray) -> FloatArray:
        return np.asarray((_rows(x, self.ndim) - self.center) @ self.rotation)

    def distance_normal(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Exact signed distance: ``|max(a, 0)| + min(max_i a_i, 0)``, ``a = |q| - size/2``.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        tuple
            ``(P,)`` signed distances and ``(P, n)`` unit normals.
        """
        q = self._local(x)
        sign = np.where(q >= 0.0, 1.0, -1.0)
        a = np.abs(q) - 0.5 * self.size
        outside = np.maximum(a, 0.0)
        d_out = np.sqrt(_dot(outside, outside))
        amax = a.max(axis=1)
        d = d_out + np.minimum(amax, 0.0)
        face = np.eye(self.ndim)[np.argmax(a, axis=1)] * sign
        n_out = sign * outside / np.where(d_out > 0, d_out, 1.0)[:, None]
        n_local = np.where((d_out > 0)[:, None], n_out, face)
        return d, np.asarray(n_local @ self.rotation.T)

    def hessian(self, x: FloatArray) -> FloatArray:
        """``(D - n n^T)/d`` outside (``D`` selects the axes beyond a face), 0 inside.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P, n, n)`` Hessians.
        """
        q = self._local(x)
        a = np.abs(q) - 0.5 * self.size
        outside = np.maximum(a, 0.0)
        d_out = np.sqrt(_dot(outside, outside))
        sign = np.where(q >= 0.0, 1.0, -1.0)
        nl = sign * outside / np.where(d_out > 0, d_out, 1.0)[:, None]
        diag = np.zeros((q.shape[0], self.ndim, self.ndim))
        idx = np.arange(self.ndim)
        diag[:, idx, idx] = (a > 0).astype(float)
        h_local = (diag - nl[:, :, None] * nl[:, None, :]) / np.where(d_out > 0, d_out, 1.0)[
            :, None, None
        ]
        h_local = np.where((d_out > 0)[:, None, None], h_local, 0.0)
        rot = self.rotation
        return np.asarray(np.einsum("ij,pjk,lk->pil", rot, h_local, rot))


# ---------------------------------------------------------------------------- ellipses
def _root(num: FloatArray, r: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """The root of ``F(s) = sum_i (num_i / (s + r_i))^2 - 1`` in ``[lo, hi]``.

    ``F`` is decreasing there. Newton's method runs on ``psi = (F + 1)^(-1/2) - 1``, which is
    exactly linear in ``s`` when one term dominates (so it converges in a few steps from any
    start); every step is safeguarded by the bracket (a halving replaces a step that leaves
    it), which keeps the robustness of Eberly's bisection at a fraction of its cost.
    """
    s = 0.5 * (lo + hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_BISECT_ITERS):
            sr = s[:, None] + r
            t2 = num / sr
            t2 *= t2
            f1 = t2.sum(axis=1)  # F + 1
            df = (t2 / sr).sum(axis=1)  # -F'/2
            above = f1 > 1.0
            lo = np.where(above, s, lo)
            hi = np.where(above, hi, s)
            newton = s + f1 * (np.sqrt(f1) - 1.0) / df  # s - psi / psi'
            inside = (newton >= lo) & (newton <= hi)
            s_new = np.where(inside, newton, 0.5 * (lo + hi))
            step = np.abs(s_new - s)
            s = s_new
            if np.all((step <= 8.9e-16 * (np.abs(s) + 1.0)) | ~np.isfinite(step)):
                break
    return s


def _ellipse_foot(e: FloatArray, y: FloatArray) -> FloatArray:
    """Closest point on the ellipse ``(e0 >= e1)`` to first-quadrant points ``y`` ``(P, 2)``.

    Eberly, "Distance from a point to an ellipse, an ellipsoid, or a hyperellipsoid" (2013): the
    general case is a root of a monotone function (found by safeguarded Newton); points on an
    axis have closed forms.
    """
    e0, e1 = float(e[0]), float(e[1])
    y0, y1 = y[:, 0], y[:, 1]
    x = np.empty_like(y)
    gen = (y0 > 0) & (y1 > 0)
    if gen.any():
        a0, a1 = y0[gen], y1[gen]
        z0, z1 = a0 / e0, a1 / e1
        g = z0 * z0 + z1 * z1 - 1.0
        r0 = (e0 / e1) ** 2
        n0 = r0 * z0
        lo = z1 - 1.0
        hi = np.where(g < 0, 0.0, np.hypot(n0, z1) - 1.0)

        num = np.stack([n0, z1], axis=1)
        sbar = np.where(g == 0, 0.0, _root(num, np.array([r0, 1.0]), lo, hi))
        x[gen, 0] = np.where(g == 0, a0, r0 * a0 / (sbar + r0))
        x[gen, 1] = np.where(g == 0, a1, a1 / (sbar + 1.0))
    on_y = (y0 <= 0) & (y1 > 0)
    x[on_y, 0] = 0.0
    x[on_y, 1] = e1
    on_x = y1 <= 0
    if on_x.any():
        numer = e0 * y0[on_x]
        denom = e0 * e0 - e1 * e1
        inner = numer < denom
        xde = np.where(inner, numer / np.where(denom > 0, denom, 1.0), 1.0)
        x[on_x, 0] = np.where(inner, e0 * xde, e0)
        x[on_x, 1] = np.where(inner, e1 * np.sqrt(np.maximum(1.0 - xde * xde, 0.0)), 0.0)
    return x


def _ellipsoid_foot(e: FloatArray, y: FloatArray) -> FloatArray:
    """Closest point on the ellipsoid ``(e0 >= e1 >= e2)`` to first-octant points ``(P, 3)``."""
    e0, e1, e2 = (float(v) for v in e)
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    x = np.zeros_like(y)
    gen = (y0 > 0) & (y1 > 0) & (y2 > 0)
    if gen.any():
        a = y[gen]
        z = a / e
        g = (z * z).sum(axis=1) - 1.0
        r0, r1 = (e0 / e2) ** 2, (e1 / e2) ** 2
        n0, n1, z2 = r0 * z[:, 0], r1 * z[:, 1], z[:, 2]
        lo = z2 - 1.0
        hi = np.where(g < 0, 0.0, np.sqrt(n0 * n0 + n1 * n1 + z2 * z2) - 1.0)

        num = np.stack([n0, n1, z2], axis=1)
        sbar = np.where(g == 0, 0.0, _root(num, np.array([r0, r1, 1.0]), lo, hi))
        foot = np.stack(
            [r0 * a[:, 0] / (sbar + r0), r1 * a[:, 1] / (sbar + r1), a[:, 2] / (sbar + 1.0)],
            axis=1,
        )
        x[gen] = np.where((g == 0)[:, None], a, foot)
    # y2 > 0 with a zero among y0, y1: the problem lives in a coordinate plane
    m = (y2 > 0) & (y0 <= 0) & (y1 > 0)
    if m.any():
        x[np.flatnonzero(m)[:, None], [1, 2]] = _ellipse_foot(np.array([e1, e2]), y[m][:, [1, 2]])
    m = (y2 > 0) & (y1 <= 0) & (y0 > 0)
    if m.any():
        x[np.flatnonzero(m)[:, None], [0, 2]] = _ellipse_foot(np.array([e0, e2]), y[m][:, [0, 2]])
    m = (y2 > 0) & (y1 <= 0) & (y0 <= 0)
    x[m, 2] = e2
    # y2 == 0
    m = y2 <= 0
    if m.any():
        idx = np.flatnonzero(m)
        d0, d1 = e0 * e0 - e2 * e2, e1 * e1 - e2 * e2
        n0, n1 = e0 * y0[idx], e1 * y1[idx]
        xde0 = n0 / d0 if d0 > 0 else np.full(idx.size, np.inf)
        xde1 = n1 / d1 if d1 > 0 else np.full(idx.size, np.inf)
        disc = 1.0 - xde0 * xde0 - xde1 * xde1
        ok = (n0 < d0) & (n1 < d1) & (disc > 0)
        x[idx[ok], 0] = e0 * xde0[ok]
        x[idx[ok], 1] = e1 * xde1[ok]
        x[idx[ok], 2] = e2 * np.sqrt(disc[ok])
        rest = idx[~ok]
        if rest.size:
            x[rest[:, None], [0, 1]] = _ellipse_foot(np.array([e0, e1]), y[rest][:, [0, 1]])
            x[rest, 2] = 0.0
    return x


@dataclass(frozen=True, eq=False)
class Ellipsoid(_Base):
    """An ellipse (2-D, rotated by ``angle``) or an axis-aligned ellipsoid (3-D).

    Parameters
    ----------
    center
        Centre.
    axes
        Semi-axes ``[a, b]`` or ``[a, b, c]``, each ``> 0``.
    angle
        Counter-clockwise rotation in radians (2-D only).
    """

    center: FloatArray
    axes: FloatArray
    angle: float = 0.0
    convex: bool = field(default=True, init=False)
    rotation: FloatArray = field(init=False, repr=False)
    _order: NDArray[np.intp] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = _check_center(self.center)
        axes = np.asarray(self.axes, dtype=float).ravel()
        if axes.size != c.size:
            raise ShapeError(f"axes needs {c.size} semi-axes, got {axes.size}")
        if not np.all(np.isfinite(axes) & (axes > 0)):
            raise ShapeError(f"semi-axes must be > 0, got {axes.tolist()}")
        angle = _check_angle(self.angle)
        if c.size == 3 and angle != 0.0:
            raise ShapeError("a 3-D ellipsoid is axis-aligned; 'angle' applies to ellipses only")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "angle", angle)
        object.__setattr__(self, "rotation", rotation_2d(angle) if c.size == 2 else np.eye(3))
        object.__setattr__(self, "_order", np.argsort(-axes, kind="stable"))

    @property
    def ndim(self) -> int:  # type: ignore[override]
        """Spatial dimension."""
        return int(self.center.size)

    @property
    def kind(self) -> str:
        """``"ellipse"`` or ``"ellipsoid"``."""
        return "ellipse" if self.ndim == 2 else "ellipsoid"

    @property
    def bound_radius(self) -> float:  # type: ignore[override]
        """The largest semi-axis."""
        return float(self.axes.max())

    @property
    def rho(self) -> float:
        """The smallest radius of curvature, ``min(axes)^2 / max(axes)``."""
        return float(self.axes.min() ** 2 / self.axes.max())

    def _foot_local(self, q: FloatArray) -> FloatArray:
        """Closest boundary points (local frame) of local points ``q``."""
        order = self._order
        e = self.axes[order]
        y = np.abs(q[:, order])
        # coordinates within rounding of an axis plane take the closed-form branches: the
        # general iteration divides by them
        y = np.where(y <= 1e-13 * e, 0.0, y)
        foot = _ellipse_foot(e, y) if self.ndim == 2 else _ellipsoid_foot(e, y)
        out = np.empty_like(q)
        out[:, order] = foot
        return np.asarray(np.where(q < 0, -out, out))

    def distance_normal(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Signed distance to the closest boundary point and the surface normal there.

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        tuple
            ``(P,)`` signed distances and ``(P, n)`` unit normals.
        """
        q = (_rows(x, self.ndim) - self.center) @ self.rotation
        foot = self._foot_local(q)
        diff = q - foot
        dist = np.sqrt(_dot(diff, diff))
        inside = _dot(q / self.axes, q / self.axes) < 1.0
        n_local = _unit(foot / self.axes**2, np.eye(self.ndim)[int(self._order[-1])])
        return np.where(inside, -dist, dist), np.asarray(n_local @ self.rotation.T)

    def hessian(self, x: FloatArray) -> FloatArray:
        """``S (I + d S)^{-1}`` with ``S`` the shape operator at the closest point.

        For a ball ``S = (I - n n^T)/R`` and this is ``(I - n n^T)/(R + d)``. Zero where
        ``I + d S`` is singular (on the inner medial axis, where ``d`` is not smooth).

        Parameters
        ----------
        x
            ``(P, n)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P, n, n)`` Hessians.
        """
        xx = _rows(x, self.ndim)
        q = (xx - self.center) @ self.rotation
        foot = self._foot_local(q)
        d, _ = self.distance_normal(xx)
        grad = foot / self.axes**2
        gnorm = np.sqrt(_dot(grad, grad))
        n = grad / np.where(gnorm > 0, gnorm, 1.0)[:, None]
        k = self.ndim
        proj = np.eye(k) - n[:, :, None] * n[:, None, :]
        hg = np.diag(1.0 / self.axes**2)
        shape_op = proj @ hg @ proj / np.where(gnorm > 0, gnorm, 1.0)[:, None, None]
        mat = np.eye(k) + d[:, None, None] * shape_op
        det = np.linalg.det(mat)
        ok = det > 1e-12
        inv = np.linalg.inv(np.where(ok[:, None, None], mat, np.eye(k)))
        h_local = np.where(ok[:, None, None], shape_op @ inv, 0.0)
        h_local = 0.5 * (h_local + np.swapaxes(h_local, 1, 2))
        rot = self.rotation
        return np.asarray(np.einsum("ij,pjk,lk->pil", rot, h_local, rot))


# ---------------------------------------------------------------------------- polygons
def _orient(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Twice the signed area of the triangles ``(a, b, c)`` (positive: counter-clockwise)."""
    return np.asarray(
        (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
        - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    )


def _segments_touch(
    p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray, eps: float
) -> BoolArray:
    """Whether segments ``p1 p2`` and ``q1 q2`` intersect or touch (broadcast)."""
    d1 = _orient(q1, q2, p1)
    d2 = _orient(q1, q2, p2)
    d3 = _orient(p1, p2, q1)
    d4 = _orient(p1, p2, q2)
    proper = (((d1 > eps) & (d2 < -eps)) | ((d1 < -eps) & (d2 > eps))) & (
        ((d3 > eps) & (d4 < -eps)) | ((d3 < -eps) & (d4 > eps))
    )

    def on(a: FloatArray, b: FloatArray, c: FloatArray, dd: FloatArray) -> BoolArray:
        lo = np.minimum(a, b) - eps
        hi = np.maximum(a, b) + eps
        return np.asarray((np.abs(dd) <= eps) & np.all((c >= lo) & (c <= hi), axis=-1))

    return np.asarray(
        proper | on(q1, q2, p1, d1) | on(q1, q2, p2, d2) | on(p1, p2, q1, d3) | on(p1, p2, q2, d4)
    )


def _segment_foot(
    x: FloatArray, a: FloatArray, ab: FloatArray, ab2: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Closest points of segments ``a + t ab`` to ``x`` (broadcast) and their ``t``."""
    t = np.clip(_dot(x - a, ab) / ab2, 0.0, 1.0)
    return a + t[..., None] * ab, t


@dataclass(frozen=True, eq=False)
class Polygon(_Base):
    """A simple polygon (convex or not), vertices in either orientation (2-D).

    Parameters
    ----------
    vertices
        ``(V, 2)`` vertices in order around the boundary, ``V >= 3``; the last is joined to the
        first. Self-intersecting or degenerate lists are refused with :class:`ShapeError`.
    """

    vertices: FloatArray
    convex: bool = field(default=False, init=False)
    _a: FloatArray = field(init=False, repr=False)
    _ab: FloatArray = field(init=False, repr=False)
    _ab2: FloatArray = field(init=False, repr=False)
    _normals: FloatArray = field(init=False, repr=False)
    _center: FloatArray = field(init=False, repr=False)
    _bound: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v = validate_polygon(self.vertices)
        object.__setattr__(self, "vertices", v)
        a = v
        ab = np.roll(v, -1, axis=0) - v
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_ab", ab)
        object.__setattr__(self, "_ab2", _dot(ab, ab))
        length = np.sqrt(_dot(ab, ab))
        # counter-clockwise: the outward normal of edge (dx, dy) is (dy, -dx)
        object.__setattr__(
            self, "_normals", np.stack([ab[:, 1], -ab[:, 0]], axis=1) / length[:, None]
        )
        turns = _orient(np.roll(v, 1, axis=0), v, np.roll(v, -1, axis=0))
        object.__setattr__(self, "convex", bool(np.all(turns >= 0)))
        lo, hi = v.min(axis=0), v.max(axis=0)
        c = 0.5 * (lo + hi)
        object.__setattr__(self, "_center", c)
        object.__setattr__(self, "_bound", float(np.sqrt(_dot(v - c, v - c)).max()))

    @property
    def ndim(self) -> int:  # type: ignore[override]
        """2."""
        return 2

    @property
    def kind(self) -> str:
        """``"polygon"``."""
        return "polygon"

    @property
    def center(self) -> FloatArray:
        """The centre of the bounding box (the reference point of motions)."""
        return self._center

    @property
    def bound_radius(self) -> float:  # type: ignore[override]
        """Largest vertex distance from :attr:`center`."""
        return self._bound

    @property
    def rho(self) -> float:
        """0 (corners)."""
        return 0.0

    def _nearest(self, x: FloatArray) -> tuple[FloatArray, FloatArray, IntArray, FloatArray]:
        """Unsigned distance, closest point, its edge index and edge parameter ``t``."""
        foot, t = _segment_foot(x[:, None, :], self._a[None], self._ab[None], self._ab2[None])
        diff = x[:, None, :] - foot
        d2 = _dot(diff, diff)
        e = np.argmin(d2, axis=1)
        rows = np.arange(x.shape[0])
        return np.sqrt(d2[rows, e]), foot[rows, e], e, t[rows, e]

    def inside(self, x: FloatArray) -> BoolArray:
        """Even-odd rule (the same as non-zero winding for a simple polygon).

        Parameters
        ----------
        x
            ``(P, 2)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` booleans.
        """
        xx = _rows(x, 2)
        a, b = self._a, self._a + self._ab
        ay, by = a[None, :, 1], b[None, :, 1]
        py = xx[:, None, 1]
        crosses = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = a[None, :, 0] + (py - ay) * (b[None, :, 0] - a[None, :, 0]) / (by - ay)
        hits = crosses & (xx[:, None, 0] < xint)
        return np.asarray(hits.sum(axis=1) % 2 == 1)

    def distance_normal(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Exact distance to the nearest edge, negative inside; the normal points outward.

        Parameters
        ----------
        x
            ``(P, 2)`` points.

        Returns
        -------
        tuple
            ``(P,)`` signed distances and ``(P, 2)`` unit normals.
        """
        xx = _rows(x, 2)
        dist, foot, e, _ = self._nearest(xx)
        inside = self.inside(xx)
        d = np.where(inside, -dist, dist)
        diff = xx - foot
        sign = np.where(inside, -1.0, 1.0)[:, None]
        n = sign * diff / np.where(dist > 0, dist, 1.0)[:, None]
        n = np.where((dist > 0)[:, None], n, self._normals[e])
        return d, np.asarray(n)

    def hessian(self, x: FloatArray) -> FloatArray:
        """0 where the closest point is inside an edge, ``(I - n n^T)/d`` at a vertex.

        Parameters
        ----------
        x
            ``(P, 2)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P, 2, 2)`` Hessians.
        """
        xx = _rows(x, 2)
        d, n = self.distance_normal(xx)
        _, _, _, t = self._nearest(xx)
        vertex = ((t <= 0.0) | (t >= 1.0)) & (d != 0)
        proj = np.eye(2) - n[:, :, None] * n[:, None, :]
        h = proj / np.where(vertex, d, 1.0)[:, None, None]
        return np.asarray(np.where(vertex[:, None, None], h, 0.0))

    def first_contact(self, x: FloatArray, w: FloatArray, level: float | FloatArray) -> FloatArray:
        """Per edge (the distance to one edge is convex), the smallest first contact.

        Outside the polygon ``d = min_e dist(x, e)``, so before the first contact with the level
        ``level >= 0`` the segment's distance is the smallest edge distance.

        Parameters
        ----------
        x, w
            ``(P, 2)`` segment starts and displacements.
        level
            The level, scalar or ``(P,)``.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` certified prefixes, 1 for a clear segment.
        """
        xx = _rows(x, 2)
        ww = _rows(w, 2)
        lev = np.broadcast_to(np.asarray(level, dtype=float), (xx.shape[0],))
        start = self.distance(xx)
        ok = start >= lev - self._tol()
        out = np.where(ok, 1.0, 0.0)
        go = np.flatnonzero(ok)
        if go.size == 0:
            return out
        xg, wg, lg = xx[go], ww[go], lev[go]
        # only edges within reach of the segment can be touched
        reach = np.sqrt(_dot(wg, wg)) + lg
        foot, _ = _segment_foot(xg[:, None, :], self._a[None], self._ab[None], self._ab2[None])
        diff = xg[:, None, :] - foot
        near = np.sqrt(_dot(diff, diff)) <= reach[:, None] * (1.0 + 1e-9) + self._tol()
        pj, pe = np.nonzero(near)
        if pj.size == 0:
            return out
        a, ab, ab2 = self._a[pe], self._ab[pe], self._ab2[pe]

        def edge(y: FloatArray, rows: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
            f, _ = _segment_foot(y, a[rows], ab[rows], ab2[rows])
            diff = y - f
            dist = np.sqrt(_dot(diff, diff))
            return dist, diff / np.where(dist > 0, dist, 1.0)[:, None]

        s = convex_first_contact(edge, xg[pj], wg[pj], lg[pj], self._tol())
        best = np.ones(go.size)
        np.minimum.at(best, pj, s)
        out[go] = best
        return out


def validate_polygon(vertices: ArrayLike) -> FloatArray:
    """Check a vertex list and return it counter-clockwise, ``(V, 2)``.

    Parameters
    ----------
    vertices
        ``(V, 2)`` vertices in order around the boundary.

    Returns
    -------
    numpy.ndarray
        The vertices, counter-clockwise (a repeated closing vertex dropped).

    Raises
    ------
    ShapeError
        Fewer than 3 vertices, non-finite or repeated consecutive vertices, zero area, or two
        edges that cross or touch (a self-intersecting boundary), naming the edges.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ShapeError(f"polygon vertices must be a list of [x, y] pairs, got shape {v.shape}")
    if v.shape[0] >= 2 and np.array_equal(v[0], v[-1]):
        v = v[:-1]  # a closed list repeats the first vertex; the polygon closes itself
    if v.shape[0] < 3:
        raise ShapeError(f"a polygon needs at least 3 vertices, got {v.shape[0]}")
    if not np.all(np.isfinite(v)):
        raise ShapeError("polygon vertices must be finite")
    nxt = np.roll(v, -1, axis=0)
    edge_len = np.sqrt(_dot(nxt - v, nxt - v))
    scale = float(np.abs(v).max()) + 1.0
    eps = 1e-12 * scale * scale
    dup = np.flatnonzero(edge_len <= 1e-12 * scale)
    if dup.size:
        i = int(dup[0])
        raise ShapeError(
            f"polygon vertices {i} and {(i + 1) % len(v)} coincide at {v[i].tolist()}; "
            "remove the repeated vertex"
        )
    # all on one line: say so (the edges would otherwise be reported as crossing)
    if np.linalg.svd(v - v.mean(axis=0), compute_uv=False)[-1] <= 1e-12 * scale:
        raise ShapeError("the polygon has zero area (its vertices are collinear)")
    m = v.shape[0]
    i_idx, j_idx = np.triu_indices(m, k=1)
    adjacent = (j_idx == i_idx + 1) | ((i_idx == 0) & (j_idx == m - 1))
    pi, pj = i_idx[~adjacent], j_idx[~adjacent]
    bad = _segments_touch(v[pi], nxt[pi], v[pj], nxt[pj], eps)
    # adjacent edges only share their common vertex; folding back on each other overlaps
    prev = np.roll(v, 1, axis=0)
    fold = (np.abs(_orient(prev, v, nxt)) <= eps) & (_dot(v - prev, nxt - v) < 0)
    if bad.any() or fold.any():
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            a, b = int(pi[k]), int(pj[k])
        else:
            b = int(np.flatnonzero(fold)[0])
            a = (b - 1) % m
        raise ShapeError(
            f"the polygon is self-intersecting: edge {a} ({v[a].tolist()} -> "
            f"{nxt[a].tolist()}) meets edge {b} ({v[b].tolist()} -> {nxt[b].tolist()}); "
            "list the vertices in order around the boundary of a simple polygon"
        )
    area2 = float(np.sum(v[:, 0] * nxt[:, 1] - nxt[:, 0] * v[:, 1]))
    if abs(area2) <= eps:
        raise ShapeError("the polygon has zero area (its vertices are collinear)")
    if area2 < 0:
        v = v[::-1].copy()
    return np.ascontiguousarray(v)


def make_shape(kind: str, **params: object) -> Shape:
    """A shape from its scenario keys (``center``, ``radius``, ``axes``, ``size``, ``angle``,
    ``vertices``), e.g. ``make_shape("ellipse", center=[0.5, 0.5], axes=[0.2, 0.1])``.

    Parameters
    ----------
    kind
        One of :data:`SHAPE_KINDS`.
    **params
        Its keys.

    Returns
    -------
    Shape
        The shape.

    Raises
    ------
    ShapeError
        For an unknown kind or invalid parameters.
    """
    angle = float(params.get("angle", 0.0) or 0.0)  # type: ignore[arg-type]
    if kind in ("circle", "sphere"):
        return Ball(np.asarray(params["center"], float), float(params["radius"]))  # type: ignore[arg-type]
    if kind in ("ellipse", "ellipsoid"):
        return Ellipsoid(
            np.asarray(params["center"], float), np.asarray(params["axes"], float), angle
        )
    if kind in ("rectangle", "box"):
        return Box(np.asarray(params["center"], float), np.asarray(params["size"], float), angle)
    if kind == "polygon":
        return Polygon(np.asarray(params["vertices"], float))
    raise ShapeError(f"unknown shape {kind!r}; choose one of {', '.join(SHAPE_KINDS)}")


# ---------------------------------------------------------------------------- sets of shapes
@dataclass(frozen=True, eq=False)
class ShapeObstacle:
    """A shape with a keep-out margin and an influence band, measured from its surface.

    Parameters
    ----------
    shape
        The shape.
    margin
        Keep-out margin ``>= 0``: the safety filters keep ``d >= margin``.
    band
        Width ``> 0`` of the influence band outside the margin.
    """

    shape: Shape
    margin: float = 0.01
    band: float = 0.05

    def __post_init__(self) -> None:
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ShapeError(f"obstacle margin must be >= 0, got {self.margin}")
        if not (np.isfinite(self.band) and self.band > 0):
            raise ShapeError(f"obstacle band must be > 0, got {self.band}")


@dataclass(frozen=True, eq=False)
class ShapeSet:
    """Shaped obstacles, possibly moving rigidly (translated by ``offsets``).

    All queries take ``offsets`` ``(S, n)``: the translation of each shape from its reference
    placement (``None``: at rest where defined).

    Parameters
    ----------
    items
        The obstacles, each with its margin and band.
    ndim
        The dimension of the domain.
    """

    items: tuple[ShapeObstacle, ...]
    ndim: int

    def __post_init__(self) -> None:
        for it in self.items:
            if it.shape.ndim != self.ndim:
                raise ShapeError(
                    f"a {it.shape.kind} of dimension {it.shape.ndim} in a {self.ndim}-D domain"
                )

    @classmethod
    def empty(cls, ndim: int) -> ShapeSet:
        """No shapes.

        Parameters
        ----------
        ndim
            The dimension.

        Returns
        -------
        ShapeSet
            An empty set.
        """
        return cls((), ndim)

    def __len__(self) -> int:
        return len(self.items)

    @property
    def centers(self) -> FloatArray:
        """Reference points ``(S, n)``."""
        if not self.items:
            return np.zeros((0, self.ndim))
        return np.array([it.shape.center for it in self.items], dtype=float)

    @property
    def margins(self) -> FloatArray:
        """``(S,)``."""
        return np.array([it.margin for it in self.items], dtype=float)

    @property
    def bands(self) -> FloatArray:
        """``(S,)``."""
        return np.array([it.band for it in self.items], dtype=float)

    @property
    def rhos(self) -> FloatArray:
        """``(S,)`` curvature offsets."""
        return np.array([it.shape.rho for it in self.items], dtype=float)

    @property
    def bound_radii(self) -> FloatArray:
        """``(S,)`` bounding radii about the centres (``inf`` for maps)."""
        return np.array([it.shape.bound_radius for it in self.items], dtype=float)

    def _offsets(self, offsets: FloatArray | None) -> FloatArray:
        if offsets is None:
            return np.zeros((len(self.items), self.ndim))
        return np.asarray(offsets, dtype=float)

    def near(
        self, x: FloatArray, reach: FloatArray | float, offsets: FloatArray | None = None
    ) -> BoolArray:
        """``(N, S)``: whether a point may be within ``reach`` (beyond the shape) of a shape.

        Parameters
        ----------
        x
            ``(N, n)`` points.
        reach
            ``(S,)`` or scalar distance beyond each shape.
        offsets
            ``(S, n)`` translations (``None``: at rest).

        Returns
        -------
        numpy.ndarray
            ``(N, S)`` booleans (a bounding-sphere test: true may still be far).
        """
        if not self.items:
            return np.zeros((x.shape[0], 0), dtype=bool)
        c = self.centers + self._offsets(offsets)
        r = x[:, None, :] - c[None]
        dist = np.sqrt(_dot(r, r))
        lim = self.bound_radii + np.asarray(reach, dtype=float)
        return np.asarray(dist <= lim * (1.0 + 1e-9) + 1e-12)

    def distance_normal(
        self,
        x: FloatArray,
        offsets: FloatArray | None = None,
        within: FloatArray | float | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``(N, S)`` signed distances and ``(N, S, n)`` normals to every shape.

        Parameters
        ----------
        x
            ``(N, n)`` points.
        offsets
            ``(S, n)`` translations (``None``: at rest).
        within
            If given (``(S,)`` or scalar), only points that may lie within this distance of a
            shape are evaluated; the others get ``inf`` and a zero normal.

        Returns
        -------
        tuple
            The distances and normals.
        """
        off = self._offsets(offsets)
        d = np.full((x.shape[0], len(self.items)), np.inf)
        nrm = np.zeros((x.shape[0], len(self.items), self.ndim))
        near = None if within is None else self.near(x, within, offsets)
        for i, it in enumerate(self.items):
            if near is None:
                d[:, i], nrm[:, i] = it.shape.distance_normal(x - off[i])
                continue
            rows = np.flatnonzero(near[:, i])
            if rows.size:
                d[rows, i], nrm[rows, i] = it.shape.distance_normal(x[rows] - off[i])
        return d, nrm

    def pair_distance_normal(
        self,
        x: FloatArray,
        jj: NDArray[np.intp],
        kk: NDArray[np.intp],
        offsets: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Distances ``(P,)`` and normals ``(P, n)`` of the pairs (point ``jj``, shape ``kk``).

        Parameters
        ----------
        x
            ``(N, n)`` points.
        jj, kk
            ``(P,)`` point and shape index of each pair.
        offsets
            ``(S, n)`` translations (``None``: at rest).

        Returns
        -------
        tuple
            ``(P,)`` distances and ``(P, n)`` normals.
        """
        off = self._offsets(offsets)
        d = np.empty(jj.size)
        nrm = np.empty((jj.size, self.ndim))
        for i in np.unique(kk):
            sel = np.flatnonzero(kk == i)
            d[sel], nrm[sel] = self.items[i].shape.distance_normal(x[jj[sel]] - off[i])
        return d, nrm

    def pair_hessian(
        self,
        x: FloatArray,
        jj: NDArray[np.intp],
        kk: NDArray[np.intp],
        offsets: FloatArray | None = None,
    ) -> FloatArray:
        """Hessians ``(P, n, n)`` of the pairs (point ``jj``, shape ``kk``).

        Parameters
        ----------
        x
            ``(N, n)`` points.
        jj, kk
            ``(P,)`` point and shape index of each pair.
        offsets
            ``(S, n)`` translations (``None``: at rest).

        Returns
        -------
        numpy.ndarray
            ``(P, n, n)`` Hessians.
        """
        off = self._offsets(offsets)
        out = np.empty((jj.size, self.ndim, self.ndim))
        for i in np.unique(kk):
            sel = np.flatnonzero(kk == i)
            out[sel] = self.items[i].shape.hessian(x[jj[sel]] - off[i])
        return out

    def min_gap(
        self, x: FloatArray, offsets: FloatArray | None = None, keepout: bool = False
    ) -> tuple[FloatArray, NDArray[np.intp], FloatArray]:
        """Per point: the smallest ``d`` (or ``d - margin``), which shape, and its normal.

        Parameters
        ----------
        x
            ``(N, n)`` points.
        offsets
            ``(S, n)`` translations (``None``: at rest).
        keepout
            Measure ``d - margin`` instead of ``d``.

        Returns
        -------
        tuple
            ``(N,)`` gaps, ``(N,)`` shape indices and ``(N, n)`` normals of the nearest shape.
        """
        d, nrm = self.distance_normal(x, offsets)
        gap = d - self.margins[None] if keepout else d
        k = np.argmin(gap, axis=1)
        rows = np.arange(x.shape[0])
        return gap[rows, k], k, nrm[rows, k]

    def first_contacts(
        self,
        x: FloatArray,
        w: FloatArray,
        offsets: FloatArray | None = None,
        levels: FloatArray | None = None,
        shifts: FloatArray | None = None,
    ) -> FloatArray:
        """First contact ``(N, S)`` of segments ``x + s w`` with each shape's keep-out surface.

        Parameters
        ----------
        x, w
            ``(N, n)`` segment starts and displacements.
        offsets
            ``(S, n)`` translations of the shapes at the start (``None``: at rest).
        levels
            ``(S,)`` or ``(N, S)`` levels (default the margins).
        shifts
            ``(S, n)`` how far each shape moves along the segment; the segment is then taken in
            the shape's frame, from ``x - offset`` to ``x + w - offset - shift``.

        Returns
        -------
        numpy.ndarray
            1 where a segment stays at or above the level (shapes out of reach are skipped),
            else its certified prefix.
        """
        out = np.ones((x.shape[0], len(self.items)))
        if not self.items or x.shape[0] == 0:
            return out
        lev = self.margins if levels is None else np.asarray(levels, dtype=float)
        lev = np.broadcast_to(lev, out.shape)
        off = self._offsets(offsets)
        for i, it in enumerate(self.items):
            rel = w if shifts is None else w - shifts[i]
            c = it.shape.center + off[i]
            r = x - c
            step = np.sqrt(_dot(rel, rel))
            reach = it.shape.bound_radius + lev[:, i] + step
            sel = np.flatnonzero(np.sqrt(_dot(r, r)) <= reach * (1.0 + 1e-9) + 1e-12)
            if sel.size:
                out[sel, i] = it.shape.first_contact(x[sel] - off[i], rel[sel], lev[sel, i])
        return out

    def first_contact(
        self,
        x: FloatArray,
        w: FloatArray,
        offsets: FloatArray | None = None,
        levels: FloatArray | None = None,
        shifts: FloatArray | None = None,
    ) -> FloatArray:
        """Smallest first contact ``(N,)`` over the shapes (see :meth:`first_contacts`).

        Parameters
        ----------
        x, w
            ``(N, n)`` segment starts and displacements.
        offsets, levels, shifts
            As in :meth:`first_contacts`.

        Returns
        -------
        numpy.ndarray
            1 where every shape's keep-out surface is clear of the whole segment.
        """
        if not self.items:
            return np.ones(x.shape[0])
        return np.asarray(self.first_contacts(x, w, offsets, levels, shifts).min(axis=1))

    def contains(self, x: FloatArray, offsets: FloatArray | None = None) -> BoolArray:
        """Whether each point lies inside any shape.

        Parameters
        ----------
        x
            ``(N, n)`` points.
        offsets
            ``(S, n)`` translations (``None``: at rest).

        Returns
        -------
        numpy.ndarray
            ``(N,)`` booleans.
        """
        off = self._offsets(offsets)
        inside = np.zeros(x.shape[0], dtype=bool)
        for i, it in enumerate(self.items):
            inside |= it.shape.contains(x - off[i])
        return inside

    def select(self, keep: Sequence[bool] | BoolArray) -> ShapeSet:
        """The shapes where ``keep`` is true.

        Parameters
        ----------
        keep
            ``(S,)`` booleans.

        Returns
        -------
        ShapeSet
            The selected shapes, in order.
        """
        return ShapeSet(tuple(it for it, k in zip(self.items, keep) if k), self.ndim)
