"""Figures: what was drawn, on the Agg backend."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.image import imread
from matplotlib.patches import Circle
from test_animation import synthetic

import ergocover
from ergocover.api import prepare
from ergocover.sim.engine import StopFlag, simulate
from ergocover.sim.results import Result, load_result
from ergocover.viz.animation import _Scene
from ergocover.viz.density import background_density
from ergocover.viz.figures import (
    draw_snapshot,
    plot_all,
    plot_metric,
    plot_snapshots,
    snapshot_indices,
)
from ergocover.viz.style import agent_colors


def test_snapshot_contents() -> None:
    res = ergocover.run("paper-fig9", overrides=["simulation.duration=0.2"])
    fig, ax = plt.subplots()
    draw_snapshot(ax, res, len(res.t) - 1)
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 4
    assert sorted(round(c.get_radius(), 3) for c in circles) == [0.05, 0.05, 0.08, 0.1]
    assert len(ax.lines) == 4  # one trajectory per agent
    assert len(ax.images) == 1  # the target density, with its zero-density box
    img = ax.images[0].get_array()
    assert img is not None
    box = img[75:85, 55:85]  # (rows: y, columns: x) inside [0.49, 0.89] x [0.69, 0.89]
    assert np.all(box == 0.0) and img[20, 10] > 1.0  # 1 is the mean, so outside it is above
    assert ax.get_xlim() == (0.0, 1.0) and ax.get_ylim() == (0.0, 1.0)
    plt.close(fig)
    assert snapshot_indices(res) == [0, 100, 200]


def test_plot_all_writes_pngs(tmp_path: Path) -> None:
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.1"])
    paths = plot_all(res, tmp_path)
    assert [p.name for p in paths] == ["snapshots.png", "metric.png"]
    snap = imread(paths[0])
    assert snap.shape[1] > 2 * snap.shape[0]  # three panels side by side
    assert imread(paths[1]).shape[0] > 100
    assert not list(tmp_path.glob(".*.tmp"))


# ---------------------------------------------------------------------------- honest figures
def _pixel(fig: Any, ax: Any, x: float, y: float) -> np.ndarray:
    """RGB (0-255) of the rendered ``fig`` at data point ``(x, y)`` of ``ax``."""
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform((x, y))
    return buf[int(round(buf.shape[0] - py)), int(round(px)), :3].astype(int)


def _is_reddish(rgb: np.ndarray) -> bool:
    return bool(rgb[0] > rgb[1] + 40 and rgb[0] > rgb[2] + 40)


def _labels(legend: Any) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]


def synthetic_holes() -> Result:
    """The synthetic result of test_animation, with its density masked where the moving
    obstacle *started* (as the engine's density_grid is): a phantom hole at (0.2, 0.2)."""
    res = synthetic()
    grid = np.ones((50, 50))
    c = (np.arange(50) + 0.5) / 50
    xx, yy = np.meshgrid(c, c, indexing="ij")
    grid[np.hypot(xx - 0.2, yy - 0.2) < 0.05] = 0.0
    grid[np.hypot(xx - 0.8, yy - 0.8) < 0.08] = 0.0  # the static one
    res.density_grid = grid
    return res


def test_no_phantom_obstacles_in_snapshots_or_frames() -> None:
    res = synthetic_holes()
    assert res.density_grid is not None and res.density_grid[10, 10] == 0.0  # the hole
    # the background density has no hole where the moving obstacle started
    filled = background_density(res)
    assert filled is not None and filled.min() == 1.0
    fig, ax = plt.subplots(figsize=(4, 4), dpi=100)
    panel = draw_snapshot(ax, res, 100)
    assert panel.density is None and not ax.images  # uniform: no image, no blob anywhere
    # where the obstacle started (it is at (0.8, 0.2) now): white, no grey blob
    for y in (0.235, 0.165):  # off the faint path line of the obstacle, inside the old hole
        assert np.all(_pixel(fig, ax, 0.2, y) >= 250), y
    plt.close(fig)
    # the real dynamic-random run: no low-density image at any snapshot
    dyn = ergocover.run("dynamic-random", overrides=["simulation.duration=0.3"])
    assert dyn.density_grid is not None and (dyn.density_grid == 0).sum() > 0  # holes at t = 0
    drawn = plot_snapshots(dyn, pyplot=False)
    for row in drawn.panels:
        for p in row:
            assert p.density is None and not p.ax.images
            for m, c in enumerate(p.obstacles):  # the obstacles where they are at that time
                np.testing.assert_allclose(c.center, dyn.obstacle_centers[p.index, m])
    # animation frames: the old hole shows the plain background colour
    scene = _Scene(res, trail=0.0, size=400)
    scene.update(100)
    frame = scene.render()
    h = frame.shape[0]

    def at(x: float, y: float) -> np.ndarray:
        px, py = scene.ax.transData.transform((x, y))
        return frame[int(round(h - py)), int(round(px))].astype(int)

    background = at(0.05, 0.5)  # far from agents and obstacles
    assert np.abs(at(0.2, 0.2) - background).max() <= 3
    assert np.abs(at(0.2, 0.24) - background).max() <= 3


def test_phi_panel_beside_the_domain() -> None:
    res = synthetic()
    scene = _Scene(res, trail=0.2, size=640)
    scene.update(50)
    frame = scene.render()
    renderer = scene.canvas.get_renderer()
    domain = scene.ax.get_window_extent(renderer)
    for other in (scene.inset, scene.stamp, *scene.fig.legends):
        assert not other.get_window_extent(renderer).overlaps(domain), other
    assert not scene.inset.get_tightbbox(renderer).overlaps(domain)
    # the static obstacle in the upper-right corner (where the inset used to be) is visible
    px, py = scene.ax.transData.transform((0.8, 0.8))
    assert _is_reddish(frame[int(round(frame.shape[0] - py)), int(round(px))].astype(int))


def test_3d_runs_get_three_labelled_projections_and_a_3d_view() -> None:
    res = synthetic(ndim=3)
    res.positions[:, 0, 2] = 0.05  # agent 0 passes under the static obstacle at z = 0.8
    drawn = plot_snapshots(res, pyplot=False)
    assert len(drawn.panels) == 3 and all(len(row) == 4 for row in drawn.panels)
    for row in drawn.panels:
        assert [p.projection for p in row] == [(0, 1), (0, 2), (1, 2), None]
        titles = [p.ax.get_title() for p in row]
        assert titles[0].startswith("x-y projection") and titles[1].startswith("x-z projection")
        assert titles[2].startswith("y-z projection") and titles[3].startswith("3-D view")
        labels = [(p.ax.get_xlabel(), p.ax.get_ylabel()) for p in row[:3]]
        assert labels == [("x", "y"), ("x", "z"), ("y", "z")]
        assert row[3].ax.name == "3d" and row[3].ax.get_zlabel() == "z"
        assert len(row[3].obstacles) == 2 and len(row[3].trails) == 3
        # each projection shows the obstacles at their projected centres
        for p in row[:3]:
            i, j = p.projection or (0, 1)
            for m, c in enumerate(p.obstacles):
                np.testing.assert_allclose(c.center, res.obstacle_centers[p.index, m, [i, j]])
    assert "projections" in drawn.title.get_text()
    # the animation: three labelled projections
    scene = _Scene(res, trail=0.3, size=480)
    assert [p.projection for p in scene.panels] == [(0, 1), (0, 2), (1, 2)]
    assert [p.ax.get_title() for p in scene.panels] == [
        "x-y projection",
        "x-z projection",
        "y-z projection",
    ]
    renderer = scene.canvas.get_renderer()
    boxes = [p.ax.get_window_extent(renderer) for p in scene.panels]
    assert not any(a.overlaps(b) for k, a in enumerate(boxes) for b in boxes[k + 1 :])
    assert not any(scene.inset.get_tightbbox(renderer).overlaps(b) for b in boxes)


def test_legend_colours_and_names(tmp_path: Path) -> None:
    res = ergocover.run("paper-fig9", overrides=["simulation.duration=0.1"])
    drawn = plot_snapshots(res, pyplot=False)
    assert _labels(drawn.legend) == [
        "obstacle",
        "keep-out (radius + margin)",
        "agent trail",
        "start",
        "agent now",
    ]
    assert drawn.colorbar is not None  # the density (and its zero box) has a colour bar
    events = plot_snapshots(synthetic(), pyplot=False)
    assert {"obstacle path", "failed agent"} <= set(_labels(events.legend))
    assert "keep-out (radius + margin)" not in _labels(events.legend)  # no margins known
    # the animation's legend, beside the domain
    scene = _Scene(res, trail=0.5, size=640)
    assert "trail (last 0.5 s)" in _labels(scene.fig.legends[0])
    # the red x of an agent inside an obstacle is listed only for a run that had one
    safe = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    assert "agent inside an obstacle" not in _labels(_Scene(safe, 0.5, 320).fig.legends[0])
    bare = ergocover.run("paper-fig4", overrides=["simulation.duration=1.0"])
    assert bare.summary["samples_inside_obstacles"] > 0
    assert "agent inside an obstacle" in _labels(_Scene(bare, 0.5, 320).fig.legends[0])
    # distinct colours for any number of agents
    for n in (4, 10, 11, 16, 20, 21, 40):
        colors = agent_colors(n)
        assert colors.shape == (n, 4) and len({tuple(c) for c in colors.round(6)}) == n, n
    many = ergocover.run(
        "paper-fig3",
        overrides=["agents.count=14", "agents.positions=null", "simulation.duration=0.02"],
    )
    fig, ax = plt.subplots()
    panel = draw_snapshot(ax, many, len(many.t) - 1)
    assert len({tuple(np.round(to_rgba(line.get_color()), 6)) for line in panel.trails}) == 14
    plt.close(fig)
    # a YAML file without a name is named after the file, not "custom"
    text = "\n".join(
        line
        for line in (Path(ergocover.__file__).parent / "io/builtin/paper-fig3.yaml")
        .read_text()
        .splitlines()
        if not line.startswith(("name:", "description:"))
    )
    path = tmp_path / "my-field.yaml"
    path.write_text(text + "\n")
    mine = ergocover.run(path, overrides=["simulation.duration=0.02"])
    assert mine.summary.scenario == "my-field.yaml"
    assert plot_snapshots(mine, pyplot=False).title.get_text().startswith("my-field.yaml:")


def test_obstacles_are_vector_patches_with_dashed_keepout() -> None:
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    fig, ax = plt.subplots()
    panel = draw_snapshot(ax, res, len(res.t) - 1)
    assert not ax.images  # no raster under the obstacles (the target is uniform outside them)
    assert [type(p) for p in panel.obstacles] == [Circle] * 4
    for c, r, center in zip(panel.obstacles, res.obstacle_radii, res.obstacle_centers[-1]):
        assert c.get_radius() == r and np.allclose(c.center, center)
        assert c.get_facecolor()[3] < 1.0 and c.get_edgecolor()[3] == 1.0
    ring = panel.keepout
    assert ring is not None and ring in ax.collections
    (_offset, dashes), *_ = ring.get_linestyle()
    assert dashes is not None and len(dashes) >= 2  # dashed
    assert not ring.get_facecolor().any()  # outline only
    assert res.obstacle_margins is not None
    for path, r, m in zip(ring.get_paths(), res.obstacle_radii, res.obstacle_margins):
        extent = np.ptp(path.vertices, axis=0)
        np.testing.assert_allclose(extent, 2 * (r + m), rtol=1e-6)
    plt.close(fig)


def test_fig4_marks_the_samples_inside_obstacles() -> None:
    res = ergocover.run("paper-fig4", overrides=["simulation.duration=0.6"])
    count = res.summary.samples_inside_obstacles
    assert count > 0
    fig, ax = plt.subplots()
    panel = draw_snapshot(ax, res, len(res.t) - 1)
    assert panel.inside is not None
    marks = panel.inside.get_offsets()
    assert len(marks) == count  # record_every = 1: every inside sample is a record
    d = np.linalg.norm(marks[:, None, :] - res.obstacle_centers[0, None, :, :], axis=2)
    assert np.all((d < res.obstacle_radii).any(axis=1))  # each mark is inside an obstacle
    assert to_rgba(panel.inside.get_facecolors()[0])[:3] == (0.8, 0.0, 0.0)
    assert panel.inside.get_zorder() > max(line.get_zorder() for line in panel.trails)
    plt.close(fig)
    drawn = plot_snapshots(res, pyplot=False)
    assert "sample inside an obstacle" in _labels(drawn.legend)
    clean = plot_snapshots(
        ergocover.run("paper-fig3", overrides=["simulation.duration=0.1"]), pyplot=False
    )
    assert "sample inside an obstacle" not in _labels(clean.legend)


def test_metric_marks_agent_events() -> None:
    res = synthetic()  # agent 2 joins at t = 0.3, agent 1 fails at t = 0.5
    drawn = plot_metric(res, pyplot=False)
    assert [float(line.get_xdata()[0]) for line in drawn.events] == [0.3, 0.5]
    assert [t.get_text().strip() for t in drawn.event_labels] == [
        "join: agent 2",
        "fail: agent 1",
    ]
    assert {"join: agent 2", "fail: agent 1"} <= set(_labels(drawn.legend))
    plain = plot_metric(ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"]))
    # one legend for both curves: phi on the left axis, coverage on the right
    assert plain.events == [] and _labels(plain.legend) == [r"$\phi(t)$", "coverage (r = 0.05)"]
    assert plain.coverage is not None and plain.legend.axes is plain.coverage.axes
    plt.close(plain.figure)


def test_partial_run_says_so() -> None:
    problem = prepare("paper-fig3", ["simulation.duration=1.0"])
    flag = StopFlag()

    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        flag.stop = done >= 300

    res = simulate(problem, progress=progress, stop=flag, progress_every=100)
    assert res.summary.complete is False
    note = "PARTIAL RUN: 300 of 1000 steps (stopped at t = 0.3)"
    snaps = plot_snapshots(res, pyplot=False)
    assert note in snaps.title.get_text() and to_rgba(snaps.title.get_color())[0] > 0.7
    metric = plot_metric(res, pyplot=False)
    assert note in metric.title.get_text()
    scene = _Scene(res, trail=0.5, size=320)
    assert any(note in t.get_text() for t in scene.fig.texts)
    full = plot_snapshots(ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"]))
    assert "PARTIAL" not in full.title.get_text()
    plt.close(full.figure)


def test_cli_report_and_figures_of_an_interrupted_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ergocover", "run", "paper-fig3", "--out", str(out),
         "--set", "simulation.duration=200", "--set", "simulation.record_every=100"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out / "result.npz").exists():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.3)  # 200,000 steps take seconds on the compiled engine: still running
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    done = json.loads((out / "summary.json").read_text())["steps_completed"]
    # phi at the last completed step (dt = 0.001), not at the planned T = 200
    assert f"paper-fig3 PARTIAL ({done} of 200000 steps): phi(t={done * 0.001:.10g})=" in stdout
    assert (out / "snapshots.png").exists()
    back = load_result(out)
    assert "PARTIAL RUN" in plot_snapshots(back, pyplot=False).title.get_text()


def test_legends_name_the_map_cells_and_the_keep_out_of_shapes() -> None:
    office = ergocover.run("map-office", overrides=["simulation.duration=0.5"])
    labels = _labels(plot_snapshots(office, pyplot=False).legend)
    assert "occupied map cell" in labels and "obstacle" not in labels  # no red obstacle drawn
    assert "occupied map cell" in _labels(_Scene(office, 0.5, 320).fig.legends[0])
    mixed = ergocover.run("shapes-mixed", overrides=["simulation.duration=0.05"])
    labels = _labels(plot_snapshots(mixed, pyplot=False).legend)
    assert "keep-out (radius + margin)" in labels and "occupied map cell" not in labels
