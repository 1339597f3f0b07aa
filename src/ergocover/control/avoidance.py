"""Blending the ergodic direction with the obstacle fields (eq. 25 and 29).

.. math:: V_j^* = \\Big(\\prod_i \\alpha_i\\Big) V_j^{opt}
   + \\sum_i (1 - \\alpha_i) \\hat F_j^{o_i},

where :math:`\\hat F` is the unit field of eq. 23 (normalised as in the authors' code) and
:math:`\\alpha_i` a bump of the distance to obstacle :math:`i`. Other agents may be included as
small obstacles (the authors' inter-agent avoidance). All of it is vectorised over agents and
obstacles.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ergocover.core._linalg import any_true, dot_last, expand_last, pick, select
from ergocover.core._tolerances import PREFILTER_SLACK, VANISH_TOL
from ergocover.geometry.bumps import BUMP_NAMES, bump_from_table, bump_table
from ergocover.geometry.fields import head_on_tangent_components, unit_field_components

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AvoidanceOptions:
    """How obstacles (and other agents) are avoided.

    Parameters
    ----------
    bump
        Name of the bump function (see :mod:`ergocover.geometry.bumps`).
    inter_agent
        Treat the other agents as small obstacles, as the authors' code does.
    agent_radius, agent_margin, agent_band
        Geometry of those agent-obstacles (the authors use 0.01, 0.01, 0.05).
    safety_filter
        Apply :func:`~ergocover.control.safety.static.filter_step` so that no step ever enters a
        keep-out
        radius. Turning it off leaves the bare blended law of the paper.
    """

    bump: str = "linear_b"
    inter_agent: bool = True
    agent_radius: float = 0.01
    agent_margin: float = 0.01
    agent_band: float = 0.05
    safety_filter: bool = True

    @property
    def agent_keepout(self) -> float:
        """``D = agent_radius + agent_margin``: the keep-out distance between agent centres.

        The one place where the sum is formed (the pair filters, the guard, the agents'
        avoidance fields and the engine's check all read it here).
        """
        return self.agent_radius + self.agent_margin

    @property
    def pair_keepout(self) -> float:
        """``D`` when the pair filters keep it (``safety_filter`` and ``inter_agent``), else 0."""
        return self.agent_keepout if self.safety_filter and self.inter_agent else 0.0

    @property
    def checked_keepout(self) -> float:
        """``D`` when agents avoid each other at all (``inter_agent``), else 0.

        What the engine checks and counts (``samples_below_agent_keepout``); without the
        safety filter nothing guarantees it, and the count shows it.
        """
        return self.agent_keepout if self.inter_agent else 0.0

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

    Parameters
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
    bump_name
        The bump ``alpha`` (one of :data:`~ergocover.geometry.bumps.BUMP_NAMES`).
    exclude_self
        The last ``N`` obstacles are the agents themselves (inter-agent avoidance); the diagonal
        pairs are ignored.

    Returns
    -------
    Blend
        ``V^*``, ``prod_i alpha_i`` and the mask of agents some field acts on.

    Notes
    -----
    Only the (agent, obstacle) pairs within the influence radius contribute (``alpha < 1``);
    the others have ``alpha = 1`` exactly and are skipped, which gives the same result.
    """
    r = positions[:, None, :] - centers[None, :, :]
    q = dot_last(r, r)
    near = q < np.asarray(outer, dtype=float)[None, :] ** 2 * PREFILTER_SLACK
    if exclude_self:
        n_agents = positions.shape[0]
        m_static = centers.shape[0] - n_agents
        idx = np.arange(n_agents)
        near[idx, m_static + idx] = False
    jj, kk = np.nonzero(near)
    table = bump_table(inner, outer)
    direction, alpha = blend_pairs(v_opt, p, jj, r[jj, kk], q[jj, kk], table[:, kk], bump_name)
    return Blend(direction=direction, alpha=alpha, active=alpha < 1.0)


# Candidate pairs are selected with a slightly larger radius than the influence radius
# (PREFILTER_SLACK), so that no pair with alpha < 1 is missed through rounding of |r|^2 versus
# |r|; the bump itself then decides (alpha = 1 exactly beyond the influence radius).


def blend_pairs(
    v_opt: FloatArray,
    p: FloatArray,
    jj: NDArray[np.intp],
    r: FloatArray,
    q: FloatArray,
    table: FloatArray,
    bump_name: str,
) -> tuple[FloatArray, FloatArray]:
    """Eq. 29 from a list of (agent, obstacle) pairs; returns ``V^*`` and ``prod alpha``.

    Parameters
    ----------
    v_opt, p
        ``(N, n)``.
    jj
        ``(P,)`` agent index of each pair (any order).
    r, q
        ``(P, n)`` relative positions ``x_j - c`` and ``(P,)`` their squared lengths.
    table
        ``(5, P)`` bump constants of each pair's obstacle (columns of
        :func:`~ergocover.geometry.bumps.bump_table`).
    bump_name
        The bump ``alpha`` (one of :data:`~ergocover.geometry.bumps.BUMP_NAMES`).

    Returns
    -------
    tuple
        ``V^*`` ``(N, n)`` (not normalised) and ``prod_i alpha_i`` ``(N,)``. Pairs not listed
        contribute ``alpha = 1``, i.e. nothing.
    """
    n_agents, n = v_opt.shape
    alpha_prod = np.ones(n_agents)
    if jj.size == 0:
        return alpha_prod[:, None] * v_opt, alpha_prod
    alpha = bump_from_table(bump_name, np.sqrt(q), table)
    np.multiply.at(alpha_prod, jj, alpha)
    w = 1.0 - alpha
    direction = alpha_prod[:, None] * v_opt
    if jj.size < _COMPONENT_PAIRS:
        field = unit_field_components(r.T, p[jj].T)
    else:
        # long pair lists: one contiguous array per axis (1-D takes are fast)
        rc = np.ascontiguousarray(r.T)
        pc = np.empty_like(rc)
        for i in range(n):
            np.take(p[:, i], jj, out=pc[i])
        field = unit_field_components(rc, pc, reciprocal=True)
    for i in range(n):
        direction[:, i] += np.bincount(jj, weights=w * field[i], minlength=n_agents)
    return direction, alpha_prod


# From this many pairs on, the blend copies the pairs into per-axis arrays (contiguous rows are
# faster for long lists; the arithmetic is the same).
_COMPONENT_PAIRS = 256


def agent_pairs(
    positions: FloatArray, radius: float, upper: FloatArray
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray]:
    """All unordered pairs of agents closer than ``radius`` (loosely), by a uniform cell grid.

    The cost is linear in the number of agents plus the number of close pairs: agents are
    sorted by cell, and each agent is compared only with the agents of the neighbouring cells
    that come after it (half of the ``3^n`` stencil), all in whole-array operations.

    Parameters
    ----------
    positions
        Agent positions, shape ``(N, n)``.
    radius
        Pair distance; pairs with ``|r|^2 < radius^2 * PREFILTER_SLACK`` are kept (the slack
        keeps every pair the caller's exact test could accept). No pairs if ``radius <= 0``.
    upper
        Upper corner of the box the agents are in, ``(n,)`` (sizes the cell grid).

    Returns
    -------
    tuple
        ``(a, b, r, q)``: agent indices ``(P,)`` and ``(P,)``, ``r = x_a - x_b`` ``(P, n)`` and
        ``q = |r|^2`` ``(P,)``; each pair once.
    """
    x = positions
    n_agents, n = x.shape
    empty_i = np.zeros(0, dtype=np.intp)
    if n_agents < 2 or not radius > 0:
        return empty_i, empty_i, np.zeros((0, n)), np.zeros(0)
    ext = np.maximum(np.asarray(upper, dtype=float), radius)
    # cells at least `radius` wide, and not many more cells than agents
    cell = max(radius, float(np.prod(ext) / (4.0 * n_agents)) ** (1.0 / n))
    ncell = np.maximum(np.floor(ext / cell).astype(np.intp), 1)
    ci = np.floor(x / cell).astype(np.intp)
    np.clip(ci, 0, ncell - 1, out=ci)
    lin = ci[:, 0]
    for i in range(1, n):
        lin = lin * ncell[i] + ci[:, i]
    order = np.argsort(lin, kind="stable")
    lin_s = lin[order]
    ci_s = ci[order]
    n_last = int(ncell[-1])
    starts = np.searchsorted(lin_s, np.arange(int(np.prod(ncell)) + 1))
    z = ci_s[:, -1]
    z_lo = np.maximum(z - 1, 0)
    z_hi = np.minimum(z + 1, n_last - 1) + 1
    los, his = [], []
    for off in _half_stencil(n - 1):
        nb = ci_s[:, :-1] + np.asarray(off, dtype=np.intp)
        valid = np.all((nb >= 0) & (nb < ncell[:-1]), axis=1)
        nb = np.where(valid[:, None], nb, 0)
        base = nb[:, 0] if n > 1 else np.zeros(n_agents, dtype=np.intp)
        for i in range(1, n - 1):
            base = base * ncell[i] + nb[:, i]
        base = base * n_last
        hi = starts[base + z_hi]
        if not any(off):
            lo = np.arange(1, n_agents + 1)  # after the agent itself, in sorted order
        else:
            lo = starts[base + z_lo]
        his.append(np.where(valid, hi, 0))
        los.append(np.where(valid, lo, 0))
    lo_all = np.concatenate(los)
    cnt = np.maximum(np.concatenate(his) - lo_all, 0)
    total = int(cnt.sum())
    if total == 0:
        return empty_i, empty_i, np.zeros((0, n)), np.zeros(0)
    owner = np.repeat(np.tile(np.arange(n_agents), len(los)), cnt)
    first = np.cumsum(cnt) - cnt
    partner = np.arange(total) - np.repeat(first - lo_all, cnt)
    # gather one coordinate at a time from contiguous columns (fast 1-D takes), in sorted order
    xs = np.ascontiguousarray(x[order].T)  # (n, N), agents in cell order
    comps = [np.take(xs[i], owner) - np.take(xs[i], partner) for i in range(n)]
    q = comps[0] * comps[0]
    for c in comps[1:]:
        q += c * c
    keep = np.flatnonzero(q < radius * radius * PREFILTER_SLACK)
    r = np.empty((keep.size, n))
    for i in range(n):
        np.take(comps[i], keep, out=r[:, i])
    return np.take(order, np.take(owner, keep)), np.take(order, np.take(partner, keep)), r, q[keep]


def _half_stencil(k: int) -> list[tuple[int, ...]]:
    """Offsets in ``{-1, 0, 1}^k`` whose first non-zero entry is positive, and the zero offset."""
    if k == 0:
        return [()]
    out: list[tuple[int, ...]] = [(0,) * k]
    for off in itertools.product((-1, 0, 1), repeat=k):
        nz = [o for o in off if o != 0]
        if nz and nz[0] > 0:
            out.append(off)
    return out


# ---------------------------------------------------------------- primitives (both backends)
# Row layout: points in rows (..., n). Numpy passes all agents, (N, n); the compiled backend
# (ergocover.control._kernels) compiles the same functions and passes one agent, (n,). Keep them
# to the numpy subset numba compiles (plus the helpers of ergocover.core._linalg).


def ergodic_direction(b: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``p_j = B_j/|B_j|`` (eq. 18 gives ``V^opt = -p``), deterministic where ``B_j = 0``.

    Where ``B_j`` vanishes (e.g. perfectly symmetric states) there is no descent information;
    ``p`` is then ``-(1, ..., 1)/sqrt(n)``, so the agent moves along the main diagonal until the
    symmetry breaks.

    Parameters
    ----------
    b
        ``B_j`` of eq. 16, shape ``(N, n)``.

    Returns
    -------
    tuple
        ``p`` ``(N, n)`` and the mask ``(N,)`` of the agents where the default was used.
    """
    norm = np.sqrt(dot_last(b, b))
    zero = ~(norm > 0.0)
    if not any_true(zero):  # the common case: no B_j vanishes
        return b / expand_last(norm), zero
    n = b.shape[-1]
    default = -np.ones(n) / np.sqrt(n)
    p = select(expand_last(zero), default, b / expand_last(select(zero, 1.0, norm)))
    return p, zero


def fallback_direction(
    positions: FloatArray, p: FloatArray, centers: FloatArray, inner: FloatArray
) -> FloatArray:
    """A deterministic unit direction for agents whose blended ``V^*`` vanishes.

    It is the tangent of the obstacle whose keep-out surface is nearest, oriented so that
    ``p^T t <= 0`` (a descent direction, eq. 26); ``(N, n)``.

    Parameters
    ----------
    positions, p
        ``(N, n)``: agent positions and orientations ``p = B/|B|``.
    centers, inner
        ``(M, n)`` and ``(M,)``: obstacle centres and keep-out radii.

    Returns
    -------
    numpy.ndarray
        Unit directions ``(N, n)``; ``(1, ..., 1)/sqrt(n)`` if there is no obstacle.
    """
    if centers.shape[0] == 0:
        return np.ones_like(positions) / np.sqrt(positions.shape[-1])
    r = positions[..., None, :] - centers
    gap = np.sqrt(dot_last(r, r)) - inner
    t = head_on_tangent_components(pick(r, np.argmin(gap, axis=-1)).T).T
    return t * expand_last(select(dot_last(t, p) > 0, -1.0, 1.0))


def unit_direction(
    direction: FloatArray,
    positions: FloatArray,
    p: FloatArray,
    centers: FloatArray,
    inner: FloatArray,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``V^* / |V^*|``, with :func:`fallback_direction` where ``|V^*|`` vanishes.

    Parameters
    ----------
    direction
        The blend ``V^*`` of eq. 29, ``(N, n)``.
    positions, p, centers, inner
        As for :func:`fallback_direction`.

    Returns
    -------
    tuple
        Unit directions ``(N, n)`` and the mask ``(N,)`` of the agents that got the fallback
        (``|V^*| <= VANISH_TOL``).
    """
    norm = np.sqrt(dot_last(direction, direction))
    vanish = norm <= VANISH_TOL
    if not any_true(vanish):
        return direction / expand_last(norm), vanish
    unit = direction / expand_last(select(vanish, 1.0, norm))
    fb = fallback_direction(positions, p, centers, inner)
    return select(expand_last(vanish), fb, unit), vanish
