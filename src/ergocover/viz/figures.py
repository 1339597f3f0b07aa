"""Figures of a result: trajectory snapshots (figures 3, 4, 7, 9) and phi(t) (figures 5, 6, 8, 10).

Every drawing function takes an optional matplotlib ``Axes`` and returns the artists it drew
(:class:`PanelArtists`, :class:`SnapshotArtists`, :class:`MetricArtists`), so that a figure
can be checked, restyled or embedded; :func:`save_snapshots`, :func:`save_metric` and
:func:`plot_all` write the PNGs of ``ergocover run`` and ``ergocover plot``.

What is drawn, and why:

* obstacles are vector disks where they are at the snapshot's time, with their keep-out circle
  (``radius + margin``) dashed, and the path of each moving obstacle faint; other shapes as
  themselves (polygons, rectangles, ellipses; boxes and ellipsoids in 3-D) with their keep-out
  curve dashed, and a map's blocked cells as a grey image (:mod:`ergocover.viz.shapes`); the
  axes are in the result's frame (a map's);
* the target density (light to darker green, with a colour bar; 1 is its mean) as if no
  obstacle were there (the stored density grid is masked where the obstacles *started*;
  drawing it as it is would show phantom obstacles where moving ones began); a uniform target
  is not drawn;
* agent trails, a square at each start and a disk at the current position, a grey cross for an
  agent that failed; one distinct colour per agent; with a pair keep-out the markers are no
  larger than it at the axes' scale (with a floor, so that they stay visible);
* every recorded sample inside an obstacle as a red ``x`` (the point of figure 4);
* 3-D runs as three labelled projections (x-y, x-z, y-z) and a 3-D view, where each sphere's
  keep-out is its dashed outline;
* axis labels with units where the scenario has them (a map's metres);
* a legend of what is drawn, and a red note in the title of a partial run.

matplotlib is imported inside the functions, so importing this module stays cheap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ergocover.core.errors import OutputError
from ergocover.sim.results import Result, atomic_write
from ergocover.viz import density, shapes, style

_DPI = 110


@dataclass
class PanelArtists:
    """The artists of one snapshot panel (one time, one projection or the 3-D view).

    Parameters
    ----------
    ax
        The axes.
    index, t
        The record drawn and its time.
    projection
        The two coordinates shown, e.g. ``(0, 2)`` for x-z; ``None`` for the 3-D view.
    obstacles
        One patch per obstacle (a disk; a surface in the 3-D view).
    keepout
        The dashed keep-out circles (one collection; in the 3-D view a list of the spheres'
        dashed outlines), or ``None``.
    obstacle_paths
        Faint lines of the moving obstacles' paths.
    trails
        One line per agent.
    starts, ends, failed, inside
        Scatter collections: start squares, current positions of active agents, crosses of
        failed agents, red ``x`` of samples inside obstacles (``None`` when empty).
    density
        The target density image, or ``None`` (a uniform target, or a 3-D panel).
    shapes
        Faces and dashed keep-out curves of the shaped obstacles (polygons, ellipses, boxes).
    map_image
        The map's blocked cells as a grey image, or ``None``.
    """

    ax: Any
    index: int
    t: float
    projection: tuple[int, int] | None
    obstacles: list[Any] = field(default_factory=list)
    keepout: Any = None
    obstacle_paths: list[Any] = field(default_factory=list)
    trails: list[Any] = field(default_factory=list)
    starts: Any = None
    ends: Any = None
    failed: Any = None
    inside: Any = None
    density: Any = None
    shapes: list[Any] = field(default_factory=list)
    map_image: Any = None


@dataclass
class SnapshotArtists:
    """What :func:`plot_snapshots` drew.

    Parameters
    ----------
    figure
        The figure.
    panels
        Per snapshot time, the panels (one in 2-D; x-y, x-z, y-z and the 3-D view in 3-D).
    legend
        The legend.
    title
        The figure title (its text ends with the partial-run note if the run is partial).
    colorbar
        The colour bar of the target density, or ``None`` when no panel draws it.
    """

    figure: Any
    panels: list[list[PanelArtists]]
    legend: Any
    title: Any
    colorbar: Any = None


@dataclass
class MetricArtists:
    """What :func:`plot_metric` drew.

    Parameters
    ----------
    figure, ax
        The figure and axes.
    line
        The ``phi(t)`` curve.
    events
        One vertical line per agent event (fail or join), labelled.
    event_labels
        Their text labels.
    legend, title
        The legend and the axes title.
    coverage
        The ``coverage(t)`` curve on the right axis (runs whose summary has a
        ``sensor_radius``), or ``None``.
    """

    figure: Any
    ax: Any
    line: Any
    events: list[Any]
    event_labels: list[Any]
    legend: Any
    title: Any
    coverage: Any = None


# ---------------------------------------------------------------------------- snapshot panels
def snapshot_indices(result: Result, times: Sequence[float] | None = None) -> list[int]:
    """Record indices closest to ``times`` (default ``0``, ``T/2`` and ``T``).

    Parameters
    ----------
    result
        The result.
    times
        Wanted times.

    Returns
    -------
    list of int
    """
    t_end = float(result.t[-1])
    wanted = (0.0, 0.5 * t_end, t_end) if times is None else tuple(times)
    return [int(np.argmin(np.abs(result.t - w))) for w in wanted]


def _first_positions(result: Result, index: int) -> np.ndarray:
    """Each agent's first finite (joined) position up to record ``index``; NaN if none."""
    pos = result.positions[: index + 1]
    ok = np.all(np.isfinite(pos), axis=2)
    if result.agent_active is not None:
        ok &= result.agent_active[: index + 1]
    first = np.argmax(ok, axis=0)
    out = pos[first, np.arange(pos.shape[1])].copy()
    out[~ok.any(axis=0)] = np.nan
    return np.asarray(out)


def _agent_state(result: Result, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Masks ``(active, failed)`` of the agents at record ``index``."""
    n = result.positions.shape[1]
    finite = np.all(np.isfinite(result.positions[index]), axis=1)
    if result.agent_active is None:
        return finite, np.zeros(n, dtype=bool)
    act = result.agent_active
    active = act[index] & finite
    failed = ~act[index] & act[: index + 1].any(axis=0)
    return active, failed


def draw_snapshot(
    ax: Any,
    result: Result,
    index: int,
    projection: tuple[int, int] = (0, 1),
) -> PanelArtists:
    """Draw the run up to record ``index`` on ``ax``, seen along the remaining axis.

    Parameters
    ----------
    ax
        A 2-D matplotlib ``Axes``.
    result
        The result (with a domain).
    index
        The record shown: obstacles where they are at ``t[index]``, trails up to it.
    projection
        The coordinates on the horizontal and vertical axis: ``(0, 1)`` is x-y (the plane of a
        2-D run); ``(0, 2)`` and ``(1, 2)`` are the x-z and y-z projections of a 3-D run.

    Returns
    -------
    PanelArtists
        Every artist drawn.
    """
    from matplotlib.collections import PatchCollection

    domain = result.require_domain()
    i, j = projection
    lengths = domain.lengths
    lo = style.frame_lower(result)
    panel = PanelArtists(ax=ax, index=index, t=float(result.t[index]), projection=projection)
    colors = style.agent_colors(result.positions.shape[1])
    if result.ndim == 2:
        panel.density = density.add_density(ax, result, zorder=0)
    centers = result.obstacle_centers[index]
    past = result.obstacle_centers[: index + 1]
    radii = result.obstacle_radii
    margins = shapes.circle_margins(result)
    for m, r in enumerate(radii):
        if np.ptp(past[:, m, i]) > 0 or np.ptp(past[:, m, j]) > 0:
            (line,) = ax.plot(past[:, m, i], past[:, m, j], color="red", alpha=0.2, lw=0.8)
            line.set_zorder(1)
            panel.obstacle_paths.append(line)
        patch = style.obstacle_patch(centers[m, [i, j]], float(r), zorder=2)
        ax.add_patch(patch)
        panel.obstacles.append(patch)
    if margins is not None and radii.size and np.any(margins > 0):
        rings = [
            style.keepout_patch(centers[m, [i, j]], float(radii[m] + margins[m]))
            for m in range(radii.size)
        ]
        panel.keepout = ax.add_collection(PatchCollection(rings, match_original=True, zorder=2.5))
    world = shapes.world(result)
    if world is not None:
        from ergocover.viz.shapes import add_map_image, add_shapes

        panel.map_image = add_map_image(ax, world)
        faces, curves = add_shapes(ax, world, result, index, None if result.ndim == 2 else (i, j))
        panel.shapes = faces + curves
    pos = result.positions[: index + 1]
    for a in range(pos.shape[1]):
        (line,) = ax.plot(pos[:, a, i], pos[:, a, j], color=colors[a], lw=0.6, zorder=3)
        panel.trails.append(line)
    first = _first_positions(result, index)
    has_start = np.all(np.isfinite(first), axis=1)
    panel.starts = ax.scatter(
        first[has_start, i],
        first[has_start, j],
        marker="s",
        s=22,
        facecolors="white",
        edgecolors=colors[has_start],
        linewidths=1.2,
        zorder=4,
    )
    active, failed = _agent_state(result, index)
    now = result.positions[index]
    panel.ends = ax.scatter(
        now[active, i], now[active, j], c=colors[active], s=22, edgecolors="k", zorder=5
    )
    if failed.any():
        panel.failed = ax.scatter(
            now[failed, i], now[failed, j], marker="X", s=40, c="none", edgecolors="0.45", zorder=5
        )
    inside = shapes.samples_inside(result, index)
    if len(inside):
        panel.inside = ax.scatter(
            inside[:, i], inside[:, j], marker="x", s=12, c=[style.INSIDE_COLOR], lw=0.8, zorder=6
        )
    ax.set_xlim(lo[i], lo[i] + lengths[i])
    ax.set_ylim(lo[j], lo[j] + lengths[j])
    ax.set_aspect("equal")
    ax.set_xlabel(style.axis_label(result, i))
    ax.set_ylabel(style.axis_label(result, j))
    fit_markers(panel, result)
    stamp = f"t = {result.t[index]:.3g} s"
    if result.ndim == 3:
        names = f"{style.AXIS_NAMES[i]}-{style.AXIS_NAMES[j]}"
        ax.set_title(f"{names} projection, {stamp}", fontsize=10)
    else:
        ax.set_title(stamp)
    return panel


def draw_snapshot_3d(ax: Any, result: Result, index: int) -> PanelArtists:
    """Draw a 3-D run up to record ``index`` on a 3-D ``Axes`` (``projection="3d"``).

    The view is orthographic, so that a sphere's outline is a circle: each sphere's keep-out
    (``radius + margin``) is drawn as its dashed outline for the view's angles (it does not
    follow an interactive rotation). The axes are shrunk a little so that the z label fits.

    Parameters
    ----------
    ax
        A ``mpl_toolkits.mplot3d`` axes.
    result
        A 3-D result.
    index
        The record shown.

    Returns
    -------
    PanelArtists
        With ``projection=None``; ``obstacles`` holds the sphere surfaces and ``keepout`` the
        dashed outlines (a list of lines, or ``None``).
    """
    domain = result.require_domain()
    lengths = domain.lengths
    panel = PanelArtists(ax=ax, index=index, t=float(result.t[index]), projection=None)
    colors = style.agent_colors(result.positions.shape[1])
    ax.set_proj_type("ortho")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    for c, r in zip(result.obstacle_centers[index], result.obstacle_radii):
        x, y, z = (c[:, None, None] + r * sphere)[:3]
        surf = ax.plot_surface(x, y, z, color=style.OBSTACLE_FACE[:3], alpha=0.35, lw=0)
        panel.obstacles.append(surf)
    margins = shapes.circle_margins(result)
    if margins is not None and np.any(margins > 0):
        edge = style.OBSTACLE_EDGE
        panel.keepout = [
            ax.plot(*_outline_3d(ax, c, float(r + m)), color=edge, lw=0.8, ls="--")[0]
            for c, r, m in zip(result.obstacle_centers[index], result.obstacle_radii, margins)
            if m > 0
        ]
    world = shapes.world(result)
    if world is not None:
        from ergocover.viz.shapes import surfaces_3d

        panel.shapes = surfaces_3d(ax, world, result, index)
    pos = result.positions[: index + 1]
    for a in range(pos.shape[1]):
        (line,) = ax.plot(pos[:, a, 0], pos[:, a, 1], pos[:, a, 2], color=colors[a], lw=0.6)
        panel.trails.append(line)
    first = _first_positions(result, index)
    ok = np.all(np.isfinite(first), axis=1)
    panel.starts = ax.scatter(
        *first[ok].T, marker="s", s=18, facecolors="white", edgecolors=colors[ok], depthshade=False
    )
    active, failed = _agent_state(result, index)
    now = result.positions[index]
    panel.ends = ax.scatter(*now[active].T, c=colors[active], s=18, edgecolors="k")
    if failed.any():
        panel.failed = ax.scatter(*now[failed].T, marker="X", s=30, c="none", edgecolors="0.45")
    inside = shapes.samples_inside(result, index)
    if len(inside):
        panel.inside = ax.scatter(*inside.T, marker="x", s=10, c=[style.INSIDE_COLOR])
    ax.set_xlim(0, lengths[0])
    ax.set_ylim(0, lengths[1])
    ax.set_zlim(0, lengths[2])
    ax.set_box_aspect(lengths, zoom=0.92)
    ax.set_xlabel(style.axis_label(result, 0), labelpad=-2)
    ax.set_ylabel(style.axis_label(result, 1), labelpad=-2)
    ax.set_zlabel(style.axis_label(result, 2), labelpad=-2)
    ax.tick_params(labelsize=8, pad=0)
    fit_markers(panel, result)
    ax.set_title(f"3-D view, t = {result.t[index]:.3g}", fontsize=10)
    return panel


def _outline_3d(ax: Any, center: Any, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The outline of a sphere seen from the camera of ``ax`` (orthographic): the circle of
    ``radius`` around ``center`` perpendicular to the view direction."""
    elev, azim = np.radians(ax.elev), np.radians(ax.azim)
    eye = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    a = np.array([-np.sin(azim), np.cos(azim), 0.0])  # horizontal, perpendicular to the eye
    b = np.cross(eye, a)
    t = np.linspace(0.0, 2.0 * np.pi, 73)
    pts = np.asarray(center, dtype=float)[:3, None] + radius * (
        np.outer(a, np.cos(t)) + np.outer(b, np.sin(t))
    )
    return pts[0], pts[1], pts[2]


def _points_per_unit_3d(ax: Any) -> float:
    """Points per unit of length of a 3-D ``Axes`` (the largest over its three edges)."""
    lo = np.array([ax.get_xlim()[0], ax.get_ylim()[0], ax.get_zlim()[0]])
    hi = np.array([ax.get_xlim()[1], ax.get_ylim()[1], ax.get_zlim()[1]])
    proj = np.asarray(ax.get_proj(), dtype=float)  # homogeneous: data -> the axes' 2-D plane
    best = 0.0
    for k in range(3):
        end = lo.copy()
        end[k] = hi[k]
        w = proj @ np.stack([np.r_[lo, 1.0], np.r_[end, 1.0]], axis=1)  # (4, 2)
        flat = (w[:2] / w[3]).T  # the two points in the axes' data plane
        (x0, y0), (x1, y1) = ax.transData.transform(flat)
        best = max(best, float(np.hypot(x1 - x0, y1 - y0)) / float(hi[k] - lo[k]))
    return best * 72.0 / ax.figure.dpi


def fit_markers(panel: PanelArtists, result: Result) -> None:
    """Size the agent markers of ``panel`` from the run's pair keep-out and the axes' current
    scale (:func:`~ergocover.viz.style.marker_points`); call again after a layout change.

    Parameters
    ----------
    panel
        A panel drawn by :func:`draw_snapshot` or :func:`draw_snapshot_3d`.
    result
        Its run.
    """
    ax = panel.ax
    if panel.projection is None:
        scale = _points_per_unit_3d(ax)
    else:
        ax.apply_aspect()
        scale = style.points_per_unit(ax)
    d = style.marker_points(result, scale)
    size, lw = style.marker_style(d)
    for art, k in ((panel.ends, 1.0), (panel.starts, 0.85), (panel.failed, 1.25)):
        if art is not None:
            art.set_sizes([size * k * k])
            art.set_linewidths([lw if art is not panel.starts else min(1.2, 1.5 * lw)])


# ---------------------------------------------------------------------------- whole figures
def _legend_for(panels: Sequence[PanelArtists]) -> list[Any]:
    return style.legend_handles(
        margins=any(p.keepout is not None or p.shapes for p in panels),
        map_cells=any(p.map_image is not None for p in panels),
        obstacles=any(p.obstacles or p.shapes for p in panels),
        inside=any(p.inside is not None for p in panels),
        obstacle_paths=any(p.obstacle_paths for p in panels),
        failed=any(p.failed is not None for p in panels),
    )


def _new_figure(figsize: tuple[float, float], pyplot: bool) -> Any:
    """A constrained-layout figure: through pyplot (shows in notebooks) or standalone (files)."""
    if pyplot:
        import matplotlib.pyplot as plt

        return plt.figure(figsize=figsize, layout="constrained")
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained", dpi=_DPI)  # the files' dpi: one layout


def plot_snapshots(
    result: Result,
    axes: Any = None,
    times: Sequence[float] | None = None,
    *,
    pyplot: bool = True,
) -> SnapshotArtists:
    """Draw the trajectories at ``times`` (default ``0``, ``T/2``, ``T``), with a legend.

    Parameters
    ----------
    result
        The result (with a domain).
    axes
        ``None`` for a new figure, or the axes to draw on: one 2-D ``Axes`` per time for a 2-D
        run (a single ``Axes`` for one time); for a 3-D run, per time three 2-D axes (x-y, x-z,
        y-z) and optionally a 3-D axes, as a ``(times, 3)`` or ``(times, 4)`` array.
    times
        Snapshot times (default ``0, T/2, T``; with ``axes`` of another length, that many
        times spread evenly over the run).
    pyplot
        Make the new figure through pyplot (``False``: a standalone figure, for files).

    Returns
    -------
    SnapshotArtists
        The figure, every panel's artists, the legend and the title.
    """
    ndim = result.ndim
    given = None if axes is None else np.asarray(axes, dtype=object).reshape(-1)
    if times is None and given is not None:
        # as many times as rows of axes (3-D: 4 axes per time if that divides, else 3)
        count = given.size if ndim == 2 else given.size // (4 if given.size % 4 == 0 else 3)
        if count != 3:
            times = list(np.linspace(0.0, float(result.t[-1]), max(count, 1)))
    idx = snapshot_indices(result, times)
    if given is None:
        if ndim == 3:
            fig = _new_figure((16.0, 3.9 * len(idx) + 1.0), pyplot)
            grid = np.empty((len(idx), 4), dtype=object)
            for r in range(len(idx)):
                for c in range(3):
                    grid[r, c] = fig.add_subplot(len(idx), 4, 4 * r + c + 1)
                grid[r, 3] = fig.add_subplot(len(idx), 4, 4 * r + 4, projection="3d")
        else:
            fig = _new_figure((4.0 * len(idx) + 0.4, 5.0), pyplot)
            grid = np.empty((len(idx), 1), dtype=object)
            for r in range(len(idx)):
                grid[r, 0] = fig.add_subplot(1, len(idx), r + 1)
        own = True
    else:
        cols = given.size // len(idx)
        fits = cols == 1 if ndim == 2 else cols in (3, 4)
        if given.size != cols * len(idx) or not fits:
            need = "one per time" if ndim == 2 else "3 or 4 per time (x-y, x-z, y-z, 3-D view)"
            raise OutputError(
                f"plot_snapshots: got {given.size} axes for {len(idx)} times; a {ndim}-D run "
                f"needs {need}"
            )
        grid = given.reshape(len(idx), cols)
        fig = grid[0, 0].figure
        own = False
    panels: list[list[PanelArtists]] = []
    for row, index in zip(grid, idx):
        drawn = []
        for c, ax in enumerate(row):
            if ndim == 2:
                drawn.append(draw_snapshot(ax, result, index))
            elif c < 3:
                drawn.append(draw_snapshot(ax, result, index, style.PROJECTIONS[c]))
            else:
                drawn.append(draw_snapshot_3d(ax, result, index))
        panels.append(drawn)
    flat = [p for row in panels for p in row]
    handles = _legend_for(flat)
    what = "agent trajectories"
    if ndim == 3:
        what += (
            " (x-y, x-z, y-z projections and a 3-D view; in a projection an agent can overlap "
            "an obstacle's disk without being inside the sphere)"
        )
    text, look = style.heading(result, what)
    if own:
        legend = fig.legend(
            handles=handles, loc="outside lower center", ncol=min(len(handles), 5), fontsize=9
        )
    else:
        legend = grid[-1, -1].legend(
            handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8
        )
    heading = fig.suptitle(text, **look)
    colorbar = None
    image = next((p.density for p in flat if p.density is not None), None)
    if image is not None:
        colorbar = fig.colorbar(
            image, ax=list(grid.ravel()), shrink=0.65, fraction=0.04, pad=0.02, aspect=22
        )
        colorbar.set_label(density.DENSITY_LABEL)
    # the marker sizes follow the axes' scale: measure it again once the layout is done
    fig.draw_without_rendering()
    for p in flat:
        fit_markers(p, result)
    return SnapshotArtists(
        figure=fig, panels=panels, legend=legend, title=heading, colorbar=colorbar
    )


def plot_metric(result: Result, ax: Any = None, *, pyplot: bool = True) -> MetricArtists:
    """Draw ``phi(t)`` (eq. 2) on log-log axes, with a line at each agent event.

    Parameters
    ----------
    result
        The result.
    ax
        The axes, or ``None`` for a new figure.
    pyplot
        Make the new figure through pyplot (``False``: standalone, for files).

    Returns
    -------
    MetricArtists
        The figure, axes, curve, event lines and labels, legend and title.
    """
    if ax is None:
        fig = _new_figure((5.8, 4.2), pyplot)
        ax = fig.add_subplot(1, 1, 1)
    fig = ax.figure
    sel = np.isfinite(result.phi) & (result.phi > 0) & (result.t > 0)
    (line,) = ax.loglog(result.t[sel], result.phi[sel], color="C0", lw=1.2, label=r"$\phi(t)$")
    events: list[Any] = []
    labels: list[Any] = []
    for ev in style.agent_events(result):
        if ev.t <= 0:
            continue
        shade = style.PARTIAL_RED if ev.kind == "fail" else "#1a7f37"
        events.append(ax.axvline(ev.t, color=shade, ls="--", lw=1.0, label=ev.label))
        labels.append(
            ax.text(
                ev.t,
                0.97,
                f" {ev.label}",
                transform=ax.get_xaxis_transform(),
                rotation=90,
                va="top",
                ha="right",
                fontsize=8,
                color=shade,
            )
        )
    ax.set_xlabel("t (s)")
    summary = getattr(result, "summary", None)
    basis = summary.get("basis") if summary is not None else None
    # phi of the free-space basis is another metric than the cosines': say which
    ax.set_ylabel(r"$\phi(t)$" + (", free-space basis" if basis == "free-space" else ""))
    text, look = style.heading(result, "ergodic metric")
    heading = ax.set_title(text, fontsize=10, **look)
    ax.grid(True, which="both", alpha=0.3)
    cover = _coverage_curve(ax, result)
    handles, names = ax.get_legend_handles_labels()
    if cover is not None:
        # one legend for both axes, below them (the curves fill the axes from corner to corner)
        handles.append(cover)
        names.append(cover.get_label())
        legend = cover.axes.legend(
            handles, names, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncols=3
        )
    else:
        legend = ax.legend(handles, names, fontsize=8)
    return MetricArtists(
        figure=fig,
        ax=ax,
        line=line,
        events=events,
        event_labels=labels,
        legend=legend,
        title=heading,
        coverage=cover,
    )


def _coverage_curve(ax: Any, result: Result) -> Any:
    """``coverage(t)`` of the summary's sensor radius on a right-hand axis (None: no radius)."""
    radius = result.summary.get("sensor_radius")
    if not isinstance(radius, (int, float)) or not radius > 0 or result.t.size < 2:
        return None
    from ergocover.sim.coverage import coverage_of_result, shape_blocker

    world = shapes.world(result)  # in the result's frame; the coverage grid in the engine's
    lo = None if result.origin is None else np.asarray(result.origin, dtype=float)
    blocked = None if world is None else shape_blocker(world.shapes, result.shape_offsets, lo)
    t, share, _ = coverage_of_result(result, float(radius), blocked)
    right = ax.twinx()
    sel = t > 0
    (line,) = right.semilogx(
        t[sel], share[sel], color="C2", lw=1.2, label=f"coverage (r = {radius:g})"
    )
    right.set_ylim(0.0, 1.02)
    right.set_ylabel(f"coverage: share of the free area seen (r = {radius:g})", color="C2")
    return line


# ---------------------------------------------------------------------------- files
def _save(fig: Any, path: Path) -> None:
    path = Path(path)
    atomic_write(
        path, lambda fh: fig.savefig(fh, format=path.suffix.lstrip(".") or "png", dpi=_DPI)
    )


def save_snapshots(result: Result, path: Path | str) -> Path:
    """Write the snapshot figure (:func:`plot_snapshots`) to ``path``, atomically.

    Parameters
    ----------
    result
        The run.
    path
        The image file; its suffix gives the format (PNG without one).

    Returns
    -------
    Path
        ``path``.
    """
    drawn = plot_snapshots(result, pyplot=False)
    _save(drawn.figure, Path(path))
    return Path(path)


def save_metric(result: Result, path: Path | str) -> Path:
    """Write the ``phi(t)`` figure (:func:`plot_metric`) to ``path``, atomically.

    Parameters
    ----------
    result
        The run.
    path
        The image file; its suffix gives the format (PNG without one).

    Returns
    -------
    Path
        ``path``.
    """
    drawn = plot_metric(result, pyplot=False)
    _save(drawn.figure, Path(path))
    return Path(path)


def plot_all(result: Result, out: Path | str) -> list[Path]:
    """Write ``snapshots.png`` and ``metric.png`` into ``out``.

    Parameters
    ----------
    result
        The run.
    out
        An existing folder.

    Returns
    -------
    list of Path
        The two files, in that order.
    """
    out = Path(out)
    return [save_snapshots(result, out / "snapshots.png"), save_metric(result, out / "metric.png")]
