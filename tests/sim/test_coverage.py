"""Tests of the sensor-footprint coverage metrics (sim/coverage.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ergocover.sim.coverage import (
    CoverageGrid,
    coverage_curve,
    min_agent_distance,
    run_metrics,
    time_to_share,
)


def _brute_first_seen(centres: np.ndarray, t: np.ndarray, x: np.ndarray, r: float) -> np.ndarray:
    d = np.linalg.norm(centres[:, None, None, :] - x[None], axis=-1)  # (P, S, N)
    return np.where((d <= r).any(axis=2), t[None, :], np.inf).min(axis=1)


def test_coverage_share_matches_brute_force_on_a_small_case() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(60) * 0.1
    x = rng.uniform([0, 0], [2.0, 1.0], size=(60, 3, 2))
    centers, radii = np.array([[1.0, 0.5], [0.3, 0.2]]), np.array([0.2, 0.1])
    share, grid = coverage_curve(t, x, [2.0, 1.0], 0.13, centers, radii, resolution=40)
    first = _brute_first_seen(grid.centres, t, x, 0.13)
    free = np.all(np.linalg.norm(grid.centres[:, None] - centers, axis=-1) >= radii, axis=1)
    np.testing.assert_array_equal(grid.free, free)
    np.testing.assert_array_equal(grid.first_seen.reshape(-1), first)
    expected = np.array([(first[free] <= ti).mean() for ti in t])
    np.testing.assert_array_equal(share, expected)
    assert 0 < share[0] < share[-1] < 1
    assert np.all(np.diff(share) >= 0)


def test_coverage_in_3d_matches_brute_force() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(20) * 1.0
    x = rng.uniform(0, 1, size=(20, 2, 3))
    share, grid = coverage_curve(t, x, [1, 1, 1], 0.2, resolution=12)
    first = _brute_first_seen(grid.centres, t, x, 0.2)
    np.testing.assert_array_equal(grid.first_seen.reshape(-1), first)
    assert share[-1] == pytest.approx(np.isfinite(first).mean())


def test_a_disc_in_the_middle_covers_its_area() -> None:
    grid = CoverageGrid(np.array([1.0, 1.0]), 0.1, resolution=400)
    grid.add(np.array([[0.5, 0.5]]))
    assert grid.share() == pytest.approx(np.pi * 0.01, rel=2e-3)
    assert grid.free_area == pytest.approx(1.0)


def test_incremental_adds_equal_one_batch_and_nan_rows_are_skipped() -> None:
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 1, size=(500, 2))
    t = np.sort(rng.uniform(0, 3, size=500))
    a = CoverageGrid(np.array([1.0, 1.0]), 0.05, 80)
    b = CoverageGrid(np.array([1.0, 1.0]), 0.05, 80)
    a.add(pts, t)
    for i in range(0, 500, 37):
        b.add(pts[i : i + 37], t[i : i + 37])
    b.add(np.full((3, 2), np.nan), 0.0)
    np.testing.assert_array_equal(a.first_seen, b.first_seen)
    np.testing.assert_array_equal(a.curve([0.5, 1.0, 3.0]), b.curve([0.5, 1.0, 3.0]))
    assert a.share(1.0) == a.curve([1.0])[0]


def test_time_to_share() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    s = np.array([0.1, 0.4, 0.55, 0.95])
    assert time_to_share(t, s, 0.5) == 2.0
    assert time_to_share(t, s, 0.9) == 3.0
    assert np.isnan(time_to_share(t, s, 0.99))


def test_min_agent_distance_matches_brute_force_and_ignores_inactive_agents() -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, size=(30, 5, 2))
    x[3:7, 2] = np.nan
    got = min_agent_distance(x)
    for s in range(30):
        pts = x[s][np.all(np.isfinite(x[s]), axis=1)]
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        assert got[s] == pytest.approx(d[np.triu_indices(len(pts), 1)].min(), rel=1e-12)
    assert np.all(np.isinf(min_agent_distance(x[:, :1])))


def test_run_metrics_reports_every_figure() -> None:
    t = np.linspace(0, 1, 101)
    x = np.stack([np.stack([t, 0.5 + 0 * t], 1), np.stack([t, 0.52 + 0 * t], 1)], axis=1)
    phi = np.r_[np.nan, 1.0 / t[1:]]
    out, curves = run_metrics(
        t,
        x,
        phi,
        [1.0, 1.0],
        np.array([[0.5, 0.9]]),
        np.array([0.05]),
        0.1,
        (0.5, 1.0),
        resolution=50,
        agent_radius=0.011,
    )
    assert out["coverage_final"] == pytest.approx(curves["coverage"][-1])
    assert 0.2 < out["coverage_final"] < 0.3
    assert np.isnan(out["t_cov50"]) and np.isnan(out["t_cov90"])
    assert out["phi_at_0.5"] == pytest.approx(2.0) and out["phi_final"] == pytest.approx(1.0)
    assert out["min_obstacle_clearance"] == pytest.approx(0.4 - 0.05 - 0.02)
    assert out["samples_inside_obstacles"] == 0
    assert out["min_agent_distance"] == pytest.approx(0.02)
    assert out["agent_collisions"] == 101  # closer than 2 * 0.011 at every record


def test_phi_after_the_last_record_is_not_phi_at_the_end() -> None:
    # a phi_time of 100 in a 1 s run was filled with phi(1) (the closest record)
    t = np.linspace(0, 1, 11)
    x = np.full((11, 1, 2), 0.5)
    phi = np.r_[np.nan, 1.0 / t[1:]]
    args = (t, x, phi, [1.0, 1.0], np.zeros((0, 2)), np.zeros(0), 0.1)
    out, _ = run_metrics(*args, (0.5, 1.04, 1.2, 100.0), resolution=20)
    assert out["phi_at_0.5"] == pytest.approx(2.0) and out["phi_at_1.04"] == pytest.approx(1.0)
    assert np.isnan(out["phi_at_1.2"]) and np.isnan(out["phi_at_100"])


def test_bad_radius_is_refused() -> None:
    with pytest.raises(ValueError, match="sensor radius"):
        CoverageGrid(np.array([1.0, 1.0]), 0.0)


def test_every_run_reports_its_coverage(tmp_path: Path) -> None:
    import json

    import ergocover
    from ergocover.sim.results import load_result
    from ergocover.viz.figures import plot_metric

    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.5", "sensor.radius=0.04"])
    extra = res.summary.extra
    assert extra["sensor_radius"] == 0.04 and extra["coverage_thinning"] == 1
    share, _ = coverage_curve(
        res.t, res.positions, [1, 1], 0.04, res.obstacle_centers[0], res.obstacle_radii
    )
    assert extra["coverage_final"] == share[-1] and 0.3 < share[-1] < 1
    assert extra["t_cov50"] == time_to_share(res.t, share, 0.5)
    assert np.isnan(extra["t_cov90"])
    res.save(tmp_path / "r")
    saved = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert saved["coverage_final"] == extra["coverage_final"] and saved["t_cov90"] is None
    drawn = plot_metric(load_result(tmp_path / "r"), pyplot=False)
    np.testing.assert_allclose(drawn.coverage.get_ydata(), share[1:])
    assert "r = 0.04" in drawn.coverage.axes.get_ylabel()


def test_long_runs_thin_the_records_for_the_summary(monkeypatch: pytest.MonkeyPatch) -> None:
    import ergocover
    from ergocover.sim import coverage

    monkeypatch.setattr(coverage, "MAX_SUMMARY_SAMPLES", 100)
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.1"])
    assert res.summary.extra["coverage_thinning"] == 5  # 101 records x 4 agents / 100
    t, _, every = coverage.coverage_of_result(res, 0.05)
    assert every == 5 and t[-1] == res.t[-1] and t.size == 21


def test_coverage_of_a_map_run_is_in_its_frame_and_excludes_blocked_cells() -> None:
    """A run in a map's frame (origin (-10, -7.5)): the summary's coverage equals a brute-force
    count of the free cells (not blocked by the map) within the sensor radius of a record."""
    from ergocover.api import run

    res = run("map-office", ["simulation.duration=6", "simulation.record_every=10"])
    assert res.origin is not None and res.domain is not None
    radius = float(res.summary.extra["sensor_radius"])
    cells = 200  # the default 2-D grid
    h = np.asarray(res.domain.lengths) / cells
    axes = [(np.arange(cells) + 0.5) * h[i] for i in range(2)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    from ergocover.api import prepare

    shapes = prepare("map-office").shapes
    assert shapes is not None
    d, _ = shapes.distance_normal(centres)
    free = np.all(d >= 0.0, axis=1)
    assert 0.5 < free.mean() < 0.99  # walls and furniture take area away
    x = np.asarray(res.positions) - np.asarray(res.origin)[:2]  # back to the engine's frame
    first = _brute_first_seen(centres[free], np.asarray(res.t), x, radius)
    expected = float(np.isfinite(first).mean())
    assert res.summary.extra["coverage_final"] == pytest.approx(expected, abs=2e-3)
    assert expected > 0.05


def test_static_shapes_take_area_away_and_moving_ones_do_not() -> None:
    from ergocover.geometry.shapes import Polygon, ShapeObstacle, ShapeSet
    from ergocover.sim.coverage import shape_blocker

    square = Polygon(np.array([[0.2, 0.2], [0.6, 0.2], [0.6, 0.6], [0.2, 0.6]]))
    shapes = ShapeSet((ShapeObstacle(square, 0.01, 0.05),), 2)
    grid = CoverageGrid(np.ones(2), 0.05, 100, blocked=shape_blocker(shapes))
    assert grid.n_free == 100 * 100 - 40 * 40
    moved = np.zeros((3, 1, 2))
    moved[1:, 0, 0] = 0.1  # it moves: no area taken
    assert shape_blocker(shapes, moved) is None
    shifted = CoverageGrid(np.ones(2), 0.05, 100, blocked=shape_blocker(shapes, shift=[0.2, 0]))
    # the grid's points are shifted by +0.2 in x before the shape is asked: the square is
    # seen 0.2 to the left
    assert shifted.n_free == grid.n_free
    assert not shifted.free.reshape(100, 100)[5, 30] and grid.free.reshape(100, 100)[5, 30]
