"""The second-order (bounded-force) ergodic controller with vector-field tracking (section 3B).

Far from obstacles it is the law of Mathew & Mezić (eq. 21),

.. math:: u_j = -F_{max} \\frac{c v_j + B_j}{\\|c v_j + B_j\\|}.

Inside the influence band of an obstacle it tracks the speed-scaled unit Panagou field
(eq. 30-32, :mod:`~ergocover.control.speed_scaling`),

.. math:: u_j = K (s \\hat F - \\dot x_j) + D_x(s \\hat F)\\, \\dot x_j,

with ``p_j = B_j(t_e)/|B_j(t_e)|`` frozen when the agent enters the band and released when it
leaves (the authors' choice; it avoids abrupt changes of the reference). The feed-forward
``d/dt (s F_hat)`` is computed analytically from the Jacobian, not by differencing steps. If
the band of several obstacles overlap, the obstacle whose keep-out surface is nearest is tracked.

Whatever the law asks for, the applied control has ``|u| <= F_max``: requests above it are cut
to the bound (and counted), and :func:`~ergocover.control.safety.braking.braking_filter` then keeps
the braking
invariant that makes every recorded position safe and inside the domain.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.control._arguments import obstacle_set, target_coefficients
from ergocover.control._second_order_compiled import CompiledSteps, _import_kernel
from ergocover.control._second_order_shapes import ShapeBraking
from ergocover.control._second_order_team import TeamSteps
from ergocover.control.avoidance import ergodic_direction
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
from ergocover.control.first_order import FREE_SPACE_KERNEL, KERNELS
from ergocover.control.safety.braking import (
    brake_velocity,
    braking_distance,
    braking_filter,
    segment_safe,
)
from ergocover.control.safety.guard import ON_UNSAFE, check_state, describe_agents
from ergocover.control.safety.shapes import check_shapes
from ergocover.control.safety.static import clip_to_bound
from ergocover.control.speed_scaling import SpeedScaling, compute_s_star, scaled_field
from ergocover.core._tolerances import MEASURED_BRAKE_SLACK
from ergocover.core.basis import FourierBasis, SpectralBasis
from ergocover.core.errors import (
    ConfigurationError,
    NonFiniteStateError,
    UnsafeStateError,
)
from ergocover.core.metric import ErgodicMetric
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.geometry.shape_fields import normal_field, normal_field_jacobian
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]


@dataclass
class SecondOrderStats(ControllerStats):
    """Counters of :class:`SecondOrderController` (in addition to the first-order ones).

    Parameters
    ----------
    force_cuts
        Agent-steps in which the law asked for more than ``F_max`` and was cut to it.
    speed_caps
        Agent-steps in which the speed cap ``v_max`` was applied.
    evasions
        Agent-steps in which an agent the pair filter would have stopped accelerated away from
        its neighbours instead (see :meth:`SecondOrderController._evade`).
    tracking
        Agent-steps spent tracking an obstacle field (inside a band).
    max_request
        Largest force the law asked for (before any cut).
    """

    force_cuts: int = 0
    speed_caps: int = 0
    evasions: int = 0
    tracking: int = 0
    max_request: float = 0.0


def ergodic_force(
    b: FloatArray,
    v: FloatArray,
    f_max: float,
    damping: float,
    positions: FloatArray | None = None,
    centre: FloatArray | None = None,
) -> FloatArray:
    """Eq. 21, ``-F_max (c v + B)/|c v + B|``, deterministic where ``c v + B = 0``.

    ``B`` vanishes on the walls' corners (the Neumann basis has no normal gradient there), so an
    agent at rest in a corner gets no information. There the force points from ``positions``
    to the domain ``centre`` (if given), else it is zero.

    Parameters
    ----------
    b
        ``B_j`` of eq. 16 per agent, shape ``(N, n)``.
    v
        Agent velocities, shape ``(N, n)``.
    f_max
        Force bound ``F_max``.
    damping
        ``c`` of eq. 21.
    positions
        Agent positions ``(N, n)``, for the default direction where ``c v + B = 0``.
    centre
        Centre of the domain, the default direction's target.

    Returns
    -------
    FloatArray
        Forces ``(N, n)`` of magnitude ``F_max`` (0 where there is no direction and no
        ``centre``).
    """
    w = damping * v + b
    norm = np.sqrt(np.einsum("ni,ni->n", w, w))
    u = -f_max * w / np.where(norm > 0, norm, np.inf)[:, None]
    zero = ~(norm > 0)
    if positions is not None and centre is not None and np.any(zero):
        d = centre - positions
        dn = np.sqrt(np.einsum("ni,ni->n", d, d))
        n = positions.shape[1]
        inward = np.where(
            (dn > 0)[:, None], d / np.where(dn > 0, dn, 1.0)[:, None], np.ones(n) / np.sqrt(n)
        )
        u = np.where(zero[:, None], f_max * inward, u)
    return np.asarray(u)


#: What an agent is whose full braking path is not clear (the recover warning).
@dataclass
class _World:
    """What one step of :class:`SecondOrderController` sees (see ``_world``)."""

    obs: ObstacleSet
    scaling: SpeedScaling
    centers: FloatArray
    ovel: FloatArray | None
    keep_centers: FloatArray
    shapes: ShapeSet | None
    s_off: FloatArray | None
    s_vel: FloatArray | None
    parked: FloatArray | None
    with_parked: bool
    kernel: Any
    upper: FloatArray


@dataclass
class SecondOrderController(TeamSteps, CompiledSteps, ShapeBraking):
    """Bounded-force ergodic coverage with obstacle avoidance, online step API.

    Parameters
    ----------
    basis, mu
        Fourier basis and target coefficients (or a density, projected with the obstacles
        masked out, as for :class:`~ergocover.control.first_order.FirstOrderController`).
    f_max
        Force (acceleration) bound; every returned control has ``|u_j| <= f_max``.
    damping
        ``c`` of eq. 21.
    gain
        ``K`` of eq. 30.
    dt
        Control period.
    obstacles
        Obstacles: an :class:`~ergocover.geometry.obstacles.ObstacleSet`, a list of
        :class:`~ergocover.geometry.obstacles.CircularObstacle` or ``None`` for none.
    v_max
        Speed cap; ``None`` derives the largest speed that can brake within ``margin + band``
        of every obstacle.
    epsilon
        ``epsilon`` of eq. 31.
    avoidance
        ``False`` for the plain law of eq. 21 (walls still enforced by the braking filter).
    agent_band
        Influence band around a parked (failed) agent, which the others track around.
    on_unsafe
        ``"raise"`` (default): a measured agent inside an obstacle, outside the domain,
        faster than ``v_max``, or whose full braking would run into a static obstacle (a
        circle, a shape or a map wall) or leave the domain raises
        :class:`~ergocover.core.errors.UnsafeStateError`;
        ``"recover"``: it is pushed out at full force (or brakes) and counted in
        ``stats.recoveries``. Agents inside a keep-out margin are always pushed out along the
        outward normal (``stats.margin_exits``); see :mod:`~ergocover.control.safety.guard`.
    agent_keepout
        Keep-out distance between agent centres kept by the pairwise braking invariant of
        :func:`~ergocover.control.safety.team.second_order_team_filter` (0: agents ignore
        each other).
    shapes
        Obstacles of other shapes and maps: tracked with the field of
        :mod:`~ergocover.geometry.shape_fields` and its Jacobian (eq. 30-32 with the curvature
        offset ``d + rho`` in place of ``|r|``), and kept out of the braking segments by
        :func:`~ergocover.control.safety.shapes.braking_clear`. Moving shapes pass their
        ``shape_offsets`` and ``shape_velocities`` to :meth:`step`.
    kernel
        ``"numpy"`` (default) or ``"numba"``: the compiled step of
        :mod:`ergocover.control._kernels.second_order` for circles (the law, the tracking and
        the braking filter in one call; the guard's interventions, the escape fan and the pair
        filter's work stay numpy). Both agree per step to rounding.
    blocks
        With the compiled kernel and circles only, let an engine take whole blocks of steps
        in one compiled call (:meth:`run_block`); ``False``: one :meth:`step` per step. The
        results are the same bit for bit.
    obstacle_max_speeds
        A bound on each obstacle's speed ``(M,)``. Among moving obstacles the braking filter
        grows each keep-out ball by the distance its obstacle can cover until the agent is at
        rest, at the larger of this bound and the obstacle's current speed; ``None``: the
        current speed only, which holds only for obstacles that do not speed up meanwhile
        (the engines pass the bounds of the motion models).

    Examples
    --------
    Two force-bounded agents around a disk, driven through the double integrator:

    >>> import numpy as np
    >>> from ergocover import CircularObstacle, Domain, FourierBasis, ObstacleSet, Uniform
    >>> from ergocover.control.dynamics import DoubleIntegrator
    >>> from ergocover.geometry.masking import masked_mu
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=10)
    >>> obs = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.1)], ndim=2)
    >>> mu = masked_mu(Uniform(), basis, obs, resolution=50)
    >>> ctrl = SecondOrderController(
    ...     basis, mu, f_max=20.0, damping=2.0, gain=20.0, dt=0.01, obstacles=obs
    ... )
    >>> x, v = np.array([[0.2, 0.2], [0.8, 0.3]]), np.zeros((2, 2))
    >>> phis = []
    >>> for _ in range(200):
    ...     u = ctrl.step(positions=x, velocities=v)
    ...     x, v = DoubleIntegrator().step(x, v, u, ctrl.dt)
    ...     phis.append(ctrl.phi)
    >>> bool(np.all(np.linalg.norm(u, axis=1) <= ctrl.f_max)), phis[-1] < phis[9]
    (True, True)
    >>> round(float(ctrl.v_max), 2)  # the derived speed cap: it brakes within margin + band
    1.45
    """

    #: Warn (:class:`~ergocover.core.errors.UnprovenStepWarning`) after a step that could not be
    #: proven safe; the engines turn it off while they run and report the totals once.
    warn_unproven = True

    order: ClassVar[int] = 2

    basis: SpectralBasis
    mu: FloatArray
    f_max: float
    damping: float
    gain: float
    dt: float
    obstacles: ObstacleSet | None = None
    v_max: float | None = None
    epsilon: float = 1.0
    avoidance: bool = True
    agent_keepout: float = 0.0
    agent_band: float = 0.05
    on_unsafe: str = "raise"
    shapes: ShapeSet | None = None
    kernel: str = "numpy"
    blocks: bool = True
    obstacle_max_speeds: FloatArray | None = None
    stats: SecondOrderStats = field(default_factory=SecondOrderStats, init=False)
    metric: ErgodicMetric = field(init=False)
    scaling: SpeedScaling = field(init=False)
    _p: FloatArray | None = field(default=None, init=False, repr=False)
    _tracked: NDArray[np.int_] | None = field(default=None, init=False, repr=False)
    _team: TeamSize = field(default_factory=TeamSize, init=False, repr=False, compare=False)
    _parked_cache: tuple[bytes, ObstacleSet, SpeedScaling] | None = field(
        default=None, init=False, repr=False, compare=False
    )
    shape_scaling: SpeedScaling | None = field(default=None, init=False, repr=False)
    _compiled: Any = field(default=None, init=False, repr=False, compare=False)
    _phi_numba: Any = field(default=None, init=False, repr=False, compare=False)
    _geometry_cache: Any = field(default=None, init=False, repr=False, compare=False)
    kernel_paths: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros(3, dtype=np.int64), init=False, repr=False, compare=False
    )
    """With the compiled kernel, the steps it took whole (0), declined to the numpy step (1)
    and handed to the numpy braking filter's escape fan (2): diagnostics of the fast path."""

    def __post_init__(self) -> None:
        for name in ("f_max", "gain", "dt"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not (np.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"damping must be finite and >= 0, got {self.damping}")
        # a list of CircularObstacle, or a density as mu: converted (or a clear ArgumentError)
        self.obstacles = obstacle_set(self.obstacles, self.basis.ndim, "SecondOrderController")
        self.mu = target_coefficients(self.mu, self.basis, self.obstacles, "SecondOrderController")
        obs = self.obstacles
        if self.on_unsafe not in ON_UNSAFE:
            raise ConfigurationError(
                f"on_unsafe must be one of {', '.join(ON_UNSAFE)}, got {self.on_unsafe!r}"
            )
        if self.shapes is not None and not len(self.shapes):
            self.shapes = None
        if self.obstacle_max_speeds is not None:
            bounds = np.asarray(self.obstacle_max_speeds, dtype=np.float64).reshape(-1)
            if bounds.shape != (len(self.obstacles),) or not np.all(
                np.isfinite(bounds) & (bounds >= 0)
            ):
                raise ValueError(
                    f"obstacle_max_speeds must be {len(self.obstacles)} finite speeds >= 0 (one "
                    f"per obstacle), got {self.obstacle_max_speeds!r}"
                )
            self.obstacle_max_speeds = bounds
        if self.kernel not in KERNELS:
            raise ConfigurationError(
                f"unknown step kernel {self.kernel!r}; choose one of {', '.join(KERNELS)}"
            )
        if self.kernel == "numba":
            if self.shapes is not None:
                raise ConfigurationError(
                    "the 'numba' step kernel knows circular obstacles only; use the 'numpy' "
                    "kernel (simulation.engine: numpy) with shaped obstacles or maps"
                )
            if not isinstance(self.basis, FourierBasis):
                raise ConfigurationError(FREE_SPACE_KERNEL)
            _import_kernel()  # a clear ConfigurationError if numba is not installed
        cap = default_speed_cap(obs, self.f_max, self.dt, self.shapes, self.obstacle_max_speeds)
        if self.v_max is None:
            self.v_max = cap
        elif self.avoidance and self.v_max > cap * (1.0 + 1e-9):
            raise UnsafeStateError(
                f"v_max = {self.v_max:g} cannot brake within margin + band of every obstacle "
                f"with f_max = {self.f_max:g} and dt = {self.dt:g}; use v_max <= {cap:.4g} "
                "(or leave it unset to derive it), a smaller dt or wider bands"
            )
        self.metric = ErgodicMetric(self.basis, self.mu)
        s_star = compute_s_star(obs.keepout, obs.influence, self.f_max, self.epsilon)
        self.scaling = SpeedScaling(s_star, self.epsilon, float(self.v_max))
        self.shape_scaling = None
        if self.shapes is not None:
            # eq. 31-32 with d + rho in place of |r| (exact for a ball, an upper bound of the
            # field's turning rate 1/(d + rho) for convex parts of other shapes)
            inner = self.shapes.rhos + self.shapes.margins
            s_shape = compute_s_star(inner, inner + self.shapes.bands, self.f_max, self.epsilon)
            self.shape_scaling = SpeedScaling(s_shape, self.epsilon, float(self.v_max))

    @property
    def phi(self) -> float:
        """The ergodic metric after the last step."""
        metric = self.metric
        if self.kernel == "numba" and metric.agent_time > 0:
            # the same phi_value as ErgodicMetric.phi, compiled
            fn = self._compiled_phi()
            return float(fn(metric.trajectory_sum, metric.agent_time, metric.mu))
        return metric.phi()

    def reset(self) -> None:
        """Forget the trajectory, the frozen orientations and the counters."""
        self.metric.reset()
        self.stats = SecondOrderStats()
        self._p = None
        self._tracked = None
        self._team.reset()
        self.kernel_paths[:] = 0

    def tracking_control(
        self,
        x: FloatArray,
        v: FloatArray,
        p: FloatArray,
        which: NDArray[np.int_],
        centers: FloatArray | None = None,
        obstacle_velocities: FloatArray | None = None,
        scaling: SpeedScaling | None = None,
    ) -> FloatArray:
        """Eq. 30 with the speed scaling of eq. 31: ``K (s F - v) + d/dt (s F)``.

        The reference ``s F_hat(x - c(t))`` changes along the motion as
        ``D(s F_hat) (x' - c')``, so a moving obstacle adds ``-D_r(s F_hat) c'``.

        Parameters
        ----------
        x, v
            Positions and velocities of the tracking agents, shape ``(N, n)``.
        p
            Their frozen orientations ``p_j``, shape ``(N, n)``.
        which
            Index of the obstacle each one tracks, shape ``(N,)``.
        centers
            Current obstacle centres ``(M, n)`` (default: the static ones).
        obstacle_velocities
            Current obstacle velocities ``(M, n)`` (default: at rest).
        scaling
            Speed scaling to use (default: the controller's).

        Returns
        -------
        FloatArray
            The requested forces ``(N, n)``, before any cut to ``F_max``.
        """
        obs = self.obstacles
        assert obs is not None
        c = obs.centers if centers is None else centers
        r = x - c[which]
        ref, dref = scaled_field(r, p, self.scaling if scaling is None else scaling, which)
        rel = v if obstacle_velocities is None else v - obstacle_velocities[which]
        return np.asarray(self.gain * (ref - v) + np.einsum("nij,nj->ni", dref, rel))

    def shape_tracking_control(
        self,
        x: FloatArray,
        v: FloatArray,
        p: FloatArray,
        which: NDArray[np.int_],
        offsets: FloatArray | None = None,
        shape_velocities: FloatArray | None = None,
    ) -> FloatArray:
        """Eq. 30 around shapes: ``K (s F - v) + D(s F) (v - c')`` with the normal field.

        Parameters
        ----------
        x, v
            ``(B, n)`` positions and velocities of the tracking agents.
        p
            ``(B, n)`` frozen orientations.
        which
            ``(B,)`` tracked shape of each agent.
        offsets, shape_velocities
            ``(S, n)`` translations and velocities of the shapes (``None``: at rest).

        Returns
        -------
        numpy.ndarray
            ``(B, n)`` requested accelerations (cut to ``F_max`` by the caller).
        """
        shapes = self.shapes
        scaling = self.shape_scaling
        assert shapes is not None and scaling is not None
        rows = np.arange(x.shape[0])
        d, n = shapes.pair_distance_normal(x, rows, which, offsets)
        hess = shapes.pair_hessian(x, rows, which, offsets)
        fh = normal_field(n, p)
        jac = normal_field_jacobian(n, hess, p)
        s_val, slope = scaling.value_and_slope(np.maximum(d + shapes.rhos[which], 0.0), which)
        ref = s_val[:, None] * fh
        dref = slope[:, None, None] * fh[:, :, None] * n[:, None, :] + s_val[:, None, None] * jac
        rel = v if shape_velocities is None else v - shape_velocities[which]
        return np.asarray(self.gain * (ref - v) + np.einsum("nij,nj->ni", dref, rel))

    def add_agents(self, count: int) -> None:
        """Make room for agents appended to the end of the state arrays.

        Parameters
        ----------
        count
            How many agents join.
        """
        if self._p is not None and self._tracked is not None:
            n = self.basis.ndim
            self._p = np.concatenate([self._p, np.zeros((count, n))])
            self._tracked = np.concatenate([self._tracked, np.full(count, -1)])
        self._team.add(count)

    def remove_agents(self, indices: ArrayLike) -> None:
        """Drop the per-agent state of agents leaving the team.

        Parameters
        ----------
        indices
            Their positions in the current arrays.
        """
        if self._p is not None and self._tracked is not None:
            keep = np.ones(self._p.shape[0], dtype=bool)
            keep[np.asarray(indices, dtype=int)] = False
            self._p = self._p[keep]
            self._tracked = self._tracked[keep]
        self._team.remove(indices)

    @property
    def bound(self) -> float:
        """The force (acceleration) bound ``F_max``."""
        return self.f_max

    def state(self) -> State:
        """The metric, the counters and the frozen band orientations.

        Returns
        -------
        State
            Copies, as a dictionary of arrays.
        """
        out = metric_state(self.metric)
        out.update(self.stats.as_state())
        if self._p is not None and self._tracked is not None:
            out["p"] = self._p.copy()
            out["tracked"] = self._tracked.copy()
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
        self.stats = SecondOrderStats()
        self.stats.load(state)
        p, tracked = state.get("p"), state.get("tracked")
        self._p = None if p is None else np.array(p, dtype=float)
        self._tracked = None if tracked is None else np.array(tracked, dtype=np.int_)
        self._team.load(state)

    def summary_figures(self) -> dict[str, Any]:
        """The second-order figures of a run's summary.

        Returns
        -------
        dict
            Speed cap, force cuts, speed caps, tracking steps, largest request and ``s*``.
        """
        st = self.stats
        return {
            "speed_cap": float(self.scaling.v_max),
            "force_cuts": st.force_cuts,
            "speed_caps": st.speed_caps,
            "tracking_steps": st.tracking,
            "max_force_requested": st.max_request,
            "s_star": [float(v) for v in self.scaling.s_star],
        }

    def _steer_force(
        self,
        x: FloatArray,
        v: FloatArray,
        directions: FloatArray,
        outside: NDArray[np.bool_] | None = None,
        static: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        static_shapes: tuple[ShapeSet, FloatArray | None] | None = None,
    ) -> FloatArray:
        """The force that takes ``v`` towards ``v_max`` along ``directions``, within both bounds.

        Out of a margin an agent heads for the velocity ``v_max`` along the outward normal, as
        fast as ``f_max`` allows. The straight way from ``v`` to that target stays in the ball
        ``|v| <= v_max`` (both ends lie in it), so the next speed never exceeds the cap; full
        force along the normal would (hypothesis found agents escaping a moving obstacle at
        full force twice in a row, at 4 with a cap of 2.8). Near a wall the normal can point
        into it: an agent whose braking segment would then leave the box drops the parts of
        the direction towards the walls, and brakes if that is not enough either. An agent
        measured outside the box (``outside``, recovered) heads back in along its direction.

        ``static`` (centres, radii and keep-out radii of the static circles) and
        ``static_shapes`` (static shapes and their offsets): the way out of one margin must not
        run into another obstacle (two discs, or a disc and a box, 0.06 apart: at full speed
        out of one, an agent could not brake before the other). An exit whose braking segment
        reaches another keep-out surface (or the body of an obstacle whose margin the agent is
        in) becomes the half-way blend with braking, or braking, which the guard's test of the
        measured state has shown clear of every obstacle.
        """
        cap = float(self.scaling.v_max)
        bound = self.f_max * (1.0 - 1e-12)
        if not np.isfinite(cap):
            return np.asarray(bound * directions)
        dt = self.dt
        domain = self.basis.domain
        none = np.zeros((0, x.shape[1]))

        def towards(d: FloatArray) -> FloatArray:
            return clip_to_bound((cap * (1.0 - 1e-9) * d - v) / dt, bound)

        u = towards(directions)
        start = x + v * dt
        ok = segment_safe(start, v + u * dt, self.f_max, dt, domain, none, np.zeros(0))
        if outside is not None:
            ok |= outside  # the way back into the box is not clipped to the box
        if not ok.all():
            bad = ~ok
            d = directions[bad].copy()
            upper = domain.upper
            # the parts towards a wall the agent is heading for (or at) go
            d = np.where(
                ((start[bad] <= 0.5 * upper) & (d < 0)) | ((start[bad] > 0.5 * upper) & (d > 0)),
                0.0,
                d,
            )
            norm = np.sqrt(np.einsum("ni,ni->n", d, d))
            d = d / np.where(norm > 0, norm, 1.0)[:, None]
            u_bad = towards(d)
            brake = clip_to_bound((brake_velocity(v[bad], self.f_max, dt) - v[bad]) / dt, bound)
            still = (norm == 0) | ~segment_safe(
                start[bad], v[bad] + u_bad * dt, self.f_max, dt, domain, none, np.zeros(0)
            )
            u[bad] = np.where(still[:, None], brake, u_bad)
        fixed_shapes = static_shapes is not None and len(static_shapes[0]) > 0
        if ((static is not None and static[0].shape[0]) or fixed_shapes) and x.shape[0]:
            need, levels = None, None
            if static is not None and static[0].shape[0]:
                centers, radii, keepout = static
                diff = x[:, None, :] - centers[None, :, :]
                inside = np.sqrt(np.einsum("nmi,nmi->nm", diff, diff)) < keepout[None, :]
                # the balls the agent is in: their bodies; the others: their keep-out balls
                need = np.where(inside, radii[None, :], keepout[None, :])
            if static_shapes is not None and fixed_shapes:
                shapes, offsets = static_shapes
                reach = shapes.margins + shapes.bands
                ds, _ = shapes.distance_normal(x, offsets, within=reach)
                # the same for the shapes: the surface of those whose margin it is in
                floor = MEASURED_BRAKE_SLACK * float(np.max(domain.upper))
                levels = np.where(ds < shapes.margins[None], floor, shapes.margins[None])

            def exits_clear(rows: NDArray[np.bool_], vel: FloatArray) -> NDArray[np.bool_]:
                """Whether the exits ``vel`` of the agents ``rows`` keep clear of the others."""
                ok = np.ones(vel.shape[0], dtype=bool)
                if need is not None:
                    ok &= segment_safe(
                        start[rows], vel, self.f_max, dt, domain, centers, need[rows]
                    )
                if levels is not None:
                    speed = np.sqrt(np.einsum("ni,ni->n", vel, vel))
                    path = vel / np.where(speed > 0, speed, 1.0)[:, None]
                    path = path * braking_distance(speed, self.f_max, dt)[:, None]
                    reach_to = shapes.first_contact(start[rows], path, offsets, levels=levels[rows])
                    ok &= reach_to >= 1.0
                return ok

            every = np.ones(x.shape[0], dtype=bool)
            clear = exits_clear(every, v + u * dt)
            if outside is not None:
                clear |= outside
            if not clear.all():
                bad = ~clear
                v_brake = brake_velocity(v[bad], self.f_max, dt)
                v_mid = 0.5 * (v[bad] + u[bad] * dt + v_brake)
                chosen = np.where(exits_clear(bad, v_mid)[:, None], v_mid, v_brake)
                u[bad] = clip_to_bound((chosen - v[bad]) / dt, bound)
        return u

    def set_escaping(self, mask: NDArray[np.bool_] | None) -> None:
        """No escape mode: force-bounded agents keep the braking invariant instead (no-op).

        Parameters
        ----------
        mask
            Ignored (the contract's argument).
        """

    def step(self, observation: Observation | None = None, /, **fields: Any) -> FloatArray:
        """Advance the metric one period and return accelerations ``(N, n)``, ``|u| <= F_max``.

        Parameters
        ----------
        observation
            An :class:`~ergocover.control.contract.Observation`, or its fields as keywords:
            ``positions`` and ``velocities`` ``(N, n)`` (both required), and for moving
            obstacles their current ``obstacle_centers`` and ``obstacle_velocities``
            (default: the static centres, at rest).
        **fields
            The fields of the observation, when ``observation`` is not given.

        Returns
        -------
        numpy.ndarray
            Accelerations ``(N, n)`` with ``|u_j| <= F_max``, to apply for ``dt``.
        """
        return reported_step(self, self._step, observation, fields)

    def _step(self, observation: Observation | None, /, **fields: Any) -> FloatArray:
        """:meth:`step` before its report of steps not proven safe: the measured state checked,
        the law with the braking filter (eq. 19-21, 30-32; compiled or numpy), then the pair
        filter."""
        ob, x, v = self._measured(observation, fields)
        w = self._world(ob)
        u_fast = None
        if w.kernel is not None and not w.with_parked:
            # None (and nothing changed) for a state the guard must act on: the numpy step
            u_fast = self._step_compiled(x, v, w.centers, w.obs, w.ovel)
        if u_fast is not None:
            u, cornered = u_fast
            w.keep_centers = w.centers if self.avoidance else w.centers[:0]
        else:
            u, cornered = self._numpy_step(x, v, w)
        if self.agent_keepout > 0.0:
            u = self._team_step(ob, x, v, u, w, cornered)
        return u

    def _measured(
        self, observation: Observation | None, fields: dict[str, Any]
    ) -> tuple[Observation, FloatArray, FloatArray]:
        """The observation, its positions and velocities, checked (shapes, finite, team)."""
        ob = Observation.of(observation, **fields)
        x = ob.positions
        n = self.basis.ndim
        if ob.velocities is None:
            raise TypeError("a second-order controller needs velocities=(N, n) as well")
        v = ob.velocities
        if x.ndim != 2 or x.shape[1] != n or v.shape != x.shape:
            raise ValueError(
                f"positions and velocities must both have shape (N, {n}), got {x.shape} and "
                f"{v.shape}"
            )
        # a finite sum implies finite entries (a sum that overflows checks them one by one)
        if not np.isfinite(x.sum() + v.sum()) and not (
            np.all(np.isfinite(x)) and np.all(np.isfinite(v))
        ):
            raise NonFiniteStateError(
                "positions or velocities contain NaN or inf: no control is safe for an agent "
                "whose position is unknown; check the measurements"
            )
        assert self.obstacles is not None
        ob = check_observation(ob, n, len(self.obstacles))
        x = ob.positions
        v = ob.velocities if ob.velocities is not None else v
        self._team.check(x.shape[0])
        return ob, x, v

    def _world(self, ob: Observation) -> _World:
        """What this step sees: obstacles where they are now, shapes, failed agents, kernel."""
        obstacle_centers = ob.obstacle_centers
        obstacle_velocities = ob.obstacle_velocities
        obs = self.obstacles
        assert obs is not None
        centers = obs.centers if obstacle_centers is None else np.asarray(obstacle_centers, float)
        ovel = None if obstacle_velocities is None else np.asarray(obstacle_velocities, float)
        scaling = self.scaling
        upper = self.basis.domain.upper
        shapes = self.shapes if self.avoidance else None
        kernel = _import_kernel() if self.kernel == "numba" and shapes is None else None
        s_off, s_vel = ob.shape_offsets, ob.shape_velocities
        parked = ob.parked_agents
        with_parked = bool(parked is not None and parked.size and self.agent_keepout > 0.0)
        return _World(
            obs=obs,
            scaling=scaling,
            centers=centers,
            ovel=ovel,
            keep_centers=centers,
            shapes=shapes,
            s_off=s_off,
            s_vel=s_vel,
            parked=parked,
            with_parked=with_parked,
            kernel=kernel,
            upper=upper,
        )

    def _numpy_step(
        self, x: FloatArray, v: FloatArray, w: _World
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The numpy step: guards, the law, tracking (eq. 30-32), the braking filter and the
        margin exits; failed agents join ``w``'s obstacles (updated in place)."""
        obs, scaling, centers, ovel = w.obs, w.scaling, w.centers, w.ovel
        shapes, s_off, s_vel, upper, parked = w.shapes, w.s_off, w.s_vel, w.upper, w.parked
        # the plain law ignores obstacles; the walls still hold
        g_centers = centers if self.avoidance else centers[:0]
        g_keep = obs.keepout if self.avoidance else obs.keepout[:0]
        g_radii = obs.radii if self.avoidance else obs.radii[:0]
        guard = check_state(x, g_centers, g_radii, g_keep, upper, self.on_unsafe)
        shape_guard = None
        if shapes is not None:
            shape_guard = check_shapes(x, shapes, s_off, self.on_unsafe)
        speed2 = np.einsum("ni,ni->n", v, v)
        too_fast = speed2 > (float(self.scaling.v_max) * (1.0 + 1e-9)) ** 2
        if too_fast.any() and self.on_unsafe != "recover":
            idx = np.flatnonzero(too_fast)
            fast = describe_agents(too_fast, "moving")
            raise UnsafeStateError(
                f"unsafe measured state: {fast} at up to "
                f"{float(np.sqrt(speed2[idx].max())):.4g}, above the speed cap v_max = "
                f"{float(self.scaling.v_max):.4g} from which they can brake before an "
                "obstacle; check the measurements, or use on_unsafe='recover' to brake them"
            )
        self._check_braking(
            x,
            v,
            g_centers,
            g_radii,
            ovel if self.avoidance else None,
            too_fast,
            shapes,
            s_off,
            s_vel,
        )
        if w.with_parked and parked is not None:
            # failed agents are static obstacles for the others (tracking and braking)
            obs, scaling = self._with_parked(parked)
            centers = np.concatenate([centers, parked])
            if ovel is not None:
                ovel = np.concatenate([ovel, np.zeros_like(parked)])
        keep_centers = centers if self.avoidance else centers[:0]
        tables: Any = self.basis.tables(x)  # the basis's own kind of tables
        self.metric.accumulate(self.basis.sum_f(tables), x.shape[0], self.dt)
        b = self.basis.contract_gradient(self.metric.weighted_S(), tables)
        self.stats.steps += 1
        u = ergodic_force(b, v, self.f_max, self.damping, x, 0.5 * self.basis.domain.upper)
        cvb = self.damping * v + b  # c v + B (eq. 19)
        self.stats.fallback += int((~(np.einsum("ni,ni->n", cvb, cvb) > 0)).sum())

        if self.avoidance and (len(obs) or shapes is not None):
            self._track(x, v, u, b, speed2, centers, ovel, obs, scaling, s_off, s_vel)

        norm = np.sqrt(np.einsum("ni,ni->n", u, u))
        self.stats.max_request = max(self.stats.max_request, float(norm.max(initial=0.0)))
        over = norm > self.f_max * (1.0 + 1e-12)
        self.stats.force_cuts += int(over.sum())
        u = clip_to_bound(u, self.f_max)
        u_law = u
        res = braking_filter(
            x,
            v,
            u,
            self.f_max,
            float(self.scaling.v_max),
            self.dt,
            self.basis.domain,
            keep_centers,
            obs.keepout if self.avoidance else obs.keepout[:0],
            None if (ovel is None or not self.avoidance) else self._obstacle_speeds(ovel),
        )
        self.stats.cornered += int(res.cornered.sum())
        self.stats.filter_acted += int(res.acted.sum())
        self.stats.speed_caps += int(res.capped.sum())
        res_cornered = res.cornered
        u = clip_to_bound(res.controls, self.f_max)
        if shapes is not None:
            u = self._shape_braking(
                x, v, u, u_law, shapes, s_off, s_vel, keep_centers, obs.keepout, ovel
            )
        # exits are checked against the static circles and shapes (moving ones: the filter)
        fixed = None
        if self.avoidance and len(obs):
            rest = (
                np.ones(len(obs), dtype=bool)
                if ovel is None
                else self._obstacle_speeds(ovel)[: len(obs)] == 0.0
            )
            fixed = (centers[rest], obs.radii[rest], obs.keepout[rest])
        fixed_shapes = None
        if shapes is not None and (s_vel is None or not np.any(s_vel)):
            fixed_shapes = (shapes, s_off)
        if shape_guard is not None:
            st = shape_guard.steer
            u[st] = self._steer_force(
                x[st], v[st], shape_guard.directions[st], None, fixed, fixed_shapes
            )
            self.stats.margin_exits += int(shape_guard.in_margin.sum())
            self.stats.recoveries += int(shape_guard.recovered.sum())
        if guard is not None:
            # out of a margin (or recovered) along the outward normal
            st = guard.steer
            u[st] = self._steer_force(
                x[st], v[st], guard.directions[st], guard.outside[st], fixed, fixed_shapes
            )
            self.stats.margin_exits += int(guard.in_margin.sum())
            self.stats.recoveries += int(guard.recovered.sum())
        if too_fast.any():
            brake = clip_to_bound(
                (brake_velocity(v, self.f_max, self.dt) - v) / self.dt, self.f_max
            )
            u[too_fast] = brake[too_fast]
            self.stats.recoveries += int(too_fast.sum())
        w.obs, w.scaling, w.centers, w.ovel, w.keep_centers = (
            obs,
            scaling,
            centers,
            ovel,
            keep_centers,
        )
        return u, res_cornered

    def _track(
        self,
        x: FloatArray,
        v: FloatArray,
        u: FloatArray,
        b: FloatArray,
        speed2: FloatArray,
        centers: FloatArray,
        ovel: FloatArray | None,
        obs: ObstacleSet,
        scaling: SpeedScaling,
        s_off: FloatArray | None,
        s_vel: FloatArray | None,
    ) -> None:
        """Agents in an obstacle's band track its field (eq. 30-32): ``u`` updated in place;
        the orientation ``p`` is frozen at band entry (``self._p``, ``self._tracked``)."""
        shapes = self.shapes
        if self._p is None or self._p.shape != x.shape:
            self._p = np.zeros_like(x)
            self._tracked = np.full(x.shape[0], -1)
        assert self._tracked is not None
        m_c = len(obs)
        if m_c:
            r = x[:, None, :] - centers[None, :, :]
            d = np.sqrt(np.einsum("nmi,nmi->nm", r, r))
            in_band = d < obs.influence[None, :]
            gaps = np.where(in_band, d - obs.keepout[None, :], np.inf)
        else:
            gaps = np.full((x.shape[0], 0), np.inf)
        if shapes is not None:
            # shapes come after the circles in the tracked index
            reach = shapes.margins + shapes.bands
            ds, _ = shapes.distance_normal(x, s_off, within=reach)
            gaps = np.concatenate(
                [gaps, np.where(ds < reach[None], ds - shapes.margins[None], np.inf)],
                axis=1,
            )
        near = np.any(np.isfinite(gaps), axis=1)
        which = np.argmin(gaps, axis=1)
        p_now, _ = ergodic_direction(b)
        entering = near & (self._tracked < 0)
        if shapes is not None:
            # an agent at rest by a shape takes a fresh orientation: a p frozen at band
            # entry can point the field into a wall (or a concave corner) for good, while
            # at rest there is no tracking to keep smooth
            resting = near & (which >= m_c) & (speed2 <= (self.f_max * self.dt) ** 2)
            entering = entering | resting
        self._p = np.where(entering[:, None], p_now, self._p)
        self._tracked = np.where(near, which, -1)
        if np.any(near):
            circle = near & (which < m_c)
            if circle.any():
                idx = np.flatnonzero(circle)
                track = self.tracking_control(
                    x[idx], v[idx], self._p[idx], which[idx], centers, ovel, scaling
                )
                u[idx] = track
            shaped = near & (which >= m_c)
            if shaped.any():
                idx = np.flatnonzero(shaped)
                u[idx] = self.shape_tracking_control(
                    x[idx], v[idx], self._p[idx], which[idx] - m_c, s_off, s_vel
                )
            self.stats.tracking += int(near.sum())


def default_speed_cap(
    obstacles: ObstacleSet,
    f_max: float,
    dt: float,
    shapes: ShapeSet | None = None,
    obstacle_speeds: FloatArray | None = None,
) -> float:
    """Largest speed that can brake within ``margin + band`` of every obstacle.

    Parameters
    ----------
    obstacles
        The obstacles.
    f_max
        Force bound.
    dt
        Control period.
    shapes
        Shaped obstacles and maps, whose margins and bands count too.
    obstacle_speeds
        Speed bound of each obstacle ``(M,)`` (``None``: static): a moving obstacle takes away
        the room it can cover until the agent is at rest.

    Returns
    -------
    float
        The speed cap; ``inf`` without obstacles.
    """
    from ergocover.control.safety.braking import max_safe_speed

    speeds = np.zeros(len(obstacles)) if obstacle_speeds is None else obstacle_speeds
    rooms = [
        (float(r), float(w))
        for r, w in zip(obstacles.margins + obstacles.bands, speeds, strict=True)
    ]
    if shapes is not None:
        rooms += [(float(r), 0.0) for r in shapes.margins + shapes.bands]
    if not rooms:
        return float("inf")
    return min(max_safe_speed(r, f_max, dt, w) for r, w in set(rooms))


__all__ = [
    "SecondOrderController",
    "SecondOrderStats",
    "braking_distance",
    "default_speed_cap",
    "ergodic_force",
]
