"""Sensor-footprint coverage of a run: the share of the free area seen so far, and friends.

A point of the free space is *seen* at time ``t`` when some agent's path up to ``t`` came
within the sensor radius ``r`` of it. On a regular grid of cells (the free cells are those whose
centre lies outside every static obstacle), :class:`CoverageGrid` stamps the disc (ball in 3-D)
of radius ``r`` around every path sample onto a boolean grid, vectorised over samples with a
fixed stencil of cell offsets, and remembers the first time each cell was seen; the coverage
curve ``coverage(t)`` and the times to 50 / 90 % follow from those first times. Samples are the
recorded positions, so with ``record_every = 1`` (steps of ``u_max dt``, much shorter than ``r``)
the stamped discs cover the swept tube up to ``(u_max dt)^2 / (8 r)``.

Moving obstacles do not take area away (they move on); only static ones do: circles and
spheres, and shaped obstacles and maps (:func:`shape_blocker`). The grid covers the domain
``[0, L]`` of the engine; a result in a map's frame is shifted back by its ``origin`` first.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
#: Which points ``(P, n)`` lie inside a static obstacle other than a circle (``(P,)`` bool).
Blocker = Callable[[FloatArray], NDArray[np.bool_]]

# Default cells per axis of the coverage grid.
DEFAULT_RESOLUTION = {2: 200, 3: 64}
# Samples stamped per vectorised chunk (bounds the temporary (chunk, stencil) arrays).
_CHUNK = 4096


def default_resolution(ndim: int) -> int:
    """Cells per axis of the coverage grid when none is given.

    Parameters
    ----------
    ndim
        Spatial dimension.

    Returns
    -------
    int
        200 in 2-D, 64 otherwise.
    """
    return DEFAULT_RESOLUTION.get(ndim, 64)


@dataclass
class CoverageGrid:
    """Incremental coverage of the free cells by discs of radius ``radius`` around samples.

    Parameters
    ----------
    upper
        Upper corner of the box ``[0, L]``.
    radius
        Sensor radius ``r > 0``.
    resolution
        Cells per axis (default :func:`default_resolution`).
    obstacle_centers, obstacle_radii
        Static obstacles ``(M, n)`` and ``(M,)``; cells whose centre is inside one are not
        free (not counted).
    blocked
        Further cells that are not free: those whose centre it marks (static shapes and maps,
        see :func:`shape_blocker`).

    Raises
    ------
    ValueError
        If ``radius`` is not finite and positive, or ``resolution < 2``.
    """

    upper: FloatArray
    radius: float
    resolution: int | None = None
    obstacle_centers: FloatArray | None = None
    obstacle_radii: FloatArray | None = None
    blocked: Blocker | None = field(default=None, repr=False)
    free: NDArray[np.bool_] = field(init=False, repr=False)
    first_seen: FloatArray = field(init=False, repr=False)
    shape: tuple[int, ...] = field(init=False, repr=False)
    h: FloatArray = field(init=False, repr=False)
    centres: FloatArray = field(init=False, repr=False)
    n_free: int = field(init=False, repr=False)
    _pad: int = field(init=False, repr=False)
    _padded: FloatArray = field(init=False, repr=False)
    _strides: NDArray[np.int64] = field(init=False, repr=False)
    _off_flat: NDArray[np.int64] = field(init=False, repr=False)
    _off_h: FloatArray = field(init=False, repr=False)
    _off_sq: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.upper = np.asarray(self.upper, dtype=float)
        n = self.upper.size
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"sensor radius must be finite and > 0, got {self.radius}")
        res = default_resolution(n) if self.resolution is None else int(self.resolution)
        if res < 2:
            raise ValueError(f"coverage resolution must be >= 2 cells per axis, got {res}")
        self.resolution = res
        self.shape = (res,) * n
        self.h = self.upper / res
        axes = [(np.arange(res) + 0.5) * self.h[i] for i in range(n)]
        mesh = np.meshgrid(*axes, indexing="ij")
        self.centres = np.stack([g.ravel() for g in mesh], axis=1)
        free = np.ones(self.centres.shape[0], dtype=bool)
        c = self.obstacle_centers
        r = self.obstacle_radii
        if c is not None and r is not None and np.asarray(r).size:
            c = np.asarray(c, dtype=float).reshape(-1, n)
            r = np.asarray(r, dtype=float).ravel()
            for i in range(0, self.centres.shape[0], 65536):  # bounded temporaries
                d = self.centres[i : i + 65536, None, :] - c[None]
                free[i : i + 65536] = np.all(np.einsum("pmi,pmi->pm", d, d) >= r * r, axis=1)
        if self.blocked is not None:
            free &= ~np.asarray(self.blocked(self.centres), dtype=bool)
        self.free = free
        self.n_free = int(free.sum())
        # stencil: every cell offset that a disc around a point of the centre cell can reach
        k = int(np.ceil(self.radius / self.h.min())) + 1
        offs = np.stack(
            [g.ravel() for g in np.meshgrid(*([np.arange(-k, k + 1)] * n), indexing="ij")],
            axis=1,
        )
        gap = np.maximum(np.abs(offs) - 1, 0) * self.h
        offs = offs[np.einsum("ki,ki->k", gap, gap) <= self.radius**2]
        # The first times live on a grid padded by k cells on every side, so that stencils
        # never need a bounds check; the padding is dropped when reading.
        self._pad = k
        padded = res + 2 * k
        self._padded = np.full((padded,) * n, np.inf)
        strides = np.array([padded ** (n - 1 - i) for i in range(n)], dtype=np.int64)
        self._strides = strides
        self._off_flat = offs @ strides
        self._off_h = offs * self.h  # (S, n)
        self._off_sq = np.einsum("si,si->s", self._off_h, self._off_h)
        self.first_seen = self._padded[(slice(k, k + res),) * n]

    @property
    def free_area(self) -> float:
        """Measure of the free cells."""
        return float(self.n_free * np.prod(self.h))

    def add(self, points: ArrayLike, times: ArrayLike | float = 0.0) -> None:
        """Stamp the discs around ``points`` seen at ``times``; a cell keeps its earliest time.

        Parameters
        ----------
        points
            Sample positions ``(K, n)``; points with a NaN coordinate (inactive agents) are
            ignored.
        times
            Time of each sample, a scalar or ``(K,)``.
        """
        p = np.asarray(points, dtype=float).reshape(-1, self.upper.size)
        t = np.broadcast_to(np.asarray(times, dtype=float), (p.shape[0],))
        ok = np.all(np.isfinite(p), axis=1)
        p, t = p[ok], t[ok]
        res = int(self.shape[0])
        r2 = self.radius**2
        flat_seen = self._padded.reshape(-1)
        for i in range(0, p.shape[0], _CHUNK):
            pc, tc = p[i : i + _CHUNK], t[i : i + _CHUNK]
            base = np.clip(np.floor(pc / self.h).astype(np.int64), 0, res - 1)
            # |centre(base + o) - p|^2 = |o h|^2 + 2 (o h).f + |f|^2 with f = centre(base) - p
            f = (base + 0.5) * self.h - pc
            d2 = self._off_sq[None, :] + 2.0 * (f @ self._off_h.T)
            d2 += np.einsum("ki,ki->k", f, f)[:, None]
            hit = d2 <= r2
            cells = ((base + self._pad) @ self._strides)[:, None] + self._off_flat[None, :]
            np.minimum.at(flat_seen, cells[hit], np.broadcast_to(tc[:, None], hit.shape)[hit])

    def seen(self) -> NDArray[np.bool_]:
        """Whether each cell has been seen (free or not).

        Returns
        -------
        numpy.ndarray
            Boolean, one entry per cell, flattened in C order.
        """
        return np.asarray(np.isfinite(self.first_seen)).reshape(-1)

    def share(self, at: float = np.inf) -> float:
        """Share of the free cells seen by time ``at``.

        Parameters
        ----------
        at
            Time bound (default: all samples so far).

        Returns
        -------
        float
            In ``[0, 1]``; NaN if no cell is free.
        """
        if self.n_free == 0:
            return float("nan")
        first = self.first_seen.reshape(-1)
        seen = self.free & np.isfinite(first) & (first <= at)
        return float(np.count_nonzero(seen) / self.n_free)

    def curve(self, times: ArrayLike) -> FloatArray:
        """``coverage(t)``, the share of the free cells first seen at or before each time.

        Parameters
        ----------
        times
            Times, any shape.

        Returns
        -------
        numpy.ndarray
            Shares, the shape of ``times`` (non-decreasing in ``t``); NaN if no cell is free.
        """
        t = np.asarray(times, dtype=float)
        if self.n_free == 0:
            return np.full(t.shape, np.nan)
        first = self.first_seen.reshape(-1)[self.free]
        first = np.sort(first[np.isfinite(first)])
        return np.asarray(np.searchsorted(first, t, side="right") / self.n_free)


def coverage_curve(
    t: ArrayLike,
    positions: ArrayLike,
    upper: ArrayLike,
    radius: float,
    obstacle_centers: ArrayLike | None = None,
    obstacle_radii: ArrayLike | None = None,
    resolution: int | None = None,
    blocked: Blocker | None = None,
) -> tuple[FloatArray, CoverageGrid]:
    """``coverage(t_i)`` of a recorded run and the grid behind it.

    Parameters
    ----------
    t
        Recorded times ``(S+1,)``.
    positions
        Recorded positions ``(S+1, N, n)`` (NaN for inactive agents).
    upper, radius, obstacle_centers, obstacle_radii, resolution, blocked
        As :class:`CoverageGrid` (static obstacles only).

    Returns
    -------
    (numpy.ndarray, CoverageGrid)
        ``coverage(t_i)`` ``(S+1,)`` and the grid with every sample stamped.
    """
    tt = np.asarray(t, dtype=float)
    x = np.asarray(positions, dtype=float)
    grid = CoverageGrid(
        np.asarray(upper, dtype=float),
        float(radius),
        resolution,
        None if obstacle_centers is None else np.asarray(obstacle_centers, dtype=float),
        None if obstacle_radii is None else np.asarray(obstacle_radii, dtype=float),
        blocked,
    )
    grid.add(x.reshape(-1, x.shape[-1]), np.repeat(tt, x.shape[1]))
    return grid.curve(tt), grid


def time_to_share(t: ArrayLike, share: ArrayLike, level: float) -> float:
    """First recorded time with ``share >= level``.

    Parameters
    ----------
    t
        Recorded times.
    share
        Coverage at those times.
    level
        Share to reach, e.g. 0.5.

    Returns
    -------
    float
        The time; NaN if never reached.
    """
    tt = np.asarray(t, dtype=float)
    s = np.asarray(share, dtype=float)
    hit = np.flatnonzero(s >= level)
    return float(tt[hit[0]]) if hit.size else float("nan")


def min_agent_distance(positions: ArrayLike) -> FloatArray:
    """Smallest distance between two agents at each record ``(S+1,)`` (inf for one agent).

    Parameters
    ----------
    positions
        ``(S+1, N, n)``; NaN rows (inactive agents) are ignored.

    Returns
    -------
    numpy.ndarray
        ``(S+1,)``; inf where fewer than two agents are active.
    """
    x = np.asarray(positions, dtype=float)
    steps, n_agents = x.shape[:2]
    out = np.full(steps, np.inf)
    if n_agents < 2:
        return out
    a, b = np.triu_indices(n_agents, 1)
    chunk = max(1, 2_000_000 // max(a.size, 1))
    for i in range(0, steps, chunk):
        d = x[i : i + chunk, a] - x[i : i + chunk, b]
        dist = np.sqrt(np.einsum("spi,spi->sp", d, d))
        out[i : i + chunk] = np.where(np.isnan(dist), np.inf, dist).min(axis=1)
    return out


def run_metrics(
    t: ArrayLike,
    positions: ArrayLike,
    phi: ArrayLike,
    upper: ArrayLike,
    obstacle_centers: ArrayLike,
    obstacle_radii: ArrayLike,
    radius: float,
    phi_times: ArrayLike = (),
    resolution: int | None = None,
    agent_radius: float = 0.0,
    blocked: Blocker | None = None,
) -> tuple[dict[str, Any], dict[str, FloatArray]]:
    """Every per-run figure of a study, and the curves behind them.

    Parameters
    ----------
    t, positions, phi
        Recorded times ``(S+1,)``, positions ``(S+1, N, n)`` and ``phi(t)`` ``(S+1,)``.
    upper
        Upper corner of the box.
    obstacle_centers
        ``(S+1, M, n)`` recorded centres (moving obstacles) or ``(M, n)``.
    obstacle_radii
        ``(M,)``.
    radius
        Sensor radius.
    phi_times
        Times at which ``phi`` is reported (the closest record; NaN for a time after the last
        record by more than half the interval between records).
    resolution
        Cells per axis of the coverage grid.
    agent_radius
        Two agents closer than twice this collide (0: only coincident agents).
    blocked
        Cells that static shapes and map walls take away (:func:`shape_blocker`), in the
        frame of ``positions``.

    Returns
    -------
    (dict, dict)
        Scalars (``coverage_final``, ``t_cov50``, ``t_cov90``, ``phi_final``, ``phi_at_<t>``,
        ``min_obstacle_clearance``, ``min_agent_distance``, ``samples_inside_obstacles``,
        ``agent_collisions``) and curves (``t``, ``coverage``, ``phi``).
    """
    tt = np.asarray(t, dtype=float)
    x = np.asarray(positions, dtype=float)
    ph = np.asarray(phi, dtype=float)
    radii = np.asarray(obstacle_radii, dtype=float).ravel()
    c = np.asarray(obstacle_centers, dtype=float)
    if c.ndim == 2:
        c = np.broadcast_to(c, (tt.size, *c.shape))
    static = np.all(c == c[:1], axis=(0, 2)) if radii.size else np.zeros(0, dtype=bool)
    share, _ = coverage_curve(
        tt, x, upper, radius, c[0][static], radii[static], resolution=resolution, blocked=blocked
    )
    out: dict[str, Any] = {
        "coverage_final": float(share[-1]),
        "t_cov50": time_to_share(tt, share, 0.5),
        "t_cov90": time_to_share(tt, share, 0.9),
        "phi_final": float(ph[-1]),
    }
    # a time after the last record by more than half a record's interval has no value (it was
    # phi at the end under the name of a later time)
    half = 0.5 * float(tt[-1] - tt[-2]) if tt.size > 1 else 0.0
    for when in np.asarray(phi_times, dtype=float).ravel():
        i = int(np.argmin(np.abs(tt - when)))
        late = when > tt[-1] + half * (1.0 + 1e-9)
        out[f"phi_at_{when:g}"] = float("nan") if late else float(ph[i])
    inside = 0
    min_clear = float("inf")
    if radii.size:
        for i in range(0, tt.size, 2048):
            d = x[i : i + 2048, :, None, :] - c[i : i + 2048, None, :, :]
            gap = np.sqrt(np.einsum("snmi,snmi->snm", d, d)) - radii
            gap = np.where(np.isnan(gap), np.inf, gap)
            min_clear = min(min_clear, float(gap.min()))
            inside += int((gap < 0).any(axis=2).sum())
    dmin = min_agent_distance(x)
    out.update(
        {
            "min_obstacle_clearance": min_clear,
            "samples_inside_obstacles": inside,
            "min_agent_distance": float(dmin.min()),
            "agent_collisions": int((dmin < 2.0 * agent_radius).sum()) if agent_radius > 0 else 0,
        }
    )
    return out, {"t": tt, "coverage": share, "phi": ph}


# Coverage of a run summary uses at most this many path samples (records are thinned evenly
# beyond it, and the summary says by how much).
MAX_SUMMARY_SAMPLES = 4_000_000


def shape_blocker(
    shapes: Any, offsets: ArrayLike | None = None, shift: ArrayLike | None = None
) -> Blocker | None:
    """The cells the static ones of ``shapes`` take away from the free area.

    Parameters
    ----------
    shapes
        A :class:`~ergocover.geometry.shapes.ShapeSet` (or ``None``).
    offsets
        The recorded translations ``(S+1, K, n)`` of the shapes (``Result.shape_offsets``),
        or ``None`` if none moves: a shape that moves takes no area away.
    shift
        Added to the grid's points before the shapes are asked (``origin`` when the shapes
        are in a map's frame and the grid in the engine's).

    Returns
    -------
    callable or None
        ``blocked(points)``: whether each point is inside a static shape; ``None`` when
        there is none.
    """
    if shapes is None or not len(shapes):
        return None
    static = (
        np.ones(len(shapes), dtype=bool)
        if offsets is None
        else np.all(np.asarray(offsets) == 0.0, axis=(0, 2))
    )
    if not static.any():
        return None
    add = None if shift is None else np.asarray(shift, dtype=float)

    def blocked(points: FloatArray) -> NDArray[np.bool_]:
        q = points if add is None else points + add[: points.shape[1]]
        out = np.zeros(q.shape[0], dtype=bool)
        for i in range(0, q.shape[0], 65536):  # bounded temporaries
            d, _ = shapes.distance_normal(q[i : i + 65536])
            out[i : i + 65536] = np.any(d[:, static] < 0.0, axis=1)
        return out

    return blocked


def coverage_of_result(
    result: Any, radius: float, blocked: Blocker | None = None
) -> tuple[FloatArray, FloatArray, int]:
    """``(t, coverage(t), thinning)`` of a :class:`~ergocover.sim.results.Result`.

    Static obstacles take area away, moving ones do not. Records are thinned by an integer
    factor so that at most :data:`MAX_SUMMARY_SAMPLES` path samples are stamped (the last
    record is always kept).

    Parameters
    ----------
    result
        The result (in a map's frame if it has an ``origin``).
    radius
        Sensor radius.
    blocked
        Cells the static shapes take away too, in the engine's frame (:func:`shape_blocker`).

    Returns
    -------
    tuple
        The kept record times, ``coverage`` at them, and the thinning factor (1: every record).
    """
    t = np.asarray(result.t, dtype=float)
    x = np.asarray(result.positions, dtype=float)
    centers = np.asarray(result.obstacle_centers, dtype=float)
    origin = getattr(result, "origin", None)
    if origin is not None:  # the grid is the engine's [0, L]
        shift = np.asarray(origin, dtype=float)[: x.shape[-1]]
        x = x - shift
        centers = centers - shift
    radii = np.asarray(result.obstacle_radii, dtype=float)
    samples = max(1, x.shape[0] * x.shape[1])
    every = max(1, int(np.ceil(samples / MAX_SUMMARY_SAMPLES)))
    keep = np.unique(np.append(np.arange(0, t.size, every), t.size - 1))
    domain = result.domain
    upper = domain.upper if domain is not None else np.nanmax(x.reshape(-1, x.shape[-1]), axis=0)
    static = np.all(centers == centers[:1], axis=(0, 2)) if radii.size else np.zeros(0, dtype=bool)
    share, _ = coverage_curve(
        t[keep],
        x[keep],
        upper,
        radius,
        centers[0][static] if radii.size else None,
        radii[static] if radii.size else None,
        blocked=blocked,
    )
    return t[keep], share, every


def with_coverage(result: Any, radius: float, shapes: Any = None) -> Any:
    """``result`` with the coverage figures added to its summary (see :func:`coverage_of_result`).

    Parameters
    ----------
    result
        The run (a :class:`~ergocover.sim.results.Result`); its summary is replaced in place.
    radius
        Sensor radius.
    shapes
        The run's :class:`~ergocover.geometry.shapes.ShapeSet` in the engine's frame
        (``Problem.shapes``): its static shapes and map take area away.

    Returns
    -------
    Result
        ``result`` itself. The summary gains ``sensor_radius``, ``coverage_final`` (share of
        the free area seen by the end), ``t_cov50`` and ``t_cov90`` (first recorded times of
        50 % and 90 %; NaN, written as ``null``, if not reached) and ``coverage_thinning``
        (1: every record was used).
    """
    from dataclasses import replace

    blocked = shape_blocker(shapes, getattr(result, "shape_offsets", None))
    t, share, every = coverage_of_result(result, radius, blocked)
    figures = {
        "sensor_radius": float(radius),
        "coverage_final": float(share[-1]) if share.size else float("nan"),
        "t_cov50": time_to_share(t, share, 0.5),
        "t_cov90": time_to_share(t, share, 0.9),
        "coverage_thinning": int(every),
    }
    summary = result.summary
    result.summary = replace(summary, extra={**summary.extra, **figures})
    return result
