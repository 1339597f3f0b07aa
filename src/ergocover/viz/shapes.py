"""Shaped obstacles and maps in the figures: outlines, keep-out curves and the map image.

A result's ``scenario.yaml`` holds every obstacle; the circles come with the result's arrays
(``obstacle_centers``, ``obstacle_radii``), the other shapes are rebuilt from the file
(:func:`result_world`), in the result's frame (a map's frame for a map scenario), and moved by
``result.shape_offsets``. Every outline is a vertex array in the shape's reference placement,
so a moving shape is one ``set_xy`` per frame:

* the face: polygon and rectangle corners, ellipses sampled along their parameter, the
  projection of a box (a rectangle) or an ellipsoid (an ellipse) in a 3-D run's projections;
* the keep-out curve ``d = margin``: the level set of the shape's own signed distance on a
  grid around it (:mod:`contourpy`, matplotlib's contouring), so concave corners and rounded
  convex corners come out as they are;
* a map: its blocked cells as a grey image under everything else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.geometry.maps import GridShape, OccupancyGrid
from ergocover.geometry.shapes import Box, Ellipsoid, Polygon, Shape, ShapeObstacle, ShapeSet
from ergocover.sim.results import Result
from ergocover.viz import style

FloatArray = NDArray[np.float64]

#: Face and keep-out styles (as the circles of :mod:`ergocover.viz.style`).
MAP_GREY = style.MAP_GREY
_OUTLINE_POINTS = 120
_CONTOUR_CELLS = 160


@dataclass
class World:
    """The non-circular obstacles of a result, in the result's frame.

    Parameters
    ----------
    shapes
        The shapes (the map last, if any).
    grid
        The occupancy map, or ``None``.
    """

    shapes: ShapeSet
    grid: OccupancyGrid | None = None
    _outlines: dict[tuple[int, tuple[int, int] | None, bool], list[FloatArray]] = field(
        default_factory=dict, repr=False
    )

    def offsets(self, result: Result, index: int) -> FloatArray:
        """Translations ``(S, n)`` of the shapes at record ``index`` (zeros if static).

        Parameters
        ----------
        result
            The result.
        index
            The record.

        Returns
        -------
        numpy.ndarray
            The translations.
        """
        off = result.shape_offsets
        if off is None or off.shape[1] != len(self.shapes):
            return np.zeros((len(self.shapes), self.shapes.ndim))
        return np.asarray(off[index], dtype=float)

    def outlines(
        self, k: int, projection: tuple[int, int] | None, keepout: bool
    ) -> list[FloatArray]:
        """Outline vertex arrays of shape ``k`` (reference placement, cached).

        Parameters
        ----------
        k
            The shape.
        projection
            The two coordinates shown (``None``: a 2-D run's plane).
        keepout
            The keep-out curve instead of the face.

        Returns
        -------
        list of numpy.ndarray
            ``(K, 2)`` closed outlines (a non-convex keep-out curve may have several).
        """
        key = (k, projection, keepout)
        if key not in self._outlines:
            item = self.shapes.items[k]
            shape = _projected(item.shape, projection)
            if shape is None:
                self._outlines[key] = []
            elif keepout:
                self._outlines[key] = _level_curves(shape, item.margin) if item.margin > 0 else []
            else:
                self._outlines[key] = [_face(shape)]
        return self._outlines[key]


def result_world(result: Result) -> World | None:
    """The shaped obstacles and map of a result, from its ``scenario.yaml``.

    Parameters
    ----------
    result
        The result.

    Returns
    -------
    World or None
        ``None`` when the scenario has circles only (or cannot be read).
    """
    if not result.scenario_yaml:
        return None
    from ergocover.io.loading import parse_yaml
    from ergocover.io.schema import Scenario
    from ergocover.io.world import map_margin_band, obstacle_shape, scenario_map

    try:
        s = Scenario.model_validate(parse_yaml(result.scenario_yaml))
    except Exception:  # an older or edited file: draw what the arrays say
        return None
    items = [
        ShapeObstacle(obstacle_shape(o), o.margin, o.band) for o in s.obstacles if not o.is_circle
    ]
    grid = None
    if s.map is not None:
        try:
            grid = scenario_map(s.map)
        except Exception:  # the map file moved: no background, no map obstacle
            grid = None
        if grid is not None:
            margin, band = map_margin_band(s.map, grid)
            items.append(ShapeObstacle(GridShape(grid, s.map.unknown), margin, band))
    if not items:
        return None
    return World(ShapeSet(tuple(items), s.ndim), grid)


def _projected(shape: Shape, projection: tuple[int, int] | None) -> Shape | None:
    """The 2-D shape whose outline is drawn (a 3-D box or ellipsoid seen along an axis)."""
    if isinstance(shape, GridShape):
        return None  # drawn as the background image
    if shape.ndim == 2:
        return shape
    i, j = (0, 1) if projection is None else projection
    if isinstance(shape, Box):
        return Box(shape.center[[i, j]], shape.size[[i, j]])
    if isinstance(shape, Ellipsoid):
        return Ellipsoid(shape.center[[i, j]], shape.axes[[i, j]])
    return None


def _face(shape: Shape) -> FloatArray:
    """The boundary of a 2-D shape as a closed vertex list."""
    if isinstance(shape, Polygon):
        return np.asarray(shape.vertices)
    if isinstance(shape, Box):
        return np.asarray(shape.corners)
    if isinstance(shape, Ellipsoid):
        t = np.linspace(0.0, 2.0 * np.pi, _OUTLINE_POINTS, endpoint=False)
        local = np.stack([shape.axes[0] * np.cos(t), shape.axes[1] * np.sin(t)], axis=1)
        return np.asarray(local @ shape.rotation.T + shape.center)
    raise TypeError(f"no outline for {shape.kind}")


def _level_curves(shape: Shape, level: float) -> list[FloatArray]:
    """The curves ``d = level`` of a 2-D shape, from a grid around it."""
    import contourpy

    pad = level + 0.1 * shape.bound_radius + 1e-9
    lo = shape.center - shape.bound_radius - pad
    hi = shape.center + shape.bound_radius + pad
    xs = np.linspace(lo[0], hi[0], _CONTOUR_CELLS)
    ys = np.linspace(lo[1], hi[1], _CONTOUR_CELLS)
    gx, gy = np.meshgrid(xs, ys)
    d = shape.distance(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(gx.shape)
    lines = contourpy.contour_generator(xs, ys, d).lines(level)
    return [np.asarray(line) for line in lines if len(line) > 2]


def add_shapes(
    ax: Any,
    world: World,
    result: Result,
    index: int,
    projection: tuple[int, int] | None = None,
    zorder: float = 2.0,
) -> tuple[list[Any], list[Any]]:
    """Draw the shapes (faces and dashed keep-out curves) where they are at record ``index``.

    Parameters
    ----------
    ax
        A 2-D matplotlib ``Axes``.
    world
        From :func:`result_world`.
    result
        The result.
    index
        The record.
    projection
        The coordinates shown (3-D runs); ``None`` for a 2-D run.
    zorder
        Of the faces (the curves go just above).

    Returns
    -------
    tuple
        The face patches and the keep-out patches, each ``(patch, shape index, outline)`` kept
        in ``patch.ergocover_shape`` for :func:`move_shapes`.
    """
    from matplotlib.patches import Polygon as MplPolygon

    faces: list[Any] = []
    rings: list[Any] = []
    off = world.offsets(result, index)
    i, j = (0, 1) if projection is None else projection
    for k in range(len(world.shapes)):
        shift = off[k, [i, j]]
        for outline in world.outlines(k, projection, keepout=False):
            patch = MplPolygon(
                outline + shift,
                closed=True,
                facecolor=style.OBSTACLE_FACE,
                edgecolor=style.OBSTACLE_EDGE,
                lw=0.8,
                zorder=zorder,
            )
            patch.ergocover_shape = (k, outline, (i, j))  # type: ignore[attr-defined]
            ax.add_patch(patch)
            faces.append(patch)
        for outline in world.outlines(k, projection, keepout=True):
            ring = MplPolygon(
                outline + shift,
                closed=True,
                fill=False,
                edgecolor=style.OBSTACLE_EDGE,
                lw=0.8,
                ls="--",
                zorder=zorder + 0.5,
            )
            ring.ergocover_shape = (k, outline, (i, j))  # type: ignore[attr-defined]
            ax.add_patch(ring)
            rings.append(ring)
    return faces, rings


def move_shapes(patches: list[Any], world: World, result: Result, index: int) -> None:
    """Translate patches from :func:`add_shapes` to where the shapes are at record ``index``.

    Parameters
    ----------
    patches
        Face or keep-out patches.
    world
        The world they show.
    result
        The result.
    index
        The record.
    """
    off = world.offsets(result, index)
    for p in patches:
        k, outline, (i, j) = p.ergocover_shape
        p.set_xy(outline + off[k, [i, j]])


def add_map_image(ax: Any, world: World, zorder: float = 0.5) -> Any:
    """The map's blocked cells as a grey image in the map's frame.

    Parameters
    ----------
    ax
        A 2-D matplotlib ``Axes``.
    world
        From :func:`result_world`.
    zorder
        Of the image.

    Returns
    -------
    Any
        The image, or ``None`` without a map.
    """
    from matplotlib.colors import ListedColormap

    grid = world.grid
    if grid is None:
        return None
    blocked = grid.blocked("free" if unknown_free(world) else "occupied")
    lo, hi = grid.origin, grid.upper
    return ax.imshow(
        np.ma.masked_where(~blocked.T, np.ones(blocked.T.shape)),
        origin="lower",
        extent=(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
        cmap=ListedColormap([MAP_GREY]),
        interpolation="nearest",
        zorder=zorder,
    )


def unknown_free(world: World) -> bool:
    """Whether the world's map treats unknown cells as free (``unknown: free``).

    Parameters
    ----------
    world
        From :func:`result_world`; a map, if any, is its last shape.

    Returns
    -------
    bool
        ``False`` without a map.
    """
    last = world.shapes.items[-1].shape if len(world.shapes) else None
    return isinstance(last, GridShape) and last.unknown == "free"


def _samples_inside_shapes(world: World, result: Result, upto: int) -> FloatArray:
    """Recorded positions ``0..upto`` inside a shape (``d < 0``), ``(K, n)``.

    Parameters
    ----------
    world
        From :func:`result_world`.
    result
        The result.
    upto
        Last record included.

    Returns
    -------
    numpy.ndarray
        The positions.
    """
    pos = result.positions[: upto + 1]
    ok = np.all(np.isfinite(pos), axis=2)
    if result.agent_active is not None:
        ok &= result.agent_active[: upto + 1]
    inside = np.zeros(ok.shape, dtype=bool)
    off = result.shape_offsets
    moving = off is not None and off.shape[1] == len(world.shapes)
    for k, item in enumerate(world.shapes.items):
        rel = pos - off[: upto + 1, None, k, :] if moving and off is not None else pos
        flat = np.nan_to_num(rel[ok])
        if flat.size:
            inside[ok] |= item.shape.distance(flat) < 0
    return np.asarray(pos[inside], dtype=np.float64)


def surfaces_3d(ax: Any, world: World, result: Result, index: int) -> list[Any]:
    """Boxes and ellipsoids of a 3-D run as surfaces in a 3-D ``Axes``.

    Parameters
    ----------
    ax
        A ``mpl_toolkits.mplot3d`` axes.
    world
        From :func:`result_world`.
    result
        The result.
    index
        The record.

    Returns
    -------
    list
        The surfaces.
    """

    out = []
    off = world.offsets(result, index)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    for k, item in enumerate(world.shapes.items):
        shape = item.shape
        c = shape.center + off[k]
        if isinstance(shape, Ellipsoid):
            pts = c[:, None, None] + shape.axes[:, None, None] * unit
        elif isinstance(shape, Box):
            # the box as a squashed sphere mesh through its corners' faces
            pts = c[:, None, None] + 0.5 * shape.size[:, None, None] * np.clip(
                unit * 1.8, -1.0, 1.0
            )
        else:
            continue
        out.append(ax.plot_surface(*pts, color=style.OBSTACLE_FACE[:3], alpha=0.35, lw=0))
    return out


def world(result: Result) -> Any:
    """The shaped obstacles of ``result`` (:func:`result_world`), cached.

    Parameters
    ----------
    result
        The result.

    Returns
    -------
    World or None
        ``None`` for circles only.
    """
    cache = result.__dict__.get("_viz_world", False)
    if cache is False:
        cache = result_world(result)
        result.__dict__["_viz_world"] = cache
    return cache


def circle_margins(result: Result) -> FloatArray | None:
    """The keep-out margins of the circles (spheres) of ``result``, one per ``obstacle_radii``.

    ``result.obstacle_margins`` when it has them; otherwise the margins of the circles of its
    ``scenario.yaml`` (a loaded result of a scenario that mixes circles and other shapes has
    none: the file lists every obstacle, the arrays the circles only). Cached.

    Parameters
    ----------
    result
        The result.

    Returns
    -------
    numpy.ndarray or None
        ``(M,)`` margins, or ``None`` if they are not known.
    """
    if result.obstacle_margins is not None:
        return result.obstacle_margins
    cache = result.__dict__.get("_viz_margins", False)
    if cache is False:
        cache = _scenario_circle_margins(result)
        result.__dict__["_viz_margins"] = cache
    return cache


def _scenario_circle_margins(result: Result) -> FloatArray | None:
    if not result.scenario_yaml:
        return None
    from ergocover.io.loading import parse_yaml
    from ergocover.io.schema import Scenario

    try:
        s = Scenario.model_validate(parse_yaml(result.scenario_yaml))
    except Exception:  # an older or edited file: no margins
        return None
    margins = np.array([float(o.margin) for o in s.obstacles if o.is_circle], dtype=np.float64)
    return margins if margins.shape == result.obstacle_radii.shape else None


def samples_inside(result: Result, upto: int) -> FloatArray:
    """The recorded agent positions ``0..upto`` that lie inside an obstacle (``|x - c| < r``).

    Parameters
    ----------
    result
        The result.
    upto
        Last record index included.

    Returns
    -------
    numpy.ndarray
        ``(K, n)`` positions (all dimensions).
    """
    radii = result.obstacle_radii
    pos = result.positions[: upto + 1]
    shaped = world(result)
    if shaped is not None:
        extra = _samples_inside_shapes(shaped, result, upto)
        if radii.size == 0:
            return extra
        circles = _inside_circles(result, upto)
        return np.concatenate([circles, extra]) if len(extra) else circles
    if radii.size == 0:
        return np.zeros((0, pos.shape[2]))
    return _inside_circles(result, upto)


def _inside_circles(result: Result, upto: int) -> FloatArray:
    radii = result.obstacle_radii
    pos = result.positions[: upto + 1]
    diff = pos[:, :, None, :] - result.obstacle_centers[: upto + 1, None, :, :]
    d2 = np.einsum("snmi,snmi->snm", diff, diff)
    inside = np.any(d2 < radii**2, axis=2)  # NaN (not yet joined) compares False
    if result.agent_active is not None:
        inside &= result.agent_active[: upto + 1]
    return np.asarray(pos[inside], dtype=np.float64)
