"""Ergodic feedback controllers with an online step API.

A controller holds the coefficient state of the ergodic metric. Each call to ``step`` takes the
*measured* state and returns a bounded control, so the same object drives a simulation
(:mod:`ergocover.engine`) or a real robot loop::

    ctrl = FirstOrderController(basis, mu, u_max=5.0, dt=1e-3, obstacles=obs)
    while running:
        u = ctrl.step(measured_positions)      # (N, n), |u_j| <= u_max
        send_velocity_commands(u)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.avoidance import AvoidanceOptions, blend, fallback_direction
from ergocover.basis import FourierBasis
from ergocover.metric import ErgodicMetric
from ergocover.obstacles import ObstacleSet
from ergocover.safety import clip_to_bound, filter_step, reflect_walls

FloatArray = NDArray[np.float64]

# |V*| below this counts as a vanishing blend (fields cancelling) and triggers the fallback.
_VANISH_TOL = 1e-12


@dataclass
class ControllerStats:
    """Counters kept by a controller over its life.

    Attributes
    ----------
    steps
        Calls to ``step``.
    filter_acted
        Agent-steps in which the safety filter changed the control.
    filter_held
        Agent-steps in which the filter's guard held the agent in place.
    fallback
        Agent-steps in which the blended direction vanished and the deterministic tangent was
        used, or ``B_j = 0`` and the fixed default direction was used.
    """

    steps: int = 0
    filter_acted: int = 0
    filter_held: int = 0
    fallback: int = 0


def ergodic_direction(b: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``p_j = B_j/|B_j|`` (eq. 18 gives ``V^opt = -p``), deterministic where ``B_j = 0``.

    Where ``B_j`` vanishes (e.g. perfectly symmetric states) there is no descent information;
    ``p`` is then ``-(1, ..., 1)/sqrt(n)``, so the agent moves along the main diagonal until the
    symmetry breaks. Returns ``p`` and the mask of agents where that default was used.
    """
    n = b.shape[1]
    norm = np.sqrt(np.einsum("ni,ni->n", b, b))
    zero = ~(norm > 0.0)
    default = -np.ones(n) / np.sqrt(n)
    p = np.where(zero[:, None], default, b / np.where(zero, 1.0, norm)[:, None])
    return p, zero


@dataclass
class FirstOrderController:
    """The first-order law with obstacle avoidance (eq. 16-18, 24-25, 29).

    Parameters
    ----------
    basis
        Fourier basis of the domain.
    mu
        Target coefficients ``mu_k``.
    u_max
        Speed bound; every returned control has ``|u_j| <= u_max``.
    dt
        Control period. The metric integrates with it, and the safety filter and the walls
        check the step ``x + u dt``.
    obstacles
        Static obstacles (``None`` for none). Moving obstacles pass their current centres to
        :meth:`step`.
    avoidance
        Avoidance options, or ``None`` for the plain Mathew & Mezić law (the baseline), which
        only reflects at the walls.
    """

    order: ClassVar[int] = 1

    basis: FourierBasis
    mu: FloatArray
    u_max: float
    dt: float
    obstacles: ObstacleSet | None = None
    avoidance: AvoidanceOptions | None = field(default_factory=AvoidanceOptions)
    stats: ControllerStats = field(default_factory=ControllerStats, init=False)
    metric: ErgodicMetric = field(init=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.u_max) and self.u_max > 0):
            raise ValueError(f"u_max must be finite and > 0, got {self.u_max}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt}")
        if self.obstacles is None:
            self.obstacles = ObstacleSet.from_obstacles([], self.basis.ndim)
        self.metric = ErgodicMetric(self.basis, self.mu)

    @property
    def phi(self) -> float:
        """The ergodic metric ``phi(t)`` after the last step."""
        return self.metric.phi()

    @property
    def time(self) -> float:
        """Time integrated so far."""
        return self.metric.time

    def reset(self) -> None:
        """Forget the trajectory and the counters."""
        self.metric.reset()
        self.stats = ControllerStats()

    def gradient_B(self, positions: FloatArray) -> FloatArray:
        """``B_j`` of eq. 16 at ``positions`` for the current ``S_k`` (no state change)."""
        tables = self.basis.tables(positions)
        return self.basis.contract_gradient(self.metric.weighted_S(), tables)

    def step(self, positions: ArrayLike, obstacle_centers: ArrayLike | None = None) -> FloatArray:
        """Advance the metric by one period and return the controls for the next one.

        Parameters
        ----------
        positions
            Measured positions ``(N, n)`` at the current time.
        obstacle_centers
            Current obstacle centres ``(M, n)``; defaults to the static ones.

        Returns
        -------
        numpy.ndarray
            Velocities ``(N, n)`` with ``|u_j| <= u_max``, to apply for ``dt``.
        """
        x = np.asarray(positions, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.basis.ndim:
            raise ValueError(f"positions must have shape (N, {self.basis.ndim}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("positions contain NaN or inf")
        obs = self.obstacles
        assert obs is not None
        centers = obs.centers if obstacle_centers is None else np.asarray(obstacle_centers, float)

        # Authors' order: add f_k(x(t)) dt, then B_j from the updated S_k, then move.
        tables = self.basis.tables(x)
        self.metric.accumulate(self.basis.sum_f(tables), x.shape[0], self.dt)
        b = self.basis.contract_gradient(self.metric.weighted_S(), tables)
        p, b_zero = ergodic_direction(b)
        v_opt = -p
        self.stats.steps += 1
        self.stats.fallback += int(b_zero.sum())

        opts = self.avoidance
        if opts is None:
            return reflect_walls(
                x, clip_to_bound(self.u_max * v_opt, self.u_max), self.dt, self.basis.domain
            )
        all_centers, inner, outer = centers, obs.keepout, obs.influence
        if opts.inter_agent and x.shape[0] > 1:
            keep = opts.agent_radius + opts.agent_margin
            all_centers = np.concatenate([centers, x])
            inner = np.concatenate([inner, np.full(x.shape[0], keep)])
            outer = np.concatenate([outer, np.full(x.shape[0], keep + opts.agent_band)])
        bl = blend(
            x,
            v_opt,
            p,
            all_centers,
            inner,
            outer,
            opts.bump,
            exclude_self=all_centers is not centers,
        )
        norm = np.sqrt(np.einsum("ni,ni->n", bl.direction, bl.direction))
        vanish = norm <= _VANISH_TOL
        direction = bl.direction / np.where(vanish, 1.0, norm)[:, None]
        if np.any(vanish):
            fb = fallback_direction(x, p, centers, obs.keepout)
            direction = np.where(vanish[:, None], fb, direction)
            self.stats.fallback += int(vanish.sum())
        u = clip_to_bound(self.u_max * direction, self.u_max)  # eq. 24
        if not opts.safety_filter:
            return reflect_walls(x, u, self.dt, self.basis.domain)
        res = filter_step(x, u, self.dt, self.basis.domain, centers, obs.keepout)
        self.stats.filter_acted += int(res.acted.sum())
        self.stats.filter_held += int(res.held.sum())
        return res.velocities
