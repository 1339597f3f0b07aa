"""Figures, animations and pages of results (matplotlib, imported inside the functions).

Modules
-------
figures
    Trajectory snapshots (figures 3, 4, 7, 9) and phi(t) (figures 5, 6, 8, 10).
animation
    ``animation.mp4`` (H.264) or ``animation.gif``.
style, shapes, density
    What the figures and the animation share (colours, obstacles, units, marker sizes); shaped
    obstacles and maps (outlines, keep-out curves, the map image); the target density (its
    image, colour map and colour bar label).
view, report
    ``view.html`` (one run, interactive) and ``report.html`` (a sweep), self-contained pages.
_svg
    A very small SVG chart kit for those pages (no plotting library, no network).

Importing this package registers :data:`PLOTTER` with :mod:`ergocover.sim.results`, which is
how :meth:`Result.plot_metric <ergocover.sim.results.Result.plot_metric>`,
:meth:`~ergocover.sim.results.Result.plot_snapshots` and
:meth:`~ergocover.sim.results.Result.animate` draw without the sim layer importing viz.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ergocover.sim.results import Result, register_plotter


class _Plotter:
    """The :class:`~ergocover.sim.results.Plotter` of the viz layer."""

    def plot_metric(self, result: Result, ax: Any = None) -> Any:
        from ergocover.viz.figures import plot_metric

        return plot_metric(result, ax)

    def plot_snapshots(
        self, result: Result, axes: Any = None, times: Sequence[float] | None = None
    ) -> Any:
        from ergocover.viz.figures import plot_snapshots

        return plot_snapshots(result, axes, times)

    def animate(self, result: Result, path: Path | str, **options: Any) -> Any:
        from ergocover.viz.animation import render_animation

        return render_animation(result, path, **options)


PLOTTER = _Plotter()
register_plotter(PLOTTER)
