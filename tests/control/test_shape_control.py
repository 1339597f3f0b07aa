"""Controllers among shaped obstacles: discrete-time safety along segments, escapes, guards."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.control.avoidance import AvoidanceOptions
from ergocover.control.first_order import FirstOrderController
from ergocover.control.safety.shapes import shape_filter
from ergocover.control.second_order import SecondOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError, UnsafeStateError
from ergocover.geometry.masking import masked_by_shapes
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
from ergocover.geometry.shapes import (
    Ball,
    Box,
    Ellipsoid,
    Polygon,
    Shape,
    ShapeObstacle,
    ShapeSet,
)
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario
from ergocover.sim.engine import simulate

U_SHAPE = np.array(
    [
        [0.2, 0.2],
        [0.8, 0.2],
        [0.8, 0.75],
        [0.65, 0.75],
        [0.65, 0.35],
        [0.35, 0.35],
        [0.35, 0.75],
        [0.2, 0.75],
    ]
)


def _segments_clear(shapes: ShapeSet, path: np.ndarray, margin_tol: float = 1e-9) -> float:
    """Smallest ``d - margin`` over the recorded points and 9 points inside each step."""
    worst = np.inf
    for s in np.linspace(0.0, 1.0, 10):
        pts = (path[:-1] + s * (path[1:] - path[:-1])).reshape(-1, path.shape[-1])
        d, _ = shapes.distance_normal(pts)
        worst = min(worst, float((d - shapes.margins[None]).min()))
    assert worst >= -margin_tol
    return worst


def _run_first_order(
    shapes: ShapeSet, x0: np.ndarray, steps: int, density: object = None, **kw: object
) -> tuple[np.ndarray, FirstOrderController]:
    domain = Domain((1.0,) * x0.shape[1])
    basis = FourierBasis(domain, 12 if x0.shape[1] == 2 else 6)
    dens = masked_by_shapes(Uniform() if density is None else density, shapes)  # type: ignore[arg-type]
    mu = mu_coefficients(dens, basis, 48 if x0.shape[1] == 2 else 16)
    ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=0.004, shapes=shapes, **kw)  # type: ignore[arg-type]
    x = x0.copy()
    path = [x.copy()]
    for _ in range(steps):
        u = ctrl.step(positions=x)
        assert np.all(np.linalg.norm(u, axis=1) <= 1.0)
        x = x + u * ctrl.dt
        path.append(x.copy())
    return np.array(path), ctrl


@pytest.mark.parametrize(
    "shape",
    [
        Polygon(U_SHAPE),
        Ellipsoid(np.array([0.5, 0.5]), np.array([0.3, 0.12]), 0.5),
        Box(np.array([0.5, 0.5]), np.array([0.5, 0.15]), -0.4),
    ],
    ids=lambda s: s.kind,
)
def test_first_order_keeps_every_segment_out_of_the_margin(shape: Shape) -> None:
    shapes = ShapeSet((ShapeObstacle(shape, 0.01, 0.05),), 2)
    x0 = np.array([[0.05, 0.05], [0.95, 0.95], [0.05, 0.95], [0.95, 0.1], [0.5, 0.95]])
    path, ctrl = _run_first_order(shapes, x0, 700)
    _segments_clear(shapes, path)
    assert np.all((path >= 0) & (path <= 1))
    assert ctrl.stats.filter_acted > 0  # the filter had something to do


def test_moving_shape_is_avoided_in_its_own_frame() -> None:
    rect = Box(np.array([0.5, 0.5]), np.array([0.3, 0.1]), 0.3)
    shapes = ShapeSet((ShapeObstacle(rect, 0.01, 0.05),), 2)
    domain = Domain((1.0, 1.0))
    basis = FourierBasis(domain, 10)
    mu = mu_coefficients(Uniform(), basis, 40)
    dt = 0.004
    ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=dt, shapes=shapes)
    x = np.array([[0.1, 0.1], [0.9, 0.9], [0.5, 0.85], [0.5, 0.15]])

    def offset(t: float) -> np.ndarray:
        return np.array([[0.25 * np.sin(2 * np.pi * t / 2.0), 0.0]])

    worst = np.inf
    for i in range(500):
        t = i * dt
        u = ctrl.step(positions=x, shape_offsets=offset(t), next_shape_offsets=offset(t + dt))
        x = x + u * dt
        d, _ = shapes.distance_normal(x, offset(t + dt))
        worst = min(worst, float(d.min()))
    assert worst >= 0.01 - 1e-9


def test_u_trap_agents_leave_the_concavity_and_phi_decays() -> None:
    """The built-in u-trap: agents start in the pocket of a U, the target lies below its floor."""
    problem = build_problem(load_scenario("u-trap", ["simulation.duration=4"]))
    res = simulate(problem)
    assert problem.shapes is not None
    path = res.positions
    _segments_clear(problem.shapes, path)
    outside_hull = (path[..., 0] < 0.2) | (path[..., 0] > 0.8) | (path[..., 1] < 0.2)
    outside_hull |= path[..., 1] > 0.75
    assert outside_hull.any(axis=0).all()  # every agent got out of the U
    assert res.summary.samples_inside_obstacles == 0
    t = res.t
    early = res.phi[np.argmin(np.abs(t - 0.4))]
    assert res.phi[-1] < 0.5 * early


def test_concave_corner_the_filter_turns_along_the_next_face() -> None:
    """Pushed into a concave corner, the agent moves along the next face instead of stopping."""
    shapes = ShapeSet((ShapeObstacle(Polygon(U_SHAPE), 0.01, 0.05),), 2)
    x = np.array([[0.36, 0.36]])  # at the margin of the pocket's floor and left wall
    res = shape_filter(x, np.array([[-1.0, 0.0]]), 0.004, np.ones(2), shapes)
    assert res.acted[0] and not res.held[0]
    assert res.velocities[0] == pytest.approx([0.0, 1.0], abs=1e-9)  # up the left wall
    # straight into the floor: the slide along it is the nearest admissible step
    res = shape_filter(
        x + np.array([[0.1, 0.0]]), np.array([[-0.6, -0.8]]), 0.004, np.ones(2), shapes
    )
    assert res.velocities[0] == pytest.approx([-0.6, 0.0])


def test_escape_mode_follows_the_boundary_out_of_the_pocket() -> None:
    shapes = ShapeSet((ShapeObstacle(Polygon(U_SHAPE), 0.01, 0.05),), 2)
    domain = Domain((1.0, 1.0))
    basis = FourierBasis(domain, 8)
    mu = mu_coefficients(Uniform(), basis, 32)
    ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=0.004, shapes=shapes)
    x = np.array([[0.64, 0.36]])  # the pocket's lower right corner
    ctrl.set_escaping(np.array([True]))
    path = [x.copy()]
    for _ in range(250):
        x = x + ctrl.step(positions=x) * ctrl.dt
        path.append(x.copy())
    arr = np.array(path)
    _segments_clear(shapes, arr)
    # counter-clockwise about the U: along the floor to the left corner, then up the wall
    assert arr[:, 0, 1].max() > 0.75
    assert ctrl.stats.escapes == 250


def test_second_order_3d_boxes_ellipsoids_spheres() -> None:
    shapes = ShapeSet(
        (
            ShapeObstacle(Box(np.array([0.5, 0.5, 0.3]), np.array([0.3, 0.2, 0.4])), 0.02, 0.06),
            ShapeObstacle(
                Ellipsoid(np.array([0.3, 0.7, 0.7]), np.array([0.15, 0.1, 0.08])), 0.02, 0.06
            ),
            ShapeObstacle(Ball(np.array([0.75, 0.3, 0.7]), 0.1), 0.02, 0.06),
        ),
        3,
    )
    domain = Domain((1.0, 1.0, 1.0))
    basis = FourierBasis(domain, 6)
    mu = mu_coefficients(masked_by_shapes(Uniform(), shapes), basis, 16)
    dt = 0.005
    ctrl = SecondOrderController(
        basis, mu, f_max=50.0, damping=2.5, gain=30.0, dt=dt, shapes=shapes
    )
    x = np.array([[0.1, 0.1, 0.1], [0.9, 0.9, 0.9], [0.1, 0.9, 0.5], [0.9, 0.1, 0.5]])
    v = np.zeros_like(x)
    path = [x.copy()]
    for _ in range(600):
        u = ctrl.step(positions=x, velocities=v)
        assert np.all(np.linalg.norm(u, axis=1) <= 50.0)
        x, v = x + v * dt, v + u * dt
        path.append(x.copy())
    arr = np.array(path)
    _segments_clear(shapes, arr)
    assert np.all((arr >= 0) & (arr <= 1))
    assert ctrl.stats.tracking > 0


def test_guard_and_configuration_errors() -> None:
    shapes = ShapeSet((ShapeObstacle(Polygon(U_SHAPE), 0.01, 0.05),), 2)
    basis = FourierBasis(Domain((1.0, 1.0)), 8)
    mu = mu_coefficients(Uniform(), basis, 32)
    ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=0.004, shapes=shapes)
    with pytest.raises(UnsafeStateError, match="inside a shaped obstacle"):
        ctrl.step(positions=np.array([[0.5, 0.3]]))
    # inside the margin: steered out along the outward normal
    u = ctrl.step(positions=np.array([[0.5, 0.355]]))
    assert u[0] == pytest.approx([0.0, 1.0], abs=1e-9)
    assert ctrl.stats.margin_exits == 1
    recover = FirstOrderController(
        basis, mu, u_max=1.0, dt=0.004, shapes=shapes, on_unsafe="recover"
    )
    u = recover.step(positions=np.array([[0.5, 0.3]]))
    assert u[0, 1] > 0 and recover.stats.recoveries == 1  # out through the nearer side
    with pytest.raises(ConfigurationError, match="numba"):
        FirstOrderController(basis, mu, u_max=1.0, dt=0.004, shapes=shapes, kernel="numba")
    with pytest.raises(UnsafeStateError, match="margin \\+ band"):
        FirstOrderController(basis, mu, u_max=20.0, dt=0.004, shapes=shapes)


def test_a_ball_shape_blends_like_the_circle() -> None:
    """Without filters, a ball as a shape gives the circle law's controls."""
    basis = FourierBasis(Domain((1.0, 1.0)), 10)
    mu = mu_coefficients(Uniform(), basis, 40)
    opts = AvoidanceOptions(inter_agent=False, safety_filter=False)
    circle = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.15)], 2)
    ball = ShapeSet((ShapeObstacle(Ball(np.array([0.5, 0.5]), 0.15), 0.01, 0.05),), 2)
    a = FirstOrderController(basis, mu, 1.0, 0.004, circle, opts)
    b = FirstOrderController(basis, mu, 1.0, 0.004, None, opts, shapes=ball)
    x = np.array([[0.2, 0.3], [0.7, 0.75]])
    for _ in range(200):
        ua = a.step(positions=x)
        ub = b.step(positions=x)
        assert np.allclose(ua, ub, atol=1e-9)
        x = x + ua * 0.004


@pytest.mark.long
def test_second_order_guard_tests_braking_into_a_shape() -> None:
    """A measured state whose full braking runs into a polygon raises, naming it; the same
    speed away from it, or one that stops short, is accepted; and accepted random states near
    the polygon stay out of it over the steps that follow."""
    shapes = ShapeSet((ShapeObstacle(Polygon(U_SHAPE), 0.01, 0.05),), 2)
    basis = FourierBasis(Domain((1.0, 1.0)), 8)
    mu = mu_coefficients(masked_by_shapes(Uniform(), shapes), basis, 32)

    def make() -> SecondOrderController:
        return SecondOrderController(basis, mu, 100.0, 2.5, 30.0, 0.005, shapes=shapes)

    # the left arm's outer face is x = 0.2 (y in [0.2, 0.75]); 0.03 to go at 3 needs 0.0525
    with pytest.raises(UnsafeStateError, match=r"agent 0 .* into a shape or the map's walls"):
        make().step(positions=[[0.17, 0.5]], velocities=[[3.0, 0.0]])
    make().step(positions=[[0.17, 0.5]], velocities=[[-3.0, 0.0]])
    make().step(positions=[[0.2 - 0.0525 - 0.004, 0.5]], velocities=[[3.0, 0.0]])
    rng = np.random.default_rng(3)
    accepted = rejected = 0
    for _ in range(150):
        ctrl = make()
        x = np.array([[rng.uniform(0.12, 0.2), rng.uniform(0.25, 0.7)]])
        v = rng.normal(size=(1, 2))
        v *= rng.uniform(0.0, float(ctrl.scaling.v_max)) / np.linalg.norm(v)
        try:
            u = ctrl.step(positions=x, velocities=v)
        except UnsafeStateError:
            rejected += 1
            continue
        accepted += 1
        for _ in range(40):
            x, v = x + v * ctrl.dt, v + u * ctrl.dt
            assert not shapes.contains(x).any()
            u = ctrl.step(positions=x, velocities=v)
    assert accepted > 50 and rejected > 5


def test_a_margin_exit_between_a_disc_and_a_box_does_not_run_into_either() -> None:
    """A disc and a box 0.06 apart (margins 0.02): an agent at rest in either margin used to
    leave it at full speed and run into the other (step 9). Exits are now checked against
    the circles and the shapes; every start in the strip stays clear and is never rejected
    by a later step."""
    shapes = ShapeSet(
        (ShapeObstacle(Box(np.array([0.5, 0.76]), np.array([0.3, 0.2])), 0.02, 0.05),), 2
    )
    obstacles = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.1, 0.02, 0.05)], 2)
    basis = FourierBasis(Domain((1.0, 1.0)), 8)
    mu = mu_coefficients(masked_by_shapes(Uniform(), shapes), basis, 32)
    rng = np.random.default_rng(1)
    starts = [np.array([0.4897, 0.6564]), np.array([0.49, 0.6036])]
    starts += [np.array([rng.uniform(0.45, 0.55), rng.uniform(0.6, 0.66)]) for _ in range(20)]
    for x0 in starts:
        ctrl = SecondOrderController(basis, mu, 100.0, 2.5, 30.0, 0.005, obstacles, shapes=shapes)
        x, v = x0[None].copy(), np.zeros((1, 2))
        for _ in range(60):
            u = ctrl.step(positions=x, velocities=v)
            x, v = x + v * ctrl.dt, v + u * ctrl.dt
            assert np.linalg.norm(x[0] - [0.5, 0.5]) >= 0.1
            assert not shapes.contains(x).any()
