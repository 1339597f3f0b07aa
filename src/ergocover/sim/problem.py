"""What the engine runs: a frozen :class:`SimConfig` and the objects of one :class:`Problem`.

The :mod:`ergocover.io` layer builds both from a scenario file; the engine never sees the
scenario itself, so a problem can just as well be put together by hand or by a sweep.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.control.contract import Controller
from ergocover.control.dynamics import Dynamics
from ergocover.core.basis import SpectralBasis
from ergocover.core.densities import Density
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError
from ergocover.geometry.motion import ObstacleMotion
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimConfig:
    """The engine's settings, all plain values.

    Parameters
    ----------
    dt
        Step length (s).
    steps
        Steps to run; the duration is ``steps * dt``.
    record_every
        Steps between recorded samples (the last step is always recorded).
    stuck_window
        Steps of the stuck detector's window.
    stuck_radius
        An agent whose net displacement over a window is below this is stuck.
    escape
        Whether stuck agents are put into the controller's escape mode for one window.
    remask_every
        Steps between re-maskings of the target around moving obstacles (``masked`` mode), or
        ``None`` for a target that does not follow the obstacles.
    remask_resolution
        Cells per axis of the DCT grid used when re-masking.
    name
        Name of the run, written to the summary.
    scenario_yaml
        The fully resolved scenario as YAML text, stored with the result (may be empty).
    agent_keepout
        Keep-out distance between agent centres that the run is checked against (0: none).
    planned_duration
        The duration as the user gave it (``None``: ``steps * dt``); the summary reports
        ``phi`` at its fractions.
    """

    dt: float
    steps: int
    record_every: int = 1
    stuck_window: int = 1000
    stuck_radius: float = 0.0
    escape: bool = False
    remask_every: int | None = None
    remask_resolution: int = 100
    name: str = "custom"
    scenario_yaml: str = ""
    agent_keepout: float = 0.0
    planned_duration: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt}")
        if self.steps < 0 or self.record_every < 1 or self.stuck_window < 1:
            raise ValueError("steps must be >= 0, record_every and stuck_window >= 1")

    @property
    def duration(self) -> float:
        """Planned duration (``steps * dt`` unless given)."""
        if self.planned_duration is not None:
            return self.planned_duration
        return self.steps * self.dt


@dataclass(frozen=True)
class AgentEvent:
    """An agent event resolved to a step: agent ``agent`` fails, or joins at ``position``.

    Parameters
    ----------
    step
        The event applies after this many steps.
    kind
        ``"fail"`` or ``"join"``.
    agent
        Index of the agent in the full team (initial agents first, then joiners in order).
    position
        Where a joining agent starts.
    """

    step: int
    kind: str
    agent: int
    position: FloatArray | None = None


@dataclass
class Problem:
    """Everything one run needs.

    Parameters
    ----------
    config
        The engine's settings.
    domain, basis
        Workspace and Fourier basis.
    density, density_grid, mu
        The target density, its samples on the DCT grid and its coefficients.
    obstacles
        Obstacles at their initial positions.
    controller
        Any :class:`~ergocover.control.contract.Controller`.
    dynamics
        Dynamics of the controller's order.
    initial_positions, initial_velocities
        Start state ``(N, n)`` in the engine's frame (:meth:`to_user_frame` gives a map's);
        velocities ``None`` for at rest.
    motion
        Motion of the obstacles (``None`` for static ones).
    base_density
        The density before masking the moving obstacles (re-masking starts from it).
    events
        Agent events, sorted by step.
    shapes
        Obstacles of other shapes than balls, and occupancy maps (``None``: none).
    shape_motion, shape_references
        How the shapes move: the translation of shape ``i`` at ``t`` is
        ``shape_motion.centers(t)[i] - shape_references[i]``.
    origin
        Where the domain's lower corner lies in the user's frame (a map's ``origin``); the
        results are translated back into that frame. ``None``: the domain's own frame.
    """

    config: SimConfig
    domain: Domain
    basis: SpectralBasis
    density: Density
    density_grid: FloatArray
    mu: FloatArray
    obstacles: ObstacleSet
    controller: Controller
    dynamics: Dynamics
    initial_positions: FloatArray
    initial_velocities: FloatArray | None = None
    motion: ObstacleMotion | None = None
    base_density: Density | None = None
    events: list[AgentEvent] = field(default_factory=list)
    shapes: ShapeSet | None = None
    shape_motion: ObstacleMotion | None = None
    shape_references: FloatArray | None = None
    origin: FloatArray | None = None

    def shape_offsets(self, t: float) -> FloatArray | None:
        """Translations of the shapes at time ``t``.

        Parameters
        ----------
        t
            The time.

        Returns
        -------
        numpy.ndarray or None
            ``(S, n)``, or ``None`` if the shapes do not move.
        """
        m = self.shape_motion
        if m is None or not m.moving or self.shape_references is None:
            return None
        return np.asarray(m.centers(t) - self.shape_references)

    def to_engine_frame(self, points: ArrayLike) -> FloatArray:
        """Points of the user's frame (a map's) in the engine's frame ``[0, L]``, where the
        controller works: ``points - origin``.

        :attr:`initial_positions` are in the engine's frame already; a robot's pose measured
        in the map's frame goes through this before ``controller.step``.

        Parameters
        ----------
        points
            ``(..., n)`` points in the user's frame.

        Returns
        -------
        numpy.ndarray
            The same points in the engine's frame (a copy).
        """
        x = np.array(points, dtype=float)
        return x if self.origin is None else x - self.origin

    def to_user_frame(self, points: ArrayLike) -> FloatArray:
        """Points of the engine's frame in the user's frame (a map's): ``points + origin``.

        The inverse of :meth:`to_engine_frame`, e.g. for a controller's positions or
        :attr:`initial_positions`.

        Parameters
        ----------
        points
            ``(..., n)`` points in the engine's frame.

        Returns
        -------
        numpy.ndarray
            The same points in the user's frame (a copy).
        """
        x = np.array(points, dtype=float)
        return x if self.origin is None else x + self.origin

    def __post_init__(self) -> None:
        check_consistent(self)

    @property
    def total_agents(self) -> int:
        """Agents at the start plus those that join later."""
        return int(self.initial_positions.shape[0]) + sum(e.kind == "join" for e in self.events)

    @property
    def moving(self) -> bool:
        """Whether any obstacle moves."""
        return self.motion is not None and self.motion.moving


def check_consistent(problem: Problem) -> None:
    """Refuse a problem whose parts disagree on a physical quantity held in two places.

    The step ``dt`` is the configuration's (:attr:`SimConfig.dt`); the controller integrates its
    metric and checks its steps with its own ``dt``, so the two must be the same number. The
    keep-out between agents that the controller's pair filters keep
    (``controller.agent_keepout``) must be the one the engine checks
    (:attr:`SimConfig.agent_keepout`); the engine may check a distance that nothing keeps (the
    safety filter off: it is counted), never the reverse.

    Parameters
    ----------
    problem
        The problem (also checked by the engine when it starts, in case either was changed).

    Raises
    ------
    ConfigurationError
        Naming both values.
    """
    cfg, ctrl = problem.config, problem.controller
    dt = float(ctrl.dt)
    if dt != cfg.dt:
        raise ConfigurationError(
            f"the controller's dt = {dt!r} differs from the simulation's dt = {cfg.dt!r} "
            "(SimConfig.dt): build the controller with the simulation's step"
        )
    keep = float(getattr(ctrl, "agent_keepout", 0.0))
    if keep > 0.0 and keep != cfg.agent_keepout:
        raise ConfigurationError(
            f"the controller keeps agents {keep!r} apart (agent_keepout) but the simulation "
            f"checks {cfg.agent_keepout!r} (SimConfig.agent_keepout): give both the same "
            "keep-out distance"
        )
