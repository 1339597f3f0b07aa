"""``lawnmower``: boustrophedon sweeps of the free space, split between the agents (2-D).

The classical coverage baseline. At the first step (and again whenever the team changes) the
free space is cut into one vertical strip per agent, of equal free area, assigned from left to
right in the order of the agents' abscissae. Each agent sweeps its strip in vertical lanes no
further apart than ``2 r (1 - overlap)`` for the sensor radius ``r``, alternating up and down;
a lane interrupted by an obstacle is split into its free runs, and the moves between runs and
lanes follow shortest paths on an 8-connected grid of cells whose centres keep a clearance from
every keep-out ball and from the margins of shapes and map walls (so the route goes *around*
obstacles and through doors, :class:`Walls`). A last *mop-up* tour visits, in
nearest-first order, the free cells the lanes left more than ``r`` away (typically beside
obstacles), so that every free cell reachable within ``r`` is seen. The agent then follows its
route at full speed and, at its end, sweeps it back (ping-pong) until the run ends.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import scipy.spatial
from numpy.typing import NDArray

from ergocover.control.peers._base import FloatArray, PeerController, StepContext
from ergocover.core.errors import ConfigurationError
from ergocover.geometry.shapes import ShapeSet

IntArray = NDArray[np.int_]


@dataclass(frozen=True)
class _Grid:
    """The planning grid: cell centres, free cells and their 8-connected graph."""

    shape: tuple[int, int]
    h: FloatArray  # (2,) cell sizes
    centres: FloatArray  # (P, 2), row-major over (ix, iy)
    free: NDArray[np.bool_]  # (P,)
    graph: scipy.sparse.csr_matrix

    def index(self, ix: IntArray, iy: IntArray) -> IntArray:
        return np.asarray(ix * self.shape[1] + iy)

    def cell_of(self, points: FloatArray) -> IntArray:
        ij = np.floor(points / self.h).astype(int)
        ij = np.clip(ij, 0, np.array(self.shape) - 1)
        return self.index(ij[:, 0], ij[:, 1])


@dataclass(frozen=True)
class Walls:
    """Shaped obstacles and map walls for the planner: where the route may go.

    Parameters
    ----------
    shapes
        The shapes (occupancy maps included).
    offsets
        Their translations when the route is planned (``None``: at rest).
    """

    shapes: ShapeSet
    offsets: FloatArray | None = None

    def clear(self, points: FloatArray, slack: float) -> NDArray[np.bool_]:
        """Whether each point lies at least ``margin + slack`` outside every shape.

        Parameters
        ----------
        points
            ``(P, 2)`` points.
        slack
            Distance beyond each shape's margin.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` booleans.
        """
        if not points.shape[0]:
            return np.zeros(0, dtype=bool)
        reach = self.shapes.margins + slack
        d, _ = self.shapes.distance_normal(points, self.offsets, within=reach)
        return np.asarray(np.all(d >= reach[None], axis=1))

    def outside(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether each point lies outside every shape (its surface, not its margin).

        Parameters
        ----------
        points
            ``(P, 2)`` points.

        Returns
        -------
        numpy.ndarray
            ``(P,)`` booleans.
        """
        if not points.shape[0]:
            return np.zeros(0, dtype=bool)
        d, _ = self.shapes.distance_normal(points, self.offsets, within=0.0)
        return np.asarray(np.all(d >= 0.0, axis=1))


def _segment_clearance(a: FloatArray, b: FloatArray, centers: FloatArray) -> FloatArray:
    """Distance from each centre to the segment ``ab``, ``(M,)``."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((centers - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(centers))
    closest = a + t[:, None] * ab
    return np.asarray(np.sqrt(((centers - closest) ** 2).sum(axis=1)))


def _build_grid(
    upper: FloatArray,
    cell: float,
    centers: FloatArray,
    keepout: FloatArray,
    clearance: float,
    walls: Walls | None = None,
) -> _Grid:
    shape = (max(2, int(np.ceil(upper[0] / cell))), max(2, int(np.ceil(upper[1] / cell))))
    h = upper / np.array(shape)
    ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    centres = np.stack([(ix.ravel() + 0.5) * h[0], (iy.ravel() + 0.5) * h[1]], axis=1)
    free = np.ones(centres.shape[0], dtype=bool)
    if centers.shape[0]:
        d = np.sqrt(((centres[:, None, :] - centers[None]) ** 2).sum(axis=-1))
        free = np.all(d >= keepout[None] + clearance, axis=1)
    if walls is not None:  # cell centres this far from a shape's margin, as from the circles
        free[free] = walls.clear(centres[free], clearance)
    f = free.reshape(shape)
    rows: list[IntArray] = []
    cols: list[IntArray] = []
    wts: list[FloatArray] = []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        x0 = slice(0, shape[0] - dx)
        x1 = slice(dx, shape[0])
        y0 = slice(max(0, -dy), shape[1] - max(0, dy))
        y1 = slice(max(0, dy), shape[1] - max(0, -dy))
        ok = f[x0, y0] & f[x1, y1]
        if dx and dy:  # no corner cutting: both orthogonal neighbours free too
            ok &= f[x1, y0] & f[x0, y1]
        a = ix[x0, y0][ok] * shape[1] + iy[x0, y0][ok]
        b = ix[x1, y1][ok] * shape[1] + iy[x1, y1][ok]
        w = float(np.hypot(dx * h[0], dy * h[1]))
        rows += [a, b]
        cols += [b, a]
        wts += [np.full(a.size, w), np.full(a.size, w)]
    n = centres.shape[0]
    graph = scipy.sparse.csr_matrix(
        (np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    return _Grid(shape, h, centres, free, graph)


class _Planner:
    """Shortest grid paths between cells, with line-of-sight shortcuts."""

    def __init__(
        self,
        grid: _Grid,
        centers: FloatArray,
        keepout: FloatArray,
        slack: float,
        walls: Walls | None = None,
    ):
        self.grid = grid
        self.walls = walls
        self.centers = centers
        self.keepout = keepout
        self.slack = slack
        self._cache: dict[int, tuple[FloatArray, IntArray]] = {}
        free_idx = np.flatnonzero(grid.free)
        self.free_idx = free_idx
        self.tree = scipy.spatial.cKDTree(grid.centres[free_idx])

    def nearest_free(self, points: FloatArray) -> IntArray:
        _, k = self.tree.query(points)
        return np.asarray(self.free_idx[np.asarray(k)])

    def dijkstra(self, source: int) -> tuple[FloatArray, IntArray]:
        hit = self._cache.get(source)
        if hit is None:
            dist, pred = scipy.sparse.csgraph.dijkstra(
                self.grid.graph, indices=source, return_predecessors=True
            )
            hit = (np.asarray(dist), np.asarray(pred))
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[source] = hit
        return hit

    def path(self, a: int, b: int) -> FloatArray | None:
        """Cell centres from ``a`` to ``b`` (both included), shortcut; ``None``: unreachable."""
        if a == b:
            return self.grid.centres[[a]]
        dist, pred = self.dijkstra(a)
        if not np.isfinite(dist[b]):
            return None
        nodes = [b]
        while nodes[-1] != a:
            nodes.append(int(pred[nodes[-1]]))
        return self.shortcut(self.grid.centres[nodes[::-1]])

    def clear(self, p: FloatArray, q: FloatArray) -> bool:
        """Whether the segment ``pq`` keeps ``slack`` from every keep-out ball and shape margin
        (shapes: sampled at a quarter of a cell)."""
        if self.centers.shape[0] and not np.all(
            _segment_clearance(p, q, self.centers) >= self.keepout + self.slack
        ):
            return False
        if self.walls is None:
            return True
        step = 0.25 * float(self.grid.h.min())
        k = max(2, int(np.ceil(float(np.linalg.norm(q - p)) / step)) + 1)
        samples = p + np.linspace(0.0, 1.0, k)[:, None] * (q - p)
        return bool(self.walls.clear(samples, self.slack).all())

    def shortcut(self, pts: FloatArray) -> FloatArray:
        out = [pts[0]]
        i = 0
        n = len(pts)
        while i < n - 1:
            j = n - 1
            while j > i + 1 and not self.clear(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return np.array(out)


def _free_runs(column: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``(first, last)`` rows of each run of free cells in a column, bottom to top."""
    padded = np.concatenate([[False], column, [False]]).astype(int)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(s), int(e) - 1) for s, e in zip(edges[::2], edges[1::2])]


def plan_routes(
    starts: FloatArray,
    upper: FloatArray,
    centers: FloatArray,
    keepout: FloatArray,
    radii: FloatArray,
    sensor_radius: float,
    overlap: float = 0.1,
    cell: float | None = None,
    min_clearance: float = 0.0,
    walls: Walls | None = None,
) -> list[FloatArray]:
    """The boustrophedon route of every agent (see the module docstring).

    Parameters
    ----------
    starts
        Agents' positions ``(N, 2)``, outside every keep-out ball.
    upper
        Upper corner of the box.
    centers, keepout, radii
        Obstacle centres ``(M, 2)``, keep-out radii and true radii ``(M,)``.
    sensor_radius
        ``r``: a point is seen when it is within ``r`` of the route.
    overlap
        Fraction of the footprint shared by neighbouring lanes (``0 <= overlap < 1``).
    cell
        Planning cell size (default: a sixth of the lane spacing).
    min_clearance
        Extra distance of every route vertex from the keep-out balls (e.g. one step
        ``u_max dt``, so that the safety filter rarely has to act).
    walls
        Shaped obstacles and map walls: the grid's free cells and the shortcuts keep the same
        clearance from their margins, so that routes go around walls and through doors
        (``None``: circles only).

    Returns
    -------
    list of numpy.ndarray
        One route ``(P_j, 2)`` per agent, starting at its position.
    """
    n_agents = starts.shape[0]
    spacing = 2.0 * sensor_radius * (1.0 - overlap)
    cell = spacing / 6.0 if cell is None else cell
    # cell centres this far from a keep-out ball keep the segments between neighbours outside it
    clearance = cell / np.sqrt(2.0) * 1.01 + min_clearance
    grid = _build_grid(upper, cell, centers, keepout, clearance, walls)
    if not grid.free.any():
        return [starts[[j]] for j in range(n_agents)]
    planner = _Planner(grid, centers, keepout, clearance / 2.0, walls)
    nx, ny = grid.shape
    start_cells = planner.nearest_free(starts)
    # the cells reachable from any agent
    reach = np.zeros(grid.free.size, dtype=bool)
    for c in np.unique(start_cells):
        reach |= np.isfinite(planner.dijkstra(int(c))[0])
    reach2 = reach.reshape(nx, ny)
    # strips of equal reachable free area, assigned in the order of the agents' abscissae
    cum = np.cumsum(reach2.sum(axis=1))
    total = max(int(cum[-1]), 1)
    bounds = [0]
    for k in range(1, n_agents):
        bounds.append(int(np.searchsorted(cum, total * k / n_agents)) + 1)
    bounds.append(nx)
    bounds = list(np.maximum.accumulate(np.clip(bounds, 0, nx)))
    order = np.argsort(starts[:, 0], kind="stable")
    legs: list[list[FloatArray]] = [[starts[[j]]] for j in range(n_agents)]
    ends = start_cells.copy()
    for rank, j in enumerate(order):
        ca, cb = bounds[rank], bounds[rank + 1]
        if cb <= ca:
            continue
        width = (cb - ca) * grid.h[0]
        n_lanes = max(1, int(np.ceil(width / spacing - 1e-9)))
        lane_x = ca * grid.h[0] + (np.arange(n_lanes) + 0.5) * width / n_lanes
        lane_cols = np.clip(np.floor(lane_x / grid.h[0]).astype(int), ca, cb - 1)
        if starts[j, 0] > 0.5 * (ca + cb) * grid.h[0]:
            lane_cols = lane_cols[::-1]
        up = starts[j, 1] < 0.5 * upper[1]
        current = int(start_cells[j])
        for col in lane_cols:
            runs = _free_runs(reach2[col])
            if not runs:
                continue
            if not up:
                runs = [(b, a) for a, b in runs[::-1]]
            for a, b in runs:
                first = int(grid.index(np.asarray(col), np.asarray(a)))
                last = int(grid.index(np.asarray(col), np.asarray(b)))
                leg = planner.path(current, first)
                if leg is None:
                    continue
                legs[j].append(leg)
                legs[j].append(grid.centres[[last]])
                current = last
            up = not up
        ends[j] = current
    # mop-up: points (on a grid twice as fine) outside the true obstacles that are still
    # further than r from every route
    fine = _build_grid(upper, cell / 2.0, centers[:0], keepout[:0], 0.0).centres
    cover_free = np.ones(fine.shape[0], dtype=bool)
    if centers.shape[0]:
        d = np.sqrt(((fine[:, None, :] - centers[None]) ** 2).sum(axis=-1))
        cover_free = np.all(d >= radii[None], axis=1)
    if walls is not None:  # the floor, not the walls, is to be seen
        cover_free[cover_free] = walls.outside(fine[cover_free])
    routes = [np.concatenate(leg) for leg in legs]
    todo = cover_free & ~_seen(fine, routes, sensor_radius, cell)
    # visit the nearest reachable free cell; only points it can see are worth the trip
    target = planner.nearest_free(fine)
    near = np.sqrt(((grid.centres[target] - fine) ** 2).sum(axis=1)) < sensor_radius
    todo &= near & reach[target]
    col_of = np.floor(fine[:, 0] / grid.h[0]).astype(int)
    owner = np.empty(fine.shape[0], dtype=int)
    for rank, j in enumerate(order):
        owner[(col_of >= bounds[rank]) & (col_of < bounds[rank + 1])] = j
    for j in range(n_agents):
        mine = np.flatnonzero(todo & (owner == j))
        current = int(ends[j])
        while mine.size:
            dist, _ = planner.dijkstra(current)
            best = int(mine[np.argmin(dist[target[mine]])])
            leg = (
                planner.path(current, int(target[best]))
                if np.isfinite(dist[target[best]])
                else None
            )
            if leg is None:
                mine = mine[mine != best]
                continue
            legs[j].append(leg)
            current = int(target[best])
            got = _seen(fine[mine], [leg], sensor_radius, cell)
            got |= mine == best
            mine = mine[~got]
    routes = [_dedupe(np.concatenate(leg)) for leg in legs]
    return routes


def _seen(
    points: FloatArray, routes: list[FloatArray], radius: float, step: float
) -> NDArray[np.bool_]:
    """Whether each point is within ``radius`` of some route (polylines sampled at ``step/2``)."""
    samples = []
    for r in routes:
        samples.append(r)
        if len(r) > 1:
            seg = np.diff(r, axis=0)
            length = np.sqrt((seg**2).sum(axis=1))
            k = np.maximum(1, np.ceil(length / (0.5 * step)).astype(int))
            rep = np.repeat(np.arange(len(seg)), k)
            frac = np.concatenate([np.arange(m) / m for m in k])
            samples.append(r[:-1][rep] + frac[:, None] * seg[rep])
    tree = scipy.spatial.cKDTree(np.concatenate(samples))
    dist, _ = tree.query(points, distance_upper_bound=radius)
    return np.asarray(dist < radius * (1.0 - 1e-9))


def _dedupe(route: FloatArray) -> FloatArray:
    keep = np.ones(len(route), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(route, axis=0)) > 1e-15, axis=1)
    return np.asarray(route[keep])


@dataclass
class LawnmowerController(PeerController):
    """Boustrophedon coverage behind the common safety layer (see the module docstring).

    Parameters
    ----------
    sensor_radius
        ``r`` of the footprint the lanes are spaced for (default ``0.05 * L_max``).
    overlap
        Fraction of the footprint shared by neighbouring lanes.
    cell
        Planning cell size (default: a sixth of the lane spacing).
    """

    method: ClassVar[str] = "lawnmower"

    sensor_radius: float | None = None
    overlap: float = 0.1
    cell: float | None = None
    _points: FloatArray | None = field(default=None, init=False, repr=False)
    _offsets: IntArray | None = field(default=None, init=False, repr=False)
    _index: IntArray | None = field(default=None, init=False, repr=False)
    _forward: NDArray[np.bool_] | None = field(default=None, init=False, repr=False)
    _plans: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.basis.ndim != 2:
            raise ConfigurationError(
                "lawnmower plans boustrophedon lanes in 2-D only; use another method in 3-D"
            )
        if self.sensor_radius is None:
            self.sensor_radius = 0.05 * float(self.basis.domain.upper.max())
        if not (np.isfinite(self.sensor_radius) and self.sensor_radius > 0):
            raise ConfigurationError(
                f"lawnmower: sensor_radius must be finite and > 0, got {self.sensor_radius}"
            )
        if not (0.0 <= self.overlap < 1.0):
            raise ConfigurationError(f"lawnmower: overlap must be in [0, 1), got {self.overlap}")
        if self.cell is not None and not (np.isfinite(self.cell) and self.cell > 0):
            raise ConfigurationError(f"lawnmower: cell must be finite and > 0, got {self.cell}")

    def routes(self) -> list[FloatArray]:
        """The current route of every agent.

        Returns
        -------
        list of numpy.ndarray
            One ``(W_j, n)`` array of waypoints per agent; empty before the first step.
        """
        if self._points is None or self._offsets is None:
            return []
        o = self._offsets
        return [self._points[o[j] : o[j + 1]] for j in range(len(o) - 1)]

    def _plan(self, x: FloatArray, centers: FloatArray, offsets: FloatArray | None) -> None:
        obs = self.obstacles
        assert obs is not None and self.sensor_radius is not None
        routes = plan_routes(
            x,
            self.basis.domain.upper,
            centers,
            obs.keepout,
            obs.radii,
            self.sensor_radius,
            self.overlap,
            self.cell,
            min_clearance=self.step_length,
            walls=None if self.shapes is None else Walls(self.shapes, offsets),
        )
        self._points = np.concatenate(routes)
        self._offsets = np.concatenate([[0], np.cumsum([len(r) for r in routes])]).astype(int)
        # waypoint 0 is the start itself: head for waypoint 1 (or stay if the route is a point)
        self._index = np.minimum(self._offsets[:-1] + 1, self._offsets[1:] - 1)
        self._forward = np.ones(x.shape[0], dtype=bool)
        self._plans += 1

    def propose(self, ctx: StepContext) -> FloatArray:
        """Toward the current waypoint at full speed; the next waypoint once it is reached.

        Routes are planned at the first step and again whenever the team size changed; at
        either end of its route an agent turns back.

        Parameters
        ----------
        ctx
            Positions, obstacle centres and basis tables of this step.

        Returns
        -------
        numpy.ndarray
            Velocities ``(N, n)``: ``u_max`` toward the waypoint, or exactly onto it when it is
            within one step.
        """
        x, centers = ctx.positions, ctx.centers
        if self._index is None or self._index.shape[0] != x.shape[0]:
            self._plan(x, centers, None if ctx.world is None else ctx.world.offsets)
        pts, off, idx, fwd = self._points, self._offsets, self._index, self._forward
        assert pts is not None and off is not None and idx is not None and fwd is not None
        step = self.step_length
        d = pts[idx] - x
        dist = np.sqrt(np.einsum("ji,ji->j", d, d))
        arrive = dist <= step
        # next waypoint, reversing at either end of the route (ping-pong)
        lo, hi = off[:-1], off[1:] - 1
        nxt = idx + np.where(fwd, 1, -1)
        flip = arrive & ((nxt > hi) | (nxt < lo))
        fwd = np.where(flip, ~fwd, fwd)
        nxt = np.where(flip, idx + np.where(fwd, 1, -1), nxt)
        nxt = np.clip(nxt, lo, hi)
        self._index = np.where(arrive, nxt, idx)
        self._forward = fwd
        scale = np.where(arrive, 1.0 / self.dt, self.u_max / np.maximum(dist, 1e-300))
        return np.asarray(d * scale[:, None])

    def own_state(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {"plans": np.asarray(self._plans)}
        if self._points is not None:
            assert self._offsets is not None and self._index is not None
            assert self._forward is not None
            out.update(
                points=self._points, offsets=self._offsets, index=self._index, forward=self._forward
            )
        return out

    def load_own_state(self, state: dict[str, NDArray[Any]]) -> None:
        self._points = state.get("points")
        self._offsets = state.get("offsets")
        self._index = state.get("index")
        self._forward = state.get("forward")
        self._plans = int(state.get("plans", np.asarray(0)))

    def team_changed(self) -> None:
        self.load_own_state({"plans": np.asarray(self._plans)})  # re-plan at the next step

    def summary_figures(self) -> dict[str, Any]:
        lengths = [
            float(np.sqrt((np.diff(r, axis=0) ** 2).sum(axis=1)).sum()) for r in self.routes()
        ]
        return {
            "method": self.method,
            "lawnmower_plans": int(self._plans),
            "lawnmower_route_length": float(sum(lengths)),
        }
