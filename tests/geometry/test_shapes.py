"""Signed distances, normals, curvature and segment contacts of every shape kind."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
import shapely
from shapely.geometry import Polygon as ShapelyPolygon

from ergocover.geometry.shapes import (
    Ball,
    Box,
    Ellipsoid,
    Polygon,
    ShapeError,
    ShapeObstacle,
    ShapeSet,
    make_shape,
    rotation_2d,
)

U_SHAPE = [
    [0.2, 0.2],
    [0.8, 0.2],
    [0.8, 0.7],
    [0.65, 0.7],
    [0.65, 0.35],
    [0.35, 0.35],
    [0.35, 0.7],
    [0.2, 0.7],
]
STAR = [
    [0.5 + r * np.cos(a), 0.5 + r * np.sin(a)]
    for a, r in zip(np.linspace(0, 2 * np.pi, 10, endpoint=False), [0.3, 0.12] * 5)
]


def _shapely_signed(vertices: list[list[float]], pts: np.ndarray) -> np.ndarray:
    poly = ShapelyPolygon(vertices)
    geoms = shapely.points(pts)
    dist = shapely.distance(poly.exterior, geoms)
    return np.where(shapely.contains(poly, geoms), -dist, dist)


def _fd_gradient(shape: object, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    n = x.shape[1]
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        cols.append((shape.distance(x + e) - shape.distance(x - e)) / (2 * h))  # type: ignore[attr-defined]
    return np.stack(cols, axis=1)


def _fd_hessian(shape: object, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    n = x.shape[1]
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        plus = shape.distance_normal(x + e)[1]  # type: ignore[attr-defined]
        minus = shape.distance_normal(x - e)[1]  # type: ignore[attr-defined]
        cols.append((plus - minus) / (2 * h))
    return np.stack(cols, axis=2)


@pytest.mark.parametrize("vertices", [U_SHAPE, STAR, [[0, 0], [1, 0], [0.4, 0.9]]])
@pytest.mark.parametrize("reverse", [False, True])
def test_polygon_distance_matches_shapely(vertices: list[list[float]], reverse: bool) -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.3, 1.3, size=(3000, 2))
    poly = Polygon(np.asarray(vertices[::-1] if reverse else vertices))
    d, n = poly.distance_normal(pts)
    ref = _shapely_signed(vertices, pts)
    assert np.abs(d - ref).max() < 1e-12
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    # the normal is the gradient: compare with finite differences away from the medial axis
    far = np.abs(d) > 1e-3
    grad = _fd_gradient(poly, pts[far])
    agree = np.abs(grad - n[far]).max(axis=1) < 1e-5
    assert agree.mean() > 0.99  # the few others sit on the medial axis, where d has a kink


def test_polygon_orientation_and_convexity() -> None:
    u = Polygon(np.asarray(U_SHAPE))
    assert not u.convex
    tri = Polygon(np.array([[0, 0], [0.4, 0.9], [1, 0]]))  # clockwise
    assert tri.convex
    pts = np.array([[0.5, 0.3], [0.5, -0.2]])
    d, n = tri.distance_normal(pts)
    assert d[0] < 0 < d[1]
    assert n[1] == pytest.approx([0.0, -1.0])
    # a closed list (first vertex repeated) is the same polygon
    closed = Polygon(np.asarray([*U_SHAPE, U_SHAPE[0]]))
    assert np.array_equal(closed.vertices, u.vertices)


@pytest.mark.parametrize(
    ("vertices", "needle"),
    [
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "self-intersecting: edge 0"),
        ([[0, 0], [1, 0], [1, 1], [0.5, -0.5], [0, 1]], "self-intersecting"),
        ([[0, 0], [1, 0], [2, 0]], "zero area .its vertices are collinear"),
        ([[0, 0], [1, 0], [2, 0], [0.5, 0]], "zero area"),
        ([[0, 0], [1, 0]], "at least 3 vertices"),
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "coincide"),
        ([[0, 0], [2, 0], [1, 0], [1, 1]], "self-intersecting"),
    ],
)
def test_bad_polygons_are_refused(vertices: list[list[float]], needle: str) -> None:
    with pytest.raises(ShapeError, match=needle):
        Polygon(np.asarray(vertices, dtype=float))


@pytest.mark.parametrize("angle", [0.0, 0.6, -2.0])
def test_rectangle_matches_shapely(angle: float) -> None:
    rect = Box(np.array([0.4, 0.6]), np.array([0.5, 0.2]), angle)
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.3, 1.3, size=(3000, 2))
    d, n = rect.distance_normal(pts)
    assert np.abs(d - _shapely_signed(rect.corners.tolist(), pts)).max() < 1e-12
    far = np.abs(d) > 1e-3
    assert np.abs(_fd_gradient(rect, pts[far]) - n[far]).max(axis=1).mean() < 1e-6


def _ellipse_boundary(center: np.ndarray, axes: np.ndarray, angle: float, k: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    local = np.stack([axes[0] * np.cos(t), axes[1] * np.sin(t)], axis=1)
    return np.asarray(local @ rotation_2d(angle).T + center)


@pytest.mark.parametrize(
    ("axes", "angle"), [([0.3, 0.1], 0.7), ([0.1, 0.25], 0.0), ([0.2, 0.2], 1.0)]
)
def test_ellipse_distance_against_a_brute_force_boundary(axes: list[float], angle: float) -> None:
    c = np.array([0.5, 0.45])
    e = Ellipsoid(c, np.asarray(axes), angle)
    rng = np.random.default_rng(5)
    pts = rng.uniform(-0.2, 1.2, size=(400, 2))
    # points on the axes and at the centre: the closed-form branches of the iteration
    rot = rotation_2d(angle)
    on_axes = c + np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.03], [0.5, 0.0], [0.0, -0.4]]) @ rot.T
    pts = np.vstack([pts, on_axes])
    d, n = e.distance_normal(pts)
    bd = _ellipse_boundary(c, np.asarray(axes), angle, 20_000)
    ref = np.sqrt(((pts[:, None, :] - bd[None]) ** 2).sum(-1)).min(axis=1)
    assert np.abs(np.abs(d) - ref).max() < 2e-6  # the sampled boundary's own spacing
    inside = ((((pts - c) @ rot) / np.asarray(axes)) ** 2).sum(axis=1) < 1
    assert np.array_equal(d < 0, inside)
    far = np.abs(d) > 1e-3
    # inside, the medial axis (a segment of the major axis) is where d has a kink
    agree = np.abs(_fd_gradient(e, pts[far]) - n[far]).max(axis=1) < 1e-5
    assert agree[d[far] > 0].all()
    assert agree.mean() > 0.98


def _ellipsoid_reference(axes: np.ndarray, p: np.ndarray) -> float:
    """Distance to the surface: the best of a brute-force grid of surface points, polished."""

    def surf(uv: np.ndarray) -> np.ndarray:
        u, v = uv[..., 0], uv[..., 1]
        return np.stack(
            [axes[0] * np.sin(u) * np.cos(v), axes[1] * np.sin(u) * np.sin(v), axes[2] * np.cos(u)],
            axis=-1,
        )

    grid = np.stack(np.meshgrid(np.linspace(0, np.pi, 181), np.linspace(0, 2 * np.pi, 361)), -1)
    grid = grid.reshape(-1, 2)
    best = grid[np.argmin(((surf(grid) - p) ** 2).sum(axis=1))]
    res = scipy.optimize.minimize(
        lambda uv: float(((surf(uv) - p) ** 2).sum()),
        best,
        method="Nelder-Mead",
        options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 4000},
    )
    return float(np.sqrt(min(res.fun, ((surf(best) - p) ** 2).sum())))


def test_ellipsoid_distance_against_a_brute_force_surface() -> None:
    axes = np.array([0.3, 0.2, 0.1])
    e = Ellipsoid(np.zeros(3), axes)
    rng = np.random.default_rng(6)
    pts = rng.uniform(-0.5, 0.5, size=(60, 3))
    pts[:5, 2] = 0.0  # in coordinate planes: the special cases of the iteration
    pts[5:10, 1] = 0.0
    pts[10:15, 0] = 0.0
    pts[15:18, :2] = 0.0
    pts[18] = 0.0
    d = e.distance(pts)
    ref = np.array([_ellipsoid_reference(axes, p) for p in pts])
    assert np.abs(np.abs(d) - ref).max() < 1e-5
    outside = pts[d > 1e-3]
    assert np.abs(_fd_gradient(e, outside) - e.distance_normal(outside)[1]).max() < 1e-5


def test_box_and_ball_distances_are_exact() -> None:
    box = Box(np.array([0.5, 0.5, 0.5]), np.array([0.2, 0.4, 0.6]))
    pts = np.array(
        [[0.5, 0.5, 0.5], [0.9, 0.5, 0.5], [0.9, 0.9, 0.5], [0.9, 0.9, 1.0], [0.55, 0.6, 0.7]]
    )
    d, n = box.distance_normal(pts)
    assert d == pytest.approx([-0.1, 0.3, np.hypot(0.3, 0.2), np.sqrt(0.09 + 0.04 + 0.04), -0.05])
    assert n[1] == pytest.approx([1, 0, 0])
    assert n[-1] == pytest.approx([1, 0, 0])
    ball = Ball(np.array([0.2, 0.3]), 0.1)
    d, n = ball.distance_normal(np.array([[0.5, 0.7]]))
    assert d[0] == pytest.approx(0.4)
    assert n[0] == pytest.approx([0.6, 0.8])
    assert ball.rho == 0.1  # d + rho is the centre distance: the circle law


@pytest.mark.parametrize(
    "shape",
    [
        Ball(np.array([0.5, 0.5]), 0.2),
        Ball(np.array([0.5, 0.5, 0.5]), 0.2),
        Box(np.array([0.5, 0.5]), np.array([0.4, 0.2]), 0.4),
        Box(np.array([0.5, 0.5, 0.5]), np.array([0.4, 0.2, 0.3])),
        Ellipsoid(np.array([0.5, 0.5]), np.array([0.3, 0.1]), 0.3),
        Ellipsoid(np.array([0.5, 0.5, 0.5]), np.array([0.3, 0.1, 0.2])),
        Polygon(np.asarray(U_SHAPE)),
    ],
    ids=lambda s: s.kind,
)
def test_hessian_is_the_derivative_of_the_normal(shape: object) -> None:
    rng = np.random.default_rng(7)
    n = shape.ndim  # type: ignore[attr-defined]
    pts = rng.uniform(-0.2, 1.2, size=(600, n))
    d = shape.distance(pts)  # type: ignore[attr-defined]
    pts = pts[d > 0.01]
    h = shape.hessian(pts)  # type: ignore[attr-defined]
    ref = _fd_hessian(shape, pts)
    good = np.abs(h - ref).max(axis=(1, 2)) < 1e-4
    assert good.mean() > 0.99  # the rest straddle a switch between nearest features
    assert np.allclose(h, np.swapaxes(h, 1, 2))


def _sampled_first_contact(shape: object, x: np.ndarray, w: np.ndarray, level: float) -> np.ndarray:
    s = np.linspace(0.0, 1.0, 401)
    d = np.stack([shape.distance(x + si * w) for si in s], axis=1)  # type: ignore[attr-defined]
    below = d < level
    return np.where(below.any(axis=1), s[np.argmax(below, axis=1)], 1.0)


@pytest.mark.parametrize(
    "shape",
    [
        Polygon(np.asarray(U_SHAPE)),
        Polygon(np.asarray(STAR)),
        Box(np.array([0.5, 0.5]), np.array([0.4, 0.2]), 0.4),
        Ellipsoid(np.array([0.5, 0.5]), np.array([0.3, 0.1]), 0.3),
        Ellipsoid(np.array([0.5, 0.5, 0.5]), np.array([0.3, 0.1, 0.2])),
        Box(np.array([0.5, 0.5, 0.5]), np.array([0.4, 0.2, 0.3])),
        Ball(np.array([0.5, 0.5, 0.5]), 0.2),
    ],
    ids=lambda s: s.kind,
)
def test_first_contact_never_passes_the_surface(shape: object) -> None:
    rng = np.random.default_rng(8)
    n = shape.ndim  # type: ignore[attr-defined]
    level = 0.02
    x = rng.uniform(-0.2, 1.2, size=(3000, n))
    x = x[shape.distance(x) >= level][:300]  # type: ignore[attr-defined]
    w = rng.normal(size=x.shape) * 0.4
    s = shape.first_contact(x, w, level)  # type: ignore[attr-defined]
    ref = _sampled_first_contact(shape, x, w, level)
    assert np.all(s <= ref + 1e-12)  # never beyond the first sampled point below the level
    assert np.all(ref - s <= 1.0 / 400 + 1e-9)  # and within one sample of it
    assert np.any(s < 1) and np.any(s == 1)
    # the certified prefix really stays above the level (to the contact tolerance)
    ends = x + s[:, None] * w
    assert shape.distance(ends).min() >= level - 1e-9  # type: ignore[attr-defined]


def test_a_tangential_slide_on_the_margin_is_clear() -> None:
    box = Box(np.array([0.5, 0.5]), np.array([0.4, 0.2]))
    x = np.array([[0.4, 0.6 + 0.02]])  # exactly at the level above the top face
    assert box.first_contact(x, np.array([[0.1, 0.0]]), 0.02)[0] == 1.0
    assert box.first_contact(x, np.array([[0.1, -1e-3]]), 0.02)[0] == 0.0
    poly = Polygon(np.asarray(U_SHAPE))
    x = np.array([[0.5, 0.35 + 0.02]])  # on the margin above the bottom of the U's pocket
    assert poly.first_contact(x, np.array([[0.05, 0.0]]), 0.02)[0] == 1.0
    # sliding into the pocket's side: stops where the side's margin begins
    s = poly.first_contact(x, np.array([[0.2, 0.0]]), 0.02)[0]
    assert s == pytest.approx((0.65 - 0.02 - 0.5) / 0.2, abs=1e-9)


@pytest.mark.parametrize(
    ("kind", "params", "needle"),
    [
        ("ellipse", {"center": [0.5, 0.5], "axes": [0.2, 0.0]}, "semi-axes must be > 0"),
        ("ellipsoid", {"center": [0.5, 0.5, 0.5], "axes": [0.2, 0.1]}, "needs 3 semi-axes"),
        ("rectangle", {"center": [0.5, 0.5], "size": [-0.1, 0.2]}, "side lengths must be > 0"),
        ("box", {"center": [0.5, 0.5, 0.5], "size": [0.1, 0.2, 0.3], "angle": 0.3}, "axis-aligned"),
        ("circle", {"center": [0.5, 0.5], "radius": 0.0}, "radius must be > 0"),
        ("blob", {"center": [0.5, 0.5]}, "unknown shape 'blob'"),
    ],
)
def test_bad_shape_parameters(kind: str, params: dict[str, object], needle: str) -> None:
    with pytest.raises(ShapeError, match=needle):
        make_shape(kind, **params)


def test_shape_set_moves_rigidly() -> None:
    poly = Polygon(np.asarray(U_SHAPE))
    ell = Ellipsoid(np.array([0.2, 0.8]), np.array([0.1, 0.05]), 0.2)
    ss = ShapeSet((ShapeObstacle(poly, 0.01, 0.05), ShapeObstacle(ell, 0.02, 0.05)), 2)
    x = np.array([[0.5, 0.1], [0.2, 0.95]])
    off = np.array([[0.1, -0.05], [0.0, 0.1]])
    d, _ = ss.distance_normal(x, off)
    assert d[0, 0] == pytest.approx(poly.distance(x[:1] - off[0])[0])
    assert d[1, 1] == pytest.approx(ell.distance(x[1:] - off[1])[0])
    gap, which, _ = ss.min_gap(x, off, keepout=True)
    assert which.tolist() == [0, 1]
    assert gap[1] == pytest.approx(d[1, 1] - 0.02)
    # a step straight down from above the moved U's bottom stops at its margin
    s = ss.first_contact(np.array([[0.5, 0.5]]), np.array([[0.0, -0.5]]), off)
    assert s[0] == pytest.approx((0.5 - (0.35 - 0.05) - 0.01) / 0.5, abs=1e-9)
