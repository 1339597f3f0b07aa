"""The controller contract: one call shape for every controller, and its conformance checker.

Every controller of ergocover (both orders of the ergodic law, and any peer method) implements
:class:`Controller`. The same object then drives a simulation (:mod:`ergocover.sim`), a sweep,
or a real robot loop::

    u = ctrl.step(positions=x)                          # first order: velocities
    u = ctrl.step(positions=x, velocities=v)            # second order: accelerations

A step takes an :class:`Observation` (or its fields as keywords) and returns one bounded control
per agent. Everything the controller carries from step to step is in :meth:`Controller.state`,
a dictionary of arrays that :meth:`Controller.load_state` restores exactly, so checkpoints never
read private attributes. :func:`check_controller` runs the contract's checks, as Gymnasium's
``check_env`` does for environments.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.control.blocks import check_block_stepper
from ergocover.core.basis import SpectralBasis
from ergocover.core.errors import (
    ArgumentError,
    ErgocoverError,
    UnprovenStepWarning,
    user_stacklevel,
)
from ergocover.core.metric import ErgodicMetric

FloatArray = NDArray[np.float64]
State = dict[str, NDArray[Any]]


@dataclass(frozen=True)
class Observation:
    """What a controller sees at one control instant.

    Parameters
    ----------
    positions
        Measured agent positions ``(N, n)``.
    velocities
        Measured agent velocities ``(N, n)``; required by second-order controllers, ignored by
        first-order ones.
    obstacle_centers
        Current obstacle centres ``(M, n)``; ``None`` for the controller's static ones.
    obstacle_velocities
        Current obstacle velocities ``(M, n)`` (moving obstacles); ``None`` for at rest.
    next_obstacle_centers
        Obstacle centres one control period later, ``(M, n)``. First-order controllers use them
        to make the step safe against where the obstacles will be; ``None`` for static obstacles.
    parked_agents
        Positions ``(P, n)`` of agents at rest that are not controlled here (failed robots, or
        robots of another team); every controlled agent keeps its keep-out distance from them.
    shape_offsets
        Current translations ``(S, n)`` of the controller's shaped obstacles from their
        reference placement (moving shapes); ``None`` for at rest.
    next_shape_offsets
        The translations one control period later (first order), ``(S, n)``.
    shape_velocities
        Velocities ``(S, n)`` of the shapes (second order), ``None`` for at rest.
    parked_velocities
        Velocities ``(P, n)`` of the parked agents; ``None`` for at rest. A failed second-order
        robot cannot stop at once: it brakes at full force until at rest, and second-order
        controllers keep the pairwise braking invariant against that braking path.
    """

    positions: FloatArray
    velocities: FloatArray | None = None
    obstacle_centers: FloatArray | None = None
    obstacle_velocities: FloatArray | None = None
    next_obstacle_centers: FloatArray | None = None
    parked_agents: FloatArray | None = None
    shape_offsets: FloatArray | None = None
    next_shape_offsets: FloatArray | None = None
    shape_velocities: FloatArray | None = None
    parked_velocities: FloatArray | None = None

    @classmethod
    def of(
        cls, observation: Observation | None = None, /, **fields_: ArrayLike | None
    ) -> Observation:
        """An observation from an instance or from its fields given as keywords.

        Parameters
        ----------
        observation
            An existing observation (then no keywords may be given), or ``None``.
        **fields_
            The fields of :class:`Observation` by name.

        Returns
        -------
        Observation
            With every given array converted to ``float64``.

        Raises
        ------
        TypeError
            If ``observation`` is not an :class:`Observation` (e.g. a bare position array, which
            would be ambiguous), if both forms are mixed, or if a keyword is unknown.
        """
        given = {k: v for k, v in fields_.items() if v is not None}
        if observation is not None:
            if not isinstance(observation, Observation):
                raise TypeError(
                    "step() takes an Observation or keyword fields, e.g. "
                    "step(positions=x, velocities=v); got a positional "
                    f"{type(observation).__name__}"
                )
            if given:
                raise TypeError("pass either an Observation or keyword fields, not both")
            return observation
        names = _FIELD_NAMES
        unknown = sorted(set(fields_) - names)
        if unknown:
            raise TypeError(
                f"unknown observation field(s) {', '.join(unknown)}; "
                f"the fields are {', '.join(sorted(names))}"
            )
        if "positions" not in given:
            raise TypeError("an observation needs positions=(N, n) array")
        return cls(**{k: np.asarray(v, dtype=float) for k, v in given.items()})


_FIELD_NAMES = frozenset(f.name for f in fields(Observation))


def check_observation(ob: Observation, ndim: int, n_obstacles: int) -> Observation:
    """Check the optional fields of an observation against the controller's world.

    The positions (and velocities) are checked by each controller; this checks the rest, so
    that a wrong shape or a NaN is one clear error, not a broadcast error deep in a filter or,
    worse, a compiled kernel that reads past (or short of) the obstacles it was given.

    Parameters
    ----------
    ob
        The observation.
    ndim
        The domain's dimension.
    n_obstacles
        The number of circular obstacles (rows of ``obstacle_centers`` and its kin).

    Returns
    -------
    Observation
        ``ob``, with its arrays made C-contiguous and writeable where they were not (the
        compiled kernels take them as they are).

    Raises
    ------
    ValueError
        A field of the wrong shape, naming it and the shape it must have.
    NonFiniteStateError
        A NaN or inf in a field.
    """
    x, v = ob.positions, ob.velocities
    if (
        _usable(x)
        and (v is None or _usable(v))
        and ob.obstacle_centers is None
        and ob.obstacle_velocities is None
        and ob.next_obstacle_centers is None
        and ob.parked_agents is None
        and ob.parked_velocities is None
        and ob.shape_offsets is None
        and ob.next_shape_offsets is None
        and ob.shape_velocities is None
    ):
        return ob  # the common case of static worlds: nothing to check
    from ergocover.core.errors import NonFiniteStateError

    rows = {
        "obstacle_centers": n_obstacles,
        "obstacle_velocities": n_obstacles,
        "next_obstacle_centers": n_obstacles,
        "parked_agents": None,
        "parked_velocities": None,
        "shape_offsets": None,
        "next_shape_offsets": None,
        "shape_velocities": None,
    }
    for name, count in rows.items():
        value = getattr(ob, name)
        if value is None:
            continue
        want = f"({count if count is not None else 'K'}, {ndim})"
        if value.ndim != 2 or value.shape[1] != ndim or (count is not None and len(value) != count):
            raise ValueError(f"{name} must have shape {want}, got {value.shape}")
        # non-finite centres now: the guard names the obstacles (check_state)
        if name != "obstacle_centers" and not np.all(np.isfinite(value)):
            raise NonFiniteStateError(
                f"{name} contain NaN or inf: no control is safe against an obstacle or agent "
                "whose place is unknown; check the measurements"
            )
    pv = ob.parked_velocities
    if pv is not None and (ob.parked_agents is None or pv.shape != ob.parked_agents.shape):
        got = None if ob.parked_agents is None else ob.parked_agents.shape
        raise ValueError(
            f"parked_velocities must have the shape of parked_agents {got}, got {pv.shape}"
        )
    # the compiled kernels take C-contiguous, writeable arrays: others (Fortran order, views,
    # read-only buffers from a message) would each compile a new specialisation (25-80 s)
    changes = {
        name: np.array(value, order="C")
        for name in ("positions", "velocities", *rows)
        if (value := getattr(ob, name)) is not None and not _usable(value)
    }
    return replace(ob, **changes) if changes else ob


def _usable(a: FloatArray) -> bool:
    """Whether the compiled kernels take ``a`` as it is (C-contiguous and writeable)."""
    return bool(a.flags.c_contiguous and a.flags.writeable)


@dataclass
class ControllerStats:
    """Counters every controller keeps over its life.

    Parameters
    ----------
    steps
        Calls to ``step``.
    filter_acted
        Agent-steps in which a safety filter changed the control.
    filter_held
        Agent-steps in which the filter's guard held the agent in place.
    fallback
        Agent-steps in which the law had no direction (``B_j = 0``, or blended fields cancelling)
        and a deterministic default was used.
    cornered
        Agent-steps in which a filter among moving obstacles found no admissible control.
    escapes
        Agent-steps spent in the controller's escape mode (see
        :meth:`Controller.set_escaping`).
    pair_acted
        Agent-steps in which the pair filter (:mod:`~ergocover.control.safety.team`) shortened
        the step or made the agent brake.
    pair_held
        Agent-steps in which the pair filter held the agent in place, or made it brake.
    pair_conflicts
        Pairs the pair filter could not keep apart (must stay 0; reported, never hidden).
    margin_exits
        Agent-steps in which a measured position inside a keep-out margin was steered out
        along the outward normal (see :mod:`~ergocover.control.safety.guard`).
    recoveries
        Agent-steps of ``on_unsafe="recover"``: an agent inside an obstacle, outside the
        domain, or too fast to brake, pushed out or braked instead of raising.
    """

    steps: int = 0
    filter_acted: int = 0
    filter_held: int = 0
    fallback: int = 0
    cornered: int = 0
    escapes: int = 0
    pair_acted: int = 0
    pair_held: int = 0
    pair_conflicts: int = 0
    margin_exits: int = 0
    recoveries: int = 0

    def as_state(self) -> State:
        """The counters, for a checkpoint.

        Returns
        -------
        State
            One 0-d array per counter, keyed ``stats.<name>``.
        """
        return {f"stats.{f.name}": np.asarray(getattr(self, f.name)) for f in fields(self)}

    def load(self, state: State) -> None:
        """Set the counters from a checkpoint.

        Parameters
        ----------
        state
            Output of :meth:`as_state` (other keys are ignored; missing counters keep their
            value).
        """
        for f in fields(self):
            key = f"stats.{f.name}"
            if key in state:
                setattr(self, f.name, type(getattr(self, f.name))(np.asarray(state[key]).item()))


def unproven_counts(stats: ControllerStats) -> tuple[int, int]:
    """``(cornered, pair_conflicts)``: the counters :func:`warn_unproven` compares.

    Parameters
    ----------
    stats
        A controller's counters.

    Returns
    -------
    tuple of int
        The two counters now.
    """
    return stats.cornered, stats.pair_conflicts


def describe_unproven(
    cornered: int, conflicts: int, unit: str = "agent", obstacles: bool = True
) -> str:
    """What a step (or a run) could not prove safe, in words (empty when nothing).

    Parameters
    ----------
    cornered
        Agents (or agent-steps) cornered among moving obstacles.
    conflicts
        Pairs the pair filter could not keep apart.
    unit
        ``"agent"`` for one step, ``"agent-step"`` for a run.
    obstacles
        Whether there are obstacles: without, a pair conflict is about the agents alone.

    Returns
    -------
    str
        E.g. ``"2 agents cornered (...)"``.
    """
    parts = []
    if cornered > 0:
        parts.append(
            f"{cornered} {unit}{'s' if cornered != 1 else ''} cornered (no control could "
            "be proven clear of where the moving obstacles may be; each took the candidate "
            "with the most room; stats.cornered)"
        )
    if conflicts > 0:
        why = (
            " without sending an agent into an obstacle's path"
            if obstacles
            else ": they were already closer than their keep-out distance, or too close to stop "
            "in time"
        )
        parts.append(
            f"{conflicts} pair{'s' if conflicts != 1 else ''} of agents the pair filter could not "
            f"keep apart{why} (stats.pair_conflicts)"
        )
    return "; ".join(parts)


#: What to do about an unproven step without obstacles (only agents can be at fault).
AGENTS_ADVICE = (
    "keep the agents at least their keep-out distance (agent_radius + agent_margin) apart, or "
    "check the measurements"
)


def has_obstacles(ctrl: Any) -> bool:
    """Whether a controller avoids any obstacle (circles or shapes).

    Parameters
    ----------
    ctrl
        A controller; one without ``obstacles`` or ``shapes`` has none.

    Returns
    -------
    bool
        True if it has at least one obstacle.
    """
    shapes = getattr(ctrl, "shapes", None)
    obstacles = getattr(ctrl, "obstacles", None)
    return bool(obstacles is not None and len(obstacles)) or bool(
        shapes is not None and len(shapes)
    )


def warn_unproven(
    stats: ControllerStats,
    before: tuple[int, int],
    when: str,
    unit: str = "agent",
    advice: str = "slow the obstacles down, widen the bands or margins, or check the measurements",
    obstacles: bool = True,
) -> None:
    """Warn (:class:`~ergocover.core.errors.UnprovenStepWarning`) if the counters grew.

    Parameters
    ----------
    stats
        The controller's counters after the step (or run).
    before
        :func:`unproven_counts` before it.
    when
        Which step or run, e.g. ``"step 12 (t = 0.06)"``.
    unit
        As in :func:`describe_unproven`.
    advice
        What to do, after the description (with obstacles).
    obstacles
        Whether there are obstacles; without, the message and the advice
        (:data:`AGENTS_ADVICE`) are about the agents only.
    """
    cornered, conflicts = unproven_counts(stats)
    text = describe_unproven(cornered - before[0], conflicts - before[1], unit, obstacles)
    advice = advice if obstacles else AGENTS_ADVICE
    if text:
        warnings.warn(
            f"{when}: {text}. Safety is not proven there; {advice}",
            UnprovenStepWarning,
            stacklevel=user_stacklevel(),  # the user's line, however deep the call
        )


def reported_step(
    ctrl: Any, step: Any, observation: Observation | None, fields: dict[str, Any]
) -> FloatArray:
    """``step(observation, **fields)``, then :func:`warn_unproven` for it if the controller's
    ``warn_unproven`` is set: the one place the controllers' public ``step`` reports from.

    Parameters
    ----------
    ctrl
        The controller (its ``stats``, ``metric`` and ``warn_unproven``).
    step
        Its unreported step.
    observation, fields
        Passed on.

    Returns
    -------
    FloatArray
        The controls.
    """
    before = unproven_counts(ctrl.stats)
    u: FloatArray = step(observation, **fields)
    if ctrl.warn_unproven:
        when = f"step {ctrl.stats.steps} (t = {ctrl.metric.time:.6g})"
        warn_unproven(ctrl.stats, before, when, obstacles=has_obstacles(ctrl))
    return u


@contextmanager
def unproven_quiet(ctrl: Any) -> Iterator[None]:
    """Turn off a controller's per-step :class:`~ergocover.core.errors.UnprovenStepWarning`
    for the duration (an engine that reports the totals once), and restore it.

    Parameters
    ----------
    ctrl
        A controller; one without ``warn_unproven`` is left as it is.

    Yields
    ------
    None
        Inside the block the controller's steps do not warn.
    """
    if not hasattr(ctrl, "warn_unproven"):
        yield
        return
    old = ctrl.warn_unproven
    ctrl.warn_unproven = False
    try:
        yield
    finally:
        ctrl.warn_unproven = old


class TeamSize:
    """The number of agents a controller expects: set by its first step, changed only by
    ``add_agents`` and ``remove_agents``.

    A step with another number of rows raises: a dropped or repeated measurement row would
    otherwise be taken for a smaller or larger team, silently.
    """

    def __init__(self) -> None:
        self.n: int | None = None

    def check(self, rows: int) -> None:
        """Accept a step with ``rows`` agents, or raise ``ValueError``.

        Parameters
        ----------
        rows
            The number of positions of the step.
        """
        if self.n is None:
            self.n = int(rows)
        elif rows != self.n:
            raise ValueError(
                f"positions has {rows} rows, but the team has {self.n} agents; call "
                "add_agents(count) or remove_agents(indices) when agents join or leave "
                "(a dropped or repeated measurement row?)"
            )

    def add(self, count: int) -> None:
        """``count`` agents joined.

        Parameters
        ----------
        count
            How many.
        """
        if self.n is not None:
            self.n += int(count)

    def remove(self, indices: ArrayLike) -> None:
        """The agents at ``indices`` left.

        Parameters
        ----------
        indices
            Their positions in the team's arrays.
        """
        if self.n is not None:
            self.n -= int(np.unique(np.asarray(indices, dtype=int)).size)

    def reset(self) -> None:
        """Forget the size (the next step sets it)."""
        self.n = None

    def state(self) -> State:
        """The size for a controller's :meth:`~Controller.state`.

        Returns
        -------
        dict
            ``{"team_size": n}`` once known, else empty.
        """
        return {} if self.n is None else {"team_size": np.array(self.n)}

    def load(self, state: State) -> None:
        """Restore :meth:`state` (a state without it: not known yet).

        Parameters
        ----------
        state
            A controller's state.
        """
        value = state.get("team_size")
        self.n = None if value is None else int(value)


def metric_state(metric: ErgodicMetric) -> State:
    """The running sums of a metric, for a checkpoint.

    Parameters
    ----------
    metric
        The running metric.

    Returns
    -------
    State
        Copies of its sums, keyed ``metric.<name>``.
    """
    return {f"metric.{k}": np.array(v, copy=True) for k, v in metric.state().items()}


def _check_metric_state(metric: ErgodicMetric, state: Any) -> None:
    """Refuse a ``state`` that :func:`load_metric_state` cannot restore, naming the key."""
    redo = "pass the dictionary that state() of this controller (or an identical one) returned"
    if not isinstance(state, Mapping):
        raise ArgumentError(
            f"load_state: state must be a dictionary, got {type(state).__name__}; {redo}"
        )
    missing = [f"metric.{k}" for k in ("trajectory_sum", "agent_time", "time")]
    missing = [k for k in missing if k not in state]
    if missing:
        has = ", ".join(repr(k) for k in list(state)[:8]) or "no keys"
        raise ArgumentError(
            f"load_state: the state has no {', '.join(repr(k) for k in missing)} (it has {has}); "
            f"{redo}"
        )
    sums = np.shape(state["metric.trajectory_sum"])
    if sums != metric.trajectory_sum.shape:
        raise ArgumentError(
            f"load_state: 'metric.trajectory_sum' has shape {sums}, this controller's basis needs "
            f"{metric.trajectory_sum.shape}; {redo}"
        )


def load_metric_state(metric: ErgodicMetric, state: State) -> None:
    """Restore what :func:`metric_state` saved.

    Parameters
    ----------
    metric
        The metric to restore into.
    state
        A checkpoint; the keys ``metric.<name>`` are used, the others ignored.

    Raises
    ------
    ArgumentError
        If ``state`` is not a mapping, lacks a key of the metric, or its sums have another
        shape (the state of another controller).
    """
    _check_metric_state(metric, state)
    metric.load_state(
        {
            k.removeprefix("metric."): np.asarray(v)
            for k, v in state.items()
            if k.startswith("metric.")
        }
    )


@runtime_checkable
class Controller(Protocol):
    """What every controller provides.

    Attributes
    ----------
    order
        1 if the control is a velocity, 2 if it is an acceleration (force per unit mass).
    bound
        Every returned control has ``|u_j| <= bound``.
    dt
        Control period; the metric integrates with it and the safety filters check one period.
    basis
        The Fourier basis, whose domain is the workspace.
    metric
        The running ergodic metric (eq. 2-4).
    stats
        Counters (:class:`ControllerStats` or a subclass).
    agent_keepout
        The keep-out distance between agent centres that the controller's pair filters keep
        (0: none); a simulation checks the same distance.
    """

    order: ClassVar[int]

    # read-only members (properties), so that implementations may narrow their types
    @property
    def dt(self) -> float:
        """The control period."""
        ...

    @property
    def basis(self) -> SpectralBasis:
        """The Fourier basis (its domain is the workspace)."""
        ...

    @property
    def metric(self) -> ErgodicMetric:
        """The running ergodic metric."""
        ...

    @property
    def stats(self) -> ControllerStats:
        """The counters."""
        ...

    @property
    def bound(self) -> float:
        """The control bound (``u_max`` or ``F_max``)."""
        ...

    @property
    def agent_keepout(self) -> float:
        """The keep-out distance between agents that the pair filters keep (0: none)."""
        ...

    @property
    def phi(self) -> float:
        """The ergodic metric ``phi(t)`` after the last step."""
        ...

    def step(self, observation: Observation | None = None, /, **fields_: Any) -> FloatArray:
        """Advance the metric by one period and return the controls for the next.

        Parameters
        ----------
        observation
            What the controller sees (:class:`Observation`), or ``None`` with its fields given
            as keywords instead.
        **fields_
            The fields of :class:`Observation` (``positions=``, ``velocities=``, ...).

        Returns
        -------
        FloatArray
            One control per agent, shape ``(N, n)``, each with ``|u_j| <= bound``.
        """
        ...

    def state(self) -> State:
        """Everything carried between steps (metric, counters, per-agent modes).

        Returns
        -------
        State
            Copies, as a dictionary of arrays.
        """
        ...

    def load_state(self, state: State) -> None:
        """Restore :meth:`state` exactly.

        Parameters
        ----------
        state
            Output of :meth:`state` (of this controller or an identical one).
        """
        ...

    def add_agents(self, count: int) -> None:
        """Append agents to the end of the team.

        Parameters
        ----------
        count
            How many agents join.
        """
        ...

    def remove_agents(self, indices: ArrayLike) -> None:
        """Drop agents from the team.

        Parameters
        ----------
        indices
            Their positions in the current arrays.
        """
        ...

    def set_escaping(self, mask: NDArray[np.bool_] | None) -> None:
        """Put agents into the controller's escape mode.

        Parameters
        ----------
        mask
            ``(N,)``: which agents escape in the next steps; ``None`` for none.
        """
        ...

    def reset(self) -> None:
        """Forget the trajectory, the per-agent modes and the counters."""
        ...

    def summary_figures(self) -> dict[str, Any]:
        """Controller-specific figures for a run's summary.

        Returns
        -------
        dict
            Plain JSON values by name (may be empty).
        """
        ...


class ContractError(ErgocoverError, AssertionError):
    """A controller does not satisfy :class:`Controller`; the message lists every failure."""


def _free_positions(ctrl: Controller, n_agents: int, rng: np.random.Generator) -> FloatArray:
    """Random positions inside the domain, away from the controller's obstacles and walls."""
    upper = ctrl.basis.domain.upper
    obstacles = getattr(ctrl, "obstacles", None)
    out: list[FloatArray] = []
    for _ in range(10_000):
        y = rng.uniform(0.1 * upper, 0.9 * upper)
        if obstacles is not None and len(obstacles):
            d = np.sqrt(((obstacles.centers - y) ** 2).sum(axis=1))
            if np.any(d < obstacles.influence + 0.01 * upper.min()):
                continue
        if any(np.sqrt(((y - z) ** 2).sum()) < 0.1 * upper.min() for z in out):
            continue
        out.append(y)
        if len(out) == n_agents:
            break
    return np.array(out)


def _observe(ctrl: Controller, x: FloatArray, v: FloatArray) -> Observation:
    return Observation(positions=x, velocities=v if ctrl.order == 2 else None)


def _advance(
    ctrl: Controller, x: FloatArray, v: FloatArray, u: FloatArray
) -> tuple[FloatArray, FloatArray]:
    if ctrl.order == 1:
        return x + u * ctrl.dt, v
    return x + v * ctrl.dt, v + u * ctrl.dt


def _rollout(
    ctrl: Controller, x: FloatArray, v: FloatArray, steps: int
) -> tuple[list[FloatArray], FloatArray, FloatArray]:
    controls = []
    for _ in range(steps):
        u = ctrl.step(_observe(ctrl, x, v))
        controls.append(np.array(u, copy=True))
        x, v = _advance(ctrl, x, v, u)
    return controls, x, v


@dataclass(frozen=True)
class CheckCase:
    """The start of the checks' rollouts: positions, velocities and the number of steps.

    Parameters
    ----------
    x0, v0
        ``(N, n)`` start positions and velocities.
    steps
        Steps of each rollout.
    """

    x0: FloatArray
    v0: FloatArray
    steps: int


def check_members(ctrl: Any) -> list[str]:
    """The protocol's attributes and methods exist.

    Parameters
    ----------
    ctrl
        The controller.

    Returns
    -------
    list of str
        One line per missing member.
    """
    problems = [
        f"missing attribute {name!r}"
        for name in ("order", "dt", "basis", "metric", "stats", "bound", "phi", "agent_keepout")
        if not hasattr(ctrl, name)
    ]
    methods = ("step", "state", "load_state", "add_agents", "remove_agents", "set_escaping")
    problems += [
        f"missing method {name}()"
        for name in (*methods, "reset")
        if not callable(getattr(ctrl, name, None))
    ]
    return problems


def check_attributes(ctrl: Controller) -> list[str]:
    """``order`` is 1 or 2, ``dt`` and ``bound`` are positive, ``agent_keepout`` is >= 0.

    Parameters
    ----------
    ctrl
        The controller.

    Returns
    -------
    list of str
        One line per problem.
    """
    problems = []
    if ctrl.order not in (1, 2):
        problems.append(f"order must be 1 or 2, got {ctrl.order!r}")
    for name in ("dt", "bound"):
        value = float(getattr(ctrl, name))
        if not (np.isfinite(value) and value > 0):
            problems.append(f"{name} must be finite and > 0, got {value!r}")
    keep = float(ctrl.agent_keepout)
    if not (np.isfinite(keep) and keep >= 0):
        problems.append(f"agent_keepout must be finite and >= 0, got {keep!r}")
    return problems


def _control_problems(ctrl: Controller, tag: str, us: list[FloatArray], n: int) -> list[str]:
    """Shape ``(n, ndim)``, finite, ``|u_j| <= bound``: the first failing step of ``us``."""
    ndim = ctrl.basis.ndim
    bound = float(ctrl.bound)
    for i, u in enumerate(us):
        if u.shape != (n, ndim):
            return [f"{tag}: step {i} returned shape {u.shape}, expected {(n, ndim)}"]
        if not np.all(np.isfinite(u)):
            return [f"{tag}: step {i} returned a non-finite control"]
        norm = float(np.sqrt((u * u).sum(axis=1)).max(initial=0.0))
        if norm > bound + bound * 1e-9:
            return [f"{tag}: step {i} has |u| = {norm:.17g} > bound {bound:.17g}"]
    return []


def check_positional_refused(ctrl: Controller, case: CheckCase) -> list[str]:
    """A bare array passed positionally to ``step`` raises ``TypeError`` (it is ambiguous).

    Parameters
    ----------
    ctrl
        The controller (a deep copy is stepped).
    case
        The start state.

    Returns
    -------
    list of str
        One line if the array was accepted or failed otherwise.
    """
    probe = copy.deepcopy(ctrl)
    try:
        probe.step(case.x0)  # type: ignore[arg-type]
    except TypeError:
        return []
    except Exception as err:  # any other failure is a contract violation
        return [f"a positional array must raise TypeError, got {type(err).__name__}"]
    return ["a positional array was accepted; step() must take keyword fields"]


def check_rollouts(ctrl: Controller, case: CheckCase) -> list[str]:
    """Controls of a rollout are admissible, ``phi`` is finite and >= 0, and two copies given
    the same observations return the same controls, bit for bit.

    Parameters
    ----------
    ctrl
        The controller (deep copies are stepped).
    case
        The start state.

    Returns
    -------
    list of str
        One line per problem.
    """
    a = copy.deepcopy(ctrl)
    us_a, _, _ = _rollout(a, case.x0, case.v0, case.steps)
    problems = _control_problems(ctrl, "rollout", us_a, case.x0.shape[0])
    phi = a.phi
    if not (np.isfinite(phi) and phi >= 0.0):
        problems.append(f"phi after {case.steps} steps is {phi!r}, expected finite and >= 0")
    us_b, _, _ = _rollout(copy.deepcopy(ctrl), case.x0, case.v0, case.steps)
    if not all(np.array_equal(p, q) for p, q in zip(us_a, us_b)):
        problems.append("two copies given the same observations returned different controls")
    return problems


def check_round_trip(ctrl: Controller, case: CheckCase) -> list[str]:
    """``load_state(state())`` on a fresh copy continues exactly as the original.

    Parameters
    ----------
    ctrl
        The controller (deep copies are stepped).
    case
        The start state.

    Returns
    -------
    list of str
        One line per problem.
    """
    problems = []
    half = max(1, case.steps // 2)
    c = copy.deepcopy(ctrl)
    _, xh, vh = _rollout(c, case.x0, case.v0, half)
    saved = c.state()
    if not isinstance(saved, dict) or not all(isinstance(v, np.ndarray) for v in saved.values()):
        problems.append("state() must return a dict of numpy arrays")
    rest_c, _, _ = _rollout(c, xh, vh, case.steps - half)
    d = copy.deepcopy(ctrl)
    d.load_state(copy.deepcopy(saved))
    rest_d, _, _ = _rollout(d, xh, vh, case.steps - half)
    if not all(np.array_equal(p, q) for p, q in zip(rest_c, rest_d)) or d.phi != c.phi:
        problems.append("load_state(state()) on a fresh copy does not continue exactly")
    return problems


def check_team_changes(ctrl: Controller, case: CheckCase) -> list[str]:
    """Controls keep the team's shape after ``remove_agents`` and ``add_agents``, and a row
    more or less without either is refused with ``ValueError`` (:class:`TeamSize`).

    Parameters
    ----------
    ctrl
        The controller (deep copies are stepped).
    case
        The start state.

    Returns
    -------
    list of str
        One line per problem.
    """
    x0, v0 = case.x0, case.v0
    e = copy.deepcopy(ctrl)
    _, xe, ve = _rollout(e, x0, v0, 2)
    e.remove_agents([0])
    us_e, xe, ve = _rollout(e, xe[1:], ve[1:], 2)
    problems = _control_problems(ctrl, "after remove_agents([0])", us_e, x0.shape[0] - 1)
    e.add_agents(1)
    xj = np.concatenate([xe, x0[:1]])
    vj = np.concatenate([ve, np.zeros((1, x0.shape[1]))])
    us_j, _, _ = _rollout(e, xj, vj, 2)
    problems += _control_problems(ctrl, "after add_agents(1)", us_j, x0.shape[0])
    if x0.shape[0] > 1:  # a measurement error, not a smaller team
        f = copy.deepcopy(ctrl)
        _rollout(f, x0, v0, 1)
        try:
            _rollout(f, x0[1:], v0[1:], 1)
        except ValueError:
            pass
        else:
            problems.append(
                "a step with one agent fewer, without remove_agents, was accepted; it "
                "must raise ValueError (contract.TeamSize)"
            )
    return problems


def check_block_stepping(ctrl: Controller, case: CheckCase) -> list[str]:
    """A controller with ``run_block`` implements :class:`~ergocover.control.blocks.BlockStepper`.

    Parameters
    ----------
    ctrl
        The controller.
    case
        The start state (unused: the equivalence of blocks and steps is the engine's test).

    Returns
    -------
    list of str
        One line per problem.
    """
    del case
    return check_block_stepper(ctrl)


#: The checks of :func:`check_controller` after :func:`check_members` and
#: :func:`check_attributes`, in order, with the tag a crash of each is reported under.
CHECKS: tuple[tuple[str, Callable[[Controller, CheckCase], list[str]]], ...] = (
    ("positional array", check_positional_refused),
    ("rollout and determinism", check_rollouts),
    ("load_state(state()) does not continue exactly", check_round_trip),
    ("team changes", check_team_changes),
    ("block stepping", check_block_stepping),
)


def _start(
    ctrl: Controller, observation: Observation | None, n_agents: int, seed: int
) -> tuple[FloatArray, FloatArray]:
    """The checks' start state: the observation's, or random free positions at rest."""
    if observation is None:
        x0 = _free_positions(ctrl, max(2, n_agents), np.random.default_rng(seed))
        return x0, np.zeros_like(x0)
    x0 = np.asarray(observation.positions, dtype=float)
    if observation.velocities is None:
        return x0, np.zeros_like(x0)
    return x0, np.asarray(observation.velocities, dtype=float)


def check_controller(
    ctrl: Controller,
    observation: Observation | None = None,
    *,
    steps: int = 20,
    n_agents: int = 3,
    seed: int = 0,
) -> None:
    """Check that ``ctrl`` satisfies the :class:`Controller` contract.

    The checks run on deep copies; ``ctrl`` itself is not changed. Each is a small function of
    this module (``check_*``, composed in :data:`CHECKS`), so that a new requirement is one more
    function; they are:

    * the protocol's attributes and methods exist, and ``order`` is 1 or 2;
    * a bare array passed positionally is refused (it would be ambiguous);
    * every control has shape ``(N, n)``, is finite and obeys ``|u_j| <= bound``;
    * ``phi`` is finite and non-negative after a step;
    * the same observations give the same controls, bit for bit (determinism);
    * :meth:`~Controller.state` then :meth:`~Controller.load_state` on a fresh copy continues
      exactly as the original (checkpoint round trip);
    * after :meth:`~Controller.remove_agents` and :meth:`~Controller.add_agents` the controls
      have the new team's shape and stay bounded;
    * a step with another number of agents, without either, raises ``ValueError``
      (:class:`TeamSize`): a dropped measurement row is not a smaller team;
    * a controller with ``run_block`` implements
      :class:`~ergocover.control.blocks.BlockStepper` (the engine's block stepping).

    Parameters
    ----------
    ctrl
        The controller to check.
    observation
        Starting observation; by default ``n_agents`` random positions away from the
        controller's obstacles, at rest.
    steps
        Steps of each rollout (each agent moves with the returned controls).
    n_agents
        Team size of the default observation (at least 2, so that removal can be checked).
    seed
        Seed of the default observation.

    Raises
    ------
    ContractError
        Listing every failed check.

    Examples
    --------
    >>> import numpy as np
    >>> from ergocover.control.first_order import FirstOrderController
    >>> from ergocover.core.basis import FourierBasis
    >>> from ergocover.core.domain import Domain
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=10)
    >>> mu = np.zeros(basis.shape); mu[0, 0] = 1.0
    >>> check_controller(FirstOrderController(basis, mu, u_max=1.0, dt=0.01))
    """
    problems = check_members(ctrl)
    if problems:
        raise ContractError("; ".join(problems))
    problems = check_attributes(ctrl)
    x0, v0 = _start(ctrl, observation, n_agents, seed)
    case = CheckCase(x0, v0, steps)
    for tag, check in CHECKS:
        try:
            problems += check(ctrl, case)
        except Exception as err:  # a crash is a failed check, reported with the others
            problems.append(f"{tag}: raised {type(err).__name__}: {err}")
    if problems:
        raise ContractError(
            f"{type(ctrl).__name__} fails the controller contract:\n  - " + "\n  - ".join(problems)
        )
