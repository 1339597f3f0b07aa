"""The figures of a run, as a typed object, and their file ``summary.json``.

:class:`Summary` has one typed field for every key the engine writes; :meth:`Summary.to_dict`
gives exactly the dictionary that goes to ``summary.json`` (same keys, same order, same values)
and :meth:`Summary.from_dict` reads one back, including files written by older versions (keys
they lack take their defaults; keys this version does not know are kept in :attr:`Summary.extra`
and written back unchanged).

Examples
--------
>>> s = Summary.from_dict({"scenario": "demo", "complete": False, "steps_completed": 3})
>>> s.complete, s["steps_completed"], s.to_dict()["scenario"]
(False, 3, 'demo')
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

_NAN = float("nan")

# Keys written only for second-order runs (absent, not null, for first-order ones).
SECOND_ORDER_KEYS = (
    "max_speed",
    "speed_cap",
    "force_cuts",
    "speed_caps",
    "tracking_steps",
    "max_force_requested",
    "s_star",
)


@dataclass(frozen=True)
class Summary:
    """What ``summary.json`` says about a run.

    Parameters
    ----------
    scenario
        The scenario's name.
    ergocover_version
        The version that ran it.
    complete
        Whether the run reached its duration (``False`` for a stopped, partial run).
    dynamics
        ``"first-order"`` or ``"second-order"``.
    basis, basis_modes
        The basis phi is measured in, ``"cosine"`` (the box's) or ``"free-space"``, and its
        number of functions (a ``summary.json`` written before the free-space basis existed
        reads as ``"cosine"`` and 0).
    n_agents, n_agents_total
        Agents at the start, and including those that join later.
    n_obstacles, moving_obstacles
        Number of obstacles and whether any of them moves.
    steps_completed, steps_planned
        Euler steps done and asked for.
    dt, t_final
        Time step and the time reached.
    phi_final
        Ergodic metric (eq. 7) at ``t_final`` (NaN before the first step).
    phi_at
        ``phi`` at 10 %, 50 % and 100 % of the duration, keyed by the time as text (only the
        times reached).
    loglog_slope
        Slope of ``log phi`` against ``log t`` over ``[0.1 T, T]`` (NaN if undefined).
    min_clearance
        Smallest distance of any agent to any obstacle surface at any step; ``None`` without
        obstacles.
    samples_inside_obstacles, samples_outside_domain
        Agent-steps inside an obstacle / outside the domain.
    failed_inside_obstacles
        Of ``samples_inside_obstacles``, the agent-steps of failed (parked) agents, which cannot
        give way to a moving obstacle (the one documented exception to the obstacle promise).
    max_control_norm, control_bound
        Largest applied control and its bound (``u_max``, or ``f_max`` for second order).
    safety_filter_acted, safety_filter_held, fallback_directions, cornered, stuck_events,
    escape_steps
        Counters of the safety filter, its fallback, cornered agents, stuck detections and
        escape-mode agent-steps.
    agent_keepout
        Keep-out distance between agent centres the run was checked against (0: none).
    min_agent_distance
        Smallest centre distance between two agents (active, or active and failed) at any
        step; ``None`` for a single agent.
    samples_below_agent_keepout
        Agent-steps closer than ``agent_keepout`` to another agent (must be 0).
    pair_filter_acted, pair_filter_held, pair_conflicts
        Agent-steps in which the pair filter shortened a step (or made the agent brake), held
        the agent, and the pairs it could not keep apart (must be 0).
    join_delays
        Steps joining agents waited for a free place.
    wall_time_s, time_per_step_us
        Wall time of the run and per step.
    max_speed, speed_cap, force_cuts, speed_caps, tracking_steps, max_force_requested, s_star
        Second-order runs only (``None`` otherwise, and then not written): largest speed, the
        speed cap, counters of the force and speed limits, largest requested force and the
        speed-scaling factors ``s*`` per obstacle.
    extra
        Keys of a ``summary.json`` that this version does not know, kept as they were.
    """

    scenario: str = ""
    ergocover_version: str = ""
    complete: bool = True
    dynamics: str = ""
    basis: str = "cosine"
    basis_modes: int = 0
    n_agents: int = 0
    n_agents_total: int = 0
    n_obstacles: int = 0
    moving_obstacles: bool = False
    steps_completed: int = 0
    steps_planned: int = 0
    dt: float = _NAN
    t_final: float = _NAN
    phi_final: float = _NAN
    phi_at: dict[str, float] = field(default_factory=dict)
    loglog_slope: float = _NAN
    min_clearance: float | None = None
    samples_inside_obstacles: int = 0
    samples_outside_domain: int = 0
    failed_inside_obstacles: int = 0
    max_control_norm: float = _NAN
    control_bound: float = _NAN
    safety_filter_acted: int = 0
    safety_filter_held: int = 0
    fallback_directions: int = 0
    cornered: int = 0
    stuck_events: int = 0
    escape_steps: int = 0
    agent_keepout: float = 0.0
    min_agent_distance: float | None = None
    samples_below_agent_keepout: int = 0
    pair_filter_acted: int = 0
    pair_filter_held: int = 0
    pair_conflicts: int = 0
    join_delays: int = 0
    wall_time_s: float = 0.0
    time_per_step_us: float = 0.0
    max_speed: float | None = None
    speed_cap: float | None = None
    force_cuts: int | None = None
    speed_caps: int | None = None
    tracking_steps: int | None = None
    max_force_requested: float | None = None
    s_star: tuple[float, ...] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ conversion
    def to_dict(self) -> dict[str, Any]:
        """The dictionary written to ``summary.json`` (NaN stays NaN; the writer makes it null).

        Returns
        -------
        dict
            Keys in the engine's order; the second-order keys only when set; then
            :attr:`extra`.
        """
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.name == "extra":
                continue
            value = getattr(self, f.name)
            if f.name in SECOND_ORDER_KEYS and value is None:
                continue
            if f.name == "phi_at":
                value = dict(value)
            elif f.name == "s_star":
                value = list(value)
            out[f.name] = value
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Summary:
        """Read a summary dictionary, e.g. a parsed ``summary.json`` of any version.

        ``null`` numbers (NaN written by the writer) come back as NaN; missing keys take the
        defaults; unknown keys go to :attr:`extra`.

        Parameters
        ----------
        data
            The mapping (keys as in :meth:`to_dict`).

        Returns
        -------
        Summary
        """
        known = {f.name: f for f in fields(cls) if f.name != "extra"}
        kwargs: dict[str, Any] = {}
        extra: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known:
                extra[key] = value
                continue
            kwargs[key] = _coerce(key, value)
        return cls(**kwargs, extra=extra)

    # ------------------------------------------------------------------ dict-like reading
    def __getitem__(self, key: str) -> Any:
        """``summary["key"]``: the value :meth:`to_dict` writes (for code using the old dict)."""
        return self.to_dict()[key]

    def get(self, key: str, default: Any = None) -> Any:
        """``summary.get("key", default)``, as for the old dictionary.

        Parameters
        ----------
        key
            A key of ``summary.json``.
        default
            Returned when the key is absent.

        Returns
        -------
        Any
            The value as written to ``summary.json``.
        """
        return self.to_dict().get(key, default)

    def __contains__(self, key: object) -> bool:
        return key in self.to_dict()

    def keys(self) -> Iterator[str]:
        """The keys of :meth:`to_dict`.

        Yields
        ------
        str
            Each key of ``summary.json``, in the order written.
        """
        return iter(self.to_dict())

    @property
    def status(self) -> str:
        """``""`` for a complete run, else e.g. ``"PARTIAL RUN: 300 of 5000 steps"``."""
        if self.complete:
            return ""
        return f"PARTIAL RUN: {self.steps_completed} of {self.steps_planned} steps"


_INT_KEYS = {
    "basis_modes",
    "n_agents",
    "n_agents_total",
    "n_obstacles",
    "steps_completed",
    "steps_planned",
    "samples_inside_obstacles",
    "samples_outside_domain",
    "failed_inside_obstacles",
    "safety_filter_acted",
    "safety_filter_held",
    "fallback_directions",
    "cornered",
    "stuck_events",
    "escape_steps",
    "samples_below_agent_keepout",
    "pair_filter_acted",
    "pair_filter_held",
    "pair_conflicts",
    "join_delays",
    "force_cuts",
    "speed_caps",
    "tracking_steps",
}
_FLOAT_KEYS = {
    "dt",
    "t_final",
    "phi_final",
    "loglog_slope",
    "max_control_norm",
    "control_bound",
    "agent_keepout",
    "wall_time_s",
    "time_per_step_us",
}
_OPTIONAL_FLOAT_KEYS = {
    "min_clearance",
    "min_agent_distance",
    "max_speed",
    "speed_cap",
    "max_force_requested",
}


def _float(value: Any) -> float:
    return _NAN if value is None else float(value)


def _coerce(key: str, value: Any) -> Any:
    """The typed value of ``key`` (JSON null of a number is NaN, or None where None means
    "not applicable")."""
    if key in _INT_KEYS:
        return int(value) if value is not None else (None if key in SECOND_ORDER_KEYS else 0)
    if key in _FLOAT_KEYS:
        return _float(value)
    if key in _OPTIONAL_FLOAT_KEYS:
        return None if value is None else float(value)
    if key in ("complete", "moving_obstacles"):
        return bool(value)
    if key == "phi_at":
        return {str(k): _float(v) for k, v in dict(value or {}).items()}
    if key == "s_star":
        return None if value is None else tuple(_float(v) for v in value)
    return "" if value is None else str(value)


def loglog_slope(t: FloatArray, phi: FloatArray, t0: float, t1: float) -> float:
    """Least-squares slope of ``log phi`` against ``log t`` over a time window.

    Parameters
    ----------
    t, phi
        Recorded times and metric values.
    t0, t1
        The window ``[t0, t1]``.

    Returns
    -------
    float
        The slope; ``nan`` with fewer than two positive finite samples in the window.
    """
    sel = (t >= t0) & (t <= t1) & np.isfinite(phi) & (phi > 0)
    if sel.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(t[sel]), np.log(phi[sel]), 1)[0])


def phi_at(t: FloatArray, phi: FloatArray, when: float) -> float:
    """The metric at the recorded time closest to a given one.

    Parameters
    ----------
    t, phi
        Recorded times and metric values.
    when
        The time wanted.

    Returns
    -------
    float
        ``phi`` at the nearest recorded time.
    """
    i = int(np.argmin(np.abs(t - when)))
    return float(phi[i])
