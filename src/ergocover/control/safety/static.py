"""Walls and the discrete-time safety filter for first-order agents.

The blended law of eq. 29 keeps agents out of obstacles in continuous time. In discrete time a
step of length ``u_max dt`` can still cut into an obstacle, and a sum of several fields can point
into one of them. :func:`filter_step` is the minimal correction that rules this out:

1. *Walls*: a velocity component that would carry the agent out of the box is reversed
   (specular reflection). The step length is unchanged.
2. *Trigger*: only if the reflected step would end inside some keep-out radius
   ``radius + margin``, or would cut through one on the way (the closest point of the segment
   is inside), does the filter act (and the agent is counted).
3. *Projection*: the inward normal component with respect to the most-violated obstacle is
   removed. From a point outside a ball, a tangential step never gets closer to its centre.
4. *Line search*: the step is shortened to the first contact of the segment with any keep-out
   ball (closed form, a quadratic per pair), so the whole segment stays outside.
5. *Guard*: if rounding still leaves the end point inside a keep-out ball or outside the box, the
   agent holds its position for this step (its previous position was safe).

The result never exceeds the speed bound and never enters a keep-out radius, so every recorded
clearance is at least the margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ergocover.core._linalg import (
    all_last,
    any_last,
    any_true,
    dot_last,
    expand_last,
    min_last,
    pick,
    select,
    unit_clip,
)
from ergocover.core._tolerances import BOUND_SHRINK, GRAZE_TOL, PREFILTER_SLACK, TINY_NORM
from ergocover.core.domain import Domain

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FilterResult:
    """Velocities after the filter and which agents it changed.

    Parameters
    ----------
    velocities
        Safe velocities ``(N, n)``.
    acted
        ``(N,)``: the step ended in or cut through a keep-out ball, so it was projected and
        shortened (steps 3-4).
    held
        ``(N,)``: the guard (step 5) set the velocity to zero.
    """

    velocities: FloatArray
    acted: NDArray[np.bool_]
    held: NDArray[np.bool_]


# ---------------------------------------------------------------- primitives (both backends)
# Row layout: points in rows (..., n), obstacles along the axis before the components. Numpy
# passes a batch of agents, (B, n) and (B, M, n); the compiled backend (ergocover.control._kernels)
# compiles the same functions and passes one agent, (n,) and (M, n). Keep them to the numpy
# subset numba compiles (plus the helpers of ergocover.core._linalg).


def outside_walls(points: FloatArray, upper: FloatArray) -> NDArray[np.bool_]:
    """Per component: whether ``points`` lies below 0 or above ``upper`` (the box check).

    Parameters
    ----------
    points
        Points, shape ``(..., n)``.
    upper
        Upper corner of the box, ``(n,)``.

    Returns
    -------
    numpy.ndarray
        Boolean, the shape of ``points``.
    """
    return (points < 0.0) | (points > upper)


def in_box(points: FloatArray, upper: FloatArray) -> NDArray[np.bool_]:
    """Per point: whether every component lies in ``[0, upper]`` (the box check).

    Parameters
    ----------
    points
        Points, shape ``(..., n)``.
    upper
        Upper corner of the box, ``(n,)``.

    Returns
    -------
    numpy.ndarray
        Boolean, shape ``(...,)``.
    """
    return all_last((points >= 0.0) & (points <= upper))


def reflect(
    positions: FloatArray, velocities: FloatArray, dt: float, upper: FloatArray
) -> FloatArray:
    """Reverse each velocity component that would leave the box ``[0, upper]`` within ``dt``.

    Parameters
    ----------
    positions, velocities
        Shape ``(..., n)``.
    dt
        Step.
    upper
        Upper corner of the box, ``(n,)``.

    Returns
    -------
    numpy.ndarray
        The reflected velocities, the shape of ``velocities``.
    """
    return select(outside_walls(positions + velocities * dt, upper), -velocities, velocities)


def clip_to_bound(controls: FloatArray, bound: float) -> FloatArray:
    """Scale rows of ``controls`` so that ``|u_j| <= bound`` holds in floating point (eq. 24).

    Unit directions times ``bound`` can exceed it by an ulp; the factor ``1 - 4 eps`` keeps every
    norm, however it is rounded, at or below the bound.

    Parameters
    ----------
    controls
        Rows ``u_j``, shape ``(..., n)``.
    bound
        ``u_max`` (or ``F_max``).

    Returns
    -------
    numpy.ndarray
        The scaled controls, the shape of ``controls`` (every row times ``1 - 4 eps``, also
        those already within the bound).
    """
    norm = np.sqrt(dot_last(controls, controls))
    # bound / max(norm, bound) is bound / norm above the bound and exactly 1 at or below it
    scale = bound / np.maximum(norm, bound)
    scale = scale * BOUND_SHRINK
    return controls * expand_last(scale)


def first_contact(q: FloatArray, w: FloatArray, rho: FloatArray) -> FloatArray:
    """Largest ``s`` in [0, 1] with ``|q + s' w| >= rho`` for all ``s' <= s``.

    Parameters
    ----------
    q
        Positions relative to the ball centres, ``(..., M, n)``.
    w
        Steps, broadcastable to ``q``.
    rho
        Ball radii ``(M,)``.

    Returns
    -------
    numpy.ndarray
        ``s`` per (point, ball), ``(..., M)``; 1 where the step never enters the ball.
    """
    a = dot_last(w, w)
    b = 2.0 * dot_last(q, w)
    c = np.maximum(dot_last(q, q) - rho**2, 0.0)
    disc = b * b - 4.0 * a * c
    hit = (b < 0.0) & (disc >= 0.0)
    denom = select(hit, -b + np.sqrt(np.maximum(disc, 0.0)), 1.0)
    s = select(hit, 2.0 * c / denom, 1.0)
    return unit_clip(s)


def filter_near(
    x: FloatArray,
    v: FloatArray,
    dt: float,
    upper: FloatArray,
    centers: FloatArray,
    keepout: FloatArray,
) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
    """Steps 2-5 of the filter for agents near some ball; ``v`` is already reflected at the walls.

    Parameters
    ----------
    x, v
        Positions and velocities, ``(B, n)``.
    dt
        The step.
    upper
        Upper corner of the box ``(n,)``.
    centers, keepout
        ``(M, n)`` and ``(M,)``.

    Returns
    -------
    tuple
        The filtered velocities ``(B, n)`` and the masks ``acted`` and ``held``, ``(B,)``.
    """
    q = x[..., None, :] - centers
    w = v * dt
    qn = (x + w)[..., None, :] - centers
    depth_end = keepout - np.sqrt(dot_last(qn, qn))
    # closest point of the segment x + s w, s in [0, 1], to each centre
    ww = dot_last(w, w)
    qw = dot_last(q, w[..., None, :])
    s_star = unit_clip(-qw / expand_last(select(ww > 0, ww, 1.0)))
    closest = q + expand_last(s_star) * w[..., None, :]
    depth_seg = keepout - np.sqrt(dot_last(closest, closest))
    end_in = any_last(depth_end > 0.0)
    acted = end_in | any_last(depth_seg > GRAZE_TOL * keepout)
    if not any_true(acted):
        held = ~in_box(x + w, upper)
        return select(expand_last(held), 0.0, v), acted, held
    depth = select(expand_last(end_in), depth_end, depth_seg)
    normal = pick(q, np.argmax(depth, axis=-1))
    normal = normal / expand_last(np.maximum(np.sqrt(dot_last(normal, normal)), TINY_NORM))
    proj = v - expand_last(np.minimum(dot_last(v, normal), 0.0)) * normal
    v = reflect(x, select(expand_last(acted), proj, v), dt, upper)
    s = min_last(first_contact(q, (v * dt)[..., None, :], keepout))
    v = select(expand_last(acted), v * expand_last(s), v)
    nxt = x + v * dt
    qn = nxt[..., None, :] - centers
    inside = any_last(np.sqrt(dot_last(qn, qn)) < keepout)
    held = inside | ~in_box(nxt, upper)
    return select(expand_last(held), 0.0, v), acted, held


# ---------------------------------------------------------------- numpy API


def reflect_walls(
    positions: FloatArray, velocities: FloatArray, dt: float, domain: Domain
) -> FloatArray:
    """Reverse each velocity component that would leave the box within the step ``dt``.

    Parameters
    ----------
    positions, velocities
        Shape ``(N, n)``.
    dt
        Step.
    domain
        The box.

    Returns
    -------
    numpy.ndarray
        The reflected velocities ``(N, n)``.
    """
    return reflect(positions, velocities, dt, domain.upper)


def reach_squared(keepout: FloatArray, max_step: float) -> FloatArray:
    """``((keepout + max_step) * slack)^2`` per obstacle, for :func:`filter_velocities`.

    An agent whose squared centre distance is at least this for every obstacle cannot touch
    any keep-out ball with a step no longer than ``max_step``.

    Parameters
    ----------
    keepout
        Keep-out radii ``(M,)``.
    max_step
        Upper bound of the step length ``|v| dt``.

    Returns
    -------
    numpy.ndarray
        Shape ``(M,)``.
    """
    return np.asarray(((np.asarray(keepout, dtype=float) + max_step) * PREFILTER_SLACK) ** 2)


def filter_step(
    positions: FloatArray,
    velocities: FloatArray,
    dt: float,
    domain: Domain,
    centers: FloatArray,
    keepout: FloatArray,
) -> FilterResult:
    """Make one Euler step ``x + v dt`` safe for static keep-out balls and the box walls.

    Parameters
    ----------
    positions
        ``(N, n)``, every one outside all keep-out balls and inside the box.
    velocities
        ``(N, n)`` proposed velocities.
    dt
        The step.
    domain
        The box.
    centers, keepout
        ``(M, n)`` and ``(M,)``.

    Returns
    -------
    FilterResult
        The safe velocities (norm never larger than the proposal), the agents the filter
        acted on (steps 3-4), and the agents held in place by the guard (step 5).
    """
    return filter_velocities(positions, velocities, dt, domain.upper, centers, keepout)


def filter_velocities(
    positions: FloatArray,
    velocities: FloatArray,
    dt: float,
    upper: FloatArray,
    centers: FloatArray,
    keepout: FloatArray,
    center_sq: FloatArray | None = None,
    reach_sq: FloatArray | None = None,
) -> FilterResult:
    """:func:`filter_step` with the box given by its upper corner, and optional shortcuts.

    Only agents within reach of a keep-out ball go through the projection and the line search
    (steps 2-5, :func:`filter_near`); every agent is computed independently of the others.

    Parameters
    ----------
    positions, velocities
        ``(N, n)``, as for :func:`filter_step`.
    dt
        The step.
    upper
        Upper corner of the box ``(n,)``.
    centers, keepout
        ``(M, n)`` and ``(M,)``.
    center_sq
        ``(N, M)`` squared distances ``|x_j - c_i|^2`` if the caller has them already.
    reach_sq
        ``(M,)`` from :func:`reach_squared` for an upper bound of the step length ``|v| dt``;
        by default it is computed per agent from ``velocities``.

    Returns
    -------
    FilterResult
        As for :func:`filter_step`.
    """
    x = positions
    n_agents = x.shape[0]
    out = outside_walls(x + velocities * dt, upper)
    any_out = any_true(out)
    v = np.where(out, -velocities, velocities) if any_out else velocities
    acted = np.zeros(n_agents, dtype=bool)
    held = np.zeros(n_agents, dtype=bool)
    if centers.shape[0]:
        if center_sq is None:
            d = x[:, None, :] - centers[None, :, :]
            center_sq = dot_last(d, d)
        if reach_sq is None:
            step = np.sqrt(dot_last(v, v)) * dt
            reach_sq = ((keepout[None, :] + step[:, None]) * PREFILTER_SLACK) ** 2
        within = center_sq < reach_sq
        if any_true(within):
            idx = np.flatnonzero(any_last(within))
            v_c, acted_c, held_c = filter_near(x[idx], v[idx], dt, upper, centers, keepout)
            v = v.copy()
            v[idx] = v_c
            acted[idx] = acted_c
            held[idx] = held_c
    if any_out:
        # after the reflection an end point can only leave the box in corner cases; agents
        # held by filter_near already have v = 0
        box_out = ~in_box(x + v * dt, upper)
        if any_true(box_out):
            held |= box_out
            v = np.where(held[:, None], 0.0, v)
    return FilterResult(np.asarray(v), acted, held)
