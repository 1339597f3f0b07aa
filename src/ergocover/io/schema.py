"""The scenario schema: pydantic models of a scenario file and every section in it.

A :class:`Scenario` describes one experiment completely: the domain, the Fourier basis, the
target density, the agents and their dynamics, the obstacles, the avoidance options and the time
stepping. The models check what one field (or one section) can check on its own; checks across
sections live in :mod:`ergocover.io.checks`, the messages in :mod:`ergocover.io.messages` and
reading files in :mod:`ergocover.io.loading`.

Every model forbids unknown keys, NaN and infinities, and is frozen. Numbers never accept
``true``/``false`` (pydantic would read them as 1 and 0, so ``count: true`` would run one agent).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator

from ergocover.control.avoidance import AvoidanceOptions
from ergocover.sim.records import auto_record_every

#: Above this many Euler steps a run needs ``simulation.force: true``.
MAX_STEPS = 20_000_000
#: Accepted range of the domain's side lengths. phi scales as ``1 / volume`` and the solver's
#: absolute tolerances (``1e-12`` in the braking check) and default sizes (margins, bands, agent
#: radii, ``stuck_radius``) are in domain units, sized for sides near 1: outside this range they
#: are either lost in rounding or larger than the domain.
MIN_SIDE, MAX_SIDE = 1e-3, 1e3


def _not_bool(value: Any) -> Any:
    """Refuse ``true``/``false`` where a number is meant (pydantic reads them as 1 and 0)."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError("Input should be a number, not true/false")
    return value


#: An integer that is not a boolean.
Int = Annotated[int, BeforeValidator(_not_bool)]


def _record_every(value: Any) -> Any:
    """``record_every``: an integer >= 1 or ``"auto"`` (one message, not one per union member)."""
    _not_bool(value)
    if value == "auto" or (isinstance(value, (int, np.integer)) and value >= 1):
        return value
    raise ValueError("Input should be an integer >= 1 or 'auto'")


#: Steps between records, or ``"auto"``.
RecordEvery = Annotated[int | Literal["auto"], BeforeValidator(_record_every)]
#: A float that is not a boolean.
Float = Annotated[float, BeforeValidator(_not_bool)]


def _only_bool(value: Any) -> Any:
    """Only ``true``/``false`` where a switch is meant (pydantic reads ``"yes"``, ``"off"`` and
    ``1`` as booleans)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    hint = " (without quotes)" if isinstance(value, str) else ""
    raise ValueError(f"Input should be true or false{hint}")


#: A boolean given as a boolean.
Bool = Annotated[bool, BeforeValidator(_only_bool)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


# ---------------------------------------------------------------------------- densities
class UniformSpec(_Model):
    """The uniform density.

    Parameters
    ----------
    kind
        ``"uniform"``.
    """

    kind: Literal["uniform"] = "uniform"


class BoxSpec(_Model):
    """One axis-aligned box ``lower <= x <= upper``.

    Parameters
    ----------
    lower, upper
        Opposite corners, one coordinate per axis, ``lower < upper`` on every axis.
    """

    lower: list[Float]
    upper: list[Float]

    @model_validator(mode="after")
    def _ordered(self) -> BoxSpec:
        if len(self.lower) != len(self.upper):
            raise ValueError("lower and upper must have the same length")
        if any(a >= b for a, b in zip(self.lower, self.upper)):
            raise ValueError(f"need lower < upper on every axis, got {self.lower} and {self.upper}")
        return self


class BoxesSpec(_Model):
    """Boxes of relative ``weight`` (1 elsewhere); ``weight: 0`` as in figure 9.

    Parameters
    ----------
    kind
        ``"boxes"``.
    boxes
        At least one box.
    weight
        Density inside the boxes relative to 1 outside, ``>= 0``.
    """

    kind: Literal["boxes"]
    boxes: list[BoxSpec] = Field(min_length=1)
    weight: Float = Field(0.0, ge=0.0)


class GaussianSpec(_Model):
    """One component of a Gaussian mixture.

    Parameters
    ----------
    mean
        The mean, one coordinate per axis of the domain.
    cov
        The covariance matrix, ``n x n``, symmetric positive definite.
    weight
        Relative weight of the component, ``>= 0``.
    """

    mean: list[Float]
    cov: list[list[Float]]
    weight: Float = Field(1.0, ge=0.0)


class GaussianMixtureSpec(_Model):
    """A Gaussian mixture.

    Parameters
    ----------
    kind
        ``"gaussian_mixture"``.
    components
        At least one :class:`GaussianSpec`.
    """

    kind: Literal["gaussian_mixture"]
    components: list[GaussianSpec] = Field(min_length=1)


class ImageSpec(_Model):
    """A density read from a ``.npy`` array or an image (``.png``) stretched over the domain.

    ``.npy`` arrays are indexed ``[ix, iy(, iz)]`` and taken as they are; ``invert: true`` uses
    ``max - value``. Images are read as displayed: the top row is ``y = L2``; the grey level in
    [0, 1] is the density (``invert: true`` uses ``1 - grey``, dark = high). See
    :func:`ergocover.io.density_files.read_density_file`.

    Parameters
    ----------
    kind
        ``"image"``.
    path
        The file; a relative path is relative to the scenario file's folder.
    invert
        Dark (or low) values are high density.
    """

    kind: Literal["image"]
    path: str
    invert: Bool = False


class ProductSpec(_Model):
    """Pointwise product of densities.

    Parameters
    ----------
    kind
        ``"product"``.
    factors
        At least one density.
    """

    kind: Literal["product"]
    factors: list[DensitySpec] = Field(min_length=1)


class SumSpec(_Model):
    """Weighted sum of densities.

    Parameters
    ----------
    kind
        ``"sum"``.
    terms
        At least one density.
    weights
        One weight per term (default: all 1).
    """

    kind: Literal["sum"]
    terms: list[DensitySpec] = Field(min_length=1)
    weights: list[Float] | None = None


DensitySpec = Annotated[
    UniformSpec | BoxesSpec | GaussianMixtureSpec | ImageSpec | ProductSpec | SumSpec,
    Field(discriminator="kind"),
]
ProductSpec.model_rebuild()
SumSpec.model_rebuild()


class TargetSpec(_Model):
    """The target distribution and how ``mu_k`` is computed (eq. 5, 33).

    Parameters
    ----------
    density
        The target density (default uniform).
    mask_obstacles
        Zero the density inside obstacles (eq. 33).
    resolution
        Grid cells per axis of the DCT that computes ``mu_k``.
    moving_mask
        How moving obstacles are masked: ``"static"`` or ``"masked"``.
    remask_every
        Steps between re-maskings in ``"masked"`` mode.
    """

    density: DensitySpec = Field(default_factory=UniformSpec)
    mask_obstacles: Bool = Field(True, description="zero the density inside obstacles (eq. 33)")
    resolution: Int = Field(200, ge=2, le=4096, description="grid cells per axis for the DCT")
    moving_mask: Literal["static", "masked"] = Field(
        "static",
        description="moving obstacles: 'static' never masks them (the authors' choice); "
        "'masked' re-masks the density at their current positions every remask_every steps",
    )
    remask_every: Int = Field(50, ge=1)


# ---------------------------------------------------------------------------- the rest
class DomainSpec(_Model):
    """The box ``[0, L1] x ... x [0, Ln]``.

    Parameters
    ----------
    lengths
        Two or three side lengths, each in ``[MIN_SIDE, MAX_SIDE]``.
    """

    lengths: list[Float] = Field(default_factory=lambda: [1.0, 1.0])

    @model_validator(mode="after")
    def _check(self) -> DomainSpec:
        if len(self.lengths) not in (2, 3):
            raise ValueError(f"the domain must be 2-D or 3-D, got {len(self.lengths)} lengths")
        if any(v <= 0 for v in self.lengths):
            raise ValueError(f"side lengths must be > 0, got {self.lengths}")
        if any(not MIN_SIDE <= v <= MAX_SIDE for v in self.lengths):
            phi = float(np.prod(self.lengths)) ** -1.0
            raise ValueError(
                f"side lengths must lie between {MIN_SIDE:g} and {MAX_SIDE:g}, got "
                f"{self.lengths}: phi scales as 1/volume (here ~{phi:.0e}) and the margins, "
                "bands, agent radii and numerical tolerances are in domain units; rescale the "
                "scenario to units in which the sides are near 1 (e.g. km instead of m)"
            )
        return self


class BasisSpec(_Model):
    """The spectral basis: the box's cosines (eq. 3-5) or the free space's eigenfunctions.

    Parameters
    ----------
    kind
        ``"cosine"``, the paper's basis on the bounding box, or ``"free-space"``, the Neumann
        eigenfunctions of the Laplacian on the free space
        (:class:`~ergocover.core.free_space.FreeSpaceBasis`), whose gradient never points
        through a wall (floor plans, non-convex obstacles).
    modes
        Cosine: wave numbers per axis, ``k_i = 0 .. modes - 1`` (default 50). Free space: the
        number of eigenfunctions (default 200).
    cell
        Free space: the grid's cell size in the domain's units (default: the longest side
        over 150 in 2-D, over 40 in 3-D). Cosine: not used.
    """

    kind: Literal["cosine", "free-space"] = Field(
        "cosine", description="cosine (the box) or free-space (Neumann eigenfunctions)"
    )
    modes: Int = Field(
        50, ge=2, le=4096, description="cosine: per axis (<= 512); free-space: in all"
    )
    cell: Float | None = Field(None, gt=0, description="free-space: the grid's cell size")

    @model_validator(mode="before")
    @classmethod
    def _default_modes(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("kind") == "free-space" and "modes" not in data:
            return {**data, "modes": 200}
        return data

    @model_validator(mode="after")
    def _check_kind(self) -> BasisSpec:
        if self.kind == "cosine" and self.modes > 512:
            raise ValueError(f"modes per axis of the cosine basis must be <= 512, got {self.modes}")
        if self.kind == "cosine" and self.cell is not None:
            raise ValueError(
                "basis.cell is the free-space basis's grid, but kind is cosine; remove it or "
                "set kind: free-space"
            )
        return self

    def cell_size(self, lengths: Sequence[float]) -> float:
        """The free-space grid's cell size for a box of sides ``lengths``.

        Parameters
        ----------
        lengths
            The domain's sides.

        Returns
        -------
        float
            ``cell``, or its default.
        """
        if self.cell is not None:
            return float(self.cell)
        return float(max(lengths)) / (150.0 if len(lengths) == 2 else 40.0)


class StaticMotionSpec(_Model):
    """The obstacle does not move.

    Parameters
    ----------
    kind
        ``"static"``.
    """

    kind: Literal["static"] = "static"


class ConstantVelocitySpec(_Model):
    """Constant velocity, reflected at the walls.

    Parameters
    ----------
    kind
        ``"constant_velocity"``.
    velocity
        The velocity, one component per axis.
    """

    kind: Literal["constant_velocity"]
    velocity: list[Float]


class SinusoidSpec(_Model):
    """``c_i(t) = center_i + amplitude_i sin(2 pi t / period_i + phase_i)`` per axis.

    Parameters
    ----------
    kind
        ``"sinusoid"``.
    amplitude
        Per-axis amplitude, ``>= 0``.
    period
        Per-axis period, ``> 0``.
    phase
        Per-axis phase in radians (default 0).
    """

    kind: Literal["sinusoid"]
    amplitude: list[Float]
    period: list[Float]
    phase: list[Float] | None = None

    @model_validator(mode="after")
    def _check(self) -> SinusoidSpec:
        if any(p <= 0 for p in self.period):
            raise ValueError(f"periods must be > 0, got {self.period}")
        if any(a < 0 for a in self.amplitude):
            raise ValueError(f"amplitudes must be >= 0, got {self.amplitude}")
        return self


class WaypointsSpec(_Model):
    """Constant-speed travel from the centre through ``points`` (looping by default).

    Parameters
    ----------
    kind
        ``"waypoints"``.
    points
        At least one waypoint.
    speed
        Travel speed, ``> 0``.
    loop
        Return to the centre and start again after the last point.
    """

    kind: Literal["waypoints"]
    points: list[list[Float]] = Field(min_length=1)
    speed: Float = Field(gt=0.0)
    loop: Bool = True


class RandomWalkSpec(_Model):
    """A seeded random walk at constant ``speed``; heading diffuses at rate ``turn``.

    Parameters
    ----------
    kind
        ``"random_walk"``.
    speed
        Travel speed, ``> 0``.
    turn
        Diffusion rate of the heading, ``>= 0``.
    seed
        Seed of the walk (default: derived from ``simulation.seed`` and the obstacle's index).
    """

    kind: Literal["random_walk"]
    speed: Float = Field(gt=0.0)
    turn: Float = Field(3.0, ge=0.0)
    seed: Int | None = Field(None, ge=0, description="default: simulation.seed + index")


MotionSpec = Annotated[
    StaticMotionSpec | ConstantVelocitySpec | SinusoidSpec | WaypointsSpec | RandomWalkSpec,
    Field(discriminator="kind"),
]


#: Obstacle shapes of a scenario file and the dimension each lives in (``None``: both).
SHAPE_DIMS: dict[str, int | None] = {
    "circle": None,
    "sphere": None,
    "ellipse": 2,
    "ellipsoid": 3,
    "rectangle": 2,
    "box": 3,
    "polygon": 2,
}
#: The keys each shape needs (besides margin, band and motion).
SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "circle": ("center", "radius"),
    "sphere": ("center", "radius"),
    "ellipse": ("center", "axes"),
    "ellipsoid": ("center", "axes"),
    "rectangle": ("center", "size"),
    "box": ("center", "size"),
    "polygon": ("vertices",),
}
_OPTIONAL_SHAPE_KEYS = {"ellipse": ("angle",), "rectangle": ("angle",)}


def article(kind: str) -> str:
    """The kind with its indefinite article.

    Parameters
    ----------
    kind
        A shape's name.

    Returns
    -------
    str
        ``"a circle"``, ``"an ellipse"``.
    """
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


class ObstacleSpec(_Model):
    """An obstacle, static unless ``motion`` says otherwise.

    ``shape`` selects the kind and its keys: ``circle``/``sphere`` (``center``, ``radius``),
    ``ellipse`` (``center``, ``axes: [a, b]``, ``angle``), ``ellipsoid`` (``center``,
    ``axes: [a, b, c]``), ``rectangle`` (``center``, ``size: [w, h]``, ``angle``), ``box``
    (``center``, ``size: [w, h, d]``) and ``polygon`` (``vertices: [[x, y], ...]``, a simple
    polygon in either orientation). Angles are in radians, counter-clockwise. Margins and bands
    are measured from the surface.

    Parameters
    ----------
    shape
        The kind (default ``circle``, so files without the key keep working).
    center
        The centre (at ``t = 0`` unless a sinusoid's phase moves it); a polygon's is the centre
        of its bounding box unless given (motions move the polygon with it).
    radius
        Radius of a circle or sphere, ``> 0``.
    axes
        Semi-axes of an ellipse or ellipsoid, each ``> 0``.
    size
        Side lengths of a rectangle or box, each ``> 0``.
    angle
        Rotation of an ellipse or rectangle in radians.
    vertices
        Vertices of a polygon, in order around its boundary.
    margin
        Keep-out margin around it, ``>= 0``; the keep-out radius is ``radius + margin``.
    band
        Width of the influence band outside the margin, ``> 0``.
    motion
        How the centre moves (default static); other shapes move rigidly with their centre.
    """

    shape: Literal["circle", "sphere", "ellipse", "ellipsoid", "rectangle", "box", "polygon"] = (
        "circle"
    )
    center: list[Float] | None = None
    radius: Float | None = Field(None, gt=0.0)
    axes: list[Float] | None = None
    size: list[Float] | None = None
    angle: Float | None = None
    vertices: list[list[Float]] | None = None
    margin: Float = Field(0.01, ge=0.0)
    band: Float = Field(0.05, gt=0.0)
    motion: MotionSpec = Field(default_factory=StaticMotionSpec)

    @model_validator(mode="after")
    def _keys(self) -> ObstacleSpec:
        need = SHAPE_KEYS[self.shape]
        allowed = {*need, *_OPTIONAL_SHAPE_KEYS.get(self.shape, ())}
        if self.shape == "polygon":
            allowed.add("center")
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ValueError(
                f"{article(self.shape)} needs {' and '.join(need)}; {', '.join(missing)} missing"
            )
        extra = [
            k
            for k in ("center", "radius", "axes", "size", "angle", "vertices")
            if k not in allowed and getattr(self, k) is not None
        ]
        if extra:
            raise ValueError(
                f"'{', '.join(extra)}' does not apply to {article(self.shape)} (it takes "
                f"{', '.join(sorted(allowed))}); set shape or remove the key"
            )
        for key in ("axes", "size"):
            vals = getattr(self, key)
            if vals is not None and any(v <= 0 for v in vals):
                raise ValueError(f"{key} of {article(self.shape)} must all be > 0, got {vals}")
        return self

    @property
    def is_circle(self) -> bool:
        """Whether this is a circle or a sphere (the paper's obstacles)."""
        return self.shape in ("circle", "sphere")

    @property
    def ref_center(self) -> list[float]:
        """The centre: given, or for a polygon the centre of its bounding box."""
        if self.center is not None:
            return list(self.center)
        v = np.asarray(self.vertices, dtype=float)
        return [float(c) for c in 0.5 * (v.min(axis=0) + v.max(axis=0))]

    @property
    def extent(self) -> float:
        """Radius of a ball about :attr:`ref_center` that holds the whole obstacle."""
        if self.radius is not None:
            return float(self.radius)
        if self.axes is not None:
            return float(max(self.axes))
        if self.size is not None:
            return float(0.5 * np.linalg.norm(self.size))
        v = np.asarray(self.vertices, dtype=float)
        return float(np.linalg.norm(v - np.asarray(self.ref_center), axis=1).max())


class FloorPlanSpec(_Model):
    """A random floor plan (:func:`~ergocover.geometry.floor_plans.floor_plan`) as the map.

    Parameters
    ----------
    seed
        Seeds the plan: the same seed, the same plan.
    size
        ``[width, height]`` of the plan, metres.
    resolution
        Cell size of its grid.
    wall
        Wall thickness.
    room_min
        Smallest side of a room.
    door
        ``[lo, hi]`` door widths (one door per dividing wall).
    desks, pillars
        ``[lo, hi]`` counts per room.
    clear
        Free space kept around desks and pillars and in front of doors.
    """

    seed: Int = Field(0, ge=0)
    size: list[Float] = Field(default_factory=lambda: [20.0, 15.0], min_length=2, max_length=2)
    resolution: Float = Field(0.05, gt=0.0)
    wall: Float = Field(0.1, gt=0.0)
    room_min: Float = Field(3.0, gt=0.0)
    door: list[Float] = Field(default_factory=lambda: [1.0, 1.4], min_length=2, max_length=2)
    desks: list[Int] = Field(default_factory=lambda: [0, 2], min_length=2, max_length=2)
    pillars: list[Int] = Field(default_factory=lambda: [0, 1], min_length=2, max_length=2)
    clear: Float = Field(0.8, ge=0.0)


class MapSpec(_Model):
    """An occupancy map (ROS ``map_server`` YAML, or a bare ``.npy`` grid) as obstacles.

    The map sets the domain: its extent is the map's, and every coordinate of the scenario
    (agent starts, obstacles, density boxes and means, join positions, waypoints) is in the
    map's frame, as are the results.

    Parameters
    ----------
    path
        The ``.yaml`` file (its ``image`` may be PGM, PNG or ``.npy``) or a ``.npy`` grid; a
        relative path is relative to the scenario file's folder.
    unknown
        ``occupied`` (default) or ``free``: how unknown cells count.
    margin
        Keep-out margin from occupied cells, at least one cell (default two cells).
    band
        Influence band outside the margin (default four cells).
    resolution, origin
        For a bare ``.npy`` grid only: metres per cell and the map-frame position ``[x, y]``
        of its lower-left corner (default ``[0, 0]``); ``origin`` also places a generated plan.
    floor_plan
        Instead of ``path``: a random floor plan generated from these parameters
        (:class:`FloorPlanSpec`), so the scenario holds its map in a few numbers.
    """

    path: str | None = None
    floor_plan: FloorPlanSpec | None = None
    unknown: Literal["occupied", "free"] = "occupied"
    margin: Float | None = Field(None, ge=0.0)
    band: Float | None = Field(None, gt=0.0)
    resolution: Float | None = Field(None, gt=0.0)
    origin: list[Float] | None = None

    @model_validator(mode="after")
    def _one_source(self) -> MapSpec:
        if (self.path is None) == (self.floor_plan is None):
            raise ValueError("give the map as exactly one of path (a file) or floor_plan")
        if self.floor_plan is not None and self.resolution is not None:
            raise ValueError("map.resolution is for .npy grids; a floor plan has its own")
        return self


class EventSpec(_Model):
    """An agent event: ``fail`` (agent index stops and leaves coverage) or ``join``.

    Parameters
    ----------
    time
        When it happens, ``>= 0``.
    kind
        ``"fail"`` or ``"join"``.
    agent
        Index of the failing agent (``fail`` only; joined agents are numbered on).
    position
        Where the new agent starts (``join`` only; default a random free point).
    """

    time: Float = Field(ge=0.0)
    kind: Literal["fail", "join"]
    agent: Int | None = Field(None, ge=0, description="index of the failing agent")
    position: list[Float] | None = Field(None, description="join position; default random")

    @model_validator(mode="after")
    def _check(self) -> EventSpec:
        if self.kind == "fail" and self.agent is None:
            raise ValueError("a 'fail' event needs the index of the failing agent ('agent')")
        if self.kind == "join" and self.agent is not None:
            raise ValueError("a 'join' event adds a new agent; give 'position', not 'agent'")
        return self


class AgentsSpec(_Model):
    """The agents: how many, where they start, their dynamics and bounds.

    Parameters
    ----------
    dynamics
        ``"first-order"`` (eq. 7) or ``"second-order"`` (eq. 19-20).
    count
        Number of agents; without ``positions`` they start at seeded random free points.
    positions
        Start positions, one per agent.
    u_max
        Speed bound of first-order agents.
    velocities
        Initial velocities of second-order agents (default at rest).
    f_max
        Force bound of second-order agents.
    damping
        ``c`` of eq. 21.
    gain
        ``K`` of eq. 30.
    v_max
        Speed cap of second-order agents (default: the largest that can brake in time).
    epsilon
        ``epsilon`` of eq. 31.
    """

    dynamics: Literal["first-order", "second-order"] = "first-order"
    count: Int | None = Field(None, ge=1, le=100_000)
    positions: list[list[Float]] | None = None
    u_max: Float = Field(5.0, gt=0.0, description="speed bound (first order)")
    velocities: list[list[Float]] | None = Field(
        None, description="initial velocities (second order); default at rest"
    )
    f_max: Float = Field(100.0, gt=0.0, description="force bound (second order)")
    damping: Float = Field(2.5, ge=0.0, description="c of eq. 21 (second order)")
    gain: Float = Field(30.0, gt=0.0, description="K of eq. 30 (second order)")
    v_max: Float | None = Field(
        None,
        gt=0.0,
        description="speed cap (second order); default: the largest that can "
        "brake within margin + band of every obstacle",
    )
    epsilon: Float = Field(1.0, gt=0.0, description="epsilon of eq. 31 (second order)")

    @model_validator(mode="after")
    def _count(self) -> AgentsSpec:
        if self.positions is None and self.count is None:
            raise ValueError("give agents.positions or agents.count (random free starts)")
        if self.positions is not None:
            if len(self.positions) == 0:
                raise ValueError("agents.positions is empty: at least one agent is needed")
            if self.count is not None and self.count != len(self.positions):
                raise ValueError(
                    f"agents.count is {self.count} but {len(self.positions)} positions are "
                    "given; set agents.positions=null (e.g. --set agents.positions=null) to "
                    f"draw {self.count} random starts, or drop agents.count"
                )
        return self

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return len(self.positions) if self.positions is not None else int(self.count or 0)


class AvoidanceSpec(_Model):
    """Obstacle avoidance (eq. 22-29) and the discrete-time safety filter.

    Parameters
    ----------
    enabled
        Avoid obstacles at all (``false``: the baseline of figure 4).
    bump
        The bump function of the blend (eq. 29).
    inter_agent
        Agents avoid each other as moving obstacles.
    agent_radius, agent_margin, agent_band
        Radius, margin and band of an agent seen as an obstacle.
    safety_filter
        Apply the discrete-time safety filter.
    escape
        First order: an agent found stuck follows the nearest obstacle for one stuck window.
    """

    enabled: Bool = True
    bump: Literal["linear_b", "linear", "quadratic", "cubic", "exponential"] = "linear_b"
    inter_agent: Bool = True
    agent_radius: Float = Field(0.01, ge=0.0)
    agent_margin: Float = Field(0.01, ge=0.0)
    agent_band: Float = Field(0.05, gt=0.0)
    safety_filter: Bool = True
    escape: Bool = Field(
        True,
        description="first order: an agent found stuck follows the nearest obstacle "
        "counter-clockwise for one stuck window",
    )

    @property
    def team_keepout(self) -> float:
        """Keep-out distance between agent centres the pair filters guarantee (0: none).

        ``agent_radius + agent_margin`` when avoidance, the safety filter and inter-agent
        avoidance are all on (:mod:`~ergocover.control.safety.team`), else 0.
        """
        return self.options().pair_keepout if self.enabled else 0.0

    @property
    def checked_keepout(self) -> float:
        """Keep-out distance the engine checks and counts (0: none): ``agent_radius +
        agent_margin`` when agents avoid each other (guaranteed or not), else 0."""
        return self.options().checked_keepout

    def options(self) -> AvoidanceOptions:
        """The controllers' options of this section (where the keep-out distance is formed).

        Returns
        -------
        AvoidanceOptions
            The same settings, as :class:`~ergocover.control.avoidance.AvoidanceOptions`.
        """
        return AvoidanceOptions(
            bump=self.bump,
            inter_agent=self.inter_agent,
            agent_radius=self.agent_radius,
            agent_margin=self.agent_margin,
            agent_band=self.agent_band,
            safety_filter=self.safety_filter,
        )


class SimulationSpec(_Model):
    """Time stepping and recording.

    Parameters
    ----------
    dt
        Euler step, ``> 0``.
    duration
        Length ``T`` of the run, ``> 0``.
    record_every
        Steps between recorded samples (at most the number of steps), or ``"auto"``: every
        step up to :data:`~ergocover.sim.records.MAX_RECORDS` records, then just enough steps
        apart to record that many (see :attr:`record_interval`).
    seed
        Seed of random starts, join positions and random walks.
    force
        Allow more than :data:`MAX_STEPS` steps.
    checkpoint_every
        Steps between checkpoints of a CLI run (0: only on interrupt).
    stuck_window, stuck_radius
        An agent that moves less than ``stuck_radius`` over ``stuck_window`` is stuck.
    engine
        Step kernel of both orders: ``"auto"`` (numba when it imports, else numpy),
        ``"numpy"`` or ``"numba"``.
    """

    dt: Float = Field(0.001, gt=0.0)
    duration: Float = Field(5.0, gt=0.0)
    record_every: RecordEvery = Field(
        "auto",
        description="steps between recorded samples, or auto: every step up to 100,000 "
        "records, then evenly spaced so that a run records at most that many",
    )
    seed: Int = Field(0, ge=0)
    force: Bool = Field(False, description=f"allow more than {MAX_STEPS} steps")
    checkpoint_every: Int = Field(
        50_000, ge=0, description="steps between checkpoints of a CLI run (0: only on interrupt)"
    )
    stuck_window: Float = Field(
        0.5,
        gt=0.0,
        description="an agent that moves less than stuck_radius over this time is stuck",
    )
    stuck_radius: Float = Field(0.005, gt=0.0)
    engine: Literal["auto", "numpy", "numba"] = Field(
        "auto",
        description="step kernel (both orders): auto (numba when it imports, else numpy), "
        "plain numpy, or numba; both compute the same law and agree per step to rounding",
    )

    @property
    def record_interval(self) -> int:
        """``record_every`` as a number of steps (``"auto"`` resolved for this duration)."""
        if self.record_every == "auto":
            return auto_record_every(self.steps)
        return int(self.record_every)

    @property
    def steps(self) -> int:
        """Number of Euler steps, ``round(duration / dt)``."""
        return int(round(self.duration / self.dt))


#: The methods a scenario can be run with (``ergodic`` is ours; the others are the peers of
#: :mod:`ergocover.control.peers`, behind the same safety layer).
METHOD_NAMES = ("ergodic", "hedac", "mezic2011", "lawnmower", "random-walk")


class SensorSpec(_Model):
    """The sensor footprint of the coverage metrics (and of the lawnmower's lane spacing).

    Parameters
    ----------
    radius
        A point is seen when an agent's path comes within this distance of it.
    """

    radius: Float = Field(0.05, gt=0.0, description="footprint radius of the coverage metric")


class Scenario(_Model):
    """A complete experiment.

    Parameters
    ----------
    name
        Name of the run (titles, default output folder); a file without one is named after
        the file.
    description
        Free text; its first line is shown by ``ergocover scenarios``.
    domain, basis, target, agents, obstacles, avoidance, simulation, events
        The sections, see :class:`DomainSpec`, :class:`BasisSpec`, :class:`TargetSpec`,
        :class:`AgentsSpec`, :class:`ObstacleSpec`, :class:`AvoidanceSpec`,
        :class:`SimulationSpec` and :class:`EventSpec`.
    map
        An occupancy map (:class:`MapSpec`); it sets the domain and the frame.
    method
        The controller: ``ergodic`` (ours, the default) or a peer method of
        :data:`METHOD_NAMES` (first-order agents).
    method_options
        Options of the peer method's controller (e.g. ``{beta: 0.02}`` for ``hedac``).
    sensor
        The sensor footprint of the coverage metrics, see :class:`SensorSpec`.
    """

    name: str = "custom"
    description: str = ""
    domain: DomainSpec = Field(default_factory=DomainSpec)
    basis: BasisSpec = Field(default_factory=BasisSpec)
    target: TargetSpec = Field(default_factory=TargetSpec)
    agents: AgentsSpec
    obstacles: list[ObstacleSpec] = Field(default_factory=list)
    avoidance: AvoidanceSpec = Field(default_factory=AvoidanceSpec)
    simulation: SimulationSpec = Field(default_factory=SimulationSpec)
    events: list[EventSpec] = Field(default_factory=list)
    map: MapSpec | None = None
    method: Literal["ergodic", "hedac", "mezic2011", "lawnmower", "random-walk"] = Field(
        "ergodic", description="ergodic (ours) or a peer method"
    )
    method_options: dict[str, Any] = Field(
        default_factory=dict, description="options of the peer method's controller"
    )
    sensor: SensorSpec = Field(default_factory=SensorSpec)

    @property
    def ndim(self) -> int:
        """Spatial dimension."""
        return len(self.domain.lengths)


def initial_center(o: ObstacleSpec) -> NDArray[np.float64]:
    """The centre of an obstacle at ``t = 0`` (a sinusoid may start away from ``center``).

    Parameters
    ----------
    o
        The obstacle.

    Returns
    -------
    numpy.ndarray
        The centre at ``t = 0``, shape ``(n,)``.
    """
    c = np.asarray(o.ref_center, dtype=float)
    m = o.motion
    if isinstance(m, SinusoidSpec):
        phase = np.zeros_like(c) if m.phase is None else np.asarray(m.phase, float)
        return np.asarray(c + np.asarray(m.amplitude, float) * np.sin(phase))
    return c
