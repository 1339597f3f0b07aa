"""The team's part of the first-order step: measured pairs too close, and the pair filter.

:class:`TeamSteps` holds the methods of :class:`~ergocover.control.first_order.FirstOrderController`
that keep the agents apart (the pair filter of :mod:`ergocover.control.safety.team` after the
obstacle filters, its resolution among moving obstacles, and the push apart of measured pairs
closer than the keep-out); the controller inherits them, so that its module holds the law, the
guard, the obstacle filters and the engines.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.safety.static import filter_velocities, outside_walls
from ergocover.control.safety.team import (
    TeamFilterResult,
    away_directions,
    close_pairs,
    describe_close_pairs,
    first_order_team_filter,
    pairs_are_apart,
)
from ergocover.core._linalg import dot_last
from ergocover.core.errors import UnsafeStateWarning, user_stacklevel

if TYPE_CHECKING:
    from ergocover.control.avoidance import AvoidanceOptions
    from ergocover.control.first_order import FirstOrderStats, _Geometry, _ShapeStep
    from ergocover.core.basis import SpectralBasis

FloatArray = NDArray[np.float64]

# Among moving obstacles: rounds of re-planning in the pair filter, and waves per round.
_MOVING_ROUNDS = 4
_WAVES = 8


class TeamSteps:
    """The pair-keeping methods of the first-order controller (a base class of it)."""

    if TYPE_CHECKING:  # what they read of the controller
        avoidance: AvoidanceOptions | None
        basis: SpectralBasis
        dt: float
        u_max: float
        kernel: str
        on_unsafe: str
        stats: FirstOrderStats

        @property
        def step_length(self) -> float: ...

        def _shape_filter(
            self,
            x: FloatArray,
            u: FloatArray,
            centers: FloatArray,
            keepout: FloatArray,
            c_next: FloatArray | None,
            world: _ShapeStep,
        ) -> FloatArray: ...

    def _check_pairs(
        self, x: FloatArray, parked: FloatArray | None, quick: Any
    ) -> NDArray[np.intp] | None:
        """Agents of measured pairs closer than the keep-out (``None``: none); warns
        (:class:`~ergocover.core.errors.UnsafeStateWarning`) unless ``on_unsafe="recover"``."""
        opts = self.avoidance
        assert opts is not None
        keep = opts.agent_keepout
        # the filters keep PAIR_INFLATE * D; rounding of a measurement may lose a little of it
        floor = keep * (1.0 - 1e-9)
        no_parked = parked is None or not parked.size
        apart = pairs_are_apart if quick is None else quick.pairs_are_apart
        if no_parked and apart(x, x * 0.0, self.dt, floor):
            return None
        a, b, d = close_pairs(x, floor, self.basis.domain.upper, parked)
        if a.size == 0:
            return None
        if self.on_unsafe != "recover":
            shown = describe_close_pairs(a, b, d, x.shape[0])
            # not an error: the other agents are safe, and the only remedy is to part them
            warnings.warn(
                f"measured agents {shown} are closer than their keep-out distance "
                f"{keep:g} (agent_radius + agent_margin): they are pushed apart at full speed "
                "(counted in stats.recoveries); check the measurements",
                UnsafeStateWarning,
                stacklevel=user_stacklevel(),
            )
        agents = np.unique(np.concatenate([a, b[b < x.shape[0]]]))
        self.stats.recoveries += int(agents.size)
        return agents

    def _push_apart(
        self,
        x: FloatArray,
        u: FloatArray,
        agents: NDArray[np.intp],
        parked: FloatArray | None,
        centers: FloatArray,
        c_next: FloatArray | None,
        geo: _Geometry,
        world: _ShapeStep | None,
    ) -> FloatArray:
        """Agents closer than the keep-out leave each other at full
        speed (obstacle-filtered, along the walls); the pair filter then runs with them locked,
        so the others give way to them."""
        opts = self.avoidance
        assert opts is not None
        keep = opts.agent_keepout
        reach = 2.0 * keep + 2.0 * self.step_length
        away = away_directions(x, agents, reach, parked)
        # coincident agents have no direction between them: each leaves at its own angle (the
        # golden angle times its index, so that no two agents share one)
        lost = np.sqrt(dot_last(away, away)) < 0.5
        if lost.any():
            theta = agents[lost] * 2.399963229728653
            away[lost] = 0.0
            away[lost, 0] = np.cos(theta)
            away[lost, 1] = np.sin(theta)
        v = away * (self.u_max * (1.0 - 1e-12))
        leaving = outside_walls(x[agents] + v * self.dt, self.basis.domain.upper)
        v = np.where(leaving, 0.0, v)
        if geo.keepout.size and c_next is None:
            v = filter_velocities(
                x[agents], v, self.dt, self.basis.domain.upper, centers, geo.keepout
            ).velocities
        elif c_next is not None and geo.keepout.size:
            # moving obstacles: clear of where they will be at the end of the step, by the
            # moving filter (a static filter would let an agent wait where an obstacle arrives)
            from ergocover.control.safety.moving import filter_step_moving

            v = filter_step_moving(
                x[agents],
                v,
                self.dt,
                self.basis.domain,
                centers,
                c_next,
                geo.keepout,
                self.u_max,
            ).velocities
        if world is not None:
            v = self._shape_filter(x[agents], v, centers, geo.keepout, c_next, world)
        out = u.copy()
        out[agents] = v
        locked = np.zeros(x.shape[0], dtype=bool)
        locked[agents] = True
        res = first_order_team_filter(
            x, out, self.dt, keep, self.basis.domain.upper, parked, locked
        )
        if c_next is not None and res.acted.any() and geo.keepout.size:
            # a step the pair filter shortened may end where a moving obstacle will be: the same
            # resolution as the pair filter's own, with the separating agents kept locked
            res = self._team_among_moving(x, out, res, parked, centers, c_next, geo, locked)
        st = self.stats
        st.pair_acted += int(res.acted.sum())
        st.pair_held += int(res.held.sum())
        st.pair_conflicts += res.conflicts
        return res.controls

    def _team_among_moving(
        self,
        x: FloatArray,
        u: FloatArray,
        res: TeamFilterResult,
        parked: FloatArray | None,
        centers: FloatArray,
        c_next: FloatArray,
        geo: _Geometry,
        locked_at_start: NDArray[np.bool_] | None = None,
    ) -> TeamFilterResult:
        """Resolve pairs whose shortened step would end where a moving obstacle will be.

        Such an agent must keep an obstacle-safe step of its own choice: it and the free agents
        within reach of it choose again with
        :func:`~ergocover.control.safety.moving.filter_step_moving`, one *wave* at a time, the
        agents closest to an obstacle first (the agents of a wave are pairwise out of reach;
        each wave treats the end points of every agent chosen before it as soft balls of radius
        ``D``), and are then *locked*; the pair filter shortens the others. An agent for which
        no candidate clears both takes the obstacle-safe candidate with the most room to the
        balls, or keeps its own obstacle-safe step. Agents the pair filter holds in a conflict
        choose again in the next round. A few rounds settle it; what is left is counted in
        ``pair_conflicts`` (obstacle safety is never traded for it). ``locked_at_start``: agents
        whose step is fixed from the start (agents separating from a too-close partner).
        """
        from ergocover.control.safety.moving import filter_step_moving

        opts = self.avoidance
        assert opts is not None
        keep = opts.agent_keepout
        dt = self.dt
        domain = self.basis.domain
        keep2 = geo.keepout**2
        ball = keep * (1.0 + 1e-9)
        locked = np.zeros(x.shape[0], dtype=bool)
        if locked_at_start is not None:
            locked |= locked_at_start
        steps = u.copy()
        reach2 = (2.0 * self.step_length + keep) ** 2
        for round_ in range(_MOVING_ROUNDS + 1):
            end = x + res.controls * dt
            q = end[:, None, :] - c_next[None]
            todo = res.acted & ~locked & np.any(dot_last(q, q) < keep2, axis=1)
            if round_ == _MOVING_ROUNDS:
                # out of rounds: a step left obstacle-unsafe goes back to the agent's own
                # obstacle-safe step (locked); what that leaves between agents is a counted
                # conflict. Each pass locks one more agent at least, so this ends.
                while todo.any():
                    locked |= todo
                    res = first_order_team_filter(x, steps, dt, keep, domain.upper, parked, locked)
                    end = x + res.controls * dt
                    q = end[:, None, :] - c_next[None]
                    todo = res.acted & ~locked & np.any(dot_last(q, q) < keep2, axis=1)
                break
            if res.conflicts:
                todo |= res.held & ~locked
            if not todo.any():
                break
            gap = x[:, None, :] - x[todo][None]
            todo |= ~locked & np.any(dot_last(gap, gap) < reach2, axis=1)
            # the most constrained first: agents closest to an obstacle choose before the
            # agents near them, which then have to make room
            q = x[:, None, :] - c_next[None]
            room = (np.sqrt(dot_last(q, q)) - geo.keepout).min(axis=1, initial=np.inf)
            for _wave in range(_WAVES):
                idx = np.flatnonzero(todo)
                if idx.size == 0:
                    break
                gap = x[idx][:, None, :] - x[idx][None]
                r_i, r_j = room[idx][:, None], room[idx][None, :]
                first = (r_j < r_i) | ((r_j == r_i) & (idx[None, :] < idx[:, None]))
                wave = idx[~np.any((dot_last(gap, gap) < reach2) & first, axis=1)]
                lk = np.flatnonzero(locked)
                again = filter_step_moving(
                    x[wave],
                    steps[wave],
                    dt,
                    domain,
                    np.concatenate([centers, x[lk]]),
                    np.concatenate([c_next, x[lk] + steps[lk] * dt]),
                    np.concatenate([geo.keepout, np.full(lk.size, ball)]),
                    self.u_max,
                    hard=centers.shape[0],
                )
                # an agent the other agents corner takes the obstacle-safe candidate with the most
                # room to them, or keeps its own obstacle-safe step: a conflict between agents is
                # counted, an obstacle is never entered for an agent's sake
                ends = x[wave] + again.velocities * dt
                q = ends[:, None, :] - c_next[None]
                safe = np.all(dot_last(q, q) >= keep2, axis=1) & domain.contains(ends)
                steps[wave[safe]] = again.velocities[safe]
                locked[wave] = True
                todo[wave] = False
            res = first_order_team_filter(x, steps, dt, keep, domain.upper, parked, locked)
        changed = np.any(res.controls != u, axis=1)
        return TeamFilterResult(res.controls, changed, res.held & changed, res.conflicts)

    def _pair_filter(
        self, x: FloatArray, u: FloatArray, keep: float, parked: FloatArray | None
    ) -> TeamFilterResult:
        """:func:`~ergocover.control.safety.team.first_order_team_filter`, compiled with the
        compiled kernel when no agent is parked (the same result, bit for bit)."""
        if self.kernel == "numba" and (parked is None or not parked.size):
            from ergocover.control import _kernels

            return _kernels.load("first_order").first_order_team_filter(x, u, self.dt, keep)
        return first_order_team_filter(x, u, self.dt, keep, self.basis.domain.upper, parked)

    def _team_filter(
        self,
        x: FloatArray,
        u: FloatArray,
        parked: FloatArray | None,
        centers: FloatArray,
        c_next: FloatArray | None,
        geo: _Geometry,
        world: _ShapeStep | None = None,
    ) -> FloatArray:
        """The pair filter of :mod:`~ergocover.control.safety.team` after the obstacle filters.

        Among moving obstacles a shortened step may end where an obstacle will be; such agents
        keep their obstacle-safe step (locked) and their partners give way alone. Among shapes
        (walls of a map, a U's pocket) two agents can press each other into a corner, where
        the pair filter would hold both for good; an agent it holds steps away from its
        neighbours instead, if that step is safe for the obstacles and the pairs.
        """
        opts = self.avoidance
        assert opts is not None
        keep = opts.agent_keepout
        upper = self.basis.domain.upper
        res = self._pair_filter(x, u, keep, parked)
        if c_next is not None and res.acted.any() and geo.keepout.size:
            res = self._team_among_moving(x, u, res, parked, centers, c_next, geo)
        if world is not None and res.held.any():
            idx = np.flatnonzero(res.held)
            reach = keep + 2.0 * self.step_length
            away = away_directions(x, idx, reach, parked) * (self.u_max * (1.0 - 1e-12))
            # the walls too when there is no circle: the shape filter leaves clear steps alone
            away = filter_velocities(x[idx], away, self.dt, upper, centers, geo.keepout).velocities
            away = self._shape_filter(x[idx], away, centers, geo.keepout, c_next, world)
            trial = res.controls.copy()
            trial[idx] = away
            again = self._pair_filter(x, trial, keep, parked)
            freed = res.held & ~again.held
            if freed.any():
                self.stats.evasions += int(freed.sum())
                res = again
        st = self.stats
        if res.acted.any():
            st.pair_acted += int(res.acted.sum())
            st.pair_held += int(res.held.sum())
        st.pair_conflicts += res.conflicts
        return res.controls
