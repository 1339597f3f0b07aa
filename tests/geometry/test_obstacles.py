"""Tests of the obstacle geometry."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.core.domain import Domain
from ergocover.geometry.obstacles import (
    CircularObstacle,
    ObstacleSet,
    center_distances,
    clearance,
    min_clearance,
)


def test_radii() -> None:
    o = CircularObstacle((0.5, 0.5), 0.1, margin=0.01, band=0.05)
    assert o.keepout == pytest.approx(0.11, abs=1e-15)
    assert o.influence == pytest.approx(0.16, abs=1e-15)
    d = CircularObstacle((0.5, 0.5, 0.2), 0.1)
    assert (d.margin, d.band) == (0.01, 0.05)
    assert d.center == (0.5, 0.5, 0.2)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"center": (0.5, np.nan), "radius": 0.1},
        {"center": (0.5, 0.5), "radius": 0.0},
        {"center": (0.5, 0.5), "radius": -0.1},
        {"center": (0.5, 0.5), "radius": 0.1, "margin": -0.01},
        {"center": (0.5, 0.5), "radius": 0.1, "band": 0.0},
        {"center": (0.5, 0.5), "radius": np.inf},
    ],
)
def test_invalid_obstacles_raise(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        CircularObstacle(**kwargs)  # type: ignore[arg-type]


def test_obstacle_set_packing() -> None:
    obs = [
        CircularObstacle((0.5, 0.5), 0.1, margin=0.01, band=0.05),
        CircularObstacle((0.2, 0.3), 0.05, margin=0.0, band=0.1),
    ]
    s = ObstacleSet.from_obstacles(obs, 2)
    assert len(s) == 2
    np.testing.assert_array_equal(s.centers, [[0.5, 0.5], [0.2, 0.3]])
    np.testing.assert_allclose(s.keepout, [0.11, 0.05], atol=1e-15)
    np.testing.assert_allclose(s.influence, [0.16, 0.15], atol=1e-15)
    moved = s.moved_to([[0.6, 0.6], [0.1, 0.1]])
    np.testing.assert_array_equal(moved.centers, [[0.6, 0.6], [0.1, 0.1]])
    np.testing.assert_array_equal(moved.keepout, s.keepout)
    empty = ObstacleSet.from_obstacles([], 3)
    assert len(empty) == 0 and empty.centers.shape == (0, 3)
    with pytest.raises(ValueError, match="dimension"):
        ObstacleSet.from_obstacles(obs, 3)


def test_distances_and_clearance() -> None:
    x = np.array([[0.5, 0.8], [0.0, 0.0], [0.2, 0.3]])
    c = np.array([[0.5, 0.5], [0.3, 0.4]])
    r = np.array([0.1, 0.05])
    expected = np.array(
        [
            [0.3, np.hypot(0.2, 0.4)],
            [np.hypot(0.5, 0.5), 0.5],
            [np.hypot(0.3, 0.2), np.hypot(0.1, 0.1)],
        ]
    )
    np.testing.assert_allclose(center_distances(x, c), expected, rtol=1e-15)
    np.testing.assert_allclose(clearance(x, c, r), expected - r[None], rtol=1e-14)
    assert min_clearance(x, c, r) == pytest.approx(np.hypot(0.1, 0.1) - 0.05, rel=1e-14)
    # negative inside
    assert min_clearance(np.array([[0.5, 0.55]]), c, r) == pytest.approx(-0.05, abs=1e-15)
    assert min_clearance(x, np.zeros((0, 2)), np.zeros(0)) == np.inf
    assert min_clearance(np.zeros((0, 2)), c, r) == np.inf


def test_domain_geometry() -> None:
    dom = Domain((2.0, 1.5))
    assert dom.volume == 3.0 and dom.ndim == 2
    np.testing.assert_array_equal(
        dom.contains(np.array([[0.0, 1.5], [2.0, 0.0], [2.0001, 1.0], [1.0, -1e-12]])),
        [True, True, False, False],
    )
    np.testing.assert_allclose(
        dom.wall_distance(np.array([[1.0, 0.75], [0.1, 1.0], [2.5, 0.5]])), [0.75, 0.1, -0.5]
    )
    cx, cy = dom.cell_centres((4, 3))
    np.testing.assert_allclose(cx, [0.25, 0.75, 1.25, 1.75])
    np.testing.assert_allclose(cy, [0.25, 0.75, 1.25])
    for bad in [(1.0,), (1.0, 1.0, 1.0, 1.0), (1.0, 0.0), (1.0, np.inf)]:
        with pytest.raises(ValueError):
            Domain(bad)
