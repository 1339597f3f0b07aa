"""Tests of the peer methods (hedac, lawnmower, random-walk, mezic2011) and their safety layer."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ergocover.control.contract import ContractError, Observation, check_controller
from ergocover.control.dynamics import step_length
from ergocover.control.first_order import FirstOrderController
from ergocover.control.peers._base import PeerController
from ergocover.control.peers.hedac import (
    HedacController,
    apply_axes,
    axis_matrices,
    coefficients_to_grid,
    grid_to_coefficients,
    helmholtz_coefficients,
    solve_helmholtz_grid,
)
from ergocover.control.peers.lawnmower import LawnmowerController, plan_routes
from ergocover.control.peers.mezic2011 import Mezic2011Controller
from ergocover.control.peers.random_walk import RandomWalkController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import ObstacleMask, Uniform, mu_coefficients, sample_grid
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
from ergocover.sim.coverage import CoverageGrid

FIG3_CENTERS = np.array([[0.5, 0.5], [0.2, 0.3], [0.7, 0.2], [0.3, 0.8]])
FIG3_RADII = np.array([0.10, 0.05, 0.08, 0.05])
FIG3_STARTS = np.array([[0.35, 0.70], [0.05, 0.30], [0.10, 0.95], [0.83, 0.03]])
U_MAX, DT = 5.0, 0.001
PEERS = (HedacController, LawnmowerController, RandomWalkController, Mezic2011Controller)


def _fig3(modes: int = 20) -> tuple[FourierBasis, np.ndarray, ObstacleSet, np.ndarray]:
    basis = FourierBasis(Domain((1.0, 1.0)), modes)
    density = ObstacleMask(Uniform(), FIG3_CENTERS, FIG3_RADII)
    mu = mu_coefficients(density, basis, resolution=100)
    obs = ObstacleSet.from_obstacles(
        [CircularObstacle(tuple(c), float(r)) for c, r in zip(FIG3_CENTERS, FIG3_RADII)], 2
    )
    grid = sample_grid(density, basis.domain, (100, 100))
    return basis, mu, obs, grid


def _make(cls: type[PeerController], modes: int = 20, **kw: Any) -> Any:
    basis, mu, obs, grid = _fig3(modes)
    if cls is HedacController:
        kw.setdefault("target_grid", grid)
    return cls(basis, mu, U_MAX, DT, obs, **kw)


def _rollout(
    ctrl: Any, x0: np.ndarray, steps: int, velocity: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (steps + 1, N, n) under the controller; obstacles move at ``velocity``."""
    x = x0.copy()
    xs = [x]
    centers = []
    obs = ctrl.obstacles
    for i in range(steps):
        if velocity is None:
            u = ctrl.step(positions=x)
            centers.append(obs.centers)
        else:
            c_now = obs.centers + velocity * i * DT
            c_next = obs.centers + velocity * (i + 1) * DT
            u = ctrl.step(Observation(x, obstacle_centers=c_now, next_obstacle_centers=c_next))
            centers.append(c_next)
        x = x + u * DT
        xs.append(x)
    return np.array(xs), np.array(centers)


# ---------------------------------------------------------------------------- the contract
@pytest.mark.parametrize("cls", PEERS, ids=lambda c: c.method)
def test_every_peer_satisfies_the_contract(cls: type[PeerController]) -> None:
    ctrl = _make(cls)
    check_controller(ctrl, steps=30, n_agents=4)
    assert ctrl.order == 1 and ctrl.bound == U_MAX


@pytest.mark.parametrize("cls", [HedacController, RandomWalkController, Mezic2011Controller])
def test_peers_satisfy_the_contract_in_3d(cls: type) -> None:
    basis = FourierBasis(Domain((1.0, 1.0, 0.5)), 6)
    mu = np.zeros(basis.shape)
    mu[0, 0, 0] = 1.0 / np.sqrt(0.5)
    obs = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5, 0.25), 0.1)], 3)
    kw = {"resolution": 12} if cls is HedacController else {}
    check_controller(cls(basis, mu, 2.0, 0.01, obs, **kw), steps=10)


def test_lawnmower_refuses_3d_with_a_clear_message() -> None:
    basis = FourierBasis(Domain((1.0, 1.0, 1.0)), 4)
    with pytest.raises(ConfigurationError, match="2-D only"):
        LawnmowerController(basis, np.zeros(basis.shape), 1.0, 0.01)


def test_a_broken_peer_fails_the_contract() -> None:
    class TooFast(RandomWalkController):
        def step(self, observation=None, /, **fields):  # type: ignore[no-untyped-def]
            return 2.0 * super().step(observation, **fields)

    with pytest.raises(ContractError, match="bound"):
        check_controller(_make(TooFast))


def test_positional_arrays_are_refused() -> None:
    with pytest.raises(TypeError, match="keyword"):
        _make(RandomWalkController).step(FIG3_STARTS)


@pytest.mark.parametrize("cls", PEERS, ids=lambda c: c.method)
def test_every_peer_steps_as_far_as_the_ergodic_controller(cls: type) -> None:
    # one source for u_max dt: control.dynamics.step_length, read by every first-order method
    ctrl = _make(cls)
    basis, mu, obs, _ = _fig3()
    ergodic = FirstOrderController(basis, mu, U_MAX, DT, obs)
    assert ctrl.step_length == ergodic.step_length == step_length(U_MAX, DT)


@pytest.mark.parametrize("cls", PEERS, ids=lambda c: c.method)
def test_reset_forgets_everything(cls: type) -> None:
    ctrl = _make(cls)
    _rollout(ctrl, FIG3_STARTS, 20)
    ctrl.reset()
    fresh = _make(cls)
    a, _ = _rollout(ctrl, FIG3_STARTS, 20)
    b, _ = _rollout(fresh, FIG3_STARTS, 20)
    np.testing.assert_array_equal(a, b)
    assert ctrl.stats.steps == 20


# ---------------------------------------------------------------------------- safety
@pytest.mark.parametrize("cls", PEERS, ids=lambda c: c.method)
def test_no_peer_enters_a_keepout_ball(cls: type) -> None:
    ctrl = _make(cls)
    xs, _ = _rollout(ctrl, FIG3_STARTS, 1500)
    obs = ctrl.obstacles
    gap = np.linalg.norm(xs[:, :, None, :] - obs.centers[None, None], axis=-1) - obs.keepout
    assert gap.min() >= -1e-12
    assert np.all((xs >= 0.0) & (xs <= 1.0))


@pytest.mark.parametrize("cls", PEERS, ids=lambda c: c.method)
def test_no_peer_enters_a_moving_keepout_ball(cls: type) -> None:
    ctrl = _make(cls)
    velocity = np.array([[0.3, 0.0], [0.0, 0.4], [-0.2, 0.2], [0.25, -0.1]])
    xs, centers = _rollout(ctrl, FIG3_STARTS, 600, velocity)
    keep = ctrl.obstacles.keepout
    gap = np.linalg.norm(xs[1:, :, None, :] - centers[:, None], axis=-1) - keep
    assert gap.min() >= -1e-12


@pytest.mark.parametrize("cls", PEERS, ids=lambda c: c.method)
def test_no_two_agents_come_closer_than_the_keepout_distance(cls: type) -> None:
    d = 0.02
    starts = np.array([[0.05, 0.05], [0.1, 0.05], [0.05, 0.1], [0.95, 0.95], [0.9, 0.95]])
    ctrl = _make(cls, agent_keepout=d)
    xs, _ = _rollout(ctrl, starts, 1500)
    gaps = np.linalg.norm(xs[:, :, None] - xs[:, None], axis=-1)
    gaps[:, np.arange(5), np.arange(5)] = np.inf
    assert gaps.min() >= d * (1 - 1e-12)
    if cls in (HedacController, RandomWalkController):
        # these teams do meet here: the filter had work to do, and without it they come closer
        assert ctrl.stats.pair_acted > 0
        ys, _ = _rollout(_make(cls), starts, 1500)
        g2 = np.linalg.norm(ys[:, :, None] - ys[:, None], axis=-1)
        g2[:, np.arange(5), np.arange(5)] = np.inf
        assert g2.min() < d


def test_the_pair_filter_keeps_agents_apart_among_moving_obstacles() -> None:
    d = 0.02
    ctrl = _make(RandomWalkController, agent_keepout=d, seed=1)
    velocity = np.array([[0.3, 0.0], [0.0, 0.4], [-0.2, 0.2], [0.25, -0.1]])
    starts = np.array([[0.05, 0.05], [0.08, 0.05], [0.05, 0.08], [0.9, 0.9]])
    xs, centers = _rollout(ctrl, starts, 800, velocity)
    gaps = np.linalg.norm(xs[:, :, None] - xs[:, None], axis=-1)
    gaps[:, np.arange(4), np.arange(4)] = np.inf
    keep = ctrl.obstacles.keepout
    obstacle_gap = np.linalg.norm(xs[1:, :, None, :] - centers[:, None], axis=-1) - keep
    assert obstacle_gap.min() >= -1e-12
    conflicts = ctrl.stats.pair_conflicts
    assert gaps.min() >= d * (1 - 1e-12) or conflicts > 0


def test_parked_agents_are_avoided() -> None:
    ctrl = _make(Mezic2011Controller, agent_keepout=0.02)
    parked = np.array([[0.5, 0.9]])
    x = np.array([[0.5, 0.95], [0.1, 0.1]])
    xs = [x]
    for _ in range(600):
        x = x + ctrl.step(positions=x, parked_agents=parked) * DT
        xs.append(x)
    d = np.linalg.norm(np.array(xs) - parked[0], axis=-1)
    assert d.min() >= 0.02 * (1 - 1e-12)


def test_escaping_agents_follow_the_keepout_surface() -> None:
    ctrl = _make(RandomWalkController)
    x = np.array([[0.5, 0.62], [0.9, 0.9]])  # agent 0 just above the big obstacle
    ctrl.set_escaping(np.array([True, False]))
    u = ctrl.step(positions=x)
    # counter-clockwise tangent of the obstacle at (0.5, 0.5): moving in -x
    assert u[0, 0] < -0.99 * U_MAX and abs(u[0, 1]) < 1e-9
    assert ctrl.stats.escapes == 1


# ---------------------------------------------------------------------------- mezic2011
def test_mezic2011_is_the_first_order_law_without_avoidance_when_nothing_is_in_the_way() -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 20)
    mu = mu_coefficients(Uniform(), basis, resolution=40)
    ours = Mezic2011Controller(basis, mu, U_MAX, DT)
    ref = FirstOrderController(basis, mu, U_MAX, DT, avoidance=None)
    x = y = FIG3_STARTS.copy()
    for _ in range(400):
        u = ours.step(positions=x)
        v = ref.step(positions=y)
        np.testing.assert_array_equal(u, v)
        x, y = x + u * DT, y + v * DT
    assert ours.phi == ref.phi


def test_mezic2011_with_obstacles_is_filtered_where_the_bare_law_enters() -> None:
    ours = _make(Mezic2011Controller)
    xs, _ = _rollout(ours, FIG3_STARTS, 3000)
    basis, mu, obs, _ = _fig3()
    bare = FirstOrderController(basis, mu, U_MAX, DT, obs, avoidance=None)
    y = FIG3_STARTS.copy()
    ys = [y]
    for _ in range(3000):
        y = y + bare.step(positions=y) * DT
        ys.append(y)

    def gap(p: np.ndarray) -> np.ndarray:
        return np.asarray(np.linalg.norm(p[:, :, None] - FIG3_CENTERS, axis=-1) - FIG3_RADII)

    assert gap(np.array(ys)).min() < 0  # the bare law of figure 4 enters an obstacle
    assert gap(xs).min() >= 0.01 - 1e-12  # ours keeps the margin
    assert ours.stats.filter_acted > 0


# ---------------------------------------------------------------------------- hedac: the PDE
def test_helmholtz_solve_of_a_cosine_mode_is_exact() -> None:
    basis = FourierBasis(Domain((1.0, 2.0)), 16)
    alpha, beta = 0.7, 0.03
    # s = cos(3 pi x) cos(2 pi y / 2) + 0.25, u = s_mode / (alpha + beta |omega|^2) + 0.25 / alpha
    res = (64, 64)
    xs, ys = basis.domain.cell_centres(res)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    s = np.cos(3 * np.pi * gx) * np.cos(np.pi * gy) + 0.25
    u_k = helmholtz_coefficients(grid_to_coefficients(s, basis), basis, alpha, beta)
    lam = alpha + beta * ((3 * np.pi) ** 2 + np.pi**2)
    pts = np.random.default_rng(0).uniform([0, 0], [1, 2], size=(50, 2))
    exact = np.cos(3 * np.pi * pts[:, 0]) * np.cos(np.pi * pts[:, 1]) / lam + 0.25 / alpha
    got = np.einsum("pab,ab->p", basis.evaluate(pts), u_k)
    np.testing.assert_allclose(got, exact, atol=1e-12)
    grad = np.einsum("pabi,ab->pi", basis.gradient(pts), u_k)
    gx_exact = -3 * np.pi * np.sin(3 * np.pi * pts[:, 0]) * np.cos(np.pi * pts[:, 1]) / lam
    np.testing.assert_allclose(grad[:, 0], gx_exact, atol=1e-11)
    np.testing.assert_allclose(
        solve_helmholtz_grid(s, (1.0, 2.0), alpha, beta),
        np.cos(3 * np.pi * gx) * np.cos(np.pi * gy) / lam + 0.25 / alpha,
        atol=1e-12,
    )


def test_helmholtz_solve_matches_the_closed_form_for_a_linear_source() -> None:
    # alpha u - beta u'' = x on [0, 1], u'(0) = u'(1) = 0:
    # u = x / alpha + C1 cosh(k x) + C2 sinh(k x), k = sqrt(alpha / beta)
    alpha, beta, g = 2.0, 0.05, 512
    k = np.sqrt(alpha / beta)
    c2 = -1.0 / (alpha * k)
    c1 = (np.cosh(k) - 1.0) / (alpha * k * np.sinh(k))
    x = (np.arange(g) + 0.5) / g
    exact = x / alpha + c1 * np.cosh(k * x) + c2 * np.sinh(k * x)
    s = np.tile(x[:, None], (1, 4))  # constant along the second axis
    u = solve_helmholtz_grid(s, (1.0, 0.25), alpha, beta)
    np.testing.assert_allclose(u[:, 0], exact, atol=2e-6)
    np.testing.assert_allclose(u[:, 3], exact, atol=2e-6)


def test_grid_and_coefficients_round_trip() -> None:
    basis = FourierBasis(Domain((1.0, 1.5)), 12)
    c = np.random.default_rng(3).normal(size=basis.shape)
    grid = coefficients_to_grid(c, basis, (30, 40))
    pts = np.stack(
        [g.ravel() for g in np.meshgrid(*basis.domain.cell_centres((30, 40)), indexing="ij")],
        axis=1,
    )
    direct = np.einsum("pab,ab->p", basis.evaluate(pts), c).reshape(30, 40)
    np.testing.assert_allclose(grid, direct, atol=1e-12)
    np.testing.assert_allclose(grid_to_coefficients(grid, basis), c, atol=1e-12)
    synth, anal = axis_matrices(basis, (30, 40))
    np.testing.assert_allclose(apply_axes(c, synth), grid, atol=1e-12)
    np.testing.assert_allclose(apply_axes(grid, anal), c, atol=1e-12)


def test_axis_matrices_match_the_dcts_in_3d() -> None:
    basis = FourierBasis(Domain((1.0, 0.5, 2.0)), 5)
    c = np.random.default_rng(5).normal(size=basis.shape)
    res = (7, 6, 9)
    synth, anal = axis_matrices(basis, res)
    grid = coefficients_to_grid(c, basis, res)
    np.testing.assert_allclose(apply_axes(c, synth), grid, atol=1e-12)
    np.testing.assert_allclose(
        apply_axes(grid, anal), grid_to_coefficients(grid, basis), atol=1e-12
    )


def _deficit(ctrl: HedacController) -> float:
    e = np.maximum(ctrl._m - ctrl.coverage_grid(), 0.0)
    return float(e.sum() * ctrl._cell)


def test_hedac_reduces_the_coverage_deficit_over_time() -> None:
    ctrl = _make(HedacController, modes=30)
    assert isinstance(ctrl, HedacController)
    x = FIG3_STARTS.copy()
    deficits = []
    for chunk in (200, 800, 2000):
        for _ in range(chunk):
            x = x + ctrl.step(positions=x) * DT
        deficits.append(_deficit(ctrl))
    assert deficits[0] > deficits[1] > deficits[2]
    assert deficits[2] < 0.6 * deficits[0]
    # and it beats a random walk over the same time
    walk = _make(RandomWalkController, modes=30)
    y = FIG3_STARTS.copy()
    for _ in range(3000):
        y = y + walk.step(positions=y) * DT
    assert ctrl.phi < walk.phi


def test_hedac_moves_at_full_speed_towards_the_deficit() -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 16)
    res = (64, 64)
    xs, _ = basis.domain.cell_centres(res)
    target = np.where(xs[:, None] > 0.7, 1.0, 0.0) * np.ones(res)  # all mass on the right
    ctrl = HedacController(
        basis, mu_coefficients(Uniform(), basis, 64), 1.0, 0.01, target_grid=target
    )
    u = ctrl.step(positions=np.array([[0.2, 0.5]]))
    assert u[0, 0] > 0.99 and np.isclose(np.linalg.norm(u[0]), 1.0, rtol=1e-9)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"alpha": 0.0}, "alpha"),
        ({"sigma": -1.0}, "sigma"),
        ({"beta": -1.0}, "beta"),
        ({"solve_every": 0}, "solve_every"),
        ({"target_grid": np.ones((5, 5))}, "at least 20 cells"),
    ],
)
def test_hedac_bad_parameters_have_clear_messages(kw: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigurationError, match=message):
        _make(HedacController, **kw)


def test_hedac_solve_every_reuses_the_potential() -> None:
    a = _make(HedacController, solve_every=5)
    _rollout(a, FIG3_STARTS, 12)
    assert a.summary_figures()["hedac_solves"] == 3


# ---------------------------------------------------------------------------- lawnmower
def test_lawnmower_covers_every_free_cell_of_a_simple_map() -> None:
    radius = 0.05
    ctrl = _make(LawnmowerController, sensor_radius=radius)
    assert isinstance(ctrl, LawnmowerController)
    x = FIG3_STARTS.copy()
    ctrl.step(positions=x)  # plans
    length = max(float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum()) for r in ctrl.routes())
    ctrl.reset()
    steps = int(np.ceil(length / (U_MAX * DT) * 1.05)) + 50
    xs, _ = _rollout(ctrl, x, steps)
    grid = CoverageGrid(np.array([1.0, 1.0]), radius, 200, FIG3_CENTERS, FIG3_RADII)
    grid.add(xs.reshape(-1, 2))
    assert grid.share() == 1.0
    assert ctrl.stats.filter_acted == 0  # the route keeps its clearance


def test_lawnmower_routes_split_the_map_between_agents() -> None:
    starts = np.array([[0.9, 0.1], [0.1, 0.1]])
    routes = plan_routes(
        starts, np.array([1.0, 1.0]), np.zeros((0, 2)), np.zeros(0), np.zeros(0), 0.05
    )
    # agent 1 (leftmost start) sweeps the left half, agent 0 the right half
    assert routes[1][1:, 0].max() < 0.5 < routes[0][1:, 0].min()
    np.testing.assert_array_equal(routes[0][0], starts[0])
    # lanes are at most 2 r (1 - overlap) apart
    lanes = np.unique(np.round(routes[1][1:, 0], 9))
    assert np.diff(lanes).max() <= 2 * 0.05 * 0.9 + 1e-9


def test_lawnmower_replans_after_team_changes() -> None:
    ctrl = _make(LawnmowerController)
    _rollout(ctrl, FIG3_STARTS, 5)
    ctrl.remove_agents([1])
    ctrl.step(positions=np.delete(FIG3_STARTS, 1, axis=0))
    assert ctrl.summary_figures()["lawnmower_plans"] == 2
    assert len(ctrl.routes()) == 3


# ---------------------------------------------------------------------------- random walk
def test_random_walk_is_seeded_and_reflects() -> None:
    a, _ = _rollout(_make(RandomWalkController, seed=3), FIG3_STARTS, 400)
    b, _ = _rollout(_make(RandomWalkController, seed=3), FIG3_STARTS, 400)
    c, _ = _rollout(_make(RandomWalkController, seed=4), FIG3_STARTS, 400)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    speed = np.linalg.norm(np.diff(a, axis=0), axis=2) / DT
    assert np.median(speed) > 0.99 * U_MAX
    assert np.all((a >= 0) & (a <= 1))


def test_agents_heading_for_each_other_pass_instead_of_stopping() -> None:
    from ergocover.control.peers._base import PeerController

    goals = np.array([[0.8, 0.5], [0.2, 0.5]])

    class Toward(PeerController):
        def propose(self, ctx):  # type: ignore[no-untyped-def]
            d = goals - ctx.positions
            dist = np.linalg.norm(d, axis=1, keepdims=True)
            return np.where(dist > 1e-3, self.u_max * d / np.maximum(dist, 1e-300), 0.0)

    basis = FourierBasis(Domain((1.0, 1.0)), 6)
    ctrl = Toward(basis, np.zeros(basis.shape), 1.0, 0.01, agent_keepout=0.05)
    x = np.array([[0.2, 0.5], [0.8, 0.5]])
    closest = np.inf
    for _ in range(150):
        x = x + ctrl.step(positions=x) * 0.01
        closest = min(closest, float(np.linalg.norm(x[0] - x[1])))
    assert closest >= 0.05 * (1 - 1e-12)
    np.testing.assert_allclose(x, goals, atol=0.02)  # both got past each other
    assert ctrl.stats.pair_acted > 0
