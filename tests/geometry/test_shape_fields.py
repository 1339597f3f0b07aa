"""The field of eq. 23 on the outward normal of any shape: eq. 26, the circle case, the Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.geometry.bumps import bump_table
from ergocover.geometry.fields import unit_field_flat, unit_field_jacobian
from ergocover.geometry.maps import GridShape, OccupancyGrid
from ergocover.geometry.shape_fields import (
    normal_field,
    normal_field_jacobian,
    pair_terms,
    shape_pairs,
)
from ergocover.geometry.shapes import (
    Ball,
    Box,
    Ellipsoid,
    Polygon,
    Shape,
    ShapeObstacle,
    ShapeSet,
)

U_SHAPE = [[0.2, 0.2], [0.8, 0.2], [0.8, 0.7], [0.65, 0.7], [0.65, 0.35], [0.35, 0.35]]
U_SHAPE += [[0.35, 0.7], [0.2, 0.7]]


def _map_shape() -> GridShape:
    cells = np.zeros((40, 40), dtype=np.int8)
    cells[10:30, 8:12] = 1
    cells[18:22, 12:30] = 1
    return GridShape(OccupancyGrid(cells, 0.025, np.zeros(2)))


KINDS_2D: list[Shape] = [
    Ball(np.array([0.5, 0.5]), 0.2),
    Ellipsoid(np.array([0.5, 0.5]), np.array([0.3, 0.1]), 0.4),
    Box(np.array([0.5, 0.5]), np.array([0.4, 0.2]), -0.7),
    Polygon(np.asarray(U_SHAPE)),
    _map_shape(),
]
KINDS_3D: list[Shape] = [
    Ball(np.array([0.5, 0.5, 0.5]), 0.2),
    Ellipsoid(np.array([0.5, 0.5, 0.5]), np.array([0.3, 0.1, 0.2])),
    Box(np.array([0.5, 0.5, 0.5]), np.array([0.4, 0.2, 0.3])),
]


def _band_points(shape: Shape, rng: np.random.Generator, k: int = 3000) -> np.ndarray:
    x = rng.uniform(0.0, 1.0, size=(k, shape.ndim))
    d = shape.distance(x)
    return x[(d > 0.005) & (d < 0.08)]


@pytest.mark.parametrize("shape", KINDS_2D + KINDS_3D, ids=lambda s: f"{s.kind}-{s.ndim}d")
def test_eq26_holds_for_every_kind(shape: Shape) -> None:
    """``B . F <= 0`` (eq. 26) with ``p = B / |B|``: ``p . F <= 0`` on the whole band."""
    rng = np.random.default_rng(11)
    x = _band_points(shape, rng)
    assert x.shape[0] > 50
    _, n = shape.distance_normal(x)
    p = rng.normal(size=x.shape)
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    f = normal_field(n, p)
    assert np.allclose(np.linalg.norm(f, axis=1), 1.0)
    assert np.max(np.einsum("pi,pi->p", p, f)) <= 1e-12
    pn = np.einsum("pi,pi->p", p, n)
    slide = (pn > 1e-3) & (pn < 1 - 1e-3)
    away = pn < -1e-3
    # lambda = 1: the field lies in the tangent plane; lambda = 0: it is the ergodic direction
    assert np.abs(np.einsum("pi,pi->p", f[slide], n[slide])).max() < 1e-9
    assert np.allclose(f[away], -p[away])


def test_head_on_gets_a_tangent() -> None:
    n = np.array([[0.0, 1.0], [0.6, 0.8]])
    f = normal_field(n, n.copy())
    assert np.allclose(np.einsum("pi,pi->p", f, n), 0.0)
    assert np.allclose(np.linalg.norm(f, axis=1), 1.0)


def test_a_ball_as_a_shape_is_the_circle_law() -> None:
    rng = np.random.default_rng(12)
    ball = Ball(np.array([0.4, 0.6]), 0.15)
    x = _band_points(ball, rng)
    p = rng.normal(size=x.shape)
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    d, n = ball.distance_normal(x)
    r = x - ball.center
    assert np.allclose(normal_field(n, p), unit_field_flat(r, p), atol=1e-12)
    jac = normal_field_jacobian(n, ball.hessian(x), p)
    assert np.allclose(jac, unit_field_jacobian(r, p), atol=1e-9)
    # the blend sees the centre distance and the circle's keep-out and influence radii
    ss = ShapeSet((ShapeObstacle(ball, 0.01, 0.05),), 2)
    _, q, table = pair_terms(d, n, np.zeros(d.size, dtype=np.intp), ss)
    assert np.allclose(q, np.einsum("pi,pi->p", r, r), rtol=1e-12)
    assert np.allclose(table, bump_table(np.full(d.size, 0.16), np.full(d.size, 0.21)))


@pytest.mark.parametrize("shape", KINDS_2D[1:4] + KINDS_3D[1:], ids=lambda s: f"{s.kind}-{s.ndim}d")
def test_jacobian_matches_finite_differences(shape: Shape) -> None:
    rng = np.random.default_rng(13)
    x = _band_points(shape, rng)[:300]
    k = shape.ndim
    p = rng.normal(size=(1, k))
    p = np.repeat(p / np.linalg.norm(p), x.shape[0], axis=0)
    _, n = shape.distance_normal(x)
    jac = normal_field_jacobian(n, shape.hessian(x), p)
    h = 1e-6
    cols = []
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        fp = normal_field(shape.distance_normal(x + e)[1], p)
        fm = normal_field(shape.distance_normal(x - e)[1], p)
        cols.append((fp - fm) / (2 * h))
    ref = np.stack(cols, axis=2)
    good = np.abs(jac - ref).max(axis=(1, 2)) < 1e-4
    # the rest straddle the switch p.n = 0 or a change of the nearest feature
    assert good.mean() > 0.95


def test_shape_pairs_select_the_band() -> None:
    poly = Polygon(np.asarray(U_SHAPE))
    ss = ShapeSet((ShapeObstacle(poly, 0.01, 0.05),), 2)
    x = np.array([[0.5, 0.15], [0.5, 0.4], [0.5, 0.9], [0.1, 0.1]])
    jj, kk, d, n = shape_pairs(x, ss)
    # 0.05 below the bottom and 0.05 above the pocket's floor; the others are too far
    assert jj.tolist() == [0, 1]
    assert d == pytest.approx([0.05, 0.05])
    assert n == pytest.approx(np.array([[0.0, -1.0], [0.0, 1.0]]))
    assert kk.tolist() == [0, 0]
