"""Figures never mislead (issue 27, section 5): the legend lists only what is drawn, the target
density is drawn with a colour bar, map axes carry metres, the 3-D view is labelled and shows
the spheres' keep-out, and agent markers are no larger than the agents' keep-out."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.patches import Patch
from test_animation import synthetic

import ergocover
from ergocover.sim.results import Result, load_result, save_result
from ergocover.viz import density, style
from ergocover.viz.animation import _Scene
from ergocover.viz.figures import draw_snapshot, draw_snapshot_3d, plot_metric, plot_snapshots
from ergocover.viz.shapes import circle_margins

NUMPY = "simulation.engine=numpy"


@pytest.fixture(scope="module")
def office() -> Result:
    return ergocover.run("map-office", overrides=["simulation.duration=0.5", NUMPY])


@pytest.fixture(scope="module")
def mixed() -> Result:
    return ergocover.run("shapes-mixed", overrides=["simulation.duration=0.05", NUMPY])


@pytest.fixture(scope="module")
def quadrotor(tmp_path_factory: pytest.TempPathFactory) -> Result:
    """quadrotor-3d as ``ergocover plot`` and ``view`` see it: saved and loaded back."""
    res = ergocover.run("quadrotor-3d", overrides=["simulation.duration=0.05", NUMPY])
    folder = tmp_path_factory.mktemp("quadrotor") / "run"
    save_result(res, folder)
    return load_result(folder)


def _labels(legend: Any) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]


def _rendered(fig: Any, dpi: float = 110) -> np.ndarray:
    """The figure as the PNG of ``ergocover run`` shows it: RGB, ``(H, W, 3)``."""
    FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def _axes_pixels(fig: Any, image: np.ndarray, axes: list[Any]) -> np.ndarray:
    """The ``(K, 3)`` pixels inside the given axes' boxes."""
    h = image.shape[0]
    out = []
    for ax in axes:
        box = ax.get_window_extent()
        rows = slice(int(h - box.y1) + 2, int(h - box.y0) - 2)
        cols = slice(int(box.x0) + 2, int(box.x1) - 2)
        out.append(image[rows, cols].reshape(-1, 3))
    return np.concatenate(out)


@pytest.mark.parametrize("name", ["mixed", "office"])
def test_legend_lists_only_what_is_drawn(name: str, request: pytest.FixtureRequest) -> None:
    """Every filled legend swatch has its colour somewhere in the panels, and the legend has
    no entry for a layer that is not drawn (the old "low-density region" of shapes-mixed and
    map-office was an image hidden under the obstacles and walls)."""
    res: Result = request.getfixturevalue(name)
    drawn = plot_snapshots(res, pyplot=False)
    labels = _labels(drawn.legend)
    expected = {
        "mixed": ["obstacle", "keep-out (radius + margin)", "agent trail", "start", "agent now"],
        "office": ["occupied map cell", "agent trail", "start", "agent now"],
    }[name]
    assert labels == expected
    image = _rendered(drawn.figure)
    pixels = _axes_pixels(drawn.figure, image, [p.ax for row in drawn.panels for p in row])
    for handle, label in zip(drawn.legend.legend_handles, labels):
        if not isinstance(handle, Patch) or not handle.get_fill():
            continue
        rgba = np.asarray(handle.get_facecolor())
        swatch = 255 * (rgba[3] * rgba[:3] + (1 - rgba[3]))  # over the white legend
        near = np.all(np.abs(pixels - swatch) <= 6, axis=1)
        assert near.sum() >= 50, (label, swatch)
    # the animation's legend too
    scene = _Scene(res, 0.5, 320)
    frame_labels = _labels(scene.fig.legends[0])
    assert "low-density region" not in frame_labels and "target density" not in frame_labels
    plt.close("all")


def test_the_target_density_is_drawn_with_a_colour_bar(office: Result) -> None:
    """map-office's denser rooms and u-trap's two Gaussians (weights 1 and 0.3) show, with a
    colour bar; a uniform target (shapes-mixed) draws nothing and has no colour bar."""
    drawn = plot_snapshots(office, pyplot=False)
    bar = drawn.colorbar
    assert bar is not None and bar.ax.get_ylabel() == density.DENSITY_LABEL
    image = drawn.panels[0][0].density
    assert image is not None and bar.mappable is image
    values = np.asarray(image.get_array())  # (y, x) cells of the 20 m x 15 m floor, 200 x 200

    def at(x: float, y: float) -> float:
        return float(values[int((y + 7.5) / 15 * 200), int((x + 10) / 20 * 200)])

    assert at(-6.0, 5.5) == pytest.approx(3 * at(0.0, -0.5))  # a dense room, the corridor
    assert at(6.0, -5.5) == pytest.approx(3 * at(6.0, 5.5))  # the other dense room, a room
    # the animation: the same image with its colour bar beside the domain
    scene = _Scene(office, 0.5, 640)
    assert scene.density is not None and scene.colorbar is not None
    renderer = scene.canvas.get_renderer()
    assert not scene.colorbar.ax.get_window_extent(renderer).overlaps(
        scene.ax.get_window_extent(renderer)
    )
    # u-trap: the 0.3-weight Gaussian at the top is drawn lighter than the main one
    trap = ergocover.run("u-trap", overrides=["simulation.duration=0.02", NUMPY])
    snaps = plot_snapshots(trap, pyplot=False)
    assert snaps.colorbar is not None
    ax = snaps.panels[0][0].ax
    rgb = _rendered(snaps.figure)
    h = rgb.shape[0]

    def pixel(x: float, y: float) -> np.ndarray:
        px, py = ax.transData.transform((x, y))
        return rgb[int(round(h - py)), int(round(px))]

    main, weak, empty = pixel(0.5, 0.08), pixel(0.5, 0.9), pixel(0.05, 0.5)
    assert main.sum() + 60 < weak.sum() < empty.sum() - 10  # darker is denser
    plt.close("all")


def test_uniform_target_draws_no_density(mixed: Result) -> None:
    drawn = plot_snapshots(mixed, pyplot=False)
    assert drawn.colorbar is None
    assert all(p.density is None and not p.ax.images for row in drawn.panels for p in row)
    plt.close("all")


def test_map_axes_are_in_metres(office: Result) -> None:
    drawn = plot_snapshots(office, pyplot=False)
    for p in drawn.panels[0]:
        assert (p.ax.get_xlabel(), p.ax.get_ylabel()) == ("x (m)", "y (m)")
    scene = _Scene(office, 0.5, 320)
    assert (scene.ax.get_xlabel(), scene.ax.get_ylabel()) == ("x (m)", "y (m)")
    # the paper's unit square has no unit, and says none
    plain = synthetic()
    _fig, ax = plt.subplots()
    draw_snapshot(ax, plain, 10)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "y")
    plt.close("all")


def test_time_is_in_seconds_in_every_figure(mixed: Result) -> None:
    drawn = plot_snapshots(mixed, pyplot=False)
    assert all(p.ax.get_title().endswith(" s") for p in drawn.panels[0])
    metric = plot_metric(mixed, pyplot=False)
    assert metric.ax.get_xlabel() == "t (s)"
    scene = _Scene(mixed, 0.5, 320)
    scene.update(0)
    assert scene.stamp.get_text().endswith(" s")
    plt.close("all")


def test_3d_view_labels_fit_in_the_figure(quadrotor: Result) -> None:
    """The z label of the 3-D view was drawn outside the figure (cut off in snapshots.png)."""
    drawn = plot_snapshots(quadrotor, pyplot=False)
    _rendered(drawn.figure)
    renderer = drawn.figure.canvas.get_renderer()
    page = drawn.figure.bbox
    for row in drawn.panels:
        ax = row[3].ax
        assert ax.name == "3d"
        for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z")):
            label = axis.label
            assert label.get_text() == name and label.get_visible()
            box = label.get_window_extent(renderer)
            assert page.x0 <= box.x0 and box.x1 <= page.x1, (name, box, page)
            assert page.y0 <= box.y0 and box.y1 <= page.y1, (name, box, page)
    plt.close("all")


def test_spheres_show_their_keep_out(quadrotor: Result) -> None:
    """A loaded run that mixes spheres and shapes still knows the spheres' margins (its
    scenario.yaml lists every obstacle, the arrays only the spheres); the projections draw the
    dashed keep-out circles and the 3-D view each sphere's dashed outline at radius + margin."""
    assert quadrotor.obstacle_margins is None  # what io reads back for mixed obstacles
    margins = circle_margins(quadrotor)
    assert margins is not None
    np.testing.assert_allclose(margins, [0.02, 0.02])
    radii, centers = quadrotor.obstacle_radii, quadrotor.obstacle_centers[-1]
    _fig, ax = plt.subplots()
    panel = draw_snapshot(ax, quadrotor, len(quadrotor.t) - 1, (0, 2))
    assert panel.keepout is not None
    for path, r in zip(panel.keepout.get_paths(), radii):
        np.testing.assert_allclose(np.ptp(path.vertices, axis=0), 2 * (r + 0.02), rtol=1e-6)
    fig3 = plt.figure()
    ax3 = fig3.add_subplot(projection="3d")
    view = draw_snapshot_3d(ax3, quadrotor, len(quadrotor.t) - 1)
    assert view.keepout is not None and len(view.keepout) == 2
    for line, c, r in zip(view.keepout, centers, radii):
        assert line.get_linestyle() == "--"
        xs, ys, zs = line.get_data_3d()
        dist = np.linalg.norm(np.stack([xs, ys, zs], axis=1) - c, axis=1)
        np.testing.assert_allclose(dist, r + 0.02, rtol=1e-9)
    # the animation's projections
    scene = _Scene(quadrotor, 0.5, 480)
    assert all(len(p.rings) == 2 for p in scene.panels)
    plt.close("all")


def _outer_diameters(collection: Any) -> np.ndarray:
    """Outer diameters (points) of the disks of a scatter: sqrt(s) plus the edge width."""
    sizes = np.sqrt(np.asarray(collection.get_sizes(), dtype=float))
    return sizes + np.asarray(collection.get_linewidths(), dtype=float)


def test_agent_markers_are_no_larger_than_the_keep_out() -> None:
    """With a pair keep-out D, a marker is at most D across at the axes' scale (markers of
    two agents never overlap unless the agents do), and at least the visibility floor."""
    plain = synthetic()
    for keep in (0.015, 1e-5, 0.0):
        res = replace(plain, summary=replace(plain.summary, agent_keepout=keep))
        drawn = plot_snapshots(res, pyplot=False)
        _rendered(drawn.figure)
        for row in drawn.panels:
            p = row[0]
            (x0, _), (x1, _) = p.ax.transData.transform([(0.0, 0.0), (1.0, 0.0)])
            keep_points = keep * (x1 - x0) * 72.0 / drawn.figure.dpi
            d = _outer_diameters(p.ends)
            if keep == 0.0:
                np.testing.assert_allclose(d, style.MARKER_POINTS)  # nothing limits it
            elif keep_points < style.MARKER_FLOOR:
                np.testing.assert_allclose(d, style.MARKER_FLOOR)
            else:
                assert style.MARKER_FLOOR < keep_points < style.MARKER_POINTS
                np.testing.assert_allclose(d, keep_points, rtol=0.02)
        scene = _Scene(res, 0.5, 640)
        (x0, _), (x1, _) = scene.ax.transData.transform([(0.0, 0.0), (1.0, 0.0)])
        keep_points = keep * (x1 - x0) * 72.0 / scene.fig.dpi
        d = _outer_diameters(scene.agents)
        assert np.all(d <= max(keep_points, style.MARKER_FLOOR) + 1e-9) or keep == 0.0
        plt.close("all")


def test_a_crowd_of_agents_draws_small_markers(tmp_path: Path) -> None:
    """swarm-32 with 400 agents: each marker is at most the keep-out across."""
    res = ergocover.run(
        "swarm-32", overrides=["agents.count=400", "simulation.duration=0.005", NUMPY]
    )
    keep = float(res.summary.agent_keepout)
    assert keep == pytest.approx(0.02)
    drawn = plot_snapshots(res, pyplot=False)
    _rendered(drawn.figure)
    ax = drawn.panels[-1][0].ax
    (x0, _), (x1, _) = ax.transData.transform([(0.0, 0.0), (1.0, 0.0)])
    keep_points = keep * (x1 - x0) * 72.0 / drawn.figure.dpi
    assert np.all(_outer_diameters(drawn.panels[-1][0].ends) <= keep_points * 1.001)
    plt.close("all")
