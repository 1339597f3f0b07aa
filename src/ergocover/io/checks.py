"""Checks of a scenario that need several fields at once: geometry, motions, events, braking.

:func:`check_scenario` runs after the schema (:mod:`ergocover.io.schema`) has validated every
field on its own. It collects every problem it finds and raises one
:class:`~ergocover.core.errors.ScenarioError` listing them, each naming the field and the fix.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.safety.braking import braking_distance, max_safe_speed
from ergocover.core.errors import ScenarioError
from ergocover.io.schema import (
    MAX_STEPS,
    BoxesSpec,
    ConstantVelocitySpec,
    GaussianMixtureSpec,
    ObstacleSpec,
    ProductSpec,
    RandomWalkSpec,
    Scenario,
    SinusoidSpec,
    StaticMotionSpec,
    SumSpec,
    WaypointsSpec,
    article,
    initial_center,
)
from ergocover.io.world import (
    build_shapes,
    frame_origin,
    internal_scenario,
    map_margin_band,
    map_problems,
    scenario_map,
    shape_problems,
)

FloatArray = NDArray[np.float64]

#: Caps on the work of one run: Fourier modes and grid cells of the density.
MAX_MODES = 2**21
MAX_GRID = 2**24
#: Keys of ``agents`` that only force-bounded (second-order) agents use.
SECOND_ORDER_ONLY = frozenset({"f_max", "damping", "gain", "v_max", "epsilon"})
#: Moving obstacles must be at most this fraction of the agents' speed (so they can escape).
ESCAPE_RATIO = 0.8


def check_scenario(s: Scenario, source: str | None = None) -> None:
    """Check what needs several fields at once; raise one error listing every problem.

    * every vector has the domain's dimension, obstacle centres lie in the domain, density
      boxes overlap the domain;
    * no obstacle covers the whole domain;
    * agent starts lie in the domain and outside every keep-out radius (outside every obstacle
      when avoidance is off); with inter-agent avoidance no two agents share a point;
    * the step count is sane and records more than the start, and the step ``u_max dt`` is no
      longer than ``margin + band`` of any obstacle (the safety condition: an agent cannot jump
      across the buffer around an obstacle in one step), nor than half the shortest side;
    * moving obstacles stay in the domain and are slow enough to escape; events name agents
      that exist and have not failed yet; second-order agents can brake in time.

    Parameters
    ----------
    s
        A scenario validated by the schema.
    source
        The file or built-in name for the message (default: the scenario's name).

    Raises
    ------
    ScenarioError
        ``"<source>: invalid scenario"`` and one line per problem.
    """
    label = source or s.name
    problems = map_problems(s) + _round_shape_problems(s)
    origin = np.zeros(len(s.domain.lengths))
    if not problems:
        # a map's scenario is in the map's frame: check it in the domain's own frame, and
        # quote positions in the map's frame, as the user wrote them
        origin = frame_origin(s)
        s = internal_scenario(s)
        problems = _shape_problems(s, origin) + shape_problems(s)
    # the physical checks below assume the shapes are right
    if not problems:
        problems = _physical_problems(s, origin)
    if problems:
        raise ScenarioError(f"{label}: invalid scenario\n  - " + "\n  - ".join(problems))


def _round_shape_problems(s: Scenario) -> list[str]:
    """A ``shape: sphere`` in 2-D or a ``shape: circle`` in 3-D, written so in the file.

    Without the key a round obstacle is the circle or the sphere of the domain's dimension.
    """
    n = s.ndim
    want = {"circle": 2, "sphere": 3}
    return [
        f"obstacles[{i}] ({o.shape}): {article(o.shape)} is {want[o.shape]}-D but the domain "
        f"is {n}-D; use shape: {'circle' if n == 2 else 'sphere'} (or leave shape out)"
        for i, o in enumerate(s.obstacles)
        if o.is_circle and "shape" in o.model_fields_set and want[o.shape] != n
    ]


def _shape_problems(s: Scenario, origin: FloatArray | None = None) -> list[str]:
    """Dimensions of every vector, the step count and the sizes of the work.

    ``origin``: a map's origin, to quote positions in the file's frame.
    """
    n = s.ndim
    lengths = np.asarray(s.domain.lengths)
    problems: list[str] = []
    for i, o in enumerate(s.obstacles):
        center = o.ref_center
        if len(center) != n:
            problems.append(f"obstacles[{i}].center has {len(center)} coordinates, need {n}")
        elif np.any(np.asarray(center) < 0) or np.any(np.asarray(center) > lengths):
            if origin is None or not np.any(origin):
                problems.append(
                    f"obstacles[{i}].center {center} lies outside the domain {s.domain.lengths}"
                )
            else:
                lo, hi = _user(np.zeros_like(lengths), origin), _user(lengths, origin)
                problems.append(
                    f"obstacles[{i}].center {_user(np.asarray(center), origin)} lies outside "
                    f"the map ({lo}..{hi})"
                )
        elif o.is_circle:
            corners = np.array(np.meshgrid(*[[0.0, L] for L in lengths])).reshape(n, -1).T
            if np.all(np.linalg.norm(corners - np.asarray(center), axis=1) <= o.extent):
                problems.append(f"obstacles[{i}] (radius {o.radius}) covers the whole domain")
    if s.agents.positions is not None:
        for j, p in enumerate(s.agents.positions):
            if len(p) != n:
                problems.append(f"agents.positions[{j}] has {len(p)} coordinates, need {n}")
    if s.agents.velocities is not None and s.agents.dynamics == "first-order":
        problems.append(
            "agents.velocities: first-order agents have no velocity (they move at the "
            "commanded speed); remove agents.velocities or set agents.dynamics: second-order"
        )
    if s.agents.dynamics == "first-order":
        # a value other than the default (a saved scenario.yaml writes every default)
        defaults = {k: type(s.agents).model_fields[k].default for k in SECOND_ORDER_ONLY}
        for key in sorted(k for k in SECOND_ORDER_ONLY if getattr(s.agents, k) != defaults[k]):
            problems.append(
                f"agents.{key} applies to second-order agents only (first-order agents move at "
                f"a speed bounded by agents.u_max); remove agents.{key} or set agents.dynamics: "
                "second-order"
            )
    for where, spec in _densities(s.target.density):
        if isinstance(spec, BoxesSpec):
            for b in spec.boxes:
                if len(b.lower) != n:
                    problems.append(f"target.density box {b.lower}..{b.upper} is not {n}-D")
        elif isinstance(spec, GaussianMixtureSpec):
            for j, c in enumerate(spec.components):
                if len(c.mean) != n:
                    problems.append(
                        f"{where}.components[{j}].mean {c.mean} has {len(c.mean)} coordinates, "
                        f"need {n} (the domain is {n}-D)"
                    )
                if len(c.cov) != n or any(len(row) != n for row in c.cov):
                    problems.append(
                        f"{where}.components[{j}].cov must be a {n} x {n} matrix "
                        f"(the domain is {n}-D), got {c.cov}"
                    )
    steps = s.simulation.steps
    if steps < 1:
        problems.append(
            f"simulation.duration {s.simulation.duration} is shorter than one step "
            f"dt={s.simulation.dt}"
        )
    elif isinstance(s.simulation.record_every, int) and s.simulation.record_every > steps:
        problems.append(
            f"simulation.record_every = {s.simulation.record_every} is larger than the {steps} "
            "steps of the run, so only the start and the end would be recorded; use "
            f"record_every <= {steps}"
        )
    if steps > MAX_STEPS and not s.simulation.force:
        problems.append(
            f"simulation: duration/dt = {steps} steps is above the cap of {MAX_STEPS}; "
            "set simulation.force: true if you mean it"
        )
    if s.basis.kind == "cosine" and s.basis.modes**n > MAX_MODES:
        problems.append(
            f"basis.modes = {s.basis.modes} gives {s.basis.modes**n} modes in {n}-D, above the "
            f"cap of {MAX_MODES}; use fewer modes per axis"
        )
    if s.target.resolution**n > MAX_GRID:
        problems.append(
            f"target.resolution = {s.target.resolution} gives {s.target.resolution**n} grid "
            f"cells in {n}-D, above the cap of {MAX_GRID}; use a coarser grid"
        )
    if s.basis.kind == "cosine" and s.target.resolution < s.basis.modes:
        problems.append(
            f"target.resolution {s.target.resolution} must be >= basis.modes {s.basis.modes}"
        )
    return problems


def _physical_problems(s: Scenario, origin: FloatArray) -> list[str]:
    """Step lengths against margins and the domain, motions, events, density boxes, starts."""
    lengths = np.asarray(s.domain.lengths)
    problems: list[str] = []
    if s.agents.dynamics == "second-order":
        problems.extend(_second_order_problems(s))
        step = 0.0
    else:
        step = s.agents.u_max * s.simulation.dt
    if step > 0.5 * lengths.min():
        problems.append(
            f"the step u_max*dt = {step:g} is longer than half the shortest side "
            f"({0.5 * lengths.min():g}); reduce agents.u_max or simulation.dt"
        )
    if s.avoidance.enabled and s.agents.dynamics == "first-order":
        short = [(where, margin + band) for where, margin, band in _margins(s)]
        short = [(where, room) for where, room in short if step > room]
        if short:
            # one message for all of them: the smallest room decides the step
            room = min(r for _, r in short)
            wheres = [w for w, _ in short]
            listed = ", ".join(wheres[:6]) + (
                f" and {len(wheres) - 6} more" if len(wheres) > 6 else ""
            )
            rooms = (
                f"margin + band = {room:g}"
                if len(short) == 1
                else (f"their margin + band (as small as {room:g})")
            )
            problems.append(
                f"{listed}: the step u_max*dt = {step:g} is longer than {rooms}, so the "
                f"avoidance law could not act in time; use dt <= {room / s.agents.u_max:g} or "
                "a wider band"
            )
    problems.extend(_motion_problems(s, lengths))
    problems.extend(_event_problems(s, lengths))
    problems.extend(_box_problems(s, lengths))
    if s.agents.positions is not None:
        pos = np.asarray(s.agents.positions, dtype=float)
        problems.extend(_start_problems(s, pos, lengths, origin))
    return problems


def _margins(s: Scenario) -> list[tuple[str, float, float]]:
    """``(where, margin, band)`` of every obstacle and of the map."""
    out = [(f"obstacles[{i}]", o.margin, o.band) for i, o in enumerate(s.obstacles)]
    if s.map is not None:
        margin, band = map_margin_band(s.map, scenario_map(s.map))
        out.append(("map", margin, band))
    return out


def _user(p: FloatArray, origin: FloatArray) -> list[float]:
    """A position as the scenario file wrote it (a map's frame), without rounding noise."""
    return [float(f"{v:.10g}") for v in (np.asarray(p) + origin).tolist()]


def _start_problems(
    s: Scenario, pos: FloatArray, lengths: FloatArray, origin: FloatArray
) -> list[str]:
    """Given starts lie in the domain, outside obstacles, and apart with inter-agent avoidance.

    ``pos`` are in the domain's own frame; messages quote them in the file's (``+ origin``).
    """
    out: list[str] = []
    lo, hi = _user(np.zeros_like(lengths), origin), _user(lengths, origin)
    outside = np.any((pos < 0) | (pos > lengths), axis=1)
    for j in (int(v) for v in np.flatnonzero(outside)):
        box = "the domain" if not np.any(origin) else f"the map ({lo}..{hi})"
        out.append(f"agents.positions[{j}] {_user(pos[j], origin)} is outside {box}")
    shapes, index = build_shapes(s)
    if len(shapes):
        d, _ = shapes.distance_normal(pos)
        for k, it in enumerate(shapes.items):
            limit = it.margin if s.avoidance.enabled else 0.0
            what = "inside the margin of" if s.avoidance.enabled else "inside"
            name = "the map" if index[k] < 0 else f"obstacles[{index[k]}] ({it.shape.kind})"
            # a start outside the domain is reported as that, once
            for j in (int(v) for v in np.flatnonzero((d[:, k] < limit) & ~outside)):
                out.append(
                    f"agents.positions[{j}] {_user(pos[j], origin)} starts {what} {name} (signed "
                    f"distance {d[j, k]:.4g} < {limit:g}); move it out"
                )
    for i, o in enumerate(s.obstacles):
        if not o.is_circle:
            continue
        d = np.linalg.norm(pos - initial_center(o), axis=1)
        limit = o.extent + o.margin if s.avoidance.enabled else o.extent
        what = "inside the margin of" if s.avoidance.enabled else "inside"
        for j in (int(v) for v in np.flatnonzero((d < limit) & ~outside)):
            out.append(
                f"agents.positions[{j}] {_user(pos[j], origin)} starts {what} obstacles[{i}] "
                f"(distance {d[j]:.4g} to its centre < {limit:g}); move it out"
            )
    if s.avoidance.enabled and s.avoidance.inter_agent and len(pos) > 1:
        uniq, inverse, counts = np.unique(pos, axis=0, return_inverse=True, return_counts=True)
        for row in np.flatnonzero(counts > 1).tolist():
            same = np.flatnonzero(inverse.ravel() == row).tolist()
            out.append(
                f"agents.positions{same} are all the point {_user(uniq[row], origin)}; with "
                "avoidance.inter_agent the field between them is undefined; move them apart "
                "or set avoidance.inter_agent: false"
            )
    keep = s.avoidance.team_keepout
    if keep > 0 and len(pos) > 1:
        out.extend(_close_start_problems(pos, keep))
    return out


def _close_start_problems(pos: FloatArray, keep: float, most: int = 3) -> list[str]:
    """Distinct starts closer than the agents' keep-out distance (the pair filters' premise)."""
    from scipy.spatial import cKDTree  # only for given starts of two or more agents

    pairs = cKDTree(pos).query_pairs(keep, output_type="ndarray")
    if not pairs.size:
        return []
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    close = (d < keep) & (d > 0)  # identical points have their own message
    pairs, d = pairs[close], d[close]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    out = [
        f"agents.positions[{i}] and agents.positions[{j}] are {dist:.9g} apart, closer than "
        f"the agents' keep-out distance avoidance.agent_radius + agent_margin = {keep:g}; "
        "move them apart (or lower avoidance.agent_radius / agent_margin)"
        for (i, j), dist in zip(pairs[order[:most]].tolist(), d[order[:most]].tolist())
    ]
    if len(pairs) > most:
        out.append(f"... and {len(pairs) - most} more pairs of agents.positions that close")
    return out


def obstacle_speed_bound(o: ObstacleSpec) -> float:
    """An upper bound on the speed of an obstacle's centre.

    Parameters
    ----------
    o
        The obstacle.

    Returns
    -------
    float
        ``|velocity|``, the largest speed of a sinusoid, the travel speed, or 0 if static.
    """
    m = o.motion
    if isinstance(m, ConstantVelocitySpec):
        return float(np.linalg.norm(m.velocity))
    if isinstance(m, SinusoidSpec):
        return float(np.linalg.norm(np.asarray(m.amplitude) * 2 * np.pi / np.asarray(m.period)))
    if isinstance(m, (WaypointsSpec, RandomWalkSpec)):
        return float(m.speed)
    return 0.0


def agent_step(s: Scenario) -> float:
    """How far an agent can move in one step: ``u_max dt``, or the speed cap times ``dt``.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    float
        The distance; for second-order agents the cap is ``agents.v_max`` or the fastest speed
        from which they can brake within the smallest ``margin + band``.
    """
    dt = s.simulation.dt
    if s.agents.dynamics == "first-order":
        return float(s.agents.u_max * dt)
    if s.agents.v_max:
        return float(s.agents.v_max * dt)
    room = min((o.margin + o.band for o in s.obstacles), default=np.inf)
    if not np.isfinite(room):
        return 0.0
    return float(max_safe_speed(room, s.agents.f_max, dt) * dt)


def wall_gap(s: Scenario) -> float:
    """How far a moving obstacle's keep-out ball stays from the walls: an agent's step.

    With avoidance on, an agent between the ball and a wall must fit (:func:`agent_step`);
    otherwise 0.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    float
        The gap.
    """
    return agent_step(s) if s.avoidance.enabled else 0.0


def _motion_problems(s: Scenario, lengths: FloatArray) -> list[str]:
    """Moving obstacles keep their keep-out ball in the domain, an agent's step from the walls
    (:func:`wall_gap`), and are slow enough to escape."""
    n = len(lengths)
    out: list[str] = []
    for i, o in enumerate(s.obstacles):
        m = o.motion
        where = f"obstacles[{i}].motion"
        vectors = {
            "velocity": getattr(m, "velocity", None),
            "amplitude": getattr(m, "amplitude", None),
            "period": getattr(m, "period", None),
            "phase": getattr(m, "phase", None),
        }
        bad = [k for k, v in vectors.items() if v is not None and len(v) != n]
        if bad:
            out.append(f"{where}: {', '.join(bad)} must have {n} components")
            continue
        if isinstance(m, StaticMotionSpec):
            continue
        # a moving obstacle keeps its keep-out ball (radius + margin) an agent's step inside
        # the domain, so it never pins an agent against a wall; a shape's ball holds the shape
        gap = wall_gap(s)
        keep = o.extent + o.margin + gap
        box = f"[{keep:g}, L - {keep:g}] (its keep-out ball must stay in the domain" + (
            f", an agent's step {gap:g} from the walls)" if gap else ")"
        )
        if np.any(2 * keep >= lengths):
            out.append(f"{where}: a moving obstacle of keep-out radius {keep:g} cannot fit")
            continue
        if isinstance(m, SinusoidSpec):
            lo = np.asarray(o.ref_center) - np.asarray(m.amplitude)
            hi = np.asarray(o.ref_center) + np.asarray(m.amplitude)
            if np.any(lo < keep - 1e-12) or np.any(hi > lengths - keep + 1e-12):
                out.append(
                    f"{where}: the sinusoid sweeps the centre over {lo.tolist()}..{hi.tolist()}, "
                    f"outside {box}; obstacles may not leave the domain"
                )
        elif isinstance(m, WaypointsSpec):
            for k, w in enumerate([o.ref_center, *m.points]):
                label = "center" if k == 0 else f"points[{k - 1}]"
                wa = np.asarray(w)
                if len(w) != n:
                    out.append(
                        f"{where}: {label} {w} has {len(w)} coordinates, need {n} (the domain "
                        f"is {n}-D)"
                    )
                elif np.any(wa < keep) or np.any(wa > lengths - keep):
                    out.append(f"{where}: {label} {w} lies outside {box}")
        elif np.any(np.asarray(o.ref_center) < keep) or np.any(
            np.asarray(o.ref_center) > lengths - keep
        ):
            out.append(
                f"obstacles[{i}].center {o.ref_center} of a moving obstacle lies outside {box}"
            )
        out.extend(_escape_problems(s, o, where))
    return out


def _escape_problems(s: Scenario, o: ObstacleSpec, where: str) -> list[str]:
    """A moving obstacle must be slow enough for the agents to get out of its way."""
    speed = obstacle_speed_bound(o)
    if speed == 0 or not s.avoidance.enabled:
        return []
    if s.agents.dynamics == "first-order":
        agent_speed = s.agents.u_max
        if speed > ESCAPE_RATIO * agent_speed:
            return [
                f"{where}: the obstacle moves at up to {speed:.4g}, faster than "
                f"{ESCAPE_RATIO:g} x u_max = {ESCAPE_RATIO * agent_speed:.4g}, so agents "
                "could not escape it; slow it down or raise agents.u_max"
            ]
        if (agent_speed + speed) * s.simulation.dt > o.margin + o.band:
            return [
                f"{where}: agent and obstacle together close (u_max + {speed:.4g}) * dt = "
                f"{(agent_speed + speed) * s.simulation.dt:.4g} per step, more than "
                f"margin + band = {o.margin + o.band:g}; reduce simulation.dt"
            ]
        return []
    room = float(min(m + b for _, m, b in _margins(s)))
    cap = s.agents.v_max or max_safe_speed(room, s.agents.f_max, s.simulation.dt)
    if speed > 0.5 * cap:
        return [
            f"{where}: the obstacle moves at up to {speed:.4g}, more than half the "
            f"agents' speed cap v_max = {cap:.4g}; force-bounded agents could not "
            "escape it"
        ]
    return []


def _event_problems(s: Scenario, lengths: FloatArray) -> list[str]:
    """Events happen during the run, to agents that exist then and have not failed yet."""
    out: list[str] = []
    count = s.agents.n_agents
    failed: dict[int, float] = {}
    for e in sorted(s.events, key=lambda ev: ev.time):
        where = f"events (at t = {e.time:g})"
        if e.time > s.simulation.duration:
            out.append(f"{where}: after the end of the run ({s.simulation.duration:g})")
        if e.kind == "fail":
            assert e.agent is not None
            if e.agent >= count:
                out.append(f"{where}: agent {e.agent} does not exist (there are {count} by then)")
            elif e.agent in failed:
                out.append(
                    f"{where}: agent {e.agent} already failed at t = {failed[e.agent]:g}; an "
                    "agent fails only once, remove one of the two events"
                )
            else:
                failed[e.agent] = e.time
        else:
            if e.position is not None and len(e.position) != len(lengths):
                out.append(
                    f"{where}: join position {e.position} has {len(e.position)} coordinates, "
                    f"need {len(lengths)} (the domain is {len(lengths)}-D)"
                )
            elif e.position is not None and (
                np.any(np.asarray(e.position) < 0) or np.any(np.asarray(e.position) > lengths)
            ):
                out.append(f"{where}: join position {e.position} is not a point of the domain")
            count += 1
    return out


def _second_order_problems(s: Scenario) -> list[str]:
    """The braking conditions of :mod:`~ergocover.control.safety.braking` for force-bounded
    agents."""
    a = s.agents
    dt = s.simulation.dt
    out: list[str] = []
    if a.velocities is not None:
        if a.positions is None or len(a.velocities) != len(a.positions):
            out.append("agents.velocities needs agents.positions with one velocity per agent")
        elif any(len(v) != s.ndim for v in a.velocities):
            out.append(f"agents.velocities must be {s.ndim}-D")
    if not s.avoidance.enabled:
        return out
    for where, margin, band in _margins(s):
        room = margin + band
        if margin <= 0:
            out.append(
                f"{where}: second-order agents need margin > 0 (the braking check keeps "
                "a rounding allowance inside it); set e.g. margin: 0.01"
            )
        if a.v_max is not None and braking_distance(a.v_max, a.f_max, dt) > room:
            cap = max_safe_speed(room, a.f_max, dt)
            out.append(
                f"{where}: at agents.v_max = {a.v_max:g} the braking distance "
                f"{float(braking_distance(a.v_max, a.f_max, dt)):.4g} (F_max = {a.f_max:g}, "
                f"dt = {dt:g}) exceeds margin + band = {room:g}; use v_max <= {cap:.4g}, "
                "a larger f_max, a smaller dt or a wider band"
            )
        if max_safe_speed(room, a.f_max, dt) <= 0:
            out.append(f"{where}: margin + band = {room:g} is too thin to brake in")
    return out


def _box_problems(s: Scenario, lengths: FloatArray) -> list[str]:
    """A density box must overlap the domain (else it silently has no effect)."""
    out: list[str] = []
    for where, spec in _densities(s.target.density):
        if not isinstance(spec, BoxesSpec):
            continue
        for j, b in enumerate(spec.boxes):
            if np.any(np.asarray(b.upper) <= 0) or np.any(np.asarray(b.lower) >= lengths):
                out.append(
                    f"{where}.boxes[{j}] {b.lower}..{b.upper} lies entirely outside the domain "
                    f"{s.domain.lengths}, so it has no effect; move it into the domain or "
                    "remove it"
                )
    return out


def _densities(spec: Any, where: str = "target.density") -> Iterator[tuple[str, Any]]:
    """Every density spec in a (possibly composed) density, with its location."""
    yield where, spec
    if isinstance(spec, ProductSpec):
        for i, child in enumerate(spec.factors):
            yield from _densities(child, f"{where}.factors[{i}]")
    elif isinstance(spec, SumSpec):
        for i, child in enumerate(spec.terms):
            yield from _densities(child, f"{where}.terms[{i}]")
