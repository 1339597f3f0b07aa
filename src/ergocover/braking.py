"""Discrete-time safety of force-bounded (second-order) agents: the braking invariant.

A force-bounded agent cannot stop at once, so safety is a property of the *state*. With explicit
Euler in the authors' order (``x <- x + v dt``, then ``v <- v + u dt``), full braking
``u = -min(F_max, |v|/dt) v_hat`` moves the agent along the straight segment from its next
position in the direction ``v_hat``, of length

.. math:: D(v) = dt \\sum_{k \\ge 0} \\max(v - k F_{max} dt, 0)
   = dt\\big((K+1) v - F_{max} dt K (K+1)/2\\big), \\quad K = \\lfloor v / (F_{max} dt) \\rfloor,

which is about :math:`v^2 / (2 F_{max}) + v\\,dt/2`.

**Invariant.** The *braking segment* of the state, from the next position ``x + v dt`` along
``v_hat`` for ``D(|v_next|)``, lies outside every keep-out ball and inside the box.

**Filter.** Each step, the controller's proposal ``v_next = v + u dt`` is kept if its braking
segment is clear; otherwise a half-way blend with braking is tried, and otherwise the agent
brakes. Braking keeps the invariant by construction: its new segment is the rest of the old one.
An agent at rest outside the keep-out balls satisfies the invariant, so by induction no recorded
position ever enters a keep-out ball or leaves the box, whatever the law asks for.

**Speed cap.** The filter also caps the speed at ``v_max`` (projecting ``v_next`` onto the ball,
which never increases ``|u|``). Validation requires ``D(v_max) <= margin + band`` for every
obstacle, so an agent entering an influence band can always stop inside it: the tracking law
(eq. 30) has the whole band to act, and the filter is a backstop rather than the mechanism.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.domain import Domain

FloatArray = NDArray[np.float64]

# Rounding allowance when a braking segment runs towards a wall or an obstacle.
_TOL = 1e-12


def braking_distance(speed: ArrayLike, f_max: float, dt: float) -> FloatArray:
    """Distance covered under full braking by Euler steps, from the next position on."""
    v = np.asarray(speed, dtype=float)
    a = f_max * dt
    k = np.floor(v / a)
    return np.asarray(dt * ((k + 1.0) * v - a * k * (k + 1.0) / 2.0))


def max_safe_speed(distance: float, f_max: float, dt: float) -> float:
    """Largest speed whose :func:`braking_distance` is at most ``distance`` (bisection)."""
    lo, hi = 0.0, max(1.0, np.sqrt(2 * f_max * distance) * 2)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if braking_distance(mid, f_max, dt) <= distance:
            lo = mid
        else:
            hi = mid
    return lo


def segment_safe(
    start: FloatArray,
    velocity: FloatArray,
    f_max: float,
    dt: float,
    domain: Domain,
    centers: FloatArray,
    keepout: FloatArray,
) -> NDArray[np.bool_]:
    """Whether the braking segment from ``start`` with ``velocity`` is clear, ``(N,)``."""
    speed = np.sqrt(np.einsum("ni,ni->n", velocity, velocity))
    dist = braking_distance(speed, f_max, dt)
    vhat = velocity / np.where(speed > 0, speed, 1.0)[:, None]
    end = start + dist[:, None] * vhat
    upper = domain.upper
    low_ok = ((vhat >= 0) & (start >= 0)) | (end >= _TOL)
    high_ok = ((vhat <= 0) & (start <= upper)) | (end <= upper - _TOL)
    ok = np.all(low_ok & high_ok, axis=1)
    if centers.shape[0]:
        q = start[:, None, :] - centers[None, :, :]
        along = np.einsum("nmi,ni->nm", q, vhat)
        s = np.clip(-along, 0.0, dist[:, None])
        closest = q + s[..., None] * vhat[:, None, :]
        d = np.sqrt(np.einsum("nmi,nmi->nm", closest, closest))
        approaching = along < 0
        need = keepout[None, :] + np.where(approaching, _TOL, 0.0)
        ok &= np.all(d >= need, axis=1)
    return ok


@dataclass(frozen=True)
class BrakingResult:
    """Accelerations after the filter, and which agents it overrode."""

    controls: FloatArray
    acted: NDArray[np.bool_]
    capped: NDArray[np.bool_]


def braking_filter(
    positions: FloatArray,
    velocities: FloatArray,
    controls: FloatArray,
    f_max: float,
    v_max: float,
    dt: float,
    domain: Domain,
    centers: FloatArray,
    keepout: FloatArray,
) -> BrakingResult:
    """Keep the braking invariant for one Euler step (see the module docstring).

    ``controls`` must already satisfy ``|u| <= f_max``; the result does too.
    """
    start = positions + velocities * dt
    v_next = velocities + controls * dt
    speed = np.sqrt(np.einsum("ni,ni->n", v_next, v_next))
    capped = speed > v_max
    v_next = np.where(
        capped[:, None], v_next * (v_max / np.where(capped, speed, 1.0))[:, None], v_next
    )
    ok = segment_safe(start, v_next, f_max, dt, domain, centers, keepout)
    acted = ~ok
    if np.all(ok):
        return BrakingResult((v_next - velocities) / dt, acted, capped)
    vs = np.sqrt(np.einsum("ni,ni->n", velocities, velocities))
    brake_speed = np.minimum(f_max * dt, vs)
    v_brake = velocities - (brake_speed / np.where(vs > 0, vs, 1.0))[:, None] * velocities
    v_mid = 0.5 * (v_next + v_brake)
    mid_ok = segment_safe(start, v_mid, f_max, dt, domain, centers, keepout)
    chosen = np.where(ok[:, None], v_next, np.where(mid_ok[:, None], v_mid, v_brake))
    return BrakingResult((chosen - velocities) / dt, acted, capped)
