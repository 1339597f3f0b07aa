"""Walls and the discrete-time safety filter for first-order agents.

The blended law of eq. 29 keeps agents out of obstacles in continuous time. In discrete time a
step of length ``u_max dt`` can still cut into an obstacle, and a sum of several fields can point
into one of them. :func:`filter_step` is the minimal correction that rules this out:

1. *Walls*: a velocity component that would carry the agent out of the box is reversed
   (specular reflection). The step length is unchanged.
2. *Trigger*: only if the reflected step would end inside some keep-out radius
   ``radius + margin`` does the filter act (and the agent is counted).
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

from ergocover.domain import Domain

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FilterResult:
    """Velocities after the filter and which agents it changed."""

    velocities: FloatArray
    acted: NDArray[np.bool_]
    held: NDArray[np.bool_]


def reflect_walls(
    positions: FloatArray, velocities: FloatArray, dt: float, domain: Domain
) -> FloatArray:
    """Reverse each velocity component that would leave the box within the step ``dt``."""
    nxt = positions + velocities * dt
    out = (nxt < 0.0) | (nxt > domain.upper)
    return np.where(out, -velocities, velocities)


def _first_contact(q: FloatArray, w: FloatArray, rho: FloatArray) -> FloatArray:
    """Largest ``s`` in [0, 1] with ``|q + s' w| >= rho`` for all ``s' <= s``; shape (N, M)."""
    a = np.einsum("nmi,nmi->nm", w, w)
    b = 2.0 * np.einsum("nmi,nmi->nm", q, w)
    c = np.maximum(np.einsum("nmi,nmi->nm", q, q) - rho[None, :] ** 2, 0.0)
    disc = b * b - 4.0 * a * c
    hit = (b < 0.0) & (disc >= 0.0)
    denom = np.where(hit, -b + np.sqrt(np.maximum(disc, 0.0)), 1.0)
    s = np.where(hit, 2.0 * c / denom, 1.0)
    return np.clip(s, 0.0, 1.0)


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
    centers, keepout
        ``(M, n)`` and ``(M,)``.

    Returns
    -------
    FilterResult
        The safe velocities (norm never larger than the proposal), the agents the filter
        acted on (steps 3-4), and the agents held in place by the guard (step 5).
    """
    v = reflect_walls(positions, velocities, dt, domain)
    n_agents = positions.shape[0]
    acted = np.zeros(n_agents, dtype=bool)
    held = np.zeros(n_agents, dtype=bool)
    if centers.shape[0] == 0:
        held = ~domain.contains(positions + v * dt)
        return FilterResult(np.where(held[:, None], 0.0, v), acted, held)
    q = positions[:, None, :] - centers[None, :, :]
    nxt = positions + v * dt
    qn = nxt[:, None, :] - centers[None, :, :]
    depth = keepout[None, :] - np.sqrt(np.einsum("nmi,nmi->nm", qn, qn))
    acted = np.any(depth > 0.0, axis=1)
    if not np.any(acted):
        held = ~domain.contains(nxt)
        return FilterResult(np.where(held[:, None], 0.0, v), acted, held)
    worst = np.argmax(depth, axis=1)
    normal = q[np.arange(n_agents), worst]
    normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    vn = np.einsum("ni,ni->n", v, normal)
    proj = v - np.minimum(vn, 0.0)[:, None] * normal
    v = np.where(acted[:, None], proj, v)
    v = reflect_walls(positions, v, dt, domain)
    s = _first_contact(q, (v * dt)[:, None, :], keepout).min(axis=1)
    v = np.where(acted[:, None], v * s[:, None], v)
    nxt = positions + v * dt
    qn = nxt[:, None, :] - centers[None, :, :]
    inside = np.any(np.sqrt(np.einsum("nmi,nmi->nm", qn, qn)) < keepout[None, :], axis=1)
    held = inside | ~domain.contains(nxt)
    v = np.where(held[:, None], 0.0, v)
    return FilterResult(v, acted, held)


def clip_to_bound(controls: FloatArray, bound: float) -> FloatArray:
    """Scale rows of ``controls`` so that ``|u_j| <= bound`` holds in floating point.

    Unit directions times ``bound`` can exceed it by an ulp; the factor ``1 - 4 eps`` keeps every
    norm, however it is rounded, at or below the bound.
    """
    norm = np.sqrt(np.einsum("ni,ni->n", controls, controls))
    scale = np.where(norm > bound, bound / np.where(norm > 0, norm, 1.0), 1.0)
    return np.asarray(controls * (scale * (1.0 - 4.0 * np.finfo(float).eps))[:, None])
