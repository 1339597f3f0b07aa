"""Blending the ergodic direction with the obstacle fields (eq. 25 and 29).

.. math:: V_j^* = \\Big(\\prod_i \\alpha_i\\Big) V_j^{opt}
   + \\sum_i (1 - \\alpha_i) \\hat F_j^{o_i},

where :math:`\\hat F` is the unit field of eq. 23 (normalised as in the authors' code) and
:math:`\\alpha_i` a bump of the distance to obstacle :math:`i`. Other agents may be included as
small obstacles (the authors' inter-agent avoidance). All of it is vectorised over agents and
obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ergocover.bumps import BUMP_NAMES, bump
from ergocover.fields import head_on_tangent, unit_field

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AvoidanceOptions:
    """How obstacles (and other agents) are avoided.

    Parameters
    ----------
    bump
        Name of the bump function (see :mod:`ergocover.bumps`).
    inter_agent
        Treat the other agents as small obstacles, as the authors' code does.
    agent_radius, agent_margin, agent_band
        Geometry of those agent-obstacles (the authors use 0.01, 0.01, 0.05).
    safety_filter
        Apply :func:`ergocover.safety.filter_step` so that no step ever enters a keep-out
        radius. Turning it off leaves the bare blended law of the paper.
    """

    bump: str = "linear_b"
    inter_agent: bool = True
    agent_radius: float = 0.01
    agent_margin: float = 0.01
    agent_band: float = 0.05
    safety_filter: bool = True

    def __post_init__(self) -> None:
        if self.bump not in BUMP_NAMES:
            raise ValueError(f"unknown bump {self.bump!r}; choose one of {', '.join(BUMP_NAMES)}")
        for name in ("agent_radius", "agent_margin", "agent_band"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class Blend:
    """The result of :func:`blend`.

    Attributes
    ----------
    direction
        ``V_j^*`` of eq. 29, shape ``(N, n)`` (not normalised).
    alpha
        ``prod_i alpha_i`` per agent, ``(N,)``.
    active
        Whether any field acts on the agent (``alpha < 1``), ``(N,)``.
    """

    direction: FloatArray
    alpha: FloatArray
    active: NDArray[np.bool_]


def blend(
    positions: FloatArray,
    v_opt: FloatArray,
    p: FloatArray,
    centers: FloatArray,
    inner: FloatArray,
    outer: FloatArray,
    bump_name: str = "linear_b",
    exclude_self: bool = False,
) -> Blend:
    """Eq. 29 for every agent against every obstacle.

    Parameters
    ----------
    positions, v_opt, p
        ``(N, n)``: agent positions, ergodic directions ``V^opt`` (eq. 18) and orientations
        ``p = -V^opt``.
    centers, inner, outer
        ``(M, n)``, ``(M,)``, ``(M,)``: obstacle centres, keep-out and influence radii.
    exclude_self
        The last ``N`` obstacles are the agents themselves (inter-agent avoidance); the diagonal
        pairs are ignored.
    """
    r = positions[:, None, :] - centers[None, :, :]
    d = np.sqrt(np.einsum("nmi,nmi->nm", r, r))
    alpha = bump(bump_name, d, inner[None, :], outer[None, :])
    if exclude_self:
        n_agents = positions.shape[0]
        m_static = centers.shape[0] - n_agents
        idx = np.arange(n_agents)
        alpha[idx, m_static + idx] = 1.0
    field = unit_field(r, p)
    alpha_prod = np.prod(alpha, axis=1)
    direction = alpha_prod[:, None] * v_opt + np.einsum("nm,nmi->ni", 1.0 - alpha, field)
    return Blend(direction=direction, alpha=alpha_prod, active=alpha_prod < 1.0)


def fallback_direction(
    positions: FloatArray, p: FloatArray, centers: FloatArray, inner: FloatArray
) -> FloatArray:
    """A deterministic unit direction for agents whose blended ``V^*`` vanishes.

    It is the tangent of the obstacle whose keep-out surface is nearest, oriented so that
    ``p^T t <= 0`` (a descent direction, eq. 26); ``(N, n)``.
    """
    n = positions.shape[1]
    if centers.shape[0] == 0:
        return np.broadcast_to(np.ones(n) / np.sqrt(n), positions.shape).copy()
    r = positions[:, None, :] - centers[None, :, :]
    gap = np.sqrt(np.einsum("nmi,nmi->nm", r, r)) - inner[None, :]
    nearest = np.argmin(gap, axis=1)
    rn = r[np.arange(positions.shape[0]), nearest]
    t = head_on_tangent(rn)
    sign = np.where(np.einsum("ni,ni->n", t, p) > 0, -1.0, 1.0)
    return np.asarray(t * sign[:, None])
