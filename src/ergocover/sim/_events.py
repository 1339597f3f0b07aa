"""Agent events of a run: failures and joins, the failed agents that stay put, the end of the team.

:class:`EventSteps` holds the methods of :class:`~ergocover.sim.engine.Simulation` that apply
the scenario's events between steps (an agent fails and becomes an obstacle for the others; an
agent joins where it keeps its keep-out, or waits), brake failed second-order agents to rest
and warn when no agent is left; the simulation inherits them.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ergocover.control.safety.braking import brake_velocity, braking_distance
from ergocover.core.errors import NoAgentsLeftWarning, user_stacklevel
from ergocover.sim._state import EngineState

if TYPE_CHECKING:
    pass

FloatArray = NDArray[np.float64]


class EventSteps(EngineState):
    """The event methods of the simulation (a base class of it)."""

    def _may_block(self) -> bool:
        """With events: whether the next steps may run in compiled blocks (every agent active,
        none failed or waiting to join)."""
        return bool(self.active.all()) and not self.pending.size

    def _parked(self, velocities: bool = False) -> FloatArray | None:
        """Positions (or velocities) of failed agents (inactive, but placed), or ``None``."""
        if not self._events:
            return None
        placed = ~self.active & np.isfinite(self.x[:, 0])
        if not placed.any():
            return None
        return self.v[placed] if velocities else self.x[placed]

    def _brake_failed(self) -> None:
        """Failed second-order agents brake at full force until at rest (they cannot stop at
        once; the others keep the pairwise braking invariant against this path)."""
        moving = ~self.active & np.isfinite(self.x[:, 0]) & np.any(self.v != 0.0, axis=1)
        if moving.any():
            self.x[moving] += self.v[moving] * self.dt
            self.v[moving] = brake_velocity(self.v[moving], self.ctrl.bound, self.dt)

    def _join_is_free(self, position: FloatArray, step: int) -> bool:
        """Whether a joining agent at ``position`` keeps its keep-out from agents and obstacles."""
        keep = self.config.agent_keepout
        placed = np.isfinite(self.x[:, 0])
        others = self.x[placed]
        if keep > 0 and others.size:
            gap = np.sqrt(((others - position) ** 2).sum(axis=1))
            if self.second:
                # the pairwise braking invariant for the new pairs: a moving agent's braking
                # path (within braking_distance of it) stays clear of the agent at rest
                speed = np.sqrt(np.einsum("ni,ni->n", self.v[placed], self.v[placed]))
                gap = gap - braking_distance(speed, self.ctrl.bound, self.dt)
            if float(gap.min()) < keep:
                return False
        obs = self.problem.obstacles
        if len(obs):
            c = self._centers(step * self.dt)
            if np.any(np.sqrt(((c - position) ** 2).sum(axis=1)) < obs.keepout):
                return False
        if self._shapes is not None:
            d, _ = self._shapes.distance_normal(position[None], self._offsets(step * self.dt))
            if np.any(d[0] < self._shapes.margins):
                return False
        return True

    def _apply_events(self, step: int) -> bool:
        """Apply the events due at ``step`` and the waiting joins; whether any took effect."""
        events = self.problem.events
        changed = False
        queue = [events[int(i)] for i in self.pending] + self._events.get(step, [])
        waiting: list[int] = []
        for e in queue:
            ids = np.flatnonzero(self.active)
            if e.kind == "fail":
                if not self.active[e.agent]:
                    continue
                rank = int(np.searchsorted(ids, e.agent))
                self.active[e.agent] = False
                if not self.second:  # a second-order agent brakes to rest (_brake_failed)
                    self.v[e.agent] = 0.0
                self.ctrl.remove_agents([rank])
                changed = True
                continue
            assert e.position is not None
            # joins keep their order: once one waits for a free place, the later ones wait too
            if waiting or not self._join_is_free(e.position, step):
                waiting.append(self._event_index[id(e)])
                self.join_delays += 1
                continue
            self.x[e.agent] = e.position
            self.v[e.agent] = 0.0
            self.active[e.agent] = True
            self.anchor[e.agent] = e.position
            self.ctrl.add_agents(1)
            changed = True
        self.pending = np.asarray(waiting, dtype=np.int64)
        if changed and not self.active.any() and not self.pending.size:
            self._warn_no_agents_left(step)
        return changed

    def _warn_no_agents_left(self, step: int) -> None:
        """Warn (:class:`NoAgentsLeftWarning`) when the last agent failed and none joins later."""
        later = any(e.kind == "join" for s, es in self._events.items() if s > step for e in es)
        if later:
            return
        t = step * self.dt
        warnings.warn(
            NoAgentsLeftWarning(
                f"every agent has failed by t = {t:g} and none joins later: phi(t) stays at its "
                f"value from t = {t:g} to the end ({self.steps * self.dt:g}), nothing covers "
                "the target; end the run there (simulation.duration) or add a join event"
            ),
            stacklevel=user_stacklevel(),  # the user's line, however deep the call
        )
