"""Discrete-time safety against obstacles of any shape (and occupancy maps), both orders.

The circle filters (:mod:`~ergocover.control.safety.static`, ``moving``, ``braking``) are exact
for balls. For other shapes, every check here runs along the step's *segment*, with
:meth:`~ergocover.geometry.shapes.ShapeSet.first_contact` (exact contact of the segment with
the keep-out surface ``d = margin``: Newton and sphere tracing on the convex distance, per edge
for polygons, piecewise quadratics for maps), never only at the end point.

**First order** (:func:`shape_filter`, after the circle filter). A proposal whose segment
clears every keep-out surface is kept. Otherwise the candidates are

1. the proposal with its inward normal part removed (relative to the shape's motion) for the
   shape it would touch first, shortened to its first contact with any keep-out surface
   (shapes and circles): for a convex shape a tangential step never gets closer, so this is the
   slide along the surface;
2. a fixed fan of full-length directions (16 in 2-D, 26 in 3-D), each admissible only if its
   whole segment is clear: at a concave corner, where the slide is blocked by the next face, the
   fan holds the direction along that face, which is how an agent gets out of a corner;
3. standing still.

The admissible candidate with the largest dot product with the proposal is applied; standing
still loses ties to a direction square to the proposal (the way along the next face). Moving
shapes are checked in their own frame (the relative segment from ``x - c(t)`` to
``x + w - c(t + dt)``), moving circles at their next centres, as the moving circle filter does.
An agent for which no candidate is admissible is held (and counted as cornered).

**Second order** (:func:`braking_clear`): the braking segment of the braking invariant is
checked against every keep-out surface; braking keeps it, so by induction no recorded or
unrecorded position has ``d < margin`` (moving shapes grow the margin by the distance they can
cover until the agent is at rest, as circles do).

**Guard** (:func:`check_shapes`): a measured agent inside a shape raises
:class:`~ergocover.core.errors.UnsafeStateError` (or is recovered); one inside a margin is
steered out along the outward normal.

Every check accepts ``d`` down to ``margin - 1e-12 (1 + size)`` (a slide exactly on the keep-out
surface must not be stopped by rounding), so the recorded clearance is the margin to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ergocover.control.safety.moving import boundary_following, escape_directions
from ergocover.core._linalg import dot_last
from ergocover.core.errors import UnsafeStateError
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# The guard tolerates this much (relative) below a margin before steering an agent out.
_MARGIN_TOL = 1e-9


@dataclass(frozen=True)
class ShapeFilterResult:
    """Velocities after :func:`shape_filter` and what it did.

    Parameters
    ----------
    velocities
        ``(N, n)`` safe velocities.
    acted
        ``(N,)`` agents whose proposal touched a keep-out surface.
    held
        ``(N,)`` agents that stand still this step.
    cornered
        ``(N,)`` agents for which no candidate was admissible.
    """

    velocities: FloatArray
    acted: BoolArray
    held: BoolArray
    cornered: BoolArray


def ball_contact(
    x: FloatArray, w: FloatArray, centers: FloatArray, keepout: FloatArray
) -> FloatArray:
    """First contact ``s in [0, 1]`` of segments ``x + s w`` with keep-out balls, ``(N,)``.

    Parameters
    ----------
    x, w
        ``(N, n)`` starts (outside every ball) and displacements.
    centers, keepout
        ``(M, n)`` centres and ``(M,)`` keep-out radii.

    Returns
    -------
    numpy.ndarray
        The smallest root of ``|x + s w - c| = keepout`` in ``[0, 1]`` over the balls (1 if
        none), a hair early so that the prefix stays outside.
    """
    if centers.shape[0] == 0:
        return np.ones(x.shape[0])
    q = x[:, None, :] - centers[None]
    a = np.einsum("ni,ni->n", w, w)[:, None]
    b = np.einsum("nmi,ni->nm", q, w)
    c = np.maximum(np.einsum("nmi,nmi->nm", q, q) - keepout[None] ** 2, 0.0)
    disc = b * b - a * c
    hit = (b < 0) & (disc >= 0) & (a > 0)
    # a start on (or, by rounding, just inside) a keep-out sphere may leave it, not go deeper
    with np.errstate(divide="ignore", invalid="ignore"):
        # the smaller root c / (-b + sqrt(disc)), stable for grazing segments
        s = np.where(hit, c / np.where(hit, -b + np.sqrt(np.maximum(disc, 0.0)), 1.0), 1.0)
    s = np.where(hit, np.clip(s * (1.0 - 1e-12), 0.0, 1.0), 1.0)
    return np.asarray(s.min(axis=1))


def _circle_ok(
    x: FloatArray,
    w: FloatArray,
    centers: FloatArray | None,
    keepout: FloatArray | None,
    next_centers: FloatArray | None,
) -> FloatArray:
    """Contact fraction against circles: along the segment (static), at the end (moving)."""
    if centers is None or keepout is None or centers.shape[0] == 0:
        return np.ones(x.shape[0])
    if next_centers is None:
        return ball_contact(x, w, centers, keepout)
    end = x + w
    q = end[:, None, :] - next_centers[None]
    clear = np.all(np.einsum("nmi,nmi->nm", q, q) >= keepout[None] ** 2, axis=1)
    return np.where(clear, 1.0, 0.0)


def shape_filter(
    x: FloatArray,
    v: FloatArray,
    dt: float,
    upper: FloatArray,
    shapes: ShapeSet,
    offsets: FloatArray | None = None,
    next_offsets: FloatArray | None = None,
    centers: FloatArray | None = None,
    keepout: FloatArray | None = None,
    next_centers: FloatArray | None = None,
    speed: float | None = None,
    distances: FloatArray | None = None,
) -> ShapeFilterResult:
    """Make the steps ``x + v dt`` clear every shape's keep-out surface (module docstring).

    Parameters
    ----------
    x
        ``(N, n)`` positions, each at ``d >= margin`` from every shape.
    v
        ``(N, n)`` proposed velocities, already safe for the circles and the walls.
    dt
        The step.
    upper
        Upper corner of the domain.
    shapes
        The shaped obstacles.
    offsets, next_offsets
        ``(S, n)`` translations of the shapes now and one step later (``None``: at rest).
    centers, keepout
        Circle centres ``(M, n)`` now and keep-out radii ``(M,)``, which the candidates must
        clear too.
    next_centers
        Circle centres one step later (moving circles; ``None``: static).
    speed
        Length of the fan directions per unit time (default: the largest proposal speed).
    distances
        ``(N, S)`` signed distances of ``x`` already known for every pair within
        ``margin + |w|`` of a shape (``inf`` elsewhere), or ``None`` to compute them.

    Returns
    -------
    ShapeFilterResult
        The safe velocities and what the filter did.
    """
    n_agents, n = x.shape
    none = np.zeros(n_agents, dtype=bool)
    if not len(shapes) or n_agents == 0:
        return ShapeFilterResult(v, none, none, none)
    shifts = None
    if next_offsets is not None:
        now = np.zeros_like(next_offsets) if offsets is None else offsets
        shifts = next_offsets - now
    w = v * dt
    step = float(np.sqrt(np.einsum("ni,ni->n", w, w)).max())
    if shifts is not None:
        step += float(np.sqrt(np.einsum("si,si->s", shifts, shifts)).max(initial=0.0))
    # an agent found inside a margin (measurement noise, a steer-out) may not get any closer
    if distances is None:
        d0, _ = shapes.distance_normal(x, offsets, within=shapes.margins + step)
    else:
        d0 = distances
    margins = shapes.margins[None]
    levels = np.minimum(margins, d0)
    ok = shapes.first_contact(x, w, offsets, levels=levels, shifts=shifts) >= 1.0
    if ok.all():
        return ShapeFilterResult(v, none, none, none)
    idx = np.flatnonzero(~ok)
    xs, vs = x[idx], v[idx]
    lev = levels[idx]
    per = shapes.first_contacts(x[idx], w[idx], offsets, levels=lev, shifts=shifts)
    worst = np.argmin(per, axis=1)
    _, normals = shapes.distance_normal(xs, offsets)
    nrm = normals[np.arange(idx.size), worst]
    shift_w = np.zeros_like(xs) if shifts is None else shifts[worst]
    rel = vs * dt - shift_w
    rel = rel - np.minimum(np.einsum("bi,bi->b", rel, nrm), 0.0)[:, None] * nrm
    proj = (rel + shift_w) / dt
    top = float(np.sqrt(np.einsum("ni,ni->n", v, v)).max()) if speed is None else float(speed)
    pn = np.linalg.norm(proj, axis=1)
    proj *= np.minimum(1.0, top / np.maximum(pn, 1e-300))[:, None]
    fan = escape_directions(n) * (top * (1.0 - 1e-12))
    moving = next_offsets is not None or next_centers is not None

    def contact(rows: NDArray[np.intp], cands: FloatArray) -> FloatArray:
        """Contact fractions ``(B, K)`` of candidate velocities ``(B, K, n)`` of agents rows."""
        k = cands.shape[1]
        starts = np.repeat(xs[rows], k, axis=0)
        flat = cands.reshape(-1, n) * dt
        s_shape = shapes.first_contact(
            starts, flat, offsets, levels=np.repeat(lev[rows], k, axis=0), shifts=shifts
        )
        s_circle = _circle_ok(starts, flat, centers, keepout, next_centers)
        return np.minimum(s_shape, s_circle).reshape(rows.size, k)

    def reflect(rows: NDArray[np.intp], cands: FloatArray) -> FloatArray:
        # walls reflect, as for every first-order step
        ends = xs[rows][:, None, :] + cands * dt
        return np.where((ends < 0.0) | (ends > upper), -cands, cands)

    def in_box(rows: NDArray[np.intp], cands: FloatArray) -> BoolArray:
        end = xs[rows][:, None, :] + cands * dt
        return np.asarray(np.all((end >= 0.0) & (end <= upper), axis=2))

    everyone = np.arange(idx.size)
    slide = reflect(everyone, proj[:, None, :])
    s_slide = contact(everyone, slide)
    slide = slide * s_slide[:, :, None]  # shortened to its first contact
    chosen = slide[:, 0].copy()
    # the full slide (a convex surface) needs nothing else; a blocked one tries the fan
    blocked = np.flatnonzero(~((s_slide[:, 0] >= 1.0) & in_box(everyone, slide)[:, 0]))
    cornered_b = np.zeros(idx.size, dtype=bool)
    if blocked.size:
        cands = np.concatenate(
            [
                slide[blocked],
                reflect(blocked, np.broadcast_to(fan, (blocked.size, *fan.shape))),
                np.zeros((blocked.size, 1, n)),
            ],
            axis=1,
        )
        k = cands.shape[1]
        s_c = contact(blocked, cands[:, 1:])
        # the slide is shortened already; the fan and standing still must be clear
        admissible = np.ones((blocked.size, k), dtype=bool)
        admissible[:, 0] = s_slide[blocked, 0] > 0.0
        admissible[:, 1:] = s_c >= 1.0
        admissible &= in_box(blocked, cands)
        if not moving:
            admissible[:, -1] = True  # standing still is safe among static obstacles
        score = np.einsum("bki,bi->bk", cands, vs[blocked])
        # standing still only where no motion along the obstacle is admissible: a direction
        # square to the proposal (along the next face at a concave corner) beats it
        score[:, -1] = -1e-9 * np.einsum("bi,bi->b", vs[blocked], vs[blocked])
        score = np.where(admissible, score, -np.inf)
        best = np.argmax(score, axis=1)
        lost = ~admissible.any(axis=1)
        best = np.where(lost, k - 1, best)
        chosen[blocked] = cands[np.arange(blocked.size), best]
        cornered_b[blocked] = lost
    out = v.copy()
    out[idx] = chosen
    acted = none.copy()
    acted[idx] = True
    held = none.copy()
    held[idx] = ~np.any(chosen != 0.0, axis=1)
    cornered = none.copy()
    cornered[idx] = cornered_b
    return ShapeFilterResult(out, acted, held, cornered)


def boundary_tangent(
    x: FloatArray, shapes: ShapeSet, offsets: FloatArray | None, speed: float
) -> tuple[FloatArray, FloatArray]:
    """The escape direction along the nearest keep-out surface, counter-clockwise.

    As :func:`~ergocover.control.safety.moving.boundary_following` does for circles: the
    outward normal turned by +90 degrees in 2-D, ``e_z x n`` in 3-D (``e_x x n`` where that
    vanishes).

    Parameters
    ----------
    x
        ``(N, n)`` positions.
    shapes
        The shaped obstacles.
    offsets
        ``(S, n)`` translations (``None``: at rest).
    speed
        Length of the returned velocities.

    Returns
    -------
    tuple
        ``(N, n)`` velocities and ``(N,)`` the gap ``d - margin`` to the nearest surface.
    """
    gap, _, nrm = shapes.min_gap(x, offsets, keepout=True)
    if x.shape[1] == 2:
        t = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
    else:
        t = np.cross(np.array([0.0, 0.0, 1.0]), nrm)
        flat = np.linalg.norm(t, axis=1) < 1e-12
        t[flat] = np.cross(np.array([1.0, 0.0, 0.0]), nrm[flat])
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    return np.asarray(speed * t / np.maximum(norm, 1e-300)), gap


def escape_tangent(
    x: FloatArray,
    centers: FloatArray,
    keepout: FloatArray,
    shapes: ShapeSet | None,
    offsets: FloatArray | None,
    speed: float,
) -> FloatArray:
    """The stuck escape: follow the nearest keep-out surface, circle or shape.

    :func:`~ergocover.control.safety.moving.boundary_following` of the nearest ball, or
    :func:`boundary_tangent` of the nearest shape where a shape's keep-out surface is nearer.

    Parameters
    ----------
    x
        ``(N, n)`` positions of the escaping agents.
    centers, keepout
        ``(M, n)`` circle centres and ``(M,)`` keep-out radii.
    shapes
        The shaped obstacles (``None``: circles only).
    offsets
        ``(S, n)`` translations of the shapes (``None``: at rest).
    speed
        Length of the returned velocities.

    Returns
    -------
    numpy.ndarray
        ``(N, n)`` velocities of norm ``speed`` (zeros with no obstacle at all).
    """
    prop = boundary_following(x, centers, keepout, speed)
    if shapes is None or not len(shapes):
        return prop
    gap_c = np.full(x.shape[0], np.inf)
    if centers.shape[0]:
        r = x[:, None, :] - centers[None]
        gap_c = (np.sqrt(dot_last(r, r)) - keepout[None]).min(axis=1)
    tangent, gap_s = boundary_tangent(x, shapes, offsets, speed)
    return np.asarray(np.where((gap_s < gap_c)[:, None], tangent, prop))


@dataclass(frozen=True)
class ShapeGuard:
    """Agents in (or inside) a shape's keep-out margin, and the way out.

    Parameters
    ----------
    steer
        ``(N,)`` agents to steer out this step.
    directions
        ``(N, n)`` outward normals (unit) for them.
    in_margin
        ``(N,)`` agents within a margin but outside every shape.
    recovered
        ``(N,)`` agents inside a shape, recovered.
    """

    steer: BoolArray
    directions: FloatArray
    in_margin: BoolArray
    recovered: BoolArray


def check_shapes(
    x: FloatArray,
    shapes: ShapeSet,
    offsets: FloatArray | None,
    on_unsafe: str = "raise",
    near: tuple[FloatArray, FloatArray] | None = None,
) -> ShapeGuard | None:
    """Classify measured positions against the shapes (see the module docstring).

    Parameters
    ----------
    x
        ``(N, n)`` measured positions.
    shapes
        The shaped obstacles.
    offsets
        ``(S, n)`` translations (``None``: at rest).
    on_unsafe
        ``"raise"`` or ``"recover"`` for agents inside a shape.
    near
        ``(N, S)`` distances and normals already computed for every pair within a margin of a
        shape (``inf`` elsewhere), or ``None``.

    Returns
    -------
    ShapeGuard or None
        ``None`` when every agent keeps every margin.

    Raises
    ------
    UnsafeStateError
        An agent inside a shape (``on_unsafe="raise"``), or a non-finite shape translation.
    """
    if not len(shapes) or x.shape[0] == 0:
        return None
    if offsets is not None and not np.all(np.isfinite(offsets)):
        raise UnsafeStateError(
            "shape positions are not finite (NaN or inf): no control is safe against an "
            "obstacle whose position is unknown; pass its last known or predicted position"
        )
    margins = shapes.margins
    if near is None:
        d, nrm = shapes.distance_normal(x, offsets, within=margins)
    else:
        d, nrm = near
    gap = d - margins[None]
    tol = _MARGIN_TOL * (1.0 + margins)
    close = gap < -tol[None]
    if not close.any():
        return None
    inside: BoolArray = np.asarray(np.any(d < 0.0, axis=1))
    if inside.any() and on_unsafe != "recover":
        j = int(np.flatnonzero(inside)[0])
        k = int(np.argmin(d[j]))
        kind = shapes.items[k].shape.kind
        raise UnsafeStateError(
            f"unsafe measured state: {int(inside.sum())} agent(s) inside a shaped obstacle "
            f"(agent {j} is {-d[j, k]:.4g} inside shape {k}, a {kind}); check the "
            "measurements, or use on_unsafe='recover' to push them out"
        )
    worst = np.argmin(gap, axis=1)
    rows = np.arange(x.shape[0])
    steer: BoolArray = np.asarray(close.any(axis=1))
    directions = np.where(steer[:, None], nrm[rows, worst], 0.0)
    return ShapeGuard(steer, np.asarray(directions), steer & ~inside, inside)


def braking_clear(
    start: FloatArray,
    velocity: FloatArray,
    distance: FloatArray,
    shapes: ShapeSet,
    offsets: FloatArray | None = None,
    grow: FloatArray | None = None,
) -> BoolArray:
    """Whether braking segments clear every shape's keep-out surface, ``(N,)``.

    Parameters
    ----------
    start
        ``(N, n)`` where the braking segments start (the next positions).
    velocity
        ``(N, n)`` velocities after the step; the segments run along them.
    distance
        ``(N,)`` braking distances (:func:`~ergocover.control.safety.braking.braking_distance`).
    shapes
        The shaped obstacles.
    offsets
        ``(S, n)`` translations (``None``: at rest).
    grow
        ``(N, S)`` extra margin per agent and shape (moving shapes: the distance they can cover
        until the agent is at rest), or ``None``.

    Returns
    -------
    numpy.ndarray
        True where the whole segment keeps ``d >= margin (+ grow)``.
    """
    if not len(shapes) or start.shape[0] == 0:
        return np.ones(start.shape[0], dtype=bool)
    speed = np.sqrt(np.einsum("ni,ni->n", velocity, velocity))
    vhat = velocity / np.where(speed > 0, speed, 1.0)[:, None]
    w = vhat * distance[:, None]
    levels = None if grow is None else shapes.margins[None] + grow
    return np.asarray(shapes.first_contact(start, w, offsets, levels=levels) >= 1.0)
