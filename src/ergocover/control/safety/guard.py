"""The online controller's guard: measured states it cannot keep safe are never passed silently.

A simulation never produces an unsafe state, but a robot's measurements can: sensor noise puts
an agent inside a keep-out margin or an obstacle, a bump pushes it out of the domain, a tracker
loses an obstacle (NaN centre), an agent is found moving faster than it can brake. Every
controller calls :func:`check_state` before its law:

* inside a keep-out margin but outside the obstacle: the agent is steered out along the outward
  normal at the bound (speed or force) and counted in ``stats.margin_exits``;
* inside an obstacle, outside the domain, or (second order) faster than the speed it can brake
  from, or moving so that full braking would carry it into a static obstacle (circle, shape
  or map wall) or out of the domain (the braking invariant of the measured state,
  :func:`~ergocover.control.safety.braking.braking_path_clear`):
  :class:`~ergocover.core.errors.UnsafeStateError` names the agents and what is wrong, or,
  with ``on_unsafe="recover"``, the agent is pushed out the same way (or left to the braking
  filter) and counted in ``stats.recoveries``;
* a non-finite obstacle centre always raises: no control is safe against an unknown obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ergocover.core._linalg import dot_last
from ergocover.core.errors import UnsafeStateError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ON_UNSAFE = ("raise", "recover")


@dataclass(frozen=True)
class GuardResult:
    """Agents the guard takes over this step.

    Parameters
    ----------
    steer
        ``(N,)`` agents steered out this step (in a margin, or recovered).
    directions
        ``(N, n)`` unit directions for the agents of ``steer`` (zero rows elsewhere).
    in_margin
        ``(N,)`` agents inside a keep-out margin but outside every obstacle and in the domain.
    recovered
        ``(N,)`` agents inside an obstacle or outside the domain, recovered (``recover`` mode).
    outside
        ``(N,)`` agents outside the domain (their way back must not be reflected at a wall).
    """

    steer: BoolArray
    directions: FloatArray
    in_margin: BoolArray
    recovered: BoolArray
    outside: BoolArray


def describe_agents(mask: BoolArray, what: str, limit: int = 8) -> str:
    """``"agent 3 is <what>"`` or ``"agents 0, 2 are <what>"`` (at most ``limit`` listed).

    Parameters
    ----------
    mask
        ``(N,)`` the agents to name.
    what
        What they are, e.g. ``"inside an obstacle"``.
    limit
        How many indices to list before "and K more".

    Returns
    -------
    str
        The phrase, with the right grammatical number.
    """
    idx = np.flatnonzero(mask)
    more = f" and {idx.size - limit} more" if idx.size > limit else ""
    listed = ", ".join(str(i) for i in idx[:limit]) + more
    return f"agent {listed} is {what}" if idx.size == 1 else f"agents {listed} are {what}"


def check_state(
    positions: FloatArray,
    centers: FloatArray,
    radii: FloatArray,
    keepout: FloatArray,
    upper: FloatArray,
    on_unsafe: str = "raise",
) -> GuardResult | None:
    """Classify measured positions and decide who is steered out.

    Parameters
    ----------
    positions
        Measured agent positions ``(N, n)`` (finite).
    centers
        Obstacle centres ``(M, n)`` as observed now.
    radii, keepout
        Obstacle radii and keep-out radii (``radius + margin``) ``(M,)``.
    upper
        Upper corner of the domain ``[0, upper]``.
    on_unsafe
        ``"raise"``: an agent inside an obstacle or outside the domain raises;
        ``"recover"``: it is steered out instead.

    Returns
    -------
    GuardResult or None
        ``None`` in the common case that every agent is clear (one comparison per agent and
        obstacle); otherwise who is steered out, and in which direction.

    Raises
    ------
    UnsafeStateError
        For a non-finite obstacle centre, and (``on_unsafe="raise"``) for agents inside an
        obstacle or outside the domain.
    """
    if centers.size and not np.all(np.isfinite(centers)):
        bad = np.flatnonzero(~np.all(np.isfinite(centers), axis=1))
        raise UnsafeStateError(
            f"obstacle centres {bad.tolist()} are not finite (NaN or inf): no control is safe "
            "against an obstacle whose position is unknown; pass its last known or predicted "
            "centre"
        )
    outside = np.any((positions < 0.0) | (positions > upper), axis=1)
    if centers.shape[0]:
        diff = positions[:, None, :] - centers[None, :, :]
        d2 = dot_last(diff, diff)
        # the same test as the filters' (|q| < R, not |q|^2 < R^2, which can disagree by an
        # ulp): a step the filter let end on a surface is on it, not inside
        dist_c = np.sqrt(d2)
        in_keep = dist_c < keepout
        if not in_keep.any() and not outside.any():
            return None
        inside = np.any(dist_c < radii, axis=1)
    else:
        if not outside.any():
            return None
        diff = np.zeros((positions.shape[0], 0, positions.shape[1]))
        d2 = np.zeros((positions.shape[0], 0))
        in_keep = np.zeros((positions.shape[0], 0), dtype=bool)
        inside = np.zeros(positions.shape[0], dtype=bool)
    unsafe = inside | outside
    if unsafe.any() and on_unsafe != "recover":
        parts = []
        if inside.any():
            parts.append(describe_agents(inside, "inside an obstacle"))
        if outside.any():
            box = " x ".join(f"[0, {float(u):g}]" for u in upper)
            parts.append(describe_agents(outside, f"outside the domain {box}"))
        raise UnsafeStateError(
            "unsafe measured state: "
            + "; ".join(parts)
            + ". The controller cannot keep such an agent safe; check the measurements, or "
            "construct the controller with on_unsafe='recover' to push the agents out and "
            "count it"
        )
    in_margin = np.any(in_keep, axis=1) & ~unsafe
    steer = in_margin | unsafe
    # outward: the sum of the unit normals of the keep-out balls the agent is in, and for an
    # agent outside the domain the way back in
    with np.errstate(invalid="ignore", divide="ignore"):
        dist = np.sqrt(d2)
        normals = np.where((in_keep & (dist > 0))[:, :, None], diff / dist[:, :, None], 0.0)
    direction = normals.sum(axis=1)
    back = np.clip(positions, 0.0, upper) - positions
    direction = np.where(outside[:, None], back, direction)
    norm = np.sqrt(dot_last(direction, direction))
    # an agent exactly at a centre (or at a symmetric point) leaves along the first axis
    fallback = np.zeros_like(direction)
    fallback[:, 0] = 1.0
    direction = np.where(
        (norm > 0)[:, None], direction / np.where(norm > 0, norm, 1.0)[:, None], fallback
    )
    direction[~steer] = 0.0
    return GuardResult(steer, direction, in_margin, unsafe, outside)
