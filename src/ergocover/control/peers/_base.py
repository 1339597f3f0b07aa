"""The shared skeleton of the peer methods: contract plumbing, metric and safety layer.

Every peer method (:mod:`~ergocover.control.peers.hedac`, ``lawnmower``, ``random_walk``,
``mezic2011``) only *proposes* a velocity per agent. :class:`PeerController` does the rest, the
same way for all of them, so that a comparison measures the methods and not their plumbing:

1. it takes an :class:`~ergocover.control.contract.Observation` (or its fields as keywords);
2. it advances the ergodic metric (eq. 2-4) in the authors' order, ``f_k(x(t)) dt`` added before
   the control is computed, so ``phi`` of every method is measured exactly as for ours;
3. it bounds the proposal to ``u_max`` and sends it through the *same* first-order safety layer
   as the ergodic controller: :func:`~ergocover.control.safety.static.filter_velocities` for
   static obstacles and the walls, or
   :func:`~ergocover.control.safety.moving.filter_step_moving` when the observation carries the
   obstacle centres one period later; then, with ``shapes`` (polygons, ellipses, rectangles,
   occupancy maps, at rest or moving with the observation's ``shape_offsets`` and
   ``next_shape_offsets``), the segment filter
   :func:`~ergocover.control.safety.shapes.shape_filter`. No method can step into a keep-out
   ball or a shape's margin;
4. agents flagged by :meth:`set_escaping` follow the nearest keep-out surface instead (the
   engine's stuck escape, :func:`~ergocover.control.safety.shapes.escape_tangent`), through the
   same filters;
5. with ``agent_keepout = D > 0`` the pair filter of :mod:`~ergocover.control.safety.team`
   (:func:`~ergocover.control.safety.team.first_order_team_filter`) then shortens steps so that
   no two agents come closer than ``D``, as for the ergodic controller; parked (failed) agents
   of the observation are static balls of radius ``D`` for both filters. Among moving obstacles
   an agent whose shortened step would end where an obstacle will be keeps its obstacle-safe
   step (it is *locked*) and its partners give way alone; what cannot be resolved that way is
   counted in ``stats.pair_conflicts``. Among moving shapes a shortened step goes through the
   shape filter again (as for the ergodic controller).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.control.contract import (
    ControllerStats,
    Observation,
    State,
    TeamSize,
    check_observation,
    load_metric_state,
    metric_state,
    reported_step,
)
from ergocover.control.dynamics import step_length
from ergocover.control.safety.moving import filter_step_moving
from ergocover.control.safety.shapes import escape_tangent, shape_filter
from ergocover.control.safety.static import clip_to_bound, filter_velocities, reach_squared
from ergocover.control.safety.team import TeamFilterResult, first_order_team_filter
from ergocover.core.basis import SpectralBasis, SpectralWorkspace
from ergocover.core.errors import ConfigurationError, NonFiniteStateError
from ergocover.core.metric import ErgodicMetric
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]

# Escape and fallback proposals run a hair below the bound so that rounding never exceeds it.
_BELOW = 1.0 - 1e-12


@dataclass(frozen=True)
class StepContext:
    """What :meth:`PeerController.propose` sees at one step.

    Parameters
    ----------
    positions
        Agent positions ``(N, n)``.
    centers
        Current obstacle centres ``(M, n)``.
    tables
        The basis tables at ``positions`` (the metric was just advanced with them).
    world
        The shaped obstacles and map walls as this step sees them (``None``: none).
    """

    positions: FloatArray
    centers: FloatArray
    tables: SpectralWorkspace
    world: ShapeView | None = None


@dataclass(frozen=True)
class ShapeView:
    """The shaped obstacles as one step sees them.

    Parameters
    ----------
    shapes
        The shapes (and occupancy maps).
    offsets, next_offsets
        ``(S, n)`` translations now and one period later (``None``: at rest).
    """

    shapes: ShapeSet
    offsets: FloatArray | None
    next_offsets: FloatArray | None


@dataclass
class PeerController:
    """Base of the peer methods: a first-order controller whose law is :meth:`propose`.

    Parameters
    ----------
    basis
        Fourier basis of the domain (the metric's, and HEDAC's spectral solver's).
    mu
        Target coefficients ``mu_k`` (eq. 5), for the metric (and the methods that use a target).
    u_max
        Speed bound; every returned velocity has ``|u_j| <= u_max``.
    dt
        Control period.
    obstacles
        Static obstacles (``None``: none). Moving ones pass their centres in the observation.
    agent_keepout
        Keep-out distance ``D`` between agents (``agent_radius + agent_margin``); 0 turns the
        pair filter off.
    shapes
        Obstacles of other shapes and occupancy maps (``None``: none); moving ones pass their
        translations in the observation (``shape_offsets``, ``next_shape_offsets``).
    """

    #: Warn (:class:`~ergocover.core.errors.UnprovenStepWarning`) after a step that could not be
    #: proven safe; the engines turn it off while they run and report the totals once.
    warn_unproven = True

    order: ClassVar[int] = 1
    method: ClassVar[str] = "peer"

    basis: SpectralBasis
    mu: FloatArray
    u_max: float
    dt: float
    obstacles: ObstacleSet | None = None
    stats: ControllerStats = field(default_factory=ControllerStats, init=False)
    metric: ErgodicMetric = field(init=False)
    agent_keepout: float = 0.0
    shapes: ShapeSet | None = None
    escaping: NDArray[np.bool_] | None = field(default=None, init=False, repr=False)
    _spec: SpectralWorkspace | None = field(default=None, init=False, repr=False, compare=False)
    _reach: FloatArray = field(init=False, repr=False, compare=False)
    _team: TeamSize = field(default_factory=TeamSize, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.u_max) and self.u_max > 0):
            raise ConfigurationError(
                f"{self.method}: u_max must be finite and > 0, got {self.u_max}"
            )
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ConfigurationError(f"{self.method}: dt must be finite and > 0, got {self.dt}")
        if self.obstacles is None:
            self.obstacles = ObstacleSet.from_obstacles([], self.basis.ndim)
        if not (np.isfinite(self.agent_keepout) and self.agent_keepout >= 0):
            raise ConfigurationError(
                f"{self.method}: agent_keepout must be finite and >= 0, got {self.agent_keepout}"
            )
        if self.shapes is not None and not len(self.shapes):
            self.shapes = None
        if self.shapes is not None and self.shapes.ndim != self.basis.ndim:
            raise ConfigurationError(
                f"{self.method}: the shapes are {self.shapes.ndim}-D but the domain is "
                f"{self.basis.ndim}-D"
            )
        self.metric = ErgodicMetric(self.basis, self.mu)
        self._reach = reach_squared(self.obstacles.keepout, self.step_length)

    # ------------------------------------------------------------------ contract
    @property
    def bound(self) -> float:
        """The speed bound ``u_max``."""
        return float(self.u_max)

    @property
    def phi(self) -> float:
        """The ergodic metric ``phi(t)`` after the last step."""
        return self.metric.phi()

    @property
    def step_length(self) -> float:
        """The longest step ``u_max dt`` (:func:`~ergocover.control.dynamics.step_length`)."""
        return step_length(self.u_max, self.dt)

    @property
    def time(self) -> float:
        """Time integrated so far."""
        return self.metric.time

    def step(self, observation: Observation | None = None, /, **fields_: Any) -> FloatArray:
        """Advance the metric by one period and return the safe velocities for the next.

        Parameters
        ----------
        observation
            An :class:`~ergocover.control.contract.Observation`, or its fields as keywords:
            ``positions`` ``(N, n)`` (required), ``obstacle_centers`` and
            ``next_obstacle_centers`` for moving obstacles, ``shape_offsets`` and
            ``next_shape_offsets`` for moving shapes. ``velocities`` are ignored.

        Returns
        -------
        numpy.ndarray
            Velocities ``(N, n)`` with ``|u_j| <= u_max``, safe for one period.
        """
        return reported_step(self, self._step, observation, fields_)

    def _step(self, observation: Observation | None, /, **fields_: Any) -> FloatArray:
        """:meth:`step` before its report of steps not proven safe."""
        ob = Observation.of(observation, **fields_)
        x = ob.positions
        n = self.basis.ndim
        if x.ndim != 2 or x.shape[1] != n:
            raise ValueError(f"positions must have shape (N, {n}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise NonFiniteStateError(
                "positions contain NaN or inf: no control is safe for an agent "
                "whose position is unknown; check the measurements"
            )
        obs = self.obstacles
        assert obs is not None
        ob = check_observation(ob, n, len(obs))
        x = ob.positions
        self._team.check(x.shape[0])
        spec = self._workspace(x.shape[0])
        # authors' order: add f_k(x(t)) dt, then compute the control from the updated sums
        spec.tables(x)
        metric = self.metric
        np.add(metric.trajectory_sum, spec.sum_f(self.dt), out=metric.trajectory_sum)
        metric.tick(x.shape[0], self.dt)
        self.stats.steps += 1
        centers = obs.centers if ob.obstacle_centers is None else ob.obstacle_centers
        world = self._shape_view(ob)
        proposal = self.propose(StepContext(x, centers, spec, world))
        u = clip_to_bound(np.asarray(proposal, dtype=float), self.u_max)
        esc = self.escaping
        if esc is not None and esc.shape == (x.shape[0],) and esc.any():
            u = self._escape(x, u, esc, centers, world)
        parked = ob.parked_agents
        c_next = ob.next_obstacle_centers
        keep = obs.keepout
        if parked is not None and parked.size:
            # parked agents are static balls of radius D for the obstacle filters
            centers = np.concatenate([centers, parked])
            keep = np.concatenate([keep, np.full(parked.shape[0], self.agent_keepout)])
            if c_next is not None:
                c_next = np.concatenate([c_next, parked])
        u = self._obstacle_filter(x, u, centers, c_next, keep, world)
        if self.agent_keepout > 0:
            u = self._team_filter(x, u, parked, centers, c_next, keep, world)
        self.after_step(x, u)
        return u

    def state(self) -> State:
        """Metric, counters, escape mode and the method's own state, as copies.

        Returns
        -------
        dict
            Arrays and numbers by name; the method's own entries are prefixed ``method.``.
        """
        out = metric_state(self.metric)
        out.update(self.stats.as_state())
        if self.escaping is not None:
            out["escaping"] = self.escaping.copy()
        out.update(
            {f"{self.method}.{k}": np.array(v, copy=True) for k, v in self.own_state().items()}
        )
        out.update(self._team.state())
        return out

    def load_state(self, state: State) -> None:
        """Restore :meth:`state` exactly.

        Parameters
        ----------
        state
            A mapping produced by :meth:`state`.
        """
        load_metric_state(self.metric, state)
        self.stats = ControllerStats()
        self.stats.load(state)
        esc = state.get("escaping")
        self.escaping = None if esc is None else np.asarray(esc, dtype=bool).copy()
        self._team.load(state)
        prefix = f"{self.method}."
        self.load_own_state(
            {
                k.removeprefix(prefix): np.array(v, copy=True)
                for k, v in state.items()
                if k.startswith(prefix)
            }
        )

    def add_agents(self, count: int) -> None:
        """Append ``count`` agents (not escaping) to the end of the team.

        Parameters
        ----------
        count
            Number of new agents.
        """
        if self.escaping is not None:
            self.escaping = np.concatenate([self.escaping, np.zeros(count, dtype=bool)])
        self.agents_added(int(count))
        self._team.add(count)
        self.team_changed()

    def remove_agents(self, indices: ArrayLike) -> None:
        """Drop the agents at ``indices``; the metric keeps what they covered.

        Parameters
        ----------
        indices
            Indices of the agents to remove.
        """
        idx = np.asarray(indices, dtype=int)
        if self.escaping is not None:
            self.escaping = np.delete(self.escaping, idx)
        self.agents_removed(idx)
        self._team.remove(idx)
        self.team_changed()

    def set_escaping(self, mask: NDArray[np.bool_] | None) -> None:
        """Agents of ``mask`` follow the nearest keep-out surface (``None``/all false: none).

        Parameters
        ----------
        mask
            Boolean ``(N,)`` of the escaping agents, or ``None``.
        """
        self.escaping = None if mask is None or not np.any(mask) else np.asarray(mask, bool).copy()

    def reset(self) -> None:
        """Forget the trajectory, the escape mode, the counters and the method's state."""
        self.metric.reset()
        self.stats = ControllerStats()
        self.escaping = None
        self._team.reset()
        self.load_own_state({})

    def summary_figures(self) -> dict[str, Any]:
        """Method-specific figures for a run's summary.

        Returns
        -------
        dict
            Plain JSON values; at least ``method``.
        """
        return {"method": self.method}

    # ------------------------------------------------------------------ for subclasses
    def propose(self, ctx: StepContext) -> FloatArray:
        """The method's velocities at ``ctx.positions``, before the bound and the filters.

        Parameters
        ----------
        ctx
            Positions, obstacle centres and basis tables of this step.

        Returns
        -------
        numpy.ndarray
            Proposed velocities ``(N, n)``; :meth:`step` clips them to ``u_max`` and filters
            them.
        """
        raise NotImplementedError

    def after_step(self, x: FloatArray, u: FloatArray) -> None:
        """Called with the safe velocities the step returns (e.g. to update a heading).

        Parameters
        ----------
        x
            Positions of this step ``(N, n)``.
        u
            The safe velocities :meth:`step` returns ``(N, n)``.
        """

    def own_state(self) -> dict[str, NDArray[Any]]:
        """The method's state carried between steps (copied by :meth:`state`).

        Returns
        -------
        dict
            Arrays by name (empty for a stateless method).
        """
        return {}

    def load_own_state(self, state: dict[str, NDArray[Any]]) -> None:
        """Restore :meth:`own_state` output.

        Parameters
        ----------
        state
            Arrays by name, as :meth:`own_state` returns them; empty means the initial state.
        """

    def agents_added(self, count: int) -> None:
        """Adapt the method's per-agent state to ``count`` new agents at the end.

        Parameters
        ----------
        count
            Number of agents appended.
        """

    def agents_removed(self, indices: NDArray[np.int_]) -> None:
        """Adapt the method's per-agent state to the removal of ``indices``.

        Parameters
        ----------
        indices
            Indices (before the removal) of the agents removed.
        """

    def team_changed(self) -> None:
        """Called after either of the above (e.g. to plan again for the new team)."""

    # ------------------------------------------------------------------ internals
    def _shape_view(self, ob: Observation) -> ShapeView | None:
        """The shapes of this step with the observation's translations (``None``: no shapes)."""
        if self.shapes is None:
            return None
        return ShapeView(self.shapes, ob.shape_offsets, ob.next_shape_offsets)

    def _escape(
        self,
        x: FloatArray,
        u: FloatArray,
        esc: NDArray[np.bool_],
        centers: FloatArray,
        world: ShapeView | None,
    ) -> FloatArray:
        """Escaping agents follow the nearest keep-out surface (the filters come after)."""
        obs = self.obstacles
        assert obs is not None
        if not len(obs) and world is None:
            return u
        idx = np.flatnonzero(esc)
        shapes = None if world is None else world.shapes
        offsets = None if world is None else world.offsets
        u = u.copy()
        u[idx] = escape_tangent(x[idx], centers, obs.keepout, shapes, offsets, self.u_max * _BELOW)
        self.stats.escapes += int(idx.size)
        return u

    def _workspace(self, n_agents: int) -> SpectralWorkspace:
        spec = self._spec
        if spec is None or spec.n_agents != n_agents:
            spec = self._spec = self.basis.workspace(n_agents)
        return spec

    def _obstacle_filter(
        self,
        x: FloatArray,
        u: FloatArray,
        centers: FloatArray,
        c_next: FloatArray | None,
        keep: FloatArray,
        world: ShapeView | None = None,
    ) -> FloatArray:
        """The circle filter (static or moving, and the walls), then the shape filter."""
        domain = self.basis.domain
        if c_next is not None:
            res = filter_step_moving(x, u, self.dt, domain, centers, c_next, keep, self.u_max)
            self.stats.filter_acted += int(res.acted.sum())
            self.stats.cornered += int(res.cornered.sum())
            v = res.velocities
        else:
            # |u| <= u_max, so the reach of one period bounds every step
            reach = self._reach if keep.size == self._reach.size else None
            out = filter_velocities(x, u, self.dt, domain.upper, centers, keep, reach_sq=reach)
            self.stats.filter_acted += int(out.acted.sum())
            self.stats.filter_held += int(out.held.sum())
            v = out.velocities
        if world is None:
            return v
        return self._shape_filter(x, v, centers, c_next, keep, world)

    def _shape_filter(
        self,
        x: FloatArray,
        u: FloatArray,
        centers: FloatArray,
        c_next: FloatArray | None,
        keep: FloatArray,
        world: ShapeView,
    ) -> FloatArray:
        """:func:`~ergocover.control.safety.shapes.shape_filter` with this step's obstacles."""
        res = shape_filter(
            x,
            u,
            self.dt,
            self.basis.domain.upper,
            world.shapes,
            world.offsets,
            world.next_offsets,
            centers,
            keep,
            c_next,
            self.u_max * _BELOW,
        )
        st = self.stats
        st.filter_acted += int(res.acted.sum())
        st.filter_held += int(res.held.sum())
        st.cornered += int(res.cornered.sum())
        return res.velocities

    def _team_filter(
        self,
        x: FloatArray,
        u: FloatArray,
        parked: FloatArray | None,
        centers: FloatArray,
        c_next: FloatArray | None,
        keep: FloatArray,
        world: ShapeView | None = None,
    ) -> FloatArray:
        """The pair filter after the obstacle filters (see the module docstring, item 5)."""
        res = self._pair_pass(x, u, parked, c_next, keep)
        acted = res.acted
        if acted.any():
            # Peers have no inter-agent field, so two agents heading for each other would stop
            # face to face for ever; those the pair filter slowed sidestep instead (turning
            # about their nearest neighbour, both the same way round, so they pass), through
            # both filters again.
            idx = np.flatnonzero(res.acted)
            side = self._sidestep(x, u, idx, parked)
            if side is not None:
                u = u.copy()
                u[idx] = self._obstacle_filter(x[idx], side, centers, c_next, keep, world)
                res = self._pair_pass(x, u, parked, c_next, keep)
        st = self.stats
        st.pair_acted += int((acted | res.acted).sum())
        st.pair_held += int(res.held.sum())
        st.pair_conflicts += res.conflicts
        if world is not None and world.next_offsets is not None:
            # a shortened step may end where a moving shape will be: filter it again
            return self._shape_filter(x, res.controls, centers, c_next, keep, world)
        return res.controls

    def _pair_pass(
        self,
        x: FloatArray,
        u: FloatArray,
        parked: FloatArray | None,
        c_next: FloatArray | None,
        keep: FloatArray,
    ) -> TeamFilterResult:
        """One pair filter; among moving obstacles, agents whose shortened step would end
        where an obstacle will be are locked and their partners give way alone."""
        upper = self.basis.domain.upper
        d = self.agent_keepout
        res = first_order_team_filter(x, u, self.dt, d, upper, parked)
        if c_next is not None and res.acted.any() and keep.size:
            locked = np.zeros(x.shape[0], dtype=bool)
            for _ in range(3):
                end = x + res.controls * self.dt
                gap = end[:, None, :] - c_next[None]
                inside = np.einsum("jmi,jmi->jm", gap, gap) < keep[None] ** 2
                unsafe = res.acted & ~locked & inside.any(axis=1)
                if not unsafe.any():
                    break
                locked |= unsafe
                res = first_order_team_filter(x, u, self.dt, d, upper, parked, locked)
        return res

    def _sidestep(
        self, x: FloatArray, u: FloatArray, idx: NDArray[np.intp], parked: FloatArray | None
    ) -> FloatArray | None:
        """Velocities of agents ``idx`` turned about their nearest neighbour (``None``: alone).

        The part of the proposal toward the neighbour is removed and a tangential part of the
        same handedness for everyone (counter-clockwise about the neighbour) is added, at full
        speed.
        """
        others = x if parked is None or not parked.size else np.concatenate([x, parked])
        if others.shape[0] < 2:
            return None
        r = x[idx, None, :] - others[None, :, :]
        d2 = np.einsum("kmi,kmi->km", r, r)
        d2[np.arange(idx.size), idx] = np.inf  # not oneself
        near = r[np.arange(idx.size), np.argmin(d2, axis=1)]
        n = near / np.maximum(np.sqrt(np.einsum("ki,ki->k", near, near)), 1e-300)[:, None]
        tangent = _ccw(n)
        v = u[idx]
        inward = np.minimum(np.einsum("ki,ki->k", v, n), 0.0)
        turned = v - inward[:, None] * n + self.u_max * tangent
        norm = np.sqrt(np.einsum("ki,ki->k", turned, turned))
        return np.asarray(turned * (self.u_max * _BELOW / np.maximum(norm, 1e-300))[:, None])


def _ccw(n: FloatArray) -> FloatArray:
    """A unit tangent of the same handedness for every outward normal ``n`` (``(K, dim)``):
    counter-clockwise in 2-D, about the fixed axis ``e_z`` in 3-D (``e_x`` when parallel)."""
    if n.shape[1] == 2:
        return np.stack([-n[:, 1], n[:, 0]], axis=1)
    t = np.cross(np.array([0.0, 0.0, 1.0]), n)
    flat = np.sqrt(np.einsum("ki,ki->k", t, t)) < 1e-9
    t[flat] = np.cross(np.array([1.0, 0.0, 0.0]), n[flat])
    return np.asarray(t / np.maximum(np.sqrt(np.einsum("ki,ki->k", t, t)), 1e-300)[:, None])
