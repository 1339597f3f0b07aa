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
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.control.safety._fan import best_candidate, fan, obstacle_clearance
from ergocover.core._tolerances import BRAKE_TOL, MEASURED_BRAKE_SLACK, TINY_NORM
from ergocover.core.domain import Domain

FloatArray = NDArray[np.float64]


def braking_distance(speed: ArrayLike, f_max: float, dt: float) -> FloatArray:
    """Distance ``D(v)`` covered under full braking by Euler steps, from the next position on.

    Parameters
    ----------
    speed
        Speeds ``|v| >= 0``, any shape.
    f_max
        Maximum acceleration ``F_max`` (eq. 21).
    dt
        Step.

    Returns
    -------
    numpy.ndarray
        ``D(v)`` (module docstring), the shape of ``speed``.
    """
    return np.asarray(braking_length(np.asarray(speed, dtype=float), f_max, dt))


def braking_length(speed: Any, f_max: float, dt: float) -> Any:
    """:func:`braking_distance` on a float or an array, without conversion (both backends).

    The compiled second-order step (:mod:`ergocover.control._kernels.second_order`) compiles
    this function for one agent's speed.

    Parameters
    ----------
    speed
        A speed ``>= 0`` (float) or an array of them.
    f_max
        Maximum acceleration.
    dt
        Step.

    Returns
    -------
    float or numpy.ndarray
        ``D(v)``, like ``speed``.
    """
    a = f_max * dt
    k = np.floor(speed / a)
    return dt * ((k + 1.0) * speed - a * k * (k + 1.0) / 2.0)


def max_safe_speed(distance: float, f_max: float, dt: float, obstacle_speed: float = 0.0) -> float:
    """Largest speed whose :func:`braking_distance` is at most ``distance`` (bisection).

    With ``obstacle_speed`` (an obstacle moving at up to that speed) the distance the obstacle
    can cover until the agent is at rest, ``obstacle_speed (stopping_time + dt)``, counts too,
    as the braking filter grows the keep-out ball by it (:func:`segment_safe`).

    Parameters
    ----------
    distance
        Available stopping distance.
    f_max
        Maximum acceleration.
    dt
        Step.
    obstacle_speed
        Speed bound of the obstacle (0: static).

    Returns
    -------
    float
        The speed (the lower end of the bisection interval, so it is safe); 0 if not even an
        agent at rest has the room.
    """
    lo, hi = 0.0, max(1.0, np.sqrt(2 * f_max * distance) * 2)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        grow = obstacle_speed * (float(stopping_time(mid, f_max, dt)) + dt)
        if braking_distance(mid, f_max, dt) + grow <= distance:
            lo = mid
        else:
            hi = mid
    return lo


def stopping_time(speed: ArrayLike, f_max: float, dt: float) -> FloatArray:
    """Time until an agent braking from ``speed`` is at rest (a multiple of ``dt``).

    Parameters
    ----------
    speed
        Speeds ``|v| >= 0``, any shape.
    f_max
        Maximum acceleration.
    dt
        Step.

    Returns
    -------
    numpy.ndarray
        ``dt (floor(v / (F_max dt)) + 1)``, the shape of ``speed``.
    """
    v = np.asarray(speed, dtype=float)
    return np.asarray(dt * (np.floor(v / (f_max * dt)) + 1.0))


def segment_safe(
    start: FloatArray,
    velocity: FloatArray,
    f_max: float,
    dt: float,
    domain: Domain,
    centers: FloatArray,
    keepout: FloatArray,
    obstacle_speeds: FloatArray | None = None,
    tol: float = BRAKE_TOL,
) -> NDArray[np.bool_]:
    """Whether the braking segment from ``start`` with ``velocity`` is clear, ``(N,)``.

    With ``obstacle_speeds`` (moving obstacles), each keep-out radius grows by the distance
    the obstacle can cover until the agent is at rest (plus one step), so the segment is
    clear of wherever the obstacle can be meanwhile.

    Parameters
    ----------
    start
        Segment starts (the next positions ``x + v dt``), shape ``(N, n)``.
    velocity
        Velocities whose braking segments are tested, ``(N, n)``.
    f_max
        Maximum acceleration.
    dt
        Step.
    domain
        The box the segment must stay in.
    centers, keepout
        Obstacle centres ``(M, n)`` and keep-out radii ``(M,)`` (or ``(N, M)``, per agent).
    obstacle_speeds
        Speed bound of each obstacle ``(M,)``, or ``None`` for static obstacles.
    tol
        Room the end of a segment must keep to a wall, and a segment running towards an
        obstacle to its keep-out ball (negative: the allowance of
        :func:`braking_path_clear`).

    Returns
    -------
    numpy.ndarray
        Boolean ``(N,)``: the segment stays in the box and outside every (grown) keep-out ball.
    """
    speed = np.sqrt(np.einsum("ni,ni->n", velocity, velocity))
    dist = braking_distance(speed, f_max, dt)
    vhat = velocity / np.where(speed > 0, speed, 1.0)[:, None]
    end = start + dist[:, None] * vhat
    upper = domain.upper
    low_ok = ((vhat >= 0) & (start >= 0)) | (end >= tol)
    high_ok = ((vhat <= 0) & (start <= upper)) | (end <= upper - tol)
    ok = np.all(low_ok & high_ok, axis=1)
    if centers.shape[0]:
        q = start[:, None, :] - centers[None, :, :]
        along = np.einsum("nmi,ni->nm", q, vhat)
        s = np.clip(-along, 0.0, dist[:, None])
        closest = q + s[..., None] * vhat[:, None, :]
        d = np.sqrt(np.einsum("nmi,nmi->nm", closest, closest))
        approaching = along < 0
        # one radius per obstacle, or (N, M): one per agent and obstacle
        need = (keepout if keepout.ndim == 2 else keepout[None, :]) + np.where(
            approaching, tol, 0.0
        )
        if obstacle_speeds is not None:
            horizon = stopping_time(speed, f_max, dt) + dt
            need = need + obstacle_speeds[None, :] * horizon[:, None]
        ok &= np.all(d >= need, axis=1)
    return ok


def braking_path_clear(
    positions: FloatArray,
    velocities: FloatArray,
    f_max: float,
    dt: float,
    domain: Domain,
    centers: FloatArray,
    radii: FloatArray,
) -> NDArray[np.bool_]:
    """Whether full braking from a *measured* state stays out of the obstacles and in the box.

    The state ``(x, v)`` moves to ``x + v dt`` whatever the control, and braking from there
    covers the rest of the segment from ``x`` along ``v_hat`` of length ``D(|v|)`` (module
    docstring). A state the filter made satisfies the invariant, so this segment is clear of
    every keep-out ball; a measured state whose segment enters an obstacle itself, or leaves
    the box, cannot be kept safe by braking: the guard of the second-order controller reports
    it. The test allows ``MEASURED_BRAKE_SLACK`` of the domain's longest side for rounding.

    Parameters
    ----------
    positions, velocities
        The measured state ``(N, n)``.
    f_max
        Maximum acceleration.
    dt
        Step.
    domain
        The box.
    centers, radii
        Centres ``(M, n)`` and radii ``(M,)`` of the obstacles (their bodies, not the
        keep-out balls; static obstacles only: a moving one's place at rest is unknown).

    Returns
    -------
    numpy.ndarray
        Boolean ``(N,)``: the braking path stays in the box and outside every obstacle.
    """
    slack = MEASURED_BRAKE_SLACK * float(np.max(domain.upper))
    return segment_safe(
        positions, velocities, f_max, dt, domain, centers, radii - slack, tol=-slack
    )


@dataclass(frozen=True)
class BrakingResult:
    """Accelerations after the filter, and which agents it overrode or could not protect.

    Parameters
    ----------
    controls
        Filtered accelerations ``(N, n)``, ``|u| <= F_max``.
    acted
        ``(N,)``: the proposal's braking segment was not clear, so it was replaced.
    capped
        ``(N,)``: the proposed velocity exceeded ``v_max`` and was scaled onto the ball.
    cornered
        ``(N,)``: among moving obstacles, no candidate (proposal, blend, braking, escape fan)
        was clear.
    """

    controls: FloatArray
    acted: NDArray[np.bool_]
    capped: NDArray[np.bool_]
    cornered: NDArray[np.bool_]


def brake_velocity(velocities: FloatArray, f_max: float, dt: float) -> FloatArray:
    """Velocity after one step of full braking, ``v - min(F_max dt, |v|) v_hat``.

    Parameters
    ----------
    velocities
        Current velocities, ``(N, n)``.
    f_max
        Maximum acceleration.
    dt
        Step.

    Returns
    -------
    numpy.ndarray
        The braked velocities, ``(N, n)`` (zero for agents that can stop within the step).
    """
    vs = np.sqrt(np.einsum("ni,ni->n", velocities, velocities))
    brake_speed = np.minimum(f_max * dt, vs)
    out = np.asarray(velocities - (brake_speed / np.where(vs > 0, vs, 1.0))[:, None] * velocities)
    # a speed whose square underflows (|v| < 1e-154) reads as 0 above and would never stop
    out[vs <= f_max * dt] = 0.0
    return out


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
    obstacle_speeds: FloatArray | None = None,
) -> BrakingResult:
    """Keep the braking invariant for one Euler step (see the module docstring).

    ``controls`` must already satisfy ``|u| <= f_max``; the result does too. With moving
    obstacles (``obstacle_speeds``) the keep-out radii grow as in :func:`segment_safe`; if
    neither the proposal, the blend nor braking is then clear, a fixed fan of full-force
    escape directions is tried, and an agent for which none is clear is reported cornered.

    Parameters
    ----------
    positions, velocities
        Current state ``(N, n)``.
    controls
        Proposed accelerations ``(N, n)`` (e.g. eq. 21 or 30).
    f_max
        Maximum acceleration.
    v_max
        Speed cap applied to the next velocity.
    dt
        Step.
    domain
        The box.
    centers, keepout
        Obstacle centres ``(M, n)`` and keep-out radii ``(M,)``.
    obstacle_speeds
        Speed bound of each obstacle ``(M,)``, or ``None`` for static obstacles.

    Returns
    -------
    BrakingResult
        The accelerations to apply and the per-agent flags.
    """
    start = positions + velocities * dt
    v_next = velocities + controls * dt
    speed = np.sqrt(np.einsum("ni,ni->n", v_next, v_next))
    capped = speed > v_max
    # the scale is 1 where not capped (an infinite cap times a zero component is no NaN)
    scale = np.where(capped, v_max / np.where(capped, speed, 1.0), 1.0)
    v_next = np.where(capped[:, None], v_next * scale[:, None], v_next)
    speeds = obstacle_speeds
    ok = segment_safe(start, v_next, f_max, dt, domain, centers, keepout, speeds)
    acted = ~ok
    cornered = np.zeros_like(ok)
    if np.all(ok):
        return BrakingResult((v_next - velocities) / dt, acted, capped, cornered)
    v_brake = brake_velocity(velocities, f_max, dt)
    v_mid = 0.5 * (v_next + v_brake)
    mid_ok = segment_safe(start, v_mid, f_max, dt, domain, centers, keepout, speeds)
    chosen = np.where(ok[:, None], v_next, np.where(mid_ok[:, None], v_mid, v_brake))
    if speeds is not None and np.any(speeds > 0):
        brake_ok = segment_safe(start, v_brake, f_max, dt, domain, centers, keepout, speeds)
        lost = ~(ok | mid_ok | brake_ok)
        if np.any(lost):
            chosen[lost], cornered[lost] = _escape(
                start[lost],
                velocities[lost],
                v_next[lost],
                f_max,
                v_max,
                dt,
                domain,
                centers,
                keepout,
                speeds,
            )
    return BrakingResult((chosen - velocities) / dt, acted, capped, cornered)


def _escape(
    start: FloatArray,
    v: FloatArray,
    v_prop: FloatArray,
    f_max: float,
    v_max: float,
    dt: float,
    domain: Domain,
    centers: FloatArray,
    keepout: FloatArray,
    speeds: FloatArray,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Full-force escape among moving obstacles: the clear fan direction nearest the proposal."""
    cands = v[:, None, :] + fan(v.shape[1], f_max * dt)[None]
    sp = np.linalg.norm(cands, axis=-1, keepdims=True)
    cands = np.where(sp > v_max, cands * (v_max / np.maximum(sp, TINY_NORM)), cands)
    b, k, n = cands.shape
    flat = cands.reshape(-1, n)
    starts = np.repeat(start, k, axis=0)
    ok = segment_safe(starts, flat, f_max, dt, domain, centers, keepout, speeds).reshape(b, k)
    # walls are never given up: a cornered agent keeps the candidate with the most room to the
    # obstacles among those whose braking segment stays in the box (or brakes if there is none)
    walls = segment_safe(starts, flat, f_max, dt, domain, centers[:0], keepout[:0]).reshape(b, k)
    gap = obstacle_clearance(starts + flat * dt, centers, keepout).reshape(b, k)
    chosen, cornered = best_candidate(cands, v_prop, ok, np.where(walls, gap, -np.inf))
    hopeless = np.asarray(cornered & ~walls.any(axis=1))
    chosen = np.where(hopeless[:, None], brake_velocity(v, f_max, dt), chosen)
    return chosen, cornered
