"""The world of a scenario beyond circles: shaped obstacles, the occupancy map and its frame.

A scenario with a ``map`` is written in the map's frame: its domain is the map's extent and
starts at the map's ``origin``. The simulation runs in the domain's own frame ``[0, L]`` (the
Fourier basis lives there), so :func:`internal_scenario` translates every coordinate of the
scenario by ``-origin`` before the checks and the build, and the engine translates the results
back (:attr:`ergocover.sim.problem.Problem.origin`): ``result.npz`` is in the map's frame.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.core.errors import ScenarioError
from ergocover.geometry.floor_plans import floor_plan
from ergocover.geometry.maps import DISTANCE_ERROR_CELLS, GridShape, OccupancyGrid
from ergocover.geometry.shapes import Shape, ShapeError, ShapeObstacle, ShapeSet, make_shape
from ergocover.io.map_files import grid_from_array, load_map
from ergocover.io.schema import FloorPlanSpec, MapSpec, ObstacleSpec, Scenario, article

FloatArray = NDArray[np.float64]

#: Default keep-out margin and influence band of a map, in cells.
MAP_MARGIN_CELLS, MAP_BAND_CELLS = 2.0, 4.0


@lru_cache(maxsize=16)
def _load_cached(
    path: str, mtime: float, resolution: float | None, origin: tuple[float, ...] | None
) -> OccupancyGrid:
    del mtime  # part of the key only: an edited file is read again
    return load_map(path, resolution, origin)


@lru_cache(maxsize=16)
def _plan_cached(params: str, origin: tuple[float, ...] | None) -> OccupancyGrid:
    spec = FloorPlanSpec.model_validate_json(params)
    try:
        plan = floor_plan(
            spec.seed,
            spec.size[0],
            spec.size[1],
            spec.resolution,
            spec.wall,
            spec.room_min,
            (spec.door[0], spec.door[1]),
            (spec.desks[0], spec.desks[1]),
            (spec.pillars[0], spec.pillars[1]),
            spec.clear,
        )
    except ValueError as err:
        raise ScenarioError(f"map.floor_plan: {err}") from None
    return grid_from_array(plan.occupied, plan.resolution, origin or (0.0, 0.0))


def scenario_map(spec: MapSpec) -> OccupancyGrid:
    """The occupancy grid of a ``map`` section, in the map's frame (cached per file version).

    Parameters
    ----------
    spec
        The ``map`` section.

    Returns
    -------
    OccupancyGrid
        The map.

    Raises
    ------
    ScenarioError
        If the file cannot be read (see :func:`ergocover.io.map_files.load_map`).
    """
    origin = None if spec.origin is None else tuple(float(v) for v in spec.origin)
    if spec.floor_plan is not None:
        return _plan_cached(spec.floor_plan.model_dump_json(), origin)
    assert spec.path is not None
    p = Path(spec.path)
    if not p.exists():
        raise ScenarioError(f"map.path: the map file {p} does not exist")
    return _load_cached(str(p), p.stat().st_mtime, spec.resolution, origin)


def map_margin_band(spec: MapSpec, grid: OccupancyGrid) -> tuple[float, float]:
    """The map's keep-out margin and influence band.

    Parameters
    ----------
    spec
        The ``map`` section.
    grid
        Its grid (for the cell size).

    Returns
    -------
    tuple
        ``(margin, band)``; by default two and four cells.
    """
    h = grid.resolution
    margin = MAP_MARGIN_CELLS * h if spec.margin is None else float(spec.margin)
    band = MAP_BAND_CELLS * h if spec.band is None else float(spec.band)
    return margin, band


def map_problems(s: Scenario) -> list[str]:
    """What is wrong with the ``map`` section (beyond what the schema checks).

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    list of str
        One message per problem.
    """
    if s.map is None:
        return []
    out: list[str] = []
    if s.ndim != 2:
        out.append(f"map: occupancy maps are 2-D, but the domain is {s.ndim}-D")
        return out
    grid = scenario_map(s.map)
    margin, _ = map_margin_band(s.map, grid)
    h = grid.resolution
    plan = s.map.floor_plan
    if plan is not None and plan.door[0] <= 2.0 * margin + h:
        out.append(
            f"map.floor_plan.door: doors of {plan.door[0]:g} are no wider than twice the map's "
            f"margin ({margin:g}) and a cell, which closes them: no agent could pass; use "
            f"doors wider than {2.0 * margin + h:g}"
        )
    if margin < h:
        out.append(
            f"map.margin = {margin:g} is below one cell ({h:g}): the map's signed distance is "
            f"accurate to {DISTANCE_ERROR_CELLS:g} cells, so a smaller margin could let an "
            f"agent into an occupied cell; use margin >= {h:g}"
        )
    if (
        s.map.path is not None
        and s.map.path.lower().endswith((".yaml", ".yml"))
        and (s.map.resolution is not None or s.map.origin is not None)
    ):
        out.append(
            "map.resolution and map.origin are for bare .npy grids; a ROS map YAML gives its own"
        )
    if s.map.origin is not None and len(s.map.origin) != 2:
        out.append(f"map.origin must be [x, y], got {s.map.origin}")
    return out


def frame_origin(s: Scenario) -> FloatArray:
    """The map-frame position of the domain's lower corner.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    numpy.ndarray
        ``(n,)``: the map's origin, zeros without a map.
    """
    if s.map is None:
        return np.zeros(s.ndim)
    return np.asarray(scenario_map(s.map).origin, dtype=float)


def _shift_point(p: Any, delta: FloatArray) -> Any:
    if isinstance(p, list) and len(p) == delta.size and all(isinstance(v, (int, float)) for v in p):
        return [float(v) + float(d) for v, d in zip(p, delta)]
    return p


def _shift_density(spec: dict[str, Any], delta: FloatArray) -> None:
    kind = spec.get("kind")
    if kind == "boxes":
        for b in spec.get("boxes", []):
            b["lower"] = _shift_point(b["lower"], delta)
            b["upper"] = _shift_point(b["upper"], delta)
    elif kind == "gaussian_mixture":
        for c in spec.get("components", []):
            c["mean"] = _shift_point(c["mean"], delta)
    for child in spec.get("factors", []) or spec.get("terms", []) or []:
        _shift_density(child, delta)


def shift_scenario(s: Scenario, delta: FloatArray) -> Scenario:
    """``s`` with every position translated by ``delta`` (velocities and sizes unchanged).

    Parameters
    ----------
    s
        The scenario.
    delta
        ``(n,)`` translation.

    Returns
    -------
    Scenario
        The translated copy (``s`` itself for a zero translation).

    Notes
    -----

    Positions are: agent starts, obstacle centres and polygon vertices, waypoints, density
    boxes and Gaussian means, join positions. Vectors of the wrong length are left as they are
    (the checks report them).
    """
    if not np.any(delta):
        return s
    data = s.model_dump(mode="python")
    if data["agents"].get("positions") is not None:
        data["agents"]["positions"] = [_shift_point(p, delta) for p in data["agents"]["positions"]]
    for o in data["obstacles"]:
        if o.get("center") is not None:
            o["center"] = _shift_point(o["center"], delta)
        if o.get("vertices") is not None:
            o["vertices"] = [_shift_point(v, delta) for v in o["vertices"]]
        m = o.get("motion") or {}
        if m.get("kind") == "waypoints":
            m["points"] = [_shift_point(p, delta) for p in m["points"]]
    _shift_density(data["target"]["density"], delta)
    for e in data["events"]:
        if e.get("position") is not None:
            e["position"] = _shift_point(e["position"], delta)
    return Scenario.model_validate(data)


def internal_scenario(s: Scenario) -> Scenario:
    """``s`` in the simulation's frame (the domain's lower corner at the origin).

    Parameters
    ----------
    s
        The scenario (in a map's frame if it has a map).

    Returns
    -------
    Scenario
        ``s`` translated by minus the map's origin (``s`` itself without a map).
    """
    if s.map is None:
        return s
    return shift_scenario(s, -frame_origin(s))


def obstacle_shape(o: ObstacleSpec) -> Shape:
    """The :class:`~ergocover.geometry.shapes.Shape` of an obstacle spec.

    A motion moves it rigidly: its translation at time ``t`` is the motion's centre at ``t``
    minus :attr:`~ergocover.io.schema.ObstacleSpec.ref_center`.

    Parameters
    ----------
    o
        A non-circular obstacle (a circle gives a :class:`~ergocover.geometry.shapes.Ball`).

    Returns
    -------
    Shape
        The shape at its reference placement.

    Raises
    ------
    ShapeError
        For invalid parameters (the caller names the obstacle).
    """
    params: dict[str, object] = {
        "center": o.ref_center,
        "radius": o.radius,
        "axes": o.axes,
        "size": o.size,
        "angle": o.angle or 0.0,
        "vertices": o.vertices,
    }
    return make_shape(o.shape, **{k: v for k, v in params.items() if v is not None})


def shape_problems(s: Scenario) -> list[str]:
    """Invalid shapes (wrong dimension, self-intersecting polygons, ...), named by index.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    list of str
        One message per problem.
    """
    n = s.ndim
    out: list[str] = []
    dims = {"ellipse": 2, "ellipsoid": 3, "rectangle": 2, "box": 3, "polygon": 2}
    other = {"ellipse": "ellipsoid", "ellipsoid": "ellipse", "rectangle": "box", "box": "rectangle"}
    for i, o in enumerate(s.obstacles):
        if o.is_circle:
            continue
        where = f"obstacles[{i}] ({o.shape})"
        want = dims[o.shape]
        if want != n:
            hint = f"; use shape: {other[o.shape]}" if o.shape in other else ""
            out.append(f"{where}: {article(o.shape)} is {want}-D but the domain is {n}-D{hint}")
            continue
        for key in ("center", "axes", "size"):
            vals = getattr(o, key)
            if vals is not None and len(vals) != n:
                out.append(f"{where}.{key} has {len(vals)} entries, need {n}")
        if o.vertices is not None and any(len(v) != 2 for v in o.vertices):
            out.append(f"{where}.vertices must be [x, y] pairs")
        if out and out[-1].startswith(where):
            continue
        if o.angle not in (None, 0.0) and n == 3:
            out.append(f"{where}: 'angle' applies to 2-D shapes only")
            continue
        try:
            obstacle_shape(o)
        except ShapeError as err:
            out.append(f"{where}: {err}")
    return out


def build_shapes(s: Scenario) -> tuple[ShapeSet, list[int]]:
    """The shaped obstacles (every non-circle, then the map) of an *internal-frame* scenario.

    Parameters
    ----------
    s
        The scenario, in the simulation's frame.

    Returns
    -------
    tuple
        The :class:`~ergocover.geometry.shapes.ShapeSet` and, per shape, the index of its
        obstacle in ``s.obstacles`` (``-1`` for the map).
    """
    items: list[ShapeObstacle] = []
    index: list[int] = []
    for i, o in enumerate(s.obstacles):
        if o.is_circle:
            continue
        try:
            items.append(ShapeObstacle(obstacle_shape(o), o.margin, o.band))
        except ShapeError as err:
            raise ScenarioError(f"{s.name}: obstacles[{i}]: {err}") from None
        index.append(i)
    if s.map is not None:
        grid = scenario_map(s.map).moved_to(np.zeros(2))
        margin, band = map_margin_band(s.map, grid)
        items.append(ShapeObstacle(GridShape(grid, s.map.unknown), margin, band))
        index.append(-1)
    return ShapeSet(tuple(items), s.ndim), index
