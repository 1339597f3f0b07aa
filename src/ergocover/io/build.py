"""Turn a validated :class:`~ergocover.io.schema.Scenario` into the objects that run it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.dynamics import DoubleIntegrator, SingleIntegrator, check_pair
from ergocover.control.first_order import FirstOrderController
from ergocover.control.safety.braking import braking_distance, segment_safe
from ergocover.control.safety.shapes import braking_clear
from ergocover.control.second_order import SecondOrderController
from ergocover.core._tolerances import PAIR_INFLATE
from ergocover.core.basis import FourierBasis, SpectralBasis
from ergocover.core.densities import (
    Boxes,
    Density,
    GaussianMixture,
    GridDensity,
    Product,
    Sum,
    Uniform,
    mu_coefficients,
    sample_grid,
)
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError, DensityError, ScenarioError
from ergocover.geometry.masking import masked_by_shapes, masked_density
from ergocover.geometry.motion import (
    ConstantVelocity,
    Motion,
    ObstacleMotion,
    RandomWalk,
    Sinusoid,
    Static,
    Waypoints,
    random_walks_apart,
)
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
from ergocover.geometry.shapes import ShapeSet
from ergocover.io.checks import agent_step, wall_gap
from ergocover.io.density_files import read_density_file
from ergocover.io.free_space import free_cells, free_space_basis
from ergocover.io.loading import dump_scenario
from ergocover.io.schema import (
    BoxesSpec,
    ConstantVelocitySpec,
    GaussianMixtureSpec,
    ImageSpec,
    ProductSpec,
    RandomWalkSpec,
    Scenario,
    SinusoidSpec,
    SumSpec,
    UniformSpec,
    WaypointsSpec,
    initial_center,
)
from ergocover.io.world import build_shapes, frame_origin, internal_scenario
from ergocover.sim.problem import AgentEvent, Problem, SimConfig

FloatArray = NDArray[np.float64]

_RANDOM_TRIES = 10_000


@dataclass
class ScenarioProblem(Problem):
    """A :class:`~ergocover.sim.problem.Problem` that remembers the scenario it was built from.

    The engine uses only the :class:`~ergocover.sim.problem.Problem` part; the CLI and the API
    also need the scenario (its name, output options, domain).

    Parameters
    ----------
    scenario
        The validated scenario (keyword only); the other parameters are those of
        :class:`~ergocover.sim.problem.Problem`.
    engine_notice
        One line for the user when ``engine: auto`` had to fall back to numpy (keyword only;
        ``None`` otherwise, see :func:`resolve_engine`).
    """

    scenario: Scenario = field(kw_only=True)
    engine_notice: str | None = field(default=None, kw_only=True)


def resolve_engine(requested: str, shaped: bool = False) -> tuple[str, str | None]:
    """The step kernel that ``simulation.engine`` asks for, and a notice if ``auto`` falls back.

    Parameters
    ----------
    requested
        ``"auto"``, ``"numpy"`` or ``"numba"``.
    shaped
        Whether the world has shaped obstacles or a map, which only the numpy kernel knows:
        ``auto`` then picks it without a notice.

    Returns
    -------
    tuple
        ``(kernel, notice)``: ``auto`` is ``"numba"`` when the compiled kernel imports, else
        ``"numpy"`` with a one-line notice saying why.
    """
    if requested != "auto":
        return requested, None
    if shaped:
        return "numpy", None
    from ergocover.control import _kernels

    reason = _kernels.unavailable()  # numba absent, or incompatible with this numpy
    if reason is not None:
        return "numpy", (
            f"note: numba is not usable ({reason}); running the numpy engine, 5-30x slower "
            "(pip install numba, or set simulation.engine: numpy to silence this)"
        )
    return "numba", None


def masks_moving_obstacles(s: Scenario) -> bool:
    """Whether the target is re-masked around moving obstacles.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    bool
        ``True`` in the ``moving_mask: masked`` mode with ``mask_obstacles`` on.
    """
    return s.target.mask_obstacles and s.target.moving_mask == "masked"


def build_motion(s: Scenario, domain: Domain, which: list[int] | None = None) -> ObstacleMotion:
    """The motion model of the obstacles ``which`` (default every obstacle).

    Parameters
    ----------
    s
        The scenario (its obstacles, and the seed and time grid for random walks).
    domain
        The domain; moving obstacles keep their keep-out ball inside it.
    which
        Indices into ``s.obstacles`` (e.g. the circles only); ``None`` for all.

    Returns
    -------
    ObstacleMotion
        One model per selected obstacle, in the order of ``which``.
    """
    models: list[Motion] = []
    upper = domain.upper
    for i in range(len(s.obstacles)) if which is None else which:
        o = s.obstacles[i]
        c = np.asarray(o.ref_center, dtype=float)
        m = o.motion
        # moving obstacles keep their keep-out ball an agent's step inside the domain
        lo = np.full(domain.ndim, o.extent + o.margin + wall_gap(s))
        hi = upper - lo
        if isinstance(m, ConstantVelocitySpec):
            models.append(ConstantVelocity(c, np.asarray(m.velocity, float), hi, lo))
        elif isinstance(m, SinusoidSpec):
            phase = np.zeros_like(c) if m.phase is None else np.asarray(m.phase, float)
            models.append(
                Sinusoid(c, np.asarray(m.amplitude, float), np.asarray(m.period, float), phase)
            )
        elif isinstance(m, WaypointsSpec):
            models.append(Waypoints(c, np.asarray(m.points, float), m.speed, m.loop))
        elif isinstance(m, RandomWalkSpec):
            seed = s.simulation.seed + 7919 * (i + 1) if m.seed is None else m.seed
            models.append(
                RandomWalk(c, m.speed, m.turn, seed, s.simulation.dt, s.simulation.steps, hi, lo)
            )
        else:
            models.append(Static(c))
    if s.avoidance.enabled and any(isinstance(m, RandomWalk) for m in models):
        chosen = range(len(s.obstacles)) if which is None else which
        keep = np.array([s.obstacles[i].extent + s.obstacles[i].margin for i in chosen])
        # random walks give way to the other obstacles: no gap narrower than an agent's step
        # (the premise :func:`_check_pincers` checks)
        return ObstacleMotion(
            random_walks_apart(models, keep, agent_step(s) * PAIR_INFLATE), domain.ndim
        )
    return ObstacleMotion(tuple(models), domain.ndim)


def resolve_events(
    s: Scenario,
    domain: Domain,
    obstacles: ObstacleSet,
    motion: ObstacleMotion,
    n0: int,
    world: World | None = None,
    origin: FloatArray | None = None,
) -> list[AgentEvent]:
    """The scenario's agent events as the engine needs them.

    Parameters
    ----------
    s
        The scenario.
    domain
        The domain.
    obstacles, motion
        The obstacles and their motion (joins must start outside the keep-out balls at their
        time).
    n0
        Agents at the start; joining agents get the ids ``n0, n0 + 1, ...``.
    world
        Shaped obstacles and the map (joins start outside their margins too).
    origin
        A map's origin: messages quote positions in the map's frame, as the file does.

    Returns
    -------
    list of AgentEvent
        Sorted by time, with join positions drawn (seeded) in free space where not given.

    Raises
    ------
    ScenarioError
        If a given join position is inside an obstacle's margin at its time.
    """
    out: list[AgentEvent] = []
    next_id = n0
    rng = np.random.default_rng(s.simulation.seed + 104729)
    for e in sorted(s.events, key=lambda ev: ev.time):
        step = int(round(e.time / s.simulation.dt))
        if e.kind == "fail":
            assert e.agent is not None
            out.append(AgentEvent(step, "fail", e.agent))
            continue
        now = obstacles.moved_to(motion.centers(step * s.simulation.dt))
        offsets = None if world is None else world.offsets(step * s.simulation.dt)
        shapes = None if world is None else world.shapes
        if e.position is None:
            pos = random_free_positions(
                1, domain, now, rng, clearance=0.0, shapes=shapes, offsets=offsets
            )[0]
        else:
            pos = np.asarray(e.position, dtype=float)
            d = np.linalg.norm(now.centers - pos, axis=1) if len(now) else np.zeros(0)
            in_shape = shapes is not None and bool(
                np.any(shapes.distance_normal(pos[None], offsets)[0] < shapes.margins)
            )
            if np.any(d < now.keepout) or in_shape:
                at = pos if origin is None else pos + origin
                shown = [float(f"{v:.10g}") for v in at.tolist()]
                raise ScenarioError(
                    f"{s.name}: the agent joining at t = {e.time:g} at {shown} would start "
                    "inside an obstacle's margin at that time"
                )
        out.append(AgentEvent(step, "join", next_id, pos))
        next_id += 1
    return out


def build_density(spec: Any, domain: Domain) -> Density:
    """The :class:`~ergocover.core.densities.Density` of a density spec.

    Parameters
    ----------
    spec
        A density model of :mod:`ergocover.io.schema` (``UniformSpec``, ``BoxesSpec``, ...).
    domain
        The domain (image and array files are stretched over it).

    Returns
    -------
    Density
        The density, composed as the spec is.

    Raises
    ------
    ScenarioError
        If the spec is of no known kind.
    """
    if isinstance(spec, UniformSpec):
        return Uniform()
    if isinstance(spec, BoxesSpec):
        return Boxes(
            tuple(tuple(b.lower) for b in spec.boxes),
            tuple(tuple(b.upper) for b in spec.boxes),
            spec.weight,
        )
    if isinstance(spec, GaussianMixtureSpec):
        return GaussianMixture(
            np.array([c.mean for c in spec.components]),
            np.array([c.cov for c in spec.components]),
            np.array([c.weight for c in spec.components]),
        )
    if isinstance(spec, ImageSpec):
        return GridDensity(read_density_file(spec.path, domain.ndim, spec.invert), domain)
    if isinstance(spec, ProductSpec):
        return Product(tuple(build_density(f, domain) for f in spec.factors))
    if isinstance(spec, SumSpec):
        weights = tuple(spec.weights) if spec.weights else ()
        if weights and len(weights) != len(spec.terms):
            raise DensityError(f"sum density: {len(weights)} weights for {len(spec.terms)} terms")
        return Sum(tuple(build_density(t, domain) for t in spec.terms), weights)
    raise ScenarioError(f"unknown density spec {spec!r}")


def random_free_positions(
    count: int,
    domain: Domain,
    obstacles: ObstacleSet,
    rng: np.random.Generator,
    clearance: float = 0.0,
    shapes: ShapeSet | None = None,
    offsets: FloatArray | None = None,
    spacing: float = 0.0,
) -> FloatArray:
    """Uniform random points in the box, outside every keep-out radius and shape margin.

    With ``spacing > 0`` the points are also pairwise at least ``spacing`` apart (the agents'
    keep-out distance): candidates too close to an accepted point, or to an earlier candidate
    of the same draw, are dropped (k-d trees, linear memory).

    Parameters
    ----------
    count
        How many points.
    domain
        The box.
    obstacles
        Obstacles to stay out of.
    rng
        The random generator (seeded by the caller).
    clearance
        Extra distance beyond each keep-out radius (and beyond each shape's margin).
    shapes, offsets
        Shaped obstacles (and the map) to stay out of, and their translations.
    spacing
        Least distance between two points (0: none).

    Returns
    -------
    FloatArray
        Shape ``(count, n)``.

    Raises
    ------
    ScenarioError
        If not enough free points turn up after many tries (the obstacles cover almost all,
        or ``count`` points ``spacing`` apart do not fit).
    """
    out = np.empty((count, domain.ndim))
    filled = 0
    idle = tries = 0
    drawn = free = 0  # candidates drawn, and those outside every obstacle
    while tries < _RANDOM_TRIES:
        tries += 1
        cand = rng.uniform(0.0, 1.0, size=(max(count, 16), domain.ndim)) * domain.upper
        drawn += cand.shape[0]
        if len(obstacles):
            d = np.linalg.norm(cand[:, None] - obstacles.centers[None], axis=-1)
            ok = np.all(d >= obstacles.keepout[None] + clearance, axis=1)
            cand = cand[ok]
        if shapes is not None and len(shapes) and cand.shape[0]:
            ds, _ = shapes.distance_normal(cand, offsets)
            cand = cand[np.all(ds >= shapes.margins[None] + clearance, axis=1)]
        free += cand.shape[0]
        if spacing > 0.0 and cand.shape[0]:
            cand = _spaced(cand, out[:filled], spacing)
            idle = 0 if cand.shape[0] else idle + 1
            if idle == 100:  # the space is (nearly) jammed: more draws would not help
                break
        take = min(count - filled, cand.shape[0])
        out[filled : filled + take] = cand[:take]
        filled += take
        if filled == count:
            return out
    raise ScenarioError(_no_room(count, filled, tries, free / max(drawn, 1), spacing, domain.ndim))


def _no_room(count: int, filled: int, tries: int, share: float, spacing: float, n: int) -> str:
    """Why ``count`` random starts did not fit: the obstacles, or the agents' keep-out."""
    apart = f" at least {spacing:g} apart" if spacing else ""
    text = (
        f"could not find free space for {count} random agent starts{apart} after {tries} "
        f"tries ({filled} placed)"
    )
    if share < 0.05 or filled == 0 or not spacing:
        covered = 100.0 if share == 0 else min(100 * (1 - share), 99.9)  # not "100" when some fit
        return (
            f"{text}; the obstacles (with their margins) cover {covered:.3g} % of the domain: "
            "make them smaller or fewer"
        )
    # starts placed at random jam at a density set by the keep-out: scale it to fit them all
    fits = 0.9 * spacing * (filled / count) ** (1.0 / n)
    return (
        f"{text}; the agents' keep-out distance "
        f"(avoidance.agent_radius + avoidance.agent_margin = {spacing:g}) leaves room for "
        f"about {filled}: make it smaller (about {fits:.2g} or less for {count} agents) or "
        "use fewer agents"
    )


def _spaced(cand: FloatArray, accepted: FloatArray, spacing: float) -> FloatArray:
    """The candidates at least ``spacing`` from ``accepted`` and from earlier candidates."""
    from scipy.spatial import cKDTree

    if accepted.shape[0]:
        d, _ = cKDTree(accepted).query(cand, k=1)
        cand = cand[d >= spacing]
    if cand.shape[0] > 1:
        # of each close pair drop the later candidate (the kept ones are pairwise apart)
        pairs = cKDTree(cand).query_pairs(spacing, output_type="ndarray")
        if pairs.size:
            close = np.linalg.norm(cand[pairs[:, 0]] - cand[pairs[:, 1]], axis=1) < spacing
            keep = np.ones(cand.shape[0], dtype=bool)
            keep[pairs[close].max(axis=1)] = False
            cand = cand[keep]
    return cand


#: Most time samples of the obstacles' motion looked at by :func:`_check_pincers`.
PINCER_SAMPLES = 20_000


def _check_pincers(
    s: Scenario, obstacles: ObstacleSet, motion: ObstacleMotion, circles: list[int]
) -> None:
    """Two obstacles, one of them moving, must keep their keep-out balls an agent's step apart.

    An agent in the gap between two keep-out balls that close on each other can be squeezed:
    no bounded step keeps it out of both (hypothesis found one between two obstacles moving
    at 0.8 ``u_max`` that met after one of them was reflected at a wall). The premise of the
    moving-obstacle filters is therefore that such a gap never narrows below the distance an
    agent covers in a step, ``u_max dt`` (the speed cap for second-order agents), as
    one obstacle is never let pin an agent against a wall (:mod:`ergocover.io.checks`).
    Static pairs may overlap: the static filter is exact. The motion is sampled at most
    :data:`PINCER_SAMPLES` times; between samples the gap can shrink by at most the pair's
    speed times half the spacing, which is added to the requirement (no slack when every step
    is sampled: the engine and its checks see the obstacles at the steps only).
    """
    if not s.avoidance.enabled or not len(obstacles):
        return
    moves = np.array([m.moves for m in motion.models], dtype=bool)
    if not moves.any() or len(obstacles) < 2:
        return
    dt = s.simulation.dt
    need = agent_step(s)
    i, j = np.triu_indices(len(obstacles), 1)
    pair = moves[i] | moves[j]
    i, j = i[pair], j[pair]
    stride = max(1, -(-s.simulation.steps // PINCER_SAMPLES))
    times = np.arange(0, s.simulation.steps + stride, stride)[: PINCER_SAMPLES + 1] * dt
    times[-1] = min(times[-1], s.simulation.steps * dt)
    c = np.stack([motion.centers(float(t)) for t in times])  # (K, M, n)
    keep = obstacles.keepout
    vmax = np.array([m.max_speed for m in motion.models])
    gap = np.linalg.norm(c[:, i] - c[:, j], axis=-1) - (keep[i] + keep[j])  # (K, P)
    # the engine (and its safety checks) sees the obstacles only at the steps
    slack = 0.0 if stride == 1 else stride * dt / 2
    short = gap - (vmax[i] + vmax[j]) * slack < need
    if not short.any():
        return
    k, p = np.argwhere(short)[0]
    a, b = circles[int(i[p])], circles[int(j[p])]
    raise ScenarioError(
        f"{s.name}: obstacles[{a}] and obstacles[{b}] (at least one moving) bring their keep-out "
        f"balls (radius + margin) within {max(float(gap[k, p]), 0.0):.4g} of each other at "
        f"t = {times[k]:.4g}, less than an agent's step ({need:.4g}): an agent between them "
        "could be squeezed with no safe step; move them apart, shrink them or their margins, "
        "or change their motion"
    )


def _check_free_space(
    s: Scenario,
    domain: Domain,
    obstacles: ObstacleSet,
    res: tuple[int, ...],
    shapes: ShapeSet | None = None,
) -> None:
    """The free space must hold at least one cell of the density grid."""
    if not len(obstacles) and (shapes is None or not len(shapes)):
        return
    axes = domain.cell_centres(res)
    mesh = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    free = np.ones(mesh.shape[0], dtype=bool)
    for c, r in zip(obstacles.centers, obstacles.keepout):
        free &= np.einsum("pi,pi->p", mesh - c, mesh - c) >= r * r
    if shapes is not None:
        for it in shapes.items:
            free &= it.shape.distance(mesh) >= it.margin
    if not np.any(free):
        raise ScenarioError(
            f"{s.name}: the free space (outside every obstacle and its margin) is empty or "
            f"smaller than one cell of the {s.target.resolution}-per-axis grid; shrink the "
            "obstacles or refine target.resolution"
        )


@dataclass(frozen=True)
class World:
    """The shaped obstacles of a built scenario and how they move.

    Parameters
    ----------
    shapes
        Every non-circular obstacle, then the map (internal frame).
    motion
        One motion model per shape (the map is static).
    references
        ``(S, n)`` reference centres: a shape's translation at ``t`` is
        ``motion.centers(t) - references``.
    index
        Per shape, its index in ``scenario.obstacles`` (``-1`` for the map).
    """

    shapes: ShapeSet
    motion: ObstacleMotion
    references: FloatArray
    index: list[int]

    def offsets(self, t: float) -> FloatArray | None:
        """Translations of the shapes at time ``t``.

        Parameters
        ----------
        t
            The time.

        Returns
        -------
        numpy.ndarray or None
            ``(S, n)``, or ``None`` when nothing moves.
        """
        if not self.motion.moving:
            return None
        return np.asarray(self.motion.centers(t) - self.references)


def build_world(s: Scenario, domain: Domain) -> World:
    """The :class:`World` of a scenario.

    Parameters
    ----------
    s
        The scenario, in the simulation's frame (:func:`~ergocover.io.world.internal_scenario`).
    domain
        Its domain.

    Returns
    -------
    World
        The shapes (every non-circular obstacle, then the map), their motions and references.
    """
    shapes, index = build_shapes(s)
    which = [i for i in index if i >= 0]
    models = list(build_motion(s, domain, which).models)
    refs = [np.asarray(s.obstacles[i].ref_center, dtype=float) for i in which]
    if s.map is not None:
        centre = shapes.items[-1].shape.center
        models.append(Static(centre))
        refs.append(np.asarray(centre, dtype=float))
    references = np.array(refs, dtype=float).reshape(-1, domain.ndim)
    return World(shapes, ObstacleMotion(tuple(models), domain.ndim), references, index)


def sim_config(s: Scenario, initial_positions: FloatArray) -> SimConfig:
    """The engine's frozen settings of a scenario (the resolved scenario YAML included).

    Parameters
    ----------
    s
        A validated scenario (in its own frame: a map's frame if it has a map).
    initial_positions
        The agents' starts as built (random starts drawn), in the simulation's frame; written
        into the stored YAML (in the scenario's frame) so that re-running it is exact.

    Returns
    -------
    SimConfig
        The settings the engine needs, nothing of the scenario beyond them.
    """
    sim = s.simulation
    return SimConfig(
        dt=sim.dt,
        steps=sim.steps,
        record_every=sim.record_interval,
        stuck_window=max(1, int(round(sim.stuck_window / sim.dt))),
        stuck_radius=sim.stuck_radius,
        escape=s.avoidance.enabled and s.avoidance.escape,
        remask_every=s.target.remask_every if masks_moving_obstacles(s) else None,
        remask_resolution=s.target.resolution,
        name=s.name,
        scenario_yaml=dump_scenario(resolved_scenario(s, initial_positions + frame_origin(s))),
        # the engine checks and reports the distance whenever agents avoid each other, also
        # without the safety filter (then nothing guarantees it: the count shows it)
        agent_keepout=s.avoidance.checked_keepout,
        planned_duration=sim.duration,
    )


def seed_matters(s: Scenario) -> bool:
    """Whether ``simulation.seed`` changes anything in a run of ``s``.

    It seeds the random agent starts (no ``agents.positions``), the random-walk obstacles
    without a seed of their own, the places of joining agents without a ``position``, and the
    random-walk method. A scenario without any of these runs the same whatever the seed.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    bool
        ``False`` when every seed gives the same run.
    """
    if s.agents.positions is None or s.method == "random-walk":
        return True
    if any(isinstance(o.motion, RandomWalkSpec) and o.motion.seed is None for o in s.obstacles):
        return True
    return any(e.kind == "join" and e.position is None for e in s.events)


def has_shapes(s: Scenario) -> bool:
    """Whether the scenario has a map or an obstacle other than a circle or sphere.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    bool
        ``True`` when only the numpy step kernel can drive it.
    """
    return s.map is not None or any(o.shape not in ("circle", "sphere") for o in s.obstacles)


def resolved_scenario(s: Scenario, initial_positions: FloatArray) -> Scenario:
    """The scenario with its random starts written out, so re-running it is exact.

    Parameters
    ----------
    s
        The scenario.
    initial_positions
        The starts actually used, ``(N, n)``.

    Returns
    -------
    Scenario
        A copy with ``agents.positions`` and ``agents.count`` set, and ``record_every`` and
        ``engine`` resolved (``auto`` depends on the duration and on numba).
    """
    agents = s.agents.model_copy(
        update={
            "positions": initial_positions.tolist(),
            "count": int(initial_positions.shape[0]),
        }
    )
    sim = s.simulation.model_copy(
        update={
            "record_every": s.simulation.record_interval,
            "engine": resolve_engine(s.simulation.engine, shaped=has_shapes(s))[0],
        }
    )
    return s.model_copy(update={"agents": agents, "simulation": sim})


def _basis(
    s: Scenario,
    domain: Domain,
    obstacles: ObstacleSet,
    moving: NDArray[np.bool_],
    world: World,
    shape_moving: NDArray[np.bool_],
    x0: FloatArray,
) -> SpectralBasis:
    """The scenario's basis: the box's cosines, or the free space's eigenfunctions (of the
    free cells outside the static obstacles, reachable from the starts; cached on disk)."""
    if s.basis.kind == "cosine":
        return FourierBasis(domain, s.basis.modes)
    keep = ~moving
    static = ObstacleSet(
        obstacles.centers[keep],
        obstacles.radii[keep],
        obstacles.margins[keep],
        obstacles.bands[keep],
        domain.ndim,
    )
    shapes = world.shapes.select(~shape_moving) if len(world.shapes) else None
    cell = s.basis.cell_size(s.domain.lengths)
    try:
        free = free_cells(domain, cell, static, shapes)
        return free_space_basis(domain, free, s.basis.modes, x0)
    except ValueError as err:
        raise ScenarioError(f"{s.name}: basis: {err}") from None


def build_problem(s: Scenario) -> ScenarioProblem:
    """Build the basis, the target coefficients, the obstacles, the controller and dynamics.

    Parameters
    ----------
    s
        A validated scenario.

    Returns
    -------
    ScenarioProblem
        Ready for :class:`~ergocover.sim.engine.Simulation`.
    """
    user = s
    s = internal_scenario(user)  # a map's scenario runs in the domain's own frame
    domain = Domain(tuple(s.domain.lengths))
    circles = [i for i, o in enumerate(s.obstacles) if o.is_circle]
    obstacles = ObstacleSet.from_obstacles(
        [
            CircularObstacle(tuple(initial_center(o)), float(o.extent), o.margin, o.band)
            for o in (s.obstacles[i] for i in circles)
        ],
        domain.ndim,
    )
    motion = build_motion(s, domain, circles)
    world = build_world(s, domain)
    try:
        base_density = build_density(s.target.density, domain)
    except DensityError as err:
        raise DensityError(f"{s.name}: target.density: {err}") from None
    moving = np.array([m.moves for m in motion.models], dtype=bool)
    if s.target.mask_obstacles and np.any(~moving):
        base_density = masked_density(
            base_density, obstacles.centers[~moving], obstacles.radii[~moving]
        )
    shape_moving = np.array([m.moves for m in world.motion.models], dtype=bool)
    if s.target.mask_obstacles and np.any(~shape_moving):
        # shapes (and the map's blocked cells) rasterised onto the mu_k grid, eq. 33
        base_density = masked_by_shapes(base_density, world.shapes.select(~shape_moving))
    density = base_density
    if masks_moving_obstacles(s) and np.any(moving):
        density = masked_density(base_density, obstacles.centers[moving], obstacles.radii[moving])
    res = (s.target.resolution,) * domain.ndim
    _check_free_space(s, domain, obstacles, res, world.shapes)
    if s.agents.positions is not None:
        x0 = np.asarray(s.agents.positions, dtype=float)
    else:
        rng = np.random.default_rng(s.simulation.seed)
        try:
            x0 = random_free_positions(
                s.agents.n_agents,
                domain,
                obstacles,
                rng,
                shapes=world.shapes,
                offsets=world.offsets(0),
                spacing=s.avoidance.team_keepout,
            )
        except ScenarioError as err:
            raise ScenarioError(f"{s.name}: agents.count: {err}") from None
    basis = _basis(s, domain, obstacles, moving, world, shape_moving, x0)
    _check_pincers(s, obstacles, motion, circles)
    grid = sample_grid(density, domain, res)
    if not np.any(grid > 0):
        raise DensityError(
            f"{s.name}: the target density is zero everywhere on the free space "
            f"(sampled on a {s.target.resolution}-per-axis grid); give it positive weight "
            "outside the obstacles"
        )
    try:
        mu = mu_coefficients(density, basis, res)
    except DensityError as err:
        raise DensityError(f"{s.name}: target.density: {err}") from None
    avoidance = None
    if s.avoidance.enabled:
        avoidance = s.avoidance.options()
    v0 = None
    controller: FirstOrderController | SecondOrderController
    dynamics: SingleIntegrator | DoubleIntegrator
    kernel, notice = resolve_engine(
        s.simulation.engine, shaped=len(world.shapes) > 0 or s.basis.kind == "free-space"
    )
    if s.agents.dynamics == "second-order":
        ag = s.agents
        controller = SecondOrderController(
            basis,
            mu,
            f_max=ag.f_max,
            damping=ag.damping,
            gain=ag.gain,
            dt=s.simulation.dt,
            obstacles=obstacles,
            v_max=ag.v_max,
            epsilon=ag.epsilon,
            avoidance=s.avoidance.enabled,
            agent_keepout=s.avoidance.team_keepout,
            agent_band=s.avoidance.agent_band,
            shapes=world.shapes if len(world.shapes) else None,
            kernel=kernel,
            # the braking filter grows the keep-out balls at the motion's speed bounds
            obstacle_max_speeds=motion.max_speeds if motion.moving else None,
        )
        dynamics = DoubleIntegrator()
        v0 = np.zeros_like(x0) if ag.velocities is None else np.asarray(ag.velocities, np.float64)
        _check_initial_braking(s, controller, x0, v0, obstacles, domain)
    else:
        controller = FirstOrderController(
            basis,
            mu,
            s.agents.u_max,
            s.simulation.dt,
            obstacles,
            avoidance,
            kernel=kernel,
            shapes=world.shapes if len(world.shapes) else None,
        )
        dynamics = SingleIntegrator()
    check_pair(controller, dynamics)
    events = resolve_events(s, domain, obstacles, motion, x0.shape[0], world, frame_origin(user))
    problem = ScenarioProblem(
        sim_config(user, x0),
        domain,
        basis,
        density,
        grid,
        mu,
        obstacles,
        controller,
        dynamics,
        x0,
        v0,
        motion=motion,
        base_density=base_density,
        events=events,
        shapes=world.shapes if len(world.shapes) else None,
        shape_motion=world.motion if len(world.shapes) else None,
        shape_references=world.references if len(world.shapes) else None,
        origin=frame_origin(user) if user.map is not None else None,
        scenario=user,
        engine_notice=notice,
    )
    if s.method != "ergodic" or s.method_options:
        problem = _with_method(s, problem)
    return problem


def _with_method(s: Scenario, problem: ScenarioProblem) -> ScenarioProblem:
    """The problem driven by the scenario's peer method (see :mod:`ergocover.io.methods`)."""
    from ergocover.io.methods import with_method

    try:
        out = with_method(problem, s.method, s.method_options, s.sensor.radius, s.simulation.seed)
    except ConfigurationError as err:
        raise ScenarioError(f"{s.name}: {err}") from None
    assert isinstance(out, ScenarioProblem)
    return out


def _check_initial_braking(
    s: Scenario,
    controller: SecondOrderController,
    x0: FloatArray,
    v0: FloatArray,
    obstacles: ObstacleSet,
    domain: Domain,
) -> None:
    """Initial velocities must satisfy the braking invariant (always true at rest)."""
    speed = np.linalg.norm(v0, axis=1)
    cap = float(controller.scaling.v_max)
    bad = np.flatnonzero(speed > cap)
    if bad.size:
        raise ScenarioError(
            f"{s.name}: agents.velocities{bad.tolist()} exceed the speed cap v_max = {cap:.4g}"
        )
    centers = obstacles.centers if s.avoidance.enabled else obstacles.centers[:0]
    keep = obstacles.keepout if s.avoidance.enabled else obstacles.keepout[:0]
    # the braking segment starts at the position one step ahead
    ok = segment_safe(
        x0 + v0 * s.simulation.dt, v0, controller.f_max, s.simulation.dt, domain, centers, keep
    )
    ok &= segment_safe(
        x0, np.zeros_like(x0), controller.f_max, s.simulation.dt, domain, centers, keep
    )
    if controller.shapes is not None and s.avoidance.enabled:
        dist = braking_distance(speed, controller.f_max, s.simulation.dt)
        ok &= braking_clear(x0 + v0 * s.simulation.dt, v0, dist, controller.shapes)
        ok &= braking_clear(x0, v0 * 0.0, dist * 0.0, controller.shapes)
    bad = np.flatnonzero(~ok)
    if bad.size:
        raise ScenarioError(
            f"{s.name}: agents {bad.tolist()} cannot brake before an obstacle or a wall from "
            "their initial velocities; start them slower or further away"
        )
    keepout = controller.agent_keepout
    if keepout > 0 and x0.shape[0] > 1 and np.any(v0 != 0.0):
        _check_initial_pairs(s, controller.f_max, x0, v0, keepout)


def _check_initial_pairs(
    s: Scenario, f_max: float, x0: FloatArray, v0: FloatArray, keepout: float
) -> None:
    """The pairwise braking invariant at the start: braking both agents of every pair from
    their initial velocities keeps them ``keepout`` apart (the premise of the pair filter)."""
    from ergocover.control.safety.team import braking_path, segment_distance

    dt = s.simulation.dt
    n = x0.shape[1]
    steps = int(np.floor(float(np.linalg.norm(v0, axis=1).max()) / (f_max * dt))) + 2
    path = braking_path(x0, v0, f_max, dt, steps)
    a, b = np.triu_indices(x0.shape[0], k=1)
    rel = path[:, a] - path[:, b]
    start, seg = rel[:-1].reshape(-1, n), (rel[1:] - rel[:-1]).reshape(-1, n)
    gap = segment_distance(start, seg).reshape(steps, -1).min(axis=0)
    close = np.flatnonzero(gap < keepout)
    if close.size:
        i, j = int(a[close[0]]), int(b[close[0]])
        raise ScenarioError(
            f"{s.name}: agents {i} and {j} cannot both brake before coming closer than their "
            f"keep-out distance {keepout:g} from their initial velocities (braking paths "
            f"{gap[close[0]]:.4g} apart); start them slower or further apart"
        )
