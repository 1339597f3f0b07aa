"""The engine's safety bookkeeping: every step's clearance and agent distances.

:class:`SafetyChecks` holds the methods of :class:`~ergocover.sim.engine.Simulation` that
check the hard safety property at *every* step, recorded or not: the steps of a block are
kept (positions, controls, obstacle centres) and checked at once, vectorised (the clearance
to every obstacle kind and the walls, the closest pair of agents in linear time), and their
minima go into the records and the run's counters; :func:`closest_pair` is the engine's
closest pair. The simulation inherits them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.avoidance import agent_pairs
from ergocover.core._tolerances import PREFILTER_SLACK
from ergocover.geometry.obstacles import clearance as clearance_matrix
from ergocover.sim._state import EngineState

if TYPE_CHECKING:
    pass

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Elements of the largest temporary of the block checks ((steps, agents, obstacles, n) offsets).
_CHECK_ELEMENTS = 2**18


def _compiled_kernel() -> Any:
    """The compiled kernels (:mod:`ergocover.control._kernels`), or ``None`` without numba."""
    global _KERNEL
    if _KERNEL is None:
        from ergocover.control import _kernels

        _KERNEL = False if _kernels.unavailable() else _kernels.load("first_order")
    return _KERNEL or None


_KERNEL: Any = None


def closest_pair(
    points: FloatArray, n_team: int, keep: float, upper: FloatArray, compiled: bool = False
) -> tuple[float, int]:
    """The smallest distance between two points of which one is in the team, by a cell grid.

    Parameters
    ----------
    points
        ``(P, n)``: the team's ``n_team`` agents first, then parked (failed) agents; two
        parked agents are not a pair.
    n_team
        Agents of the team.
    keep
        Keep-out distance (``0``: none).
    upper
        The domain's upper corner (sizes the grid).
    compiled
        Search on the compiled kernel's grid
        (:func:`ergocover.control._kernels.first_order.closest_pair`,
        the same numbers) when numba imports.

    Returns
    -------
    tuple
        The smallest distance, and how many points have a partner closer than ``keep``.

    Notes
    -----
    :func:`~ergocover.control.avoidance.agent_pairs` finds every pair closer than a radius
    ``r`` in ``O(P + pairs)`` time and memory. Starting from ``r = keep`` (or the mean spacing),
    ``r`` doubles until some pair is closer than ``r``: the closest pair is then among those
    found. For teams at a bounded density this is one search; no ``P x P`` array is formed.
    """
    total, n = points.shape
    span = float(np.sqrt(np.sum((points.max(axis=0) - points.min(axis=0)) ** 2)))
    r = keep if keep > 0 else float(np.prod(np.maximum(upper, 1e-12)) / total) ** (1.0 / n)
    r = max(r, 1e-12)
    kernel = _compiled_kernel() if compiled else None
    if kernel is not None:
        # the same search and distances on the compiled grid: the same numbers, faster
        best, below = kernel.closest_pair(
            np.ascontiguousarray(points, dtype=np.float64),
            n_team,
            float(keep),
            r,
            span,
            float(PREFILTER_SLACK),
        )
        return float(best), int(below)
    while True:
        a, b, _, q = agent_pairs(points, r, upper)
        if n_team < total:
            team = (a < n_team) | (b < n_team)
            a, b, q = a[team], b[team], q[team]
        d = np.sqrt(q)
        if np.any(d < r) or r > span:
            break
        r *= 2.0
    if d.size == 0:  # no pair with a team member (fewer than two points)
        return float("inf"), 0
    below = 0
    if keep > 0:
        close = d < keep
        if close.any():
            hit = np.zeros(total, dtype=bool)
            hit[a[close]] = True
            hit[b[close]] = True
            below = int(hit.sum())
    return float(d.min()), below


class SafetyChecks(EngineState):
    """The safety bookkeeping of the simulation (a base class of it)."""

    def _clearance(
        self, x: FloatArray, centers: FloatArray, offsets: FloatArray | None = None
    ) -> float:
        radii = self.problem.obstacles.radii
        out = float("inf")
        if radii.size and x.shape[0]:
            out = float(clearance_matrix(x, centers, radii).min())
        if self._shapes is not None and x.shape[0]:
            d, _ = self._shapes.distance_normal(x, offsets)
            out = min(out, float(d.min()))
        return out

    def _shape_distances(self, x: FloatArray, offsets: FloatArray | None) -> FloatArray:
        """``(T, N)`` smallest signed distance to a shape; ``offsets`` ``(T, S, n)`` or None."""
        shapes = self._shapes
        assert shapes is not None
        n_steps, n_agents, n = x.shape
        flat = x.reshape(-1, n)
        out = np.full(flat.shape[0], np.inf)
        for i, it in enumerate(shapes.items):
            if offsets is None:
                pts = flat
            else:
                pts = (x - offsets[:, None, i, :]).reshape(-1, n)
            out = np.minimum(out, it.shape.distance(pts))
        return out.reshape(n_steps, n_agents)

    def _check_step(
        self,
        x: FloatArray,
        u: FloatArray,
        v: FloatArray | None,
        centers: FloatArray,
        offsets: FloatArray | None = None,
    ) -> tuple[float, float]:
        """Bookkeeping of one step; returns its clearance and its minimum agent distance."""
        self._check_block(
            x[None],
            u[None],
            None if v is None else v[None],
            centers[None],
            self._parked(),
            None if offsets is None else offsets[None],
        )
        return float(self._last_block_clearance[0]), float(self._last_block_agent[0])

    def _flush(self) -> None:
        """Check the buffered steps of the current block (see :meth:`_check_block`)."""
        j = self._nbuf
        if j == 0:
            return
        self._nbuf = 0
        centers = self._bc[:j] if self.problem.moving else self.problem.obstacles.centers[None]
        self._check_block(
            self._bx[:j],
            self._bu[:j],
            self._bv[:j] if self.second else None,
            centers,
            offsets=self._bs[:j] if self._shapes_moving else None,
        )
        rec = self._brec[:j]
        sel = rec >= 0
        row = rec[sel] - self.buf.base  # every pending record is in the current window
        self.buf.rows["clearance"][row] = self._last_block_clearance[sel]
        self.buf.rows["agent_distance"][row] = self._last_block_agent[sel]

    def _agent_distances(
        self, x: FloatArray, parked: FloatArray | None, count: bool = True
    ) -> FloatArray:
        """Per step, the smallest distance between two agents (active, or active and parked).

        ``x`` has shape ``(T, N, n)``; returns ``(T,)``, ``inf`` with fewer than two agents.
        Small teams compare all pairs of a block at once; large ones search a cell grid per
        step (:func:`closest_pair`: ``O(N)`` time and memory at a bounded density).
        """
        n_steps, n_agents, _ = x.shape
        n_parked = 0 if parked is None else parked.shape[0]
        if n_agents == 0 or n_agents + n_parked < 2:
            return np.full(n_steps, np.inf)
        if parked is not None:
            x = np.concatenate([x, np.broadcast_to(parked, (n_steps, *parked.shape))], axis=1)
        total = n_agents + n_parked
        kernel = self._kernel
        if total <= 32 and kernel is not None:
            per_step, below = kernel.block_agent_distances(
                np.ascontiguousarray(x, dtype=np.float64), n_agents, self.config.agent_keepout
            )
            if count and below:
                self.below_agent += int(below)
            return np.asarray(per_step)
        if total <= 32:
            diff = x[:, :, None, :] - x[:, None, :, :]
            d2 = np.einsum("tabi,tabi->tab", diff, diff)
            d2[:, np.arange(total), np.arange(total)] = np.inf
            if n_parked:  # two parked agents are not a pair of the team
                d2[:, n_agents:, n_agents:] = np.inf
            nearest = np.sqrt(d2.min(axis=2))
        else:
            keep = self.config.agent_keepout
            upper = self.problem.domain.upper
            # the compiled engine's bookkeeping on its grid (the same numbers)
            compiled = kernel is not None
            per_step = np.empty(n_steps)
            below = 0
            for t in range(n_steps):
                per_step[t], close = closest_pair(x[t], n_agents, keep, upper, compiled)
                below += close
            if count:
                self.below_agent += below
            return per_step
        per_step = nearest.min(axis=1)
        keep = self.config.agent_keepout
        if count and keep > 0 and per_step.min() < keep:
            self.below_agent += int((nearest < keep).sum())
        return np.asarray(per_step)

    def _check_block(
        self,
        x: FloatArray,
        u: FloatArray,
        v: FloatArray | None,
        centers: FloatArray,
        parked: FloatArray | None = None,
        offsets: FloatArray | None = None,
    ) -> None:
        """Clearance, samples inside obstacles / outside the domain, largest control and speed.

        ``x``, ``u``, ``v`` have shape ``(T, N, n)`` for ``T`` steps and ``centers`` ``(T or 1,
        M, n)``; ``parked`` ``(P, n)`` are failed agents, whose clearance and samples inside
        count too (a moving obstacle can run over an agent that cannot move). Computed from the
        positions alone, independently of the controller.
        """
        agent = self._agent_distances(x, parked)
        self._last_block_agent = agent
        self.min_agent = min(self.min_agent, float(agent.min(initial=np.inf)))
        radii = self.problem.obstacles.radii
        upper = self.problem.domain.upper
        if u.size:
            self.max_u2 = max(self.max_u2, float(np.einsum("tni,tni->tn", u, u).max()))
        if v is not None and v.size:
            speed2 = float(np.einsum("tni,tni->tn", v, v).max())
            self.max_speed = max(self.max_speed, float(np.sqrt(speed2)))
        out = (x < 0.0) | (x > upper)
        if out.any():
            self.outside += int(out.any(axis=2).sum())
        kernel = self._kernel
        if radii.size and x.shape[1] and kernel is not None:
            per_step, inside = kernel.block_clearance(
                np.ascontiguousarray(x, dtype=np.float64),
                np.ascontiguousarray(centers, dtype=np.float64),
                np.ascontiguousarray(radii, dtype=np.float64),
            )
            self.min_clear = min(self.min_clear, float(per_step.min()))
            if per_step.min() < 0:
                self.inside += int(inside)
            self._last_block_clearance = per_step
        elif radii.size and x.shape[1]:
            # (T, N, M, n) offsets in slices of agents: memory bounded for large teams (the
            # minimum over agents does not depend on the slicing)
            n_steps, n_agents = x.shape[:2]
            width = max(1, _CHECK_ELEMENTS // (n_steps * radii.size * x.shape[2]))
            nearest2 = np.full((n_steps, radii.size), np.inf)
            r2 = radii * radii
            inside = 0
            for lo in range(0, n_agents, width):
                diff = x[:, lo : lo + width, None, :] - centers[:, None, :, :]
                d2 = np.einsum("tnmi,tnmi->tnm", diff, diff)
                slice_min = d2.min(axis=1)
                np.minimum(nearest2, slice_min, out=nearest2)
                if np.any(slice_min < r2):  # rare: count the samples inside
                    inside += int((d2 < r2).any(axis=2).sum())
            per_step = (np.sqrt(nearest2) - radii).min(axis=1)
            self.min_clear = min(self.min_clear, float(per_step.min()))
            if per_step.min() < 0:
                self.inside += inside
            self._last_block_clearance = per_step
        else:
            self._last_block_clearance = np.full(x.shape[0], np.inf)
        if parked is not None and parked.shape[0] and radii.size:
            # failed agents cannot give way: a moving obstacle that runs over one is counted
            # and shown, not hidden behind the active agents' clearance
            diff = parked[None, :, None, :] - centers[:, None, :, :]
            gap = np.sqrt(np.einsum("tpmi,tpmi->tpm", diff, diff)) - radii  # (T or 1, P, M)
            per_parked = np.broadcast_to(gap.min(axis=(1, 2)), (x.shape[0],))
            self._last_block_clearance = np.minimum(self._last_block_clearance, per_parked)
            self.min_clear = min(self.min_clear, float(per_parked.min()))
            hit = np.broadcast_to((gap < 0).any(axis=2).sum(axis=1), (x.shape[0],))
            self.inside += int(hit.sum())
            self.inside_failed += int(hit.sum())
        if self._shapes is not None and x.shape[1]:
            # shaped obstacles and maps: the signed distance of every sample
            d = self._shape_distances(x, offsets)
            per = d.min(axis=1)
            self.min_clear = min(self.min_clear, float(per.min()))
            self.inside += int((d < 0).sum())
            self._last_block_clearance = np.minimum(self._last_block_clearance, per)

    def _record(self, k: int, cmin: float, amin: float, centers: FloatArray, span: int) -> None:
        rows = self.buf.rows
        r = k - self.buf.base
        rows["t"][r] = self.done * self.dt
        rows["positions"][r] = self.x
        if self.second:
            rows["velocities"][r] = self.v
        # mean control per agent over the interval; NaN for agents inactive at its end
        ctl = rows["controls"][r]
        np.divide(self.u_sum, span, out=ctl)
        if not self.active.all():
            ctl[~self.active] = np.nan
        self.u_sum[...] = 0.0
        rows["phi"][r] = self.ctrl.phi
        rows["clearance"][r] = cmin
        rows["agent_distance"][r] = amin
        rows["obstacle_centers"][r] = centers
        if "agent_active" in rows:
            rows["agent_active"][r] = self.active
