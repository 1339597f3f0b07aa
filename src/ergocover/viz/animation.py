"""Animations of a result: ``animation.mp4`` (H.264) or ``animation.gif``.

The figure is built once: the domain panel (2-D) or the x-y, x-z and y-z projections (3-D),
and beside them, never over them, the phi(t) panel, the time stamp and a legend. Its static part
(axes, ticks, density background, legend) is drawn once with ``canvas.draw()`` and kept. Every
frame restores it, updates and draws only the moving artists (trail segments, agent markers,
obstacle disks and keep-out circles, the phi(t) curve and the time stamp), takes the Agg
``buffer_rgba`` as a numpy array and streams it to the writer:

* MP4 through ``imageio-ffmpeg`` (the ``video`` extra, ``pip install ergocover[video]``), which
  ships its own ffmpeg binary: H.264 (libx264), yuv420p, even frame size;
* GIF through Pillow (a dependency of matplotlib, so always there) when the extra is missing or
  ``fmt="gif"`` is asked for.

Frames: ``frames = min(round(fps * duration), S + 1)``, at times spaced uniformly from ``t[0]``
to ``t[-1]``; each frame shows the record nearest to its time. The video therefore lasts
``frames / fps`` seconds, which is ``duration`` unless the result has fewer records than that.

matplotlib is imported lazily, inside the functions, so ``import ergocover`` does not need it.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ergocover.core.errors import OutputError
from ergocover.sim.results import Result, atomic_write, load_result, publish
from ergocover.viz import density, shapes, style

FORMATS = ("mp4", "gif")
VIDEO_HINT = "pip install ergocover[video]"
_TRAIL_SEGMENTS = 120  # at most this many segments per agent trail
_INSET_POINTS = 1500  # at most this many points on the phi(t) curve


class AnimationError(OutputError):
    """An animation cannot be made (bad settings, missing writer, write failure)."""


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`render_animation` wrote.

    Parameters
    ----------
    path
        The file written.
    frames
        Number of frames.
    width, height
        Frame size in pixels.
    seconds
        Wall time of the rendering (drawing and encoding).
    bytes
        Size of the file.
    """

    path: Path
    frames: int
    width: int
    height: int
    seconds: float
    bytes: int

    def line(self) -> str:
        """A one-line report: path, frames, size and render time.

        Returns
        -------
        str
            E.g. ``"out/animation.mp4: 200 frames 640x480, 1.25 MB, rendered in 3.1 s"``.
        """
        return (
            f"{self.path}: {self.frames} frames {self.width}x{self.height}, "
            f"{_human_size(self.bytes)}, rendered in {self.seconds:.1f} s"
        )


def _human_size(n: int) -> str:
    if n >= 1 << 20:
        return f"{n / (1 << 20):.2f} MB"
    if n >= 1 << 10:
        return f"{n / (1 << 10):.1f} kB"
    return f"{n} B"


def video_available() -> bool:
    """Whether the ``video`` extra (imageio-ffmpeg) can be imported.

    Returns
    -------
    bool
        ``True`` if MP4 can be written.
    """
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def _resolve_target(path: Path, fmt: str | None) -> tuple[Path, str]:
    """The file to write and its format.

    ``path`` is a folder (the file is ``animation.<fmt>`` in it) or a file. Without ``fmt``, a
    ``.mp4``/``.gif`` file suffix decides; otherwise MP4 if the video extra is installed, else GIF.
    """
    path = Path(path)
    if fmt is not None:
        fmt = fmt.lower().lstrip(".")
        if fmt not in FORMATS:
            raise AnimationError(f"unknown animation format '{fmt}'; choose mp4 or gif")
    is_dir = path.is_dir() or path.suffix == ""
    suffix = "" if is_dir else path.suffix.lower().lstrip(".")
    if suffix and suffix not in FORMATS:
        raise AnimationError(f"{path}: an animation file must end in .mp4 or .gif")
    if fmt is not None and suffix and suffix != fmt:
        raise AnimationError(f"{path}: the suffix .{suffix} does not match --format {fmt}")
    chosen = fmt or suffix or ("mp4" if video_available() else "gif")
    if chosen == "mp4" and not video_available():
        raise AnimationError(
            "MP4 needs the video extra (imageio-ffmpeg), which is not installed: "
            f"`{VIDEO_HINT}`, or use --format gif"
        )
    target = path / f"animation.{chosen}" if is_dir else path
    if not target.parent.is_dir():
        raise AnimationError(f"{target.parent}: no such folder")
    return target, chosen


def frame_indices(t: NDArray[np.float64], fps: float, duration: float) -> NDArray[np.intp]:
    """Record indices of the frames (see the module docstring for the rule).

    Parameters
    ----------
    t
        Recorded times ``(S+1,)``, non-decreasing.
    fps
        Frames per second.
    duration
        Video length in seconds.

    Returns
    -------
    numpy.ndarray
        ``min(max(1, round(fps * duration)), S + 1)`` indices: the record nearest to each of
        that many times spaced uniformly over ``[t[0], t[-1]]`` (the earlier one on a tie).
    """
    n = int(min(max(1, round(fps * duration)), len(t)))
    if len(t) == 1:
        return np.zeros(n, dtype=np.intp)
    times = np.linspace(t[0], t[-1], n)
    idx = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    nearer_left = (times - t[idx - 1]) <= (t[idx] - times)
    return np.asarray(np.where(nearer_left, idx - 1, idx), dtype=np.intp)


Rect = tuple[float, float, float, float]


@dataclass(frozen=True)
class _Layout:
    """Where things go in a frame; rectangles are ``(left, bottom, width, height)`` figure
    fractions, points ``(x, y)``."""

    panels: tuple[Rect, ...]  # the domain panels: x-y (2-D), or x-y, x-z, y-z (3-D)
    phi: Rect  # the phi(t) panel, beside the domain panels
    stamp: tuple[float, float]  # top centre of the time stamp, under the phi panel
    heading: tuple[float, float]  # bottom centre of the title
    legend: Rect  # the legend's box
    legend_columns: int
    scale: float  # frame size relative to 640 x 640 (<= 1): fonts shrink with it
    colorbar: Rect | None = None  # the target density's colour bar (2-D), under the legend


def _layout(width: int, height: int, lengths: tuple[float, ...]) -> _Layout:
    """The frame layout: the domain panels never share pixels with the phi(t) panel, the time
    stamp or the legend, so that nothing hides an agent or an obstacle.

    2-D: the domain on the left (centred vertically), and a column on its right with the phi(t)
    panel, the stamp and the legend. 3-D: the x-y, x-z and y-z projections in three cells of a
    2 x 2 grid, phi(t) and the stamp in the fourth, the legend in a strip underneath.
    """
    w, h = float(width), float(height)
    k = min(1.0, w / 640.0, h / 640.0)  # the pixel sizes below are for 640 x 640 frames
    title, ticks, left, gap = 30.0 * k, 34.0 * k, 46.0 * k, 14.0 * k  # ticks: with the label
    phi_ticks = 38.0 * k  # room left of the phi panel for its y tick labels
    if len(lengths) == 2:
        lx, ly = lengths
        column = max(0.27 * w, 120.0 * k)
        box_w = w - left - column - gap
        box_h = h - title - ticks - 8.0 * k
        scale = min(box_w / lx, box_h / ly)
        dw, dh = scale * lx, scale * ly
        top = h - title - 0.5 * (box_h - dh)
        panels: tuple[Rect, ...] = ((left / w, (top - dh) / h, dw / w, dh / h),)
        x0 = left + dw + gap + phi_ticks
        pw = w - x0 - 10.0 * k
        ph = min(0.45 * dh, 1.1 * pw)
        phi_top = top - 14.0 * k  # its title above
        stamp_y = phi_top - ph - 30.0 * k
        col_x = left + dw + gap
        legend_h = max(stamp_y - 34.0 * k - top + dh, 1.0)
        legend = (col_x / w, (top - dh) / h, (w - col_x - 4.0 * k) / w, legend_h / h)
        bar_x, bar_w = col_x + 10.0 * k, w - col_x - 24.0 * k  # ticks below, label above
        bar = (bar_x / w, (top - dh + 16.0 * k) / h, bar_w / w, 7.0 * k / h)
        return _Layout(
            panels,
            (x0 / w, (phi_top - ph) / h, pw / w, ph / h),
            ((x0 + 0.5 * pw - 0.5 * phi_ticks) / w, stamp_y / h),
            ((left + 0.5 * dw) / w, (top + 6.0 * k) / h),
            legend,
            1,
            k,
            bar,
        )
    lx, ly, lz = lengths
    strip, row_gap, cell_title = 46.0 * k, 52.0 * k, 16.0 * k
    cell_w = (w - 2 * left - gap) / 2
    cell_h = (h - title - cell_title - row_gap - ticks - strip) / 2
    rects: list[Rect] = []
    cells = ((0, 0, lx, ly), (1, 0, lx, lz), (0, 1, ly, lz), (1, 1, 1.0, 1.0))
    corners = []
    for col, row, a, b in cells:
        x = left + col * (cell_w + left + gap)
        y_top = h - title - cell_title - row * (cell_h + row_gap)
        corners.append((x, y_top))
        scale = min(cell_w / a, cell_h / b)
        rects.append((x / w, (y_top - scale * b) / h, scale * a / w, scale * b / h))
    x0, y_top = corners[3]
    x0 += phi_ticks - left + 10.0 * k
    pw = w - x0 - 10.0 * k
    ph = 0.55 * cell_h
    return _Layout(
        tuple(rects[:3]),
        (x0 / w, (y_top - ph) / h, pw / w, ph / h),
        ((x0 + 0.5 * pw) / w, (y_top - ph - 30.0 * k) / h),
        (0.5, (h - title + 6.0 * k) / h),
        (0.0, 0.0, 1.0, (strip - 4.0 * k) / h),
        4,
        k,
    )


class _Panel:
    """The moving artists of one domain panel (the x-y plane, or one projection in 3-D)."""

    def __init__(
        self,
        ax: Any,
        result: Result,
        projection: tuple[int, int],
        colors: NDArray[np.float64],
    ) -> None:
        from matplotlib.collections import LineCollection

        self.ax = ax
        self.projection = projection
        i, j = projection
        self.xy = result.positions[..., [i, j]]
        self.centers = result.obstacle_centers[..., [i, j]]
        self.circles: list[Any] = []
        self.rings: list[Any] = []
        margins = shapes.circle_margins(result)
        self.margins = margins
        for m, r in enumerate(result.obstacle_radii):
            c = style.obstacle_patch(self.centers[0, m], float(r), zorder=2)
            ax.add_patch(c)
            self.circles.append(c)
            if margins is not None and margins[m] > 0:
                ring = style.keepout_patch(self.centers[0, m], float(r + margins[m]), zorder=2.5)
                ax.add_patch(ring)
                self.rings.append(ring)
        # shaped obstacles and the map (static shapes are part of the background)
        self.world = shapes.world(result)
        self.shapes: list[Any] = []
        if self.world is not None:
            from ergocover.viz.shapes import add_map_image, add_shapes

            add_map_image(ax, self.world)
            faces, curves = add_shapes(
                ax, self.world, result, 0, None if result.ndim == 2 else projection
            )
            self.shapes = faces + curves
        self.trails: Any = LineCollection([], zorder=3, capstyle="round")
        ax.add_collection(self.trails)
        # markers no larger than the pair keep-out at this panel's scale (with a floor)
        ax.apply_aspect()
        size, lw = style.marker_style(
            style.marker_points(result, style.points_per_unit(ax), default=6.8)
        )
        self.agents: Any = ax.scatter(
            self.xy[0, :, 0], self.xy[0, :, 1], s=size, c=colors, edgecolors="k", zorder=4
        )
        self.agents.set_linewidth(lw)
        self.inside: Any = ax.scatter(
            [], [], marker="x", s=60, c=[style.INSIDE_COLOR], linewidths=1.6, zorder=5
        )
        self.moving: list[Any] = [
            *self.circles,
            *self.rings,
            *(self.shapes if result.shape_offsets is not None else []),
            self.trails,
            self.agents,
            self.inside,
        ]


class _Scene:
    """The figure and its per-frame artists."""

    def __init__(self, result: Result, trail: float, size: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator, NullFormatter

        self.result = result
        self.trail = float(trail)
        lengths = result.require_domain().lengths
        pos = result.positions
        n_agents = pos.shape[1]
        lx, ly = float(lengths[0]), float(lengths[1])
        ratio = min(max(ly / lx, 0.5), 2.0)
        dpi = 100
        width = 2 * round(size / 2)
        height = 2 * round(size * ratio / 2)
        fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas: Any = FigureCanvasAgg(fig)
        self.fig = fig
        layout = _layout(width, height, lengths)
        self.layout = layout
        fs = max(layout.scale, 0.5)  # font scale
        self.colors = style.agent_colors(n_agents)
        projections = ((0, 1),) if len(lengths) == 2 else style.PROJECTIONS
        self.panels: list[_Panel] = []
        lo = style.frame_lower(result)
        for rect, (i, j) in zip(layout.panels, projections):
            ax = fig.add_axes(rect)
            ax.set_xlim(lo[i], lo[i] + lengths[i])
            ax.set_ylim(lo[j], lo[j] + lengths[j])
            ax.set_aspect("equal")
            ax.set_xlabel(style.axis_label(result, i), labelpad=1, fontsize=10 * fs)
            ax.set_ylabel(style.axis_label(result, j), labelpad=1, fontsize=10 * fs)
            ax.tick_params(labelsize=(7 if len(lengths) == 3 else 8) * fs)
            if len(lengths) == 3:
                ax.set_title(
                    f"{style.AXIS_NAMES[i]}-{style.AXIS_NAMES[j]} projection",
                    fontsize=8 * fs,
                    pad=3,
                )
            self.panels.append(_Panel(ax, result, (i, j), self.colors))
        main = self.panels[0]
        self.ax = main.ax  # the x-y panel
        self.circles, self.trails, self.agents = main.circles, main.trails, main.agents

        # the target density (not drawn if uniform) and its colour bar under the legend
        self.density: Any = density.add_density(main.ax, result, zorder=0)
        self.colorbar: Any = None
        if self.density is not None and layout.colorbar is not None:
            cax = fig.add_axes(layout.colorbar)
            self.colorbar = fig.colorbar(self.density, cax=cax, orientation="horizontal")
            self.colorbar.ax.tick_params(labelsize=6 * fs, length=2, pad=1)
            self.colorbar.locator = MaxNLocator(4)
            cax.set_title(density.DENSITY_LABEL, fontsize=7 * fs, pad=2)

        self.active = result.agent_active
        self.was_active = (
            None if self.active is None else np.logical_or.accumulate(self.active, axis=0)
        )
        heading, look = style.heading(result, "ergodic coverage")
        fig.text(*layout.heading, heading, ha="center", va="bottom", fontsize=10 * fs, **look)
        handles = style.legend_handles(
            margins=any(p.rings or p.shapes for p in self.panels),
            map_cells=self.panels[0].world is not None and self.panels[0].world.grid is not None,
            obstacles=any(p.circles or p.shapes for p in self.panels),
            # the red x only where the run has samples inside (the baseline without avoidance)
            inside=_has_inside(result, self.panels[0].world is not None),
            obstacle_paths=False,
            failed=any(ev.kind == "fail" for ev in style.agent_events(result)),
            starts=False,
            failed_marker="o",
            trail_label=f"trail (last {self.trail:g} s)",
            inside_label="agent inside an obstacle",
        )
        fig.legend(
            handles=handles,
            loc="upper center" if layout.legend_columns == 1 else "center",
            bbox_to_anchor=layout.legend,
            ncol=layout.legend_columns,
            fontsize=7 * fs,
            frameon=False,
            handlelength=1.5,
            columnspacing=1.0,
            borderaxespad=0.0,
        )
        t_end = float(result.t[-1])
        self.t_fmt = "{:.3f}" if t_end < 10 else "{:.2f}"
        self.stamp = fig.text(
            *layout.stamp,
            "",
            va="top",
            ha="center",
            fontsize=10 * fs,
            family="monospace",
            bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "0.6"},
        )

        self.inset: Any = None
        sel = np.flatnonzero(np.isfinite(result.phi) & (result.phi > 0) & (result.t > 0))
        if sel.size:
            stride = max(1, int(np.ceil(sel.size / _INSET_POINTS)))
            keep = sel[::stride]
            if keep[-1] != sel[-1]:
                keep = np.append(keep, sel[-1])
            self.inset_idx = keep
            ins = fig.add_axes(layout.phi)
            ins.set_xscale("log")
            ins.set_yscale("log")
            tt, pp = result.t[keep], result.phi[keep]
            x0, x1 = float(tt[0]), float(tt[-1])
            if x1 <= x0:
                x1 = x0 * 10.0
            y0, y1 = float(pp.min()), float(pp.max())
            if y1 <= y0:
                y0, y1 = y0 / 2.0, y1 * 2.0
            ins.set_xlim(x0, x1)
            ins.set_ylim(y0 / 1.3, y1 * 1.3)
            ins.tick_params(which="both", labelsize=6 * fs, length=2, pad=1)
            ins.xaxis.set_minor_formatter(NullFormatter())
            ins.yaxis.set_minor_formatter(NullFormatter())
            ins.set_title(r"$\phi(t)$", fontsize=8 * fs, pad=2)
            ins.set_xlabel("t (s)", fontsize=7 * fs, labelpad=0)
            ins.grid(True, which="major", alpha=0.3)
            (self.phi_line,) = ins.plot([], [], color="C0", lw=1.0)
            (self.phi_dot,) = ins.plot([], [], "o", color="C3", ms=3.5)
            self.inset = ins
        self._prepare_blit()

    def _prepare_blit(self) -> None:
        """Draw the static part once and keep it; frames then only draw the moving artists."""
        for p in self.panels:
            for a in p.moving:
                a.set_animated(True)
        self.stamp.set_animated(True)
        if self.inset is not None:
            for a in (self.phi_line, self.phi_dot):
                a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def update(self, i: int) -> None:
        """Set the artists to record ``i``."""
        res = self.result
        t = res.t
        now = float(t[i])
        # agents: active coloured, failed grey and hollow, not yet joined hidden
        face = self.colors.copy()
        edge = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (len(face), 1))
        on = np.all(np.isfinite(res.positions[i]), axis=1)
        if self.active is not None and self.was_active is not None:
            on = self.active[i]
            failed = ~on & self.was_active[i]
            hidden = ~on & ~failed
            face[failed] = (0.0, 0.0, 0.0, 0.0)
            edge[failed] = (0.5, 0.5, 0.5, 1.0)
            face[hidden] = (0.0, 0.0, 0.0, 0.0)
            edge[hidden] = (0.0, 0.0, 0.0, 0.0)
        inside = np.zeros(len(face), dtype=bool)
        radii = res.obstacle_radii
        if radii.size:
            diff = res.positions[i, :, None, :] - res.obstacle_centers[i, None, :, :]
            inside = on & np.any(np.einsum("nmi,nmi->nm", diff, diff) < radii**2, axis=1)
        shaped = self.panels[0].world
        if shaped is not None and on.any():
            d, _ = shaped.shapes.distance_normal(
                np.nan_to_num(res.positions[i]), shaped.offsets(res, i)
            )
            inside |= on & np.any(d < 0, axis=1)
        k = self._trail_records(i)
        for p in self.panels:
            if p.world is not None and res.shape_offsets is not None:
                from ergocover.viz.shapes import move_shapes

                move_shapes(p.shapes, p.world, res, i)
            # obstacles and their keep-out circles at their current position
            for m, c in enumerate(p.circles):
                c.center = (float(p.centers[i, m, 0]), float(p.centers[i, m, 1]))
            rings = iter(p.rings)
            margins = p.margins
            for m in range(len(p.circles)):
                if margins is not None and margins[m] > 0:
                    next(rings).center = (float(p.centers[i, m, 0]), float(p.centers[i, m, 1]))
            p.agents.set_offsets(np.nan_to_num(p.xy[i]))
            p.agents.set_facecolors(face)
            p.agents.set_edgecolors(edge)
            p.inside.set_offsets(p.xy[i][inside] if inside.any() else np.zeros((0, 2)))
            self._set_trails(p, i, k)
        # phi(t) panel up to now
        if self.inset is not None:
            upto = self.inset_idx[self.inset_idx <= i]
            self.phi_line.set_data(t[upto], res.phi[upto])
            if upto.size:
                self.phi_dot.set_data([t[upto[-1]]], [res.phi[upto[-1]]])
            else:
                self.phi_dot.set_data([], [])
        self.stamp.set_text("t = " + self.t_fmt.format(now) + " s")

    def _trail_records(self, i: int) -> NDArray[np.intp] | None:
        """The records of the trails at frame ``i`` (at most ``_TRAIL_SEGMENTS + 1``)."""
        if self.trail <= 0 or i == 0:
            return None
        t = self.result.t
        lo = int(np.searchsorted(t, float(t[i]) - self.trail, side="left"))
        lo = min(lo, i - 1)
        return np.unique(np.linspace(lo, i, min(_TRAIL_SEGMENTS, i - lo) + 1).round()).astype(
            np.intp
        )

    def _set_trails(self, p: _Panel, i: int, k: NDArray[np.intp] | None) -> None:
        """Trails over the last ``trail`` seconds, alpha and width fading with age."""
        if k is None:
            p.trails.set_segments([])
            return
        t = self.result.t
        a, b = k[:-1], k[1:]
        age = np.clip((float(t[i]) - 0.5 * (t[a] + t[b])) / self.trail, 0.0, 1.0)
        alpha = 0.9 * (1.0 - age)
        width = 0.4 + 1.8 * (1.0 - age)
        pts = p.xy[k]  # (K, N, 2)
        seg = np.stack([pts[:-1], pts[1:]], axis=2)  # (K-1, N, 2, 2)
        ok = np.all(np.isfinite(seg), axis=(2, 3))
        if self.active is not None:
            ok &= self.active[a] & self.active[b]
        # agent-major order, as the colours are per agent
        seg, ok = seg.transpose(1, 0, 2, 3), ok.T
        if not ok.any():
            p.trails.set_segments([])
            return
        rgba = np.repeat(self.colors[:, None, :], len(a), axis=1)
        rgba[:, :, 3] = alpha[None, :]
        widths = np.broadcast_to(width[None, :], ok.shape)
        p.trails.set_segments(list(seg[ok]))
        p.trails.set_color(rgba[ok])
        p.trails.set_linewidths(widths[ok])

    def render(self) -> NDArray[np.uint8]:
        """The current frame as an ``(H, W, 3)`` uint8 array with even H and W."""
        canvas = self.canvas
        canvas.restore_region(self.background)
        for p in self.panels:
            for a in p.moving:
                p.ax.draw_artist(a)
        if self.inset is not None:
            self.inset.draw_artist(self.phi_line)
            self.inset.draw_artist(self.phi_dot)
        self.fig.draw_artist(self.stamp)
        buf = np.asarray(canvas.buffer_rgba())
        h, w = buf.shape[0] - buf.shape[0] % 2, buf.shape[1] - buf.shape[1] % 2
        return np.ascontiguousarray(buf[:h, :w, :3])

    def frames(self, indices: NDArray[np.intp]) -> Iterator[NDArray[np.uint8]]:
        for i in indices:
            self.update(int(i))
            yield self.render()


def _write_mp4(
    target: Path,
    frames: Iterator[NDArray[np.uint8]],
    first: NDArray[np.uint8],
    fps: float,
    _colors: NDArray[np.float64],  # same signature as _write_gif; an MP4 needs no palette
) -> None:
    import imageio_ffmpeg

    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".mp4", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    h, w = first.shape[:2]
    try:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (w, h),
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            fps=fps,
            codec="libx264",
            quality=6,
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],
        )
        writer.send(None)
        try:
            writer.send(first)
            for frame in frames:
                writer.send(frame)
        finally:
            writer.close()
        publish(tmp, target)
    except (OSError, RuntimeError) as err:
        tmp.unlink(missing_ok=True)
        raise AnimationError(f"{target}: writing the MP4 failed ({err})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _palette_source(first: NDArray[np.uint8], colors: NDArray[np.float64]) -> NDArray[np.uint8]:
    """The first frame plus swatches of the trail colours faded over its background.

    The first frame alone has almost no trail pixels, so a palette made from it alone would
    lose the agents' colours.
    """
    bg = np.median(first.reshape(-1, 3), axis=0) / 255.0
    rgb = np.vstack([colors[:, :3], [[0.5, 0.5, 0.5]]])
    alpha = np.linspace(0.1, 1.0, 10)[:, None, None]
    over = np.concatenate([alpha * rgb + (1 - alpha) * base for base in (bg, np.ones(3))])
    swatch = np.round(255 * over.reshape(-1, 3)).astype(np.uint8)
    block = 12
    width = first.shape[1]
    per_row = max(1, width // block)
    rows = -(-len(swatch) // per_row)
    strip = np.empty((rows * block, per_row * block, 3), dtype=np.uint8)
    strip[...] = first[0, 0]
    for k, c in enumerate(swatch):
        r, q = divmod(k, per_row)
        strip[r * block : (r + 1) * block, q * block : (q + 1) * block] = c
    pad = np.empty((strip.shape[0], width, 3), dtype=np.uint8)
    pad[...] = first[0, 0]
    pad[:, : strip.shape[1]] = strip
    return np.vstack([first, pad, pad])


def _write_gif(
    target: Path,
    frames: Iterator[NDArray[np.uint8]],
    first: NDArray[np.uint8],
    fps: float,
    colors: NDArray[np.float64],
) -> None:
    from PIL import Image

    # one palette for the whole animation, no dithering: no flicker between frames
    source = Image.fromarray(_palette_source(first, colors))
    palette = source.quantize(colors=255, method=Image.Quantize.MEDIANCUT)

    def images() -> Iterator[Any]:
        for frame in frames:
            yield Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE)

    head = Image.fromarray(first).quantize(palette=palette, dither=Image.Dither.NONE)
    ms = max(20, round(1000.0 / fps))

    def write(fh: IO[bytes]) -> None:
        head.save(
            fh, format="GIF", save_all=True, append_images=images(), duration=ms, loop=0, disposal=1
        )

    try:
        atomic_write(target, write)
    except OSError as err:
        raise AnimationError(f"{target}: writing the GIF failed ({err})") from None


def render_animation(
    result: Result,
    path: Path | str,
    fps: float = 20,
    duration: float = 10.0,
    trail: float = 0.5,
    fmt: str | None = None,
    *,
    size: int = 640,
) -> AnimationInfo:
    """Render ``result`` as an animation and write it atomically.

    Each frame shows the domain (2-D), or its x-y, x-z and y-z projections (3-D), with the
    obstacles and their keep-out circles where they are at that time, fading agent trails, the
    agents (a red ``x`` over one inside an obstacle), and beside it the ``phi(t)`` curve up to
    that time, the time stamp and a legend; nothing is drawn over the domain.

    Parameters
    ----------
    result
        A run's :class:`~ergocover.sim.results.Result` (with a domain).
    path
        A folder (the file is ``animation.mp4`` or ``animation.gif`` in it) or a file path
        ending in ``.mp4`` or ``.gif``.
    fps, duration
        Frame rate and video length in seconds; ``min(round(fps * duration), S + 1)`` frames
        sampled uniformly over the recorded times.
    trail
        Length of the fading agent trails, in seconds of simulated time (0 for none).
    fmt
        ``"mp4"``, ``"gif"`` or ``None``: from the file suffix, else MP4 if the ``video`` extra
        is installed, else GIF.
    size
        Width of the frames in pixels (rounded to even; the height follows the domain).

    Returns
    -------
    AnimationInfo
        The file, frame count and size, render time and file size.
    """
    if not np.isfinite(fps) or fps <= 0:
        raise AnimationError(f"fps must be a positive number, got {fps}")
    if not np.isfinite(duration) or duration <= 0:
        raise AnimationError(f"duration must be a positive number of seconds, got {duration}")
    if not np.isfinite(trail) or trail < 0:
        raise AnimationError(f"trail must be >= 0 seconds, got {trail}")
    if size < 64:
        raise AnimationError(f"size must be at least 64 pixels, got {size}")
    if result.domain is None:
        raise AnimationError(
            "the result has no readable scenario.yaml with domain.lengths; cannot size the plot"
        )
    if result.t.size == 0:
        raise AnimationError("the result has no recorded steps")
    target, chosen = _resolve_target(Path(path), fmt)
    start = time.perf_counter()
    scene = _Scene(result, trail, size)
    indices = frame_indices(result.t, fps, duration)
    stream = scene.frames(indices)
    first = next(stream)
    writer: Callable[..., None] = _write_mp4 if chosen == "mp4" else _write_gif
    writer(target, stream, first, float(fps), scene.colors)
    seconds = time.perf_counter() - start
    h, w = first.shape[:2]
    return AnimationInfo(target, len(indices), w, h, seconds, target.stat().st_size)


def animate_folder(
    folder: Path | str,
    out: Path | str | None = None,
    fps: float = 20,
    duration: float = 10.0,
    trail: float = 0.5,
    fmt: str | None = None,
) -> AnimationInfo:
    """Animate the result saved in ``folder`` (see :func:`render_animation`).

    Parameters
    ----------
    folder
        A result folder.
    out
        Folder or ``.mp4``/``.gif`` file to write; default ``folder``.
    fps, duration, trail, fmt
        As for :func:`render_animation`.

    Returns
    -------
    AnimationInfo
        What was written.

    Raises
    ------
    OutputError
        If the result cannot be loaded, or (:class:`AnimationError`) the animation cannot be
        made.
    """
    result = load_result(Path(folder))
    return render_animation(
        result,
        Path(folder) if out is None else Path(out),
        fps=fps,
        duration=duration,
        trail=trail,
        fmt=fmt,
    )


def _has_inside(result: Result, shaped: bool) -> bool:
    """Whether the run recorded an agent inside an obstacle (the legend's red ``x``)."""
    count = result.summary.get("samples_inside_obstacles")
    if isinstance(count, (int, float)):
        return count > 0
    return result.obstacle_radii.size > 0 or shaped  # no summary: it may happen
