"""view.html's payload and text (no browser): what the page is given to draw is what happened."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_animation import synthetic

import ergocover
from ergocover.api import prepare
from ergocover.sim.coverage import CoverageGrid
from ergocover.sim.engine import StopFlag, simulate
from ergocover.sim.results import Result, load_result, save_result
from ergocover.viz.view import build_view, column_levels, view_data, write_view

NUMPY = "simulation.engine=numpy"


@pytest.fixture(scope="module")
def quadrotor(tmp_path_factory: pytest.TempPathFactory) -> Result:
    """quadrotor-3d as ``ergocover view`` sees it: saved and loaded back."""
    res = ergocover.run("quadrotor-3d", overrides=["simulation.duration=1.0", NUMPY])
    folder = tmp_path_factory.mktemp("quadrotor") / "run"
    save_result(res, folder)
    return load_result(folder)


def partial_run() -> Result:
    """paper-fig3 stopped after 300 of its 1000 steps."""
    problem = prepare("paper-fig3", ["simulation.duration=1.0", NUMPY])
    flag = StopFlag()

    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        flag.stop = done >= 300

    res = simulate(problem, progress=progress, stop=flag, progress_every=100)
    assert res.summary.complete is False
    return res


def test_a_partial_run_says_so(tmp_path: Path) -> None:
    res = partial_run()
    save_result(res, tmp_path / "run")
    text = write_view(tmp_path / "run").read_text()
    note = "PARTIAL RUN: 300 of 1000 steps (stopped at t = 0.3)"
    assert f"<div id='partial' class='partial' role='alert'>{note}" in text
    assert "(PARTIAL RUN)</title>" in text
    full = build_view(ergocover.run("paper-fig3", overrides=["simulation.duration=0.05", NUMPY]))
    assert "id='partial'" not in full and "PARTIAL" not in full.split("<script")[0]


def test_column_levels_are_the_seen_share_of_each_column() -> None:
    grid = CoverageGrid(np.ones(3), 0.12, 8)
    rng = np.random.default_rng(3)
    pts = rng.uniform(0.0, 1.0, (12, 3))
    times = np.arange(12, dtype=float)
    grid.add(pts, times)
    levels = column_levels(grid, times, 4)
    assert levels.shape == (8, 8, 4)
    first = grid.first_seen.reshape(8, 8, 8)
    for f in (0, 3, 7, 11):
        true = (first <= times[f]).sum(axis=2) / 8  # every cell is free here
        shown = ((levels >= 0) & (levels <= f)).sum(axis=2) / 4
        assert np.all(shown <= true + 1e-12) and np.all(shown > true - 0.25 - 1e-12)


def test_the_3d_tint_adds_up_to_the_coverage(quadrotor: Result) -> None:
    """A 3-D run's tint was the x-y projection of every sensor ball: a cell seen at any height
    was tinted in full, and the page looked covered at 24.7 % coverage. The tint is now each
    column's seen share, which sums (weighted by free cells) to coverage(t) within 1/levels."""
    data = view_data(quadrotor, 0.05)
    cov = data["coverage_grid"]
    levels = cov["levels"]
    assert levels == 8
    frames = np.asarray(cov["first_frame"])
    free = np.asarray(cov["free"], dtype=float)
    assert frames.shape == (*free.shape, levels)
    coverage = np.asarray(data["coverage"], dtype=float)
    for f in (len(coverage) // 3, len(coverage) - 1):
        shown = ((frames >= 0) & (frames <= f)).sum(axis=2) / levels
        tint = float((shown * free).sum() / free.sum())
        assert coverage[f] - 1.0 / levels <= tint <= coverage[f] + 1e-9, (f, tint, coverage[f])
    # what a projection shows is far more than what was seen
    projected = float(((frames >= 0).any(axis=2) & (free > 0)).mean())
    assert projected > 2 * coverage[-1]


def test_view_knows_the_spheres_keep_out(quadrotor: Result) -> None:
    assert quadrotor.obstacle_margins is None  # the loaded arrays do not say (mixed shapes)
    data = view_data(quadrotor, 0.05)
    radius = np.asarray(data["obstacles"]["radius"])
    np.testing.assert_allclose(np.asarray(data["obstacles"]["keepout"]), radius + 0.02)


def test_map_view_says_metres_and_shows_the_density_scale() -> None:
    office = ergocover.run(
        "map-office", overrides=["simulation.duration=0.5", "simulation.record_every=10", NUMPY]
    )
    text = build_view(office, 0.5)
    assert "domain 20 x 15 m (map frame, lower corner (-10, -7.5))" in text
    assert "sensor radius 0.5 m" in text
    assert "<span id='density-scale'>target density (1 = its mean)" in text
    data = view_data(office, 0.5)
    assert data["unit"] == "m" and data["density"]["max_over_mean"] == pytest.approx(1.9, 0.05)
    plain = build_view(synthetic())  # uniform target, unit square
    assert "target density: uniform (not drawn)" in plain and "domain 1 x 1," in plain


def test_view_carries_the_agents_keep_out() -> None:
    res = synthetic()
    assert view_data(res)["agent_keepout"] == 0.0
    keep = replace(res, summary=replace(res.summary, agent_keepout=0.01))
    assert view_data(keep)["agent_keepout"] == 0.01
    assert "(at most their keep-out 0.01 across, at least 3 px)" in build_view(keep)
