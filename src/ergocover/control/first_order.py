"""Ergodic feedback controllers with an online step API.

A controller holds the coefficient state of the ergodic metric. Each call to ``step`` takes the
*measured* state and returns a bounded control, so the same object drives a simulation
(:mod:`ergocover.sim.engine`) or a real robot loop::

    ctrl = FirstOrderController(basis, mu, u_max=5.0, dt=1e-3, obstacles=obs)
    while running:
        u = ctrl.step(positions=measured_positions)      # (N, n), |u_j| <= u_max
        send_velocity_commands(u)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.control._arguments import obstacle_set, target_coefficients
from ergocover.control._first_order_compiled import CompiledSteps, _import_numba_kernel
from ergocover.control._first_order_filters import FilterSteps
from ergocover.control._first_order_team import TeamSteps
from ergocover.control.avoidance import (
    AvoidanceOptions,
    agent_pairs,
    blend_pairs,
    fallback_direction,
    unit_direction,
)
from ergocover.control.avoidance import ergodic_direction as ergodic_direction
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
from ergocover.control.safety.guard import ON_UNSAFE, check_state
from ergocover.control.safety.shapes import (
    check_shapes,
)
from ergocover.control.safety.static import (
    clip_to_bound,
    filter_velocities,
    reach_squared,
    reflect_walls,
)
from ergocover.control.safety.team import (
    pairs_are_apart,
)
from ergocover.core._linalg import count_true, dot_last
from ergocover.core._tolerances import PAIR_INFLATE, PREFILTER_SLACK
from ergocover.core.basis import FourierBasis, SpectralBasis
from ergocover.core.errors import (
    ConfigurationError,
    NonFiniteStateError,
    UnsafeStateError,
)
from ergocover.core.metric import ErgodicMetric
from ergocover.geometry.bumps import bump_table
from ergocover.geometry.fields import head_on_tangent
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.geometry.shape_fields import pair_terms, shape_pairs
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]

# Step kernels of FirstOrderController.
#: Why the compiled kernel refuses a free-space basis.
FREE_SPACE_KERNEL = (
    "the 'numba' step kernel knows the cosine basis of the box only; with a free-space basis "
    "use kernel='numpy' (in a scenario: simulation.engine: numpy, or auto)"
)
KERNELS = ("numpy", "numba")
# Up to this many agents the inter-agent pairs are found densely (N x N); above, by a cell grid.
_DENSE_AGENTS = 48


@dataclass
class FirstOrderStats(ControllerStats):
    """:class:`~ergocover.control.contract.ControllerStats` of :class:`FirstOrderController`.

    The escape mode is :attr:`FirstOrderController.escaping`; its steps are counted in
    ``escapes``.

    Parameters
    ----------
    evasions
        Agent-steps in which an agent the pair filter would have held among shaped obstacles
        stepped away from its neighbours instead.
    """

    evasions: int = 0


class _Geometry:
    """Constants of one obstacle set and avoidance options, computed once, not every step."""

    def __init__(
        self, obs: ObstacleSet, opts: AvoidanceOptions | None, u_max: float, dt: float
    ) -> None:
        step = step_length(u_max, dt)
        self.obstacles = obs
        self.options = opts
        # the compiled step and the numpy tables use both, not only their product
        self.limits = (u_max, dt)
        self.step = step  # the longest step u_max dt
        self.keepout = np.asarray(obs.keepout, dtype=float)
        self.influence = np.asarray(obs.influence, dtype=float)
        self.m_static = int(self.keepout.shape[0])
        self.reach_sq = reach_squared(self.keepout, step)
        self.outer_sq = self.influence**2 * PREFILTER_SLACK
        keep = band = 0.0
        if opts is not None:
            keep = opts.agent_keepout
            band = keep + opts.agent_band
        self.agent_outer = band
        # bump constants: static obstacles, then one column shared by all agent-obstacles
        self.table = bump_table(np.append(self.keepout, keep), np.append(self.influence, band))
        self.table_static = np.ascontiguousarray(self.table[:, : self.m_static])


class _Buffers:
    """Per-agent-count buffers of the numpy step."""

    def __init__(self, basis: SpectralBasis, geo: _Geometry, n_agents: int, dense: bool) -> None:
        m_static = geo.m_static
        self.n_agents = n_agents
        self.spectral = basis.workspace(n_agents)
        self.s_k = np.empty(basis.shape)
        self.dense = dense
        if dense:
            # centres of the static obstacles followed by the agents, and per-column constants
            width = m_static + n_agents
            self.centers = np.empty((width, basis.ndim))
            self.centers_src: FloatArray | None = None
            outer_sq = np.concatenate(
                [geo.outer_sq, np.full(n_agents, geo.agent_outer**2 * PREFILTER_SLACK)]
            )
            # per (agent, column) thresholds; -1 on the agent's own column excludes it
            self.outer_sq = np.repeat(outer_sq[None, :], n_agents, axis=0)
            self.outer_sq[np.arange(n_agents), m_static + np.arange(n_agents)] = -1.0
            self.column = np.concatenate([np.arange(m_static), np.full(n_agents, m_static)]).astype(
                np.intp
            )
            self.table = np.ascontiguousarray(geo.table[:, self.column])
            self.r = np.empty((n_agents, width, basis.ndim))
            self.clear = _ClearanceTests(geo, basis.domain.upper, n_agents)
            self.ok = np.empty((n_agents, width), dtype=bool)


class _ClearanceTests:
    """Per (agent, column) squared distances beyond which a check of the step has nothing to do.

    Columns are those of the dense step: the static obstacles, then the agents. Each table
    implies the "nothing to do" answer of one check (by a relative slack of 1e-9 over its own
    test, so that rounding of a squared distance computed another way cannot turn it):

    - ``guard``: no agent in a keep-out margin (:func:`check_state` returns ``None``);
    - ``pairs``: no measured pair closer than the keep-out (``_check_pairs``) and no pair the
      pair filter could shorten, for any controls of norm at most ``u_max``
      (:func:`pairs_are_apart`);
    - ``reach``: no agent within reach of a keep-out ball (the static filter's own test);
    - ``all``: the largest of these and the blend's influence radius, one test for the
      common step with nothing near.

    The box ``[lo, upper - lo]`` with ``lo`` just above ``u_max dt`` keeps every step inside
    the walls and every agent inside the domain. Own columns are ``-1``: never a reason to
    act. A NaN distance fails every test; centres given with the observation that are not
    finite (an infinite centre would pass them) skip the tables, so the guard reports them.
    """

    def __init__(self, geo: _Geometry, upper: FloatArray, n_agents: int) -> None:
        step = geo.step
        m = geo.m_static
        width = m + n_agents
        slack = 1.0 + 1e-9
        opts = geo.options
        keep = 0.0 if opts is None else opts.agent_keepout
        apart = (keep * PAIR_INFLATE + 2.0 * step * slack) ** 2 * (1.0 + 1e-12) * slack
        own = (np.arange(n_agents), m + np.arange(n_agents))
        self.guard = np.full((n_agents, width), -1.0)
        self.guard[:, :m] = (geo.keepout * slack) ** 2
        self.pairs = np.full((n_agents, width), apart)
        self.pairs[:, :m] = -1.0
        self.pairs[own] = -1.0
        self.reach = np.full((n_agents, width), -1.0)
        self.reach[:, :m] = geo.reach_sq
        outer = np.concatenate(
            [geo.outer_sq, np.full(n_agents, geo.agent_outer**2 * PREFILTER_SLACK)]
        )
        self.all = np.maximum(np.maximum(self.guard, self.pairs), np.maximum(self.reach, outer))
        self.all[own] = -1.0
        self.lo = step * slack
        self.hi = np.asarray(upper, dtype=float) - self.lo


@dataclass
class _Clearance:
    """Which checks of one dense numpy step have nothing to do (see :class:`_ClearanceTests`)."""

    r: FloatArray
    q: FloatArray
    guard_free: bool
    pairs_free: bool
    filter_free: bool
    nothing_near: bool


@dataclass
class FirstOrderController(TeamSteps, CompiledSteps, FilterSteps):
    """The first-order law with obstacle avoidance (eq. 16-18, 24-25, 29).

    Parameters
    ----------
    basis
        Fourier basis of the domain.
    mu
        Target coefficients ``mu_k``, or a density (e.g. ``ergocover.Uniform()``): projected
        onto the basis with the obstacles masked out (eq. 33,
        :func:`~ergocover.control._arguments.target_coefficients`).
    u_max
        Speed bound; every returned control has ``|u_j| <= u_max``.
    dt
        Control period. The metric integrates with it, and the safety filter and the walls
        check the step ``x + u dt``.
    obstacles
        Static obstacles: an :class:`~ergocover.geometry.obstacles.ObstacleSet`, a list of
        :class:`~ergocover.geometry.obstacles.CircularObstacle` or ``None`` for none. Moving
        obstacles pass their current centres to :meth:`step`.
    avoidance
        Avoidance options, or ``None`` for the plain Mathew & Mezić law (the baseline), which
        only reflects at the walls.
    on_unsafe
        What a measured position inside an obstacle or outside the domain does:
        ``"raise"`` (default) an :class:`~ergocover.core.errors.UnsafeStateError`, or
        ``"recover"``: push the agent out along the outward normal and count it in
        ``stats.recoveries``. Positions inside a keep-out margin are always steered out (and
        counted in ``stats.margin_exits``). See :mod:`~ergocover.control.safety.guard`.
    kernel
        ``"numpy"`` (default) or ``"numba"``: the compiled step of
        :mod:`ergocover.control._kernels` (the ``fast`` extra). Both compute the same law; they
        agree per step to rounding. The compiled step knows circles only.
    shapes
        Obstacles of other shapes and occupancy maps
        (:class:`~ergocover.geometry.shapes.ShapeSet`): the field of eq. 23 on their signed
        distance and normal (:mod:`~ergocover.geometry.shape_fields`), and the segment filter
        of :mod:`~ergocover.control.safety.shapes`. Moving shapes pass their translations to
        :meth:`step` (``shape_offsets`` and ``next_shape_offsets``).
    blocks
        With the compiled kernel and circles only, let an engine take whole blocks of steps in
        one compiled call (:meth:`run_block`); ``False``: one :meth:`step` per step. The
        results are the same bit for bit.

    Examples
    --------
    Two agents cover the unit square around a disk, with the target density masked by it
    (eq. 33):

    >>> import numpy as np
    >>> from ergocover import CircularObstacle, Domain, FourierBasis, ObstacleSet, Uniform
    >>> from ergocover.geometry.masking import masked_mu
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=10)
    >>> obs = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.1)], ndim=2)
    >>> mu = masked_mu(Uniform(), basis, obs, resolution=50)
    >>> ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=0.01, obstacles=obs)
    >>> x = np.array([[0.2, 0.2], [0.8, 0.3]])
    >>> phis = []
    >>> for _ in range(100):
    ...     u = ctrl.step(positions=x)
    ...     x = x + u * ctrl.dt
    ...     phis.append(ctrl.phi)
    >>> u.shape, bool(np.all(np.linalg.norm(u, axis=1) <= ctrl.u_max))
    ((2, 2), True)
    >>> phis[-1] < phis[9], ctrl.stats.steps
    (True, 100)
    """

    #: Warn (:class:`~ergocover.core.errors.UnprovenStepWarning`) after a step that could not be
    #: proven safe; the engines turn it off while they run and report the totals once.
    warn_unproven = True

    order: ClassVar[int] = 1

    basis: SpectralBasis
    mu: FloatArray
    u_max: float
    dt: float
    obstacles: ObstacleSet | None = None
    avoidance: AvoidanceOptions | None = field(default_factory=AvoidanceOptions)
    kernel: str = "numpy"
    on_unsafe: str = "raise"
    shapes: ShapeSet | None = None
    blocks: bool = True
    stats: FirstOrderStats = field(default_factory=FirstOrderStats, init=False)
    metric: ErgodicMetric = field(init=False)
    _geo: _Geometry | None = field(default=None, init=False, repr=False, compare=False)
    _buf: _Buffers | None = field(default=None, init=False, repr=False, compare=False)
    _compiled: object = field(default=None, init=False, repr=False, compare=False)
    _phi_numba: Any = field(default=None, init=False, repr=False, compare=False)
    _lam: FloatArray = field(init=False, repr=False, compare=False)
    _team: TeamSize = field(default_factory=TeamSize, init=False, repr=False, compare=False)
    _parked_cache: tuple[bytes, ObstacleSet] | None = field(
        default=None, init=False, repr=False, compare=False
    )
    escaping: NDArray[np.bool_] | None = field(default=None, init=False, repr=False)
    """Agents (in the order of ``positions``) in escape mode: instead of the law they follow
    the nearest keep-out surface counter-clockwise
    (:func:`~ergocover.control.safety.moving.boundary_following`),
    through the safety filter. The engine sets it for agents found stuck and clears it after
    one stuck window; a robot loop may set it too."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.u_max) and self.u_max > 0):
            raise ValueError(f"u_max must be finite and > 0, got {self.u_max}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt}")
        if self.kernel not in KERNELS:
            raise ConfigurationError(
                f"unknown step kernel {self.kernel!r}; choose one of {', '.join(KERNELS)}"
            )
        if self.on_unsafe not in ON_UNSAFE:
            raise ConfigurationError(
                f"on_unsafe must be one of {', '.join(ON_UNSAFE)}, got {self.on_unsafe!r}"
            )
        # a list of CircularObstacle, or a density as mu: converted (or a clear ArgumentError)
        self.obstacles = obstacle_set(self.obstacles, self.basis.ndim, "FirstOrderController")
        self.mu = target_coefficients(self.mu, self.basis, self.obstacles, "FirstOrderController")
        obs = self.obstacles
        if self.avoidance is not None and len(obs):
            room = float((obs.margins + obs.bands).min())
            if self.step_length > room:
                raise UnsafeStateError(
                    f"the step u_max*dt = {self.step_length:g} is longer than the smallest "
                    f"margin + band = {room:g} of the obstacles, so the avoidance law could not "
                    f"act in time; use dt <= {room / self.u_max:g} or wider bands"
                )
        if self.shapes is not None and len(self.shapes):
            if self.shapes.ndim != self.basis.ndim:
                raise ConfigurationError(
                    f"the shapes are {self.shapes.ndim}-D but the domain is {self.basis.ndim}-D"
                )
            if self.kernel == "numba":
                raise ConfigurationError(
                    "the 'numba' step kernel knows circular obstacles only; use the 'numpy' "
                    "kernel (simulation.engine: numpy) with shaped obstacles or maps"
                )
            if self.avoidance is not None:
                room = float((self.shapes.margins + self.shapes.bands).min())
                if self.step_length > room:
                    raise UnsafeStateError(
                        f"the step u_max*dt = {self.step_length:g} is longer than the "
                        f"smallest margin + band = {room:g} of the shapes, so the avoidance law "
                        f"could not act in time; use dt <= {room / self.u_max:g} or wider bands"
                    )
        else:
            self.shapes = None
        self.metric = ErgodicMetric(self.basis, self.mu)
        self._lam = np.ascontiguousarray(self.basis.lambdas)
        if self.kernel == "numba":
            if not isinstance(self.basis, FourierBasis):
                raise ConfigurationError(FREE_SPACE_KERNEL)
            _import_numba_kernel()  # a clear ConfigurationError if numba is not installed

    @property
    def phi(self) -> float:
        """The ergodic metric ``phi(t)`` after the last step."""
        metric = self.metric
        if self.kernel == "numba" and metric.agent_time > 0:
            # the same phi_value as ErgodicMetric.phi, compiled
            fn = self._phi_numba
            if fn is None:
                fn = self._phi_numba = _import_numba_kernel().CompiledPhi(self.basis.lambdas)
            return float(fn(metric.trajectory_sum, metric.agent_time, metric.mu))
        return metric.phi()

    @property
    def time(self) -> float:
        """Time integrated so far."""
        return self.metric.time

    def reset(self) -> None:
        """Forget the trajectory, the escape mode and the counters."""
        self.metric.reset()
        self.stats = FirstOrderStats()
        self.escaping = None
        self._team.reset()

    def gradient_B(self, positions: FloatArray) -> FloatArray:
        """``B_j`` of eq. 16 for the current ``S_k`` (no state change).

        Parameters
        ----------
        positions
            Agent positions, shape ``(N, n)``.

        Returns
        -------
        FloatArray
            ``B_j``, shape ``(N, n)``.
        """
        tables: Any = self.basis.tables(positions)  # the basis's own kind of tables
        return self.basis.contract_gradient(self.metric.weighted_S(), tables)

    @property
    def agent_keepout(self) -> float:
        """The keep-out distance between agents that the pair filters keep (0: none).

        :attr:`AvoidanceOptions.pair_keepout`; 0 for the baseline without avoidance.
        """
        return 0.0 if self.avoidance is None else self.avoidance.pair_keepout

    @property
    def step_length(self) -> float:
        """The longest step ``u_max dt`` (:func:`~ergocover.control.dynamics.step_length`)."""
        return step_length(self.u_max, self.dt)

    @property
    def bound(self) -> float:
        """The speed bound ``u_max``."""
        return self.u_max

    def step(self, observation: Observation | None = None, /, **fields: Any) -> FloatArray:
        """Advance the metric by one period and return the controls for the next one.

        Parameters
        ----------
        observation
            An :class:`~ergocover.control.contract.Observation`; or give its fields as
            keywords: ``positions`` ``(N, n)`` (required), ``obstacle_centers`` (current
            centres ``(M, n)``, default the static ones) and ``next_obstacle_centers`` (the
            centres one period later, for moving obstacles: the step is then made safe against
            the keep-out balls there by
            :func:`~ergocover.control.safety.moving.filter_step_moving` instead of the static
            filter). ``velocities`` are ignored (the control is the velocity).
        **fields
            The fields of the observation, when ``observation`` is not given.

        Returns
        -------
        numpy.ndarray
            Velocities ``(N, n)`` with ``|u_j| <= u_max``, to apply for ``dt``.
        """
        return reported_step(self, self._step, observation, fields)

    def _step(self, observation: Observation | None, /, **fields: Any) -> FloatArray:
        """:meth:`step` before its report of steps not proven safe."""
        ob = Observation.of(observation, **fields)
        x = ob.positions
        if x.ndim != 2 or x.shape[1] != self.basis.ndim:
            raise ValueError(f"positions must have shape (N, {self.basis.ndim}), got {x.shape}")
        assert self.obstacles is not None
        ob = check_observation(ob, self.basis.ndim, len(self.obstacles))
        x = ob.positions
        # a finite sum implies finite entries; only a non-finite sum needs the full check
        if not np.isfinite(x.sum()) and not np.all(np.isfinite(x)):
            raise NonFiniteStateError(
                "positions contain NaN or inf: no control is safe for an agent "
                "whose position is unknown; check the measurements"
            )
        self._team.check(x.shape[0])
        obstacle_centers = ob.obstacle_centers
        next_centers = ob.next_obstacle_centers
        obs = self.obstacles
        assert obs is not None
        if obstacle_centers is None:
            centers = obs.centers
        else:
            centers = np.asarray(obstacle_centers, dtype=float)
        opts = self.avoidance
        c_next = None if next_centers is None else np.asarray(next_centers, dtype=float)
        parked = ob.parked_agents
        if parked is not None and parked.size and opts is not None:
            # failed agents are static obstacles for the others (field, filters and bumps)
            obs = self._with_parked(parked)
            centers = np.concatenate([centers, parked])
            if c_next is not None:
                c_next = np.concatenate([c_next, parked])
        geo = self._geometry(obs)
        shapes = self.shapes if opts is not None else None
        world = None if shapes is None else _ShapeStep(shapes, ob, self.step_length)
        guard = None
        shape_guard = None
        quick = _import_numba_kernel() if self.kernel == "numba" and world is None else None
        lean = None
        if (
            quick is None
            and world is None
            and c_next is None
            and opts is not None
            and opts.safety_filter
            and (parked is None or not parked.size)
        ):
            lean = self._clearance(x, centers, geo)
        if (
            opts is not None
            and not (lean is not None and lean.guard_free)
            and not (
                quick is not None
                and quick.state_is_clear(x, centers, geo.keepout, self.basis.domain.upper)
            )
        ):
            guard = check_state(
                x, centers, obs.radii, geo.keepout, self.basis.domain.upper, self.on_unsafe
            )
            if world is not None:
                shape_guard = check_shapes(
                    x, world.shapes, world.offsets, self.on_unsafe, world.near_distances(x)
                )
        # measured agents closer than their keep-out: the pair filter cannot separate them (it
        # can only shorten steps), so they are pushed apart, counted, and warned about
        crowded = None
        if (
            opts is not None
            and opts.safety_filter
            and opts.inter_agent
            and x.shape[0] > 1
            and not (lean is not None and lean.pairs_free)
        ):
            crowded = self._check_pairs(x, ob.parked_agents, quick)
        if c_next is not None and opts is not None and opts.safety_filter:
            u = self._step_moving(x, centers, c_next, geo, world)
        elif self.kernel == "numba":
            u = self._step_numba(x, centers, geo)
        else:
            u = self._step_numpy(x, centers, geo, world=world, lean=lean)
        esc = self.escaping
        if (
            esc is not None
            and esc.shape == (x.shape[0],)
            and esc.any()
            and (geo.keepout.size or world is not None)
        ):
            u = self._escape(x, u, esc, centers, centers if c_next is None else c_next, geo, world)
        if shape_guard is not None:
            u = self._steer_out_shapes(x, u, shape_guard)
        if guard is not None:
            u = self._steer_out(x, u, guard)
        if world is not None and (guard is not None or shape_guard is not None):
            # a way out of one obstacle's margin must not cut into a shape's
            steered = np.zeros(x.shape[0], dtype=bool)
            for g in (guard, shape_guard):
                if g is not None:
                    steered |= g.steer
            idx = np.flatnonzero(steered)
            u[idx] = self._shape_filter(x[idx], u[idx], centers, geo.keepout, c_next, world)
        if crowded is not None:
            u = self._push_apart(x, u, crowded, ob.parked_agents, centers, c_next, geo, world)
        elif (
            opts is not None
            and opts.safety_filter
            and opts.inter_agent
            and not (lean is not None and lean.pairs_free)
            and not (
                (parked is None or not parked.size)
                and (pairs_are_apart if quick is None else quick.pairs_are_apart)(
                    x, u, self.dt, opts.agent_keepout * PAIR_INFLATE
                )
            )
        ):
            u_team = self._team_filter(x, u, ob.parked_agents, centers, c_next, geo, world)
            if world is not None and world.moving:
                # a shortened step may end where a moving shape will be: filter it again
                u_team = self._shape_filter(x, u_team, centers, geo.keepout, c_next, world)
            u = u_team
        return u

    # ------------------------------------------------------------------ contract: state
    def state(self) -> State:
        """The metric, the counters and the escape mode (see the contract).

        Returns
        -------
        State
            Copies, as a dictionary of arrays.
        """
        out = metric_state(self.metric)
        out.update(self.stats.as_state())
        if self.escaping is not None:
            out["escaping"] = self.escaping.copy()
        out.update(self._team.state())
        return out

    def load_state(self, state: State) -> None:
        """Restore :meth:`state` exactly.

        Parameters
        ----------
        state
            Output of :meth:`state`.
        """
        load_metric_state(self.metric, state)
        self.stats = FirstOrderStats()
        self.stats.load(state)
        esc = state.get("escaping")
        self.escaping = None if esc is None else np.asarray(esc, dtype=bool).copy()
        self._team.load(state)

    def add_agents(self, count: int) -> None:
        """Append agents (not escaping) to the end of the team.

        Parameters
        ----------
        count
            How many agents join.
        """
        if self.escaping is not None:
            self.escaping = np.concatenate([self.escaping, np.zeros(count, dtype=bool)])
        self._team.add(count)

    def remove_agents(self, indices: ArrayLike) -> None:
        """Drop agents from the team; the metric keeps what they covered.

        Parameters
        ----------
        indices
            Their positions in the current arrays.
        """
        if self.escaping is not None:
            self.escaping = np.delete(self.escaping, np.asarray(indices, dtype=int))
        self._team.remove(indices)

    def summary_figures(self) -> dict[str, Any]:
        """No figures beyond the common counters.

        Returns
        -------
        dict
            Empty.
        """
        return {}

    def set_escaping(self, mask: NDArray[np.bool_] | None) -> None:
        """Set :attr:`escaping`.

        Parameters
        ----------
        mask
            ``(N,)``: the agents in escape mode; ``None`` or all false for none.
        """
        self.escaping = None if mask is None or not np.any(mask) else np.asarray(mask, bool)

    # ------------------------------------------------------------------ internals
    def _geometry(self, obs: ObstacleSet) -> _Geometry:
        geo = self._geo
        if (
            geo is None
            or geo.obstacles is not obs
            or geo.options is not self.avoidance
            or geo.limits != (self.u_max, self.dt)  # u_max or dt set on the controller
        ):
            geo = _Geometry(obs, self.avoidance, self.u_max, self.dt)
            self._geo = geo
            self._buf = None
            self._compiled = None
        return geo

    def _buffers(self, geo: _Geometry, n_agents: int) -> _Buffers:
        buf = self._buf
        if buf is None or buf.n_agents != n_agents:
            opts = self.avoidance
            dense = opts is not None and opts.inter_agent and 1 < n_agents <= _DENSE_AGENTS
            buf = _Buffers(self.basis, geo, n_agents, dense)
            self._buf = buf
        return buf

    @staticmethod
    def _dense_distances(
        x: FloatArray, centers: FloatArray, geo: _Geometry, buf: _Buffers
    ) -> tuple[FloatArray, FloatArray]:
        """``r = x_j - c`` ``(N, M + N, n)`` and ``|r|^2``: static centres, then the agents."""
        cc = buf.centers
        m_static = geo.m_static
        if buf.centers_src is not centers:
            cc[:m_static] = centers
            buf.centers_src = centers if obstacle_static(centers, geo) else None
        cc[m_static:] = x
        r = np.subtract(x[:, None, :], cc[None, :, :], out=buf.r)
        return r, _dot_last3(r)

    def _clearance(self, x: FloatArray, centers: FloatArray, geo: _Geometry) -> _Clearance | None:
        """The dense step's distances, and which checks they show to have nothing to do.

        One ``(N, M + N)`` table of squared distances serves the guard, both pair checks,
        the blend and the static filter of a small team among static circles; each check
        still runs in full whenever its table does not rule it out (``None``: a large team).
        """
        buf = self._buffers(geo, x.shape[0])
        if not buf.dense:
            return None
        if not obstacle_static(centers, geo) and not np.isfinite(centers.sum()):
            return None  # an infinite centre passes every ">=" test: the guard reports it
        r, q = self._dense_distances(x, centers, geo, buf)
        tests = buf.clear
        ok = buf.ok
        size = ok.size
        in_box = float(x.min()) >= tests.lo and float((x - tests.hi).max()) <= 0.0
        # count_nonzero is the cheapest reduction of a small boolean table
        if in_box and np.count_nonzero(np.greater_equal(q, tests.all, out=ok)) == size:
            return _Clearance(r, q, True, True, True, True)
        guard_free = in_box and np.count_nonzero(np.greater_equal(q, tests.guard, out=ok)) == size
        pairs_free = np.count_nonzero(np.greater_equal(q, tests.pairs, out=ok)) == size
        filter_free = in_box and np.count_nonzero(np.greater_equal(q, tests.reach, out=ok)) == size
        return _Clearance(r, q, guard_free, pairs_free, filter_free, False)

    def _step_numpy(
        self,
        x: FloatArray,
        centers: FloatArray,
        geo: _Geometry,
        static_filter: bool = True,
        world: _ShapeStep | None = None,
        lean: _Clearance | None = None,
    ) -> FloatArray:
        """The numpy step; with ``static_filter=False`` the bounded control before any filter.

        ``world`` adds the (agent, shape) pairs to the blend and the shape filter after the
        circle filter; without it the step is exactly the circle law. ``lean`` gives the
        distances of :meth:`_clearance`, and skips the parts it shows to have nothing to do.
        """
        n_agents = x.shape[0]
        dt = self.dt
        buf = self._buffers(geo, n_agents)
        spec = buf.spectral
        metric = self.metric

        # Authors' order: add f_k(x(t)) dt, then B_j from the updated S_k, then move.
        spec.tables(x)
        sf = spec.sum_f(dt)  # dt * sum_j f_k(x_j), as ErgodicMetric.accumulate adds it
        np.add(metric.trajectory_sum, sf, out=metric.trajectory_sum)
        metric.tick(n_agents, dt)
        s_k = np.multiply(metric.mu, metric.agent_time, out=buf.s_k)
        np.subtract(metric.trajectory_sum, s_k, out=s_k)
        b = spec.gradient(s_k)
        p, b_zero = ergodic_direction(b)
        v_opt = -p
        self.stats.steps += 1
        zeros = count_true(b_zero)
        if zeros:
            self.stats.fallback += zeros

        opts = self.avoidance
        upper = self.basis.domain.upper
        if opts is None:
            return reflect_walls(
                x, clip_to_bound(self.u_max * v_opt, self.u_max), dt, self.basis.domain
            )
        m_static = geo.m_static
        inter = opts.inter_agent and n_agents > 1
        # --- (agent, obstacle) pairs within an influence radius
        if lean is not None and lean.nothing_near:
            q_static = lean.q[:, :m_static]
            direction = None
        elif buf.dense:
            if lean is None:
                r, q = self._dense_distances(x, centers, geo, buf)
            else:
                r, q = lean.r, lean.q
            near = q < buf.outer_sq
            q_static = q[:, :m_static]
            extra = None if world is None else world.pair_terms(x)
            if near.any() or extra is not None:
                jj, kk = np.nonzero(near)
                rp, qp, tab = r[jj, kk], q[jj, kk], buf.table[:, kk]
                if extra is not None:
                    jj, rp, qp, tab = _with_pairs((jj, rp, qp, tab), extra)
                direction, _ = blend_pairs(v_opt, p, jj, rp, qp, tab, opts.bump)
            else:
                direction = None
        else:
            r = x[:, None, :] - centers[None, :, :]
            q_static = _dot_last3(r)
            jj, kk = np.nonzero(q_static < geo.outer_sq)
            rp, qp, tab = r[jj, kk], q_static[jj, kk], geo.table_static[:, kk]
            if inter:
                a, bb, r_ab, q_ab = agent_pairs(x, geo.agent_outer, upper)
                if a.size:
                    col = geo.table[:, m_static : m_static + 1]
                    jj = np.concatenate([jj, a, bb])
                    rp = np.concatenate([rp, r_ab, -r_ab])
                    qp = np.concatenate([qp, q_ab, q_ab])
                    tab = np.concatenate([tab, np.broadcast_to(col, (5, 2 * a.size))], axis=1)
            extra = None if world is None else world.pair_terms(x)
            if extra is not None:
                jj, rp, qp, tab = _with_pairs((jj, rp, qp, tab), extra)
            if jj.size:
                direction, _ = blend_pairs(v_opt, p, jj, rp, qp, tab, opts.bump)
            else:
                direction = None
        if direction is None:
            # no pair within an influence radius: V* = V_opt, already a unit vector
            direction = v_opt
        else:
            # --- normalise V*, with the deterministic fallback where it vanishes
            direction, vanish = unit_direction(direction, x, p, centers, geo.keepout)
            fell_back = count_true(vanish)
            if fell_back:
                if world is not None:
                    # the tangent of the nearest keep-out surface, circles and shapes together
                    fb = world.fallback(
                        x, p, centers, geo.keepout, fallback_direction(x, p, centers, geo.keepout)
                    )
                    direction = np.where(vanish[:, None], fb, direction)
                self.stats.fallback += fell_back
        u = clip_to_bound(self.u_max * direction, self.u_max)  # eq. 24
        if not static_filter:
            return u
        if not opts.safety_filter:
            return reflect_walls(x, u, dt, self.basis.domain)
        if lean is not None and lean.filter_free:
            return u  # what filter_velocities returns: no step can reach a ball or a wall
        res = filter_velocities(
            x, u, dt, upper, centers, geo.keepout, center_sq=q_static, reach_sq=geo.reach_sq
        )
        if res.acted.any():
            self.stats.filter_acted += int(res.acted.sum())
            self.stats.filter_held += int(res.held.sum())
        if world is None:
            return res.velocities
        return self._shape_filter(x, res.velocities, centers, geo.keepout, None, world)


PairLists = tuple[NDArray[np.intp], FloatArray, FloatArray, FloatArray]


def _with_pairs(pairs: PairLists, extra: PairLists) -> PairLists:
    """The circle pair lists ``(jj, r, q, table)`` followed by the shape pairs."""
    jj, rp, qp, tab = pairs
    ej, er, eq, et = extra
    return (
        np.concatenate([jj, ej]),
        np.concatenate([rp, er]),
        np.concatenate([qp, eq]),
        np.concatenate([tab, et], axis=1),
    )


class _ShapeStep:
    """The shaped obstacles as one step sees them (their translations now and next)."""

    def __init__(self, shapes: ShapeSet, ob: Observation, step: float) -> None:
        self.shapes = shapes
        self.offsets = ob.shape_offsets
        self.next_offsets = ob.next_shape_offsets
        if self.next_offsets is not None and self.offsets is None:
            self.offsets = np.zeros_like(self.next_offsets)
        reach = step
        if self.next_offsets is not None and self.offsets is not None:
            shift = self.next_offsets - self.offsets
            reach += float(np.sqrt(np.einsum("si,si->s", shift, shift)).max(initial=0.0))
        # every query of this step (guard, pairs, filter) is within this of a surface
        self.reach = shapes.margins + shapes.bands + reach
        self._cache: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def near_distances(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(N, S)`` distances and normals of the agents near a shape (``inf`` elsewhere).

        Computed once per step for the step's positions and shared by the guard, the blend
        and the filter.
        """
        cache = self._cache
        if cache is None or cache[0] is not x:
            d, n = self.shapes.distance_normal(x, self.offsets, within=self.reach)
            cache = self._cache = (x, d, n)
        return cache[1], cache[2]

    @property
    def moving(self) -> bool:
        """Whether the shapes move during this step."""
        return self.next_offsets is not None

    def pair_terms(self, x: FloatArray) -> PairLists | None:
        """The (agent, shape) pairs within a band, as blend pairs (``None`` if there is none)."""
        jj, kk, d, n = shape_pairs(x, self.shapes, self.offsets, self.near_distances(x))
        if jj.size == 0:
            return None
        r, q, table = pair_terms(d, n, kk, self.shapes)
        return jj, r, q, table

    def fallback(
        self,
        x: FloatArray,
        p: FloatArray,
        centers: FloatArray,
        keepout: FloatArray,
        circle_fallback: FloatArray,
    ) -> FloatArray:
        """The fallback tangent of the nearest keep-out surface, circles and shapes together."""
        gap_s, _, nrm = self.shapes.min_gap(x, self.offsets, keepout=True)
        if centers.shape[0]:
            r = x[:, None, :] - centers[None]
            gap_c = (np.sqrt(dot_last(r, r)) - keepout[None]).min(axis=1)
        else:
            gap_c = np.full(x.shape[0], np.inf)
        t = head_on_tangent(nrm)
        t = np.where((dot_last(t, p) > 0)[:, None], -t, t)  # p^T t <= 0: eq. 26
        return np.asarray(np.where((gap_s < gap_c)[:, None], t, circle_fallback))


def obstacle_static(centers: FloatArray, geo: _Geometry) -> bool:
    """Whether the centres are the obstacle set's own static array (not a moving copy).

    Parameters
    ----------
    centers
        The centres a step was given.
    geo
        The controller's obstacle geometry.

    Returns
    -------
    bool
        ``True`` if ``centers`` is ``geo.obstacles.centers`` itself (identity, not equality).
    """
    return centers is geo.obstacles.centers


def _dot_last3(r: FloatArray) -> FloatArray:
    """``|r|^2`` over the last axis of an ``(N, M, n)`` array."""
    return dot_last(r, r)
