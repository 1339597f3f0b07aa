"""Tests of the first-order ergodic controller (eq. 16-18, 24-25, 29)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ergocover.control.avoidance import AvoidanceOptions, blend
from ergocover.control.dynamics import SingleIntegrator
from ergocover.control.first_order import FirstOrderController, ergodic_direction
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import GaussianMixture, ObstacleMask, Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import UnsafeStateWarning
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet

SETTINGS = settings(max_examples=50, deadline=None, database=None, derandomize=True)

# The figure-3 scenario of paper-scenarios.md
FIG3_CENTERS = np.array([[0.5, 0.5], [0.2, 0.3], [0.7, 0.2], [0.3, 0.8]])
FIG3_RADII = np.array([0.10, 0.05, 0.08, 0.05])
FIG3_STARTS = np.array([[0.35, 0.70], [0.05, 0.30], [0.10, 0.95], [0.83, 0.03]])
U_MAX, DT = 5.0, 0.001


def _fig3_obstacles() -> ObstacleSet:
    obs = [
        CircularObstacle(tuple(c), float(r), margin=0.01, band=0.05)
        for c, r in zip(FIG3_CENTERS, FIG3_RADII)
    ]
    return ObstacleSet.from_obstacles(obs, 2)


def _fig3_controller(modes: int = 50, **kwargs: object) -> FirstOrderController:
    basis = FourierBasis(Domain((1.0, 1.0)), modes)
    density = ObstacleMask(Uniform(), FIG3_CENTERS, FIG3_RADII)
    mu = mu_coefficients(density, basis, resolution=100)
    return FirstOrderController(
        basis,
        mu,
        u_max=U_MAX,
        dt=DT,
        obstacles=_fig3_obstacles(),
        **kwargs,  # type: ignore[arg-type]
    )


def _run(ctrl: FirstOrderController, steps: int) -> tuple[np.ndarray, np.ndarray, list[float]]:
    dyn = SingleIntegrator()
    x = FIG3_STARTS.copy()
    xs, us, phis = [x], [], []
    for _ in range(steps):
        u = ctrl.step(positions=x)
        x = dyn.step(x, u, ctrl.dt)
        xs.append(x)
        us.append(u)
        phis.append(ctrl.phi)
    return np.array(xs), np.array(us), phis


# ---------------------------------------------------------------- ergodic_direction
@pytest.mark.parametrize("n", [2, 3])
def test_ergodic_direction_zero_b_default(n: int) -> None:
    b = np.zeros((3, n))
    b[1] = np.arange(1, n + 1)
    p, zero = ergodic_direction(b)
    assert np.all(np.isfinite(p))
    np.testing.assert_array_equal(zero, [True, False, True])
    np.testing.assert_allclose(p[0], -np.ones(n) / np.sqrt(n), atol=1e-15)
    np.testing.assert_allclose(p[2], -np.ones(n) / np.sqrt(n), atol=1e-15)
    np.testing.assert_allclose(p[1], b[1] / np.linalg.norm(b[1]), atol=1e-15)


def test_ergodic_direction_tiny_b_is_normalised() -> None:
    b = np.array([[3e-100, -4e-100], [3e-20, 4e-20], [-3.0, 4.0]])
    p, zero = ergodic_direction(b)
    assert not zero.any()
    np.testing.assert_allclose(p, [[0.6, -0.8], [0.6, 0.8], [-0.6, 0.8]], rtol=1e-12)


# ---------------------------------------------------------------- bounds and validation
@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5)])
def test_step_respects_u_max_random_positions(lengths: tuple[float, ...]) -> None:
    n = len(lengths)
    basis = FourierBasis(Domain(lengths), 6)
    dens = GaussianMixture(
        means=np.asarray(lengths)[None] * 0.3, covariances=np.eye(n) * 0.2, weights=np.ones(1)
    )
    mu = mu_coefficients(dens, basis, resolution=24)
    centers = np.asarray(lengths)[None] * np.array([[0.5] * n, [0.2] * n])
    obs = ObstacleSet.from_obstacles(
        [CircularObstacle(tuple(c), 0.12, margin=0.01, band=0.05) for c in centers], n
    )
    upper = np.asarray(lengths)

    @SETTINGS
    @given(
        frac=st.lists(
            st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n), min_size=1, max_size=4
        ),
        u_max=st.sampled_from([0.5, 5.0, 40.0]),
        warm=st.integers(0, 3),
    )
    def check(frac: list[list[float]], u_max: float, warm: int) -> None:
        x = np.array(frac) * upper
        dist = np.linalg.norm(x[:, None] - obs.centers[None], axis=2)
        assume(np.all(dist >= obs.keepout[None]))
        ctrl = FirstOrderController(basis, mu, u_max=u_max, dt=1e-3, obstacles=obs)
        for _ in range(warm + 1):
            with warnings.catch_warnings():
                # drawn agents may coincide: the warning that they are pushed apart is expected
                warnings.simplefilter("ignore", UnsafeStateWarning)
                u = ctrl.step(positions=x)
            norm = np.linalg.norm(u, axis=1)
            assert np.all(np.isfinite(u))
            assert np.all(norm <= u_max * (1 + 1e-12))

    check()


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_invalid_u_max_and_dt_raise(bad: float) -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 4)
    mu = mu_coefficients(Uniform(), basis, resolution=8)
    with pytest.raises(ValueError, match="u_max"):
        FirstOrderController(basis, mu, u_max=bad, dt=0.001)
    with pytest.raises(ValueError, match="dt"):
        FirstOrderController(basis, mu, u_max=1.0, dt=bad)


def test_invalid_positions_raise() -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 4)
    mu = mu_coefficients(Uniform(), basis, resolution=8)
    ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=0.001)
    with pytest.raises(ValueError, match="NaN"):
        ctrl.step(positions=np.array([[0.5, np.nan]]))
    with pytest.raises(ValueError, match="NaN or inf"):
        ctrl.step(positions=np.array([[0.5, 0.5], [np.inf, 0.1]]))
    with pytest.raises(ValueError, match="shape"):
        ctrl.step(positions=np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match="shape"):
        ctrl.step(positions=np.array([[0.5, 0.5, 0.5]]))
    # a rejected call does not advance the state
    assert ctrl.time == 0.0 and ctrl.stats.steps == 0


# ---------------------------------------------------------------- the law itself
def test_far_from_obstacles_is_steepest_descent() -> None:
    # eq. 27: alpha = 1 for all obstacles gives u = -u_max B / |B|, with B from the updated S
    ctrl = _fig3_controller(modes=12)
    x = np.array([[0.9, 0.9], [0.05, 0.6]])
    for _ in range(5):
        u = ctrl.step(positions=x)
        b = ctrl.gradient_B(x)
        np.testing.assert_allclose(u, -U_MAX * b / np.linalg.norm(b, axis=1, keepdims=True))
        x = x + u * DT
    assert ctrl.stats.steps == 5
    assert ctrl.stats.filter_acted == 0


def test_gradient_b_matches_naive_sum() -> None:
    # B_j = sum_k Lambda_k S_k grad f_k(x_j) (eq. 16)
    ctrl = _fig3_controller(modes=10)
    x = FIG3_STARTS.copy()
    for _ in range(3):
        x = x + ctrl.step(positions=x) * DT
    basis = ctrl.basis
    s_k = ctrl.metric.trajectory_sum - ctrl.metric.agent_time * ctrl.mu
    grad = basis.gradient(x).reshape(x.shape[0], -1, 2)
    naive = np.einsum("k,jki->ji", (basis.lambdas * s_k).ravel(), grad)
    np.testing.assert_allclose(ctrl.gradient_B(x), naive, rtol=1e-12, atol=1e-15)


def test_metric_accumulates_before_moving() -> None:
    # Authors' order: the positions passed to step() are integrated with weight dt.
    ctrl = _fig3_controller(modes=8)
    x = FIG3_STARTS.copy()
    ctrl.step(positions=x)
    f = ctrl.basis.evaluate(x).sum(axis=0)
    np.testing.assert_allclose(ctrl.metric.trajectory_sum, f * DT, rtol=1e-14, atol=1e-17)
    assert ctrl.time == pytest.approx(DT)
    assert ctrl.metric.agent_time == pytest.approx(4 * DT)
    expected_phi = float(np.sum(ctrl.basis.lambdas * (f / 4 - ctrl.mu) ** 2))
    assert ctrl.phi == pytest.approx(expected_phi, rel=1e-12)


# states, controls, phi per step, and the controller after the run
Fig3Run = tuple[np.ndarray, np.ndarray, list[float], FirstOrderController]


@pytest.fixture(scope="module")
def fig3_run() -> Fig3Run:
    ctrl = _fig3_controller()
    xs, us, phis = _run(ctrl, 300)
    return xs, us, phis, ctrl


def test_fig3_never_inside_keepout(fig3_run: Fig3Run) -> None:
    xs, us, _, ctrl = fig3_run
    obs = ctrl.obstacles
    assert obs is not None
    q = xs[:, :, None, :] - obs.centers[None, None]
    dist = np.sqrt(np.einsum("snmi,snmi->snm", q, q))
    assert np.all(dist >= obs.keepout[None, None])
    assert np.all((xs >= 0.0) & (xs <= 1.0))
    speeds = np.linalg.norm(us, axis=2)
    assert np.all(speeds <= U_MAX * (1 + 1e-12))
    # the avoidance law was exercised: some agent came within the influence band
    assert np.any(dist < obs.influence[None, None])


def test_fig3_phi_decreases(fig3_run: Fig3Run) -> None:
    _, _, phis, ctrl = fig3_run
    assert len(phis) == 300
    assert np.all(np.isfinite(phis))
    assert phis[299] < phis[9]
    assert ctrl.time == pytest.approx(0.3, rel=1e-12)
    assert ctrl.stats.steps == 300


def test_fig3_phi_matches_recomputation(fig3_run: Fig3Run) -> None:
    from ergocover.core.metric import phi_from_trajectory

    xs, _, phis, ctrl = fig3_run
    ref = phi_from_trajectory(ctrl.basis, ctrl.mu, xs, DT)
    np.testing.assert_allclose(ref, phis, rtol=1e-9)


def test_baseline_runs_at_full_speed() -> None:
    ctrl = _fig3_controller(modes=20, avoidance=None)
    xs, us, phis = _run(ctrl, 100)
    np.testing.assert_allclose(np.linalg.norm(us, axis=2), U_MAX, rtol=1e-12)
    assert np.all((xs >= 0.0) & (xs <= 1.0))
    assert np.all(np.isfinite(phis))
    assert ctrl.stats.filter_acted == 0


def test_baseline_ignores_obstacles() -> None:
    # the baseline is the plain law: same controls as a controller without any obstacle
    basis = FourierBasis(Domain((1.0, 1.0)), 12)
    mu = mu_coefficients(ObstacleMask(Uniform(), FIG3_CENTERS, FIG3_RADII), basis, resolution=60)
    a = FirstOrderController(basis, mu, U_MAX, DT, obstacles=_fig3_obstacles(), avoidance=None)
    b = FirstOrderController(basis, mu, U_MAX, DT, obstacles=None, avoidance=None)
    x = np.array([[0.5, 0.62], [0.2, 0.37]])  # inside the influence bands
    for _ in range(5):
        ua, ub = a.step(positions=x), b.step(positions=x)
        np.testing.assert_array_equal(ua, ub)
        x = x + ua * DT


def test_determinism_bit_identical() -> None:
    a = _fig3_controller(modes=16)
    b = _fig3_controller(modes=16)
    xa, ua, pa = _run(a, 60)
    xb, ub, pb = _run(b, 60)
    np.testing.assert_array_equal(ua, ub)
    np.testing.assert_array_equal(xa, xb)
    assert pa == pb
    # reset brings the controller back to the start
    a.reset()
    _, uc, _ = _run(a, 60)
    np.testing.assert_array_equal(uc, ua)


@pytest.mark.parametrize(
    "x",
    [
        np.array([[0.10, 0.10], [0.13, 0.12]]),  # heading towards each other
        np.array([[0.40, 0.40], [0.43, 0.40]]),  # already heading apart: V* = V_opt
        np.array([[0.70, 0.30], [0.66, 0.33], [0.2, 0.9]]),
    ],
)
def test_inter_agent_avoidance_blend(x: np.ndarray) -> None:
    # Other agents are obstacles of keep-out 0.02 and influence 0.07 (the authors' values);
    # the control is u_max V*/|V*| with V* of eq. 29 over those agent-obstacles.
    basis = FourierBasis(Domain((1.0, 1.0)), 12)
    mu = mu_coefficients(Uniform(), basis, resolution=24)
    on = FirstOrderController(basis, mu, U_MAX, DT)
    off = FirstOrderController(basis, mu, U_MAX, DT, avoidance=AvoidanceOptions(inter_agent=False))
    u_on, u_off = on.step(positions=x), off.step(positions=x)
    # without inter-agent avoidance and without obstacles: the plain law
    b = off.gradient_B(x)
    p = b / np.linalg.norm(b, axis=1, keepdims=True)
    np.testing.assert_allclose(u_off, -U_MAX * p, rtol=1e-12)
    inner, outer = np.full(len(x), 0.02), np.full(len(x), 0.07)
    bl = blend(x, -p, p, x.copy(), inner, outer, exclude_self=True)
    expected = U_MAX * bl.direction / np.linalg.norm(bl.direction, axis=1, keepdims=True)
    np.testing.assert_allclose(u_on, expected, rtol=1e-12, atol=1e-12)
    assert bl.active[:2].all()


def test_inter_agent_avoidance_changes_controls() -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 12)
    mu = mu_coefficients(Uniform(), basis, resolution=24)
    x = np.array([[0.10, 0.10], [0.13, 0.12]])
    on = FirstOrderController(basis, mu, U_MAX, DT)
    off = FirstOrderController(basis, mu, U_MAX, DT, avoidance=AvoidanceOptions(inter_agent=False))
    assert np.abs(on.step(positions=x) - off.step(positions=x)).max() > 1.0


@pytest.mark.parametrize("lengths", [(1.0, 2.0, 0.5)])
def test_3d_controller_stays_safe(lengths: tuple[float, ...]) -> None:
    basis = FourierBasis(Domain(lengths), 6)
    mu = mu_coefficients(Uniform(), basis, resolution=12)
    obs = ObstacleSet.from_obstacles(
        [
            CircularObstacle((0.5, 1.0, 0.25), 0.15, margin=0.01, band=0.05),
            CircularObstacle((0.2, 0.4, 0.2), 0.1, margin=0.01, band=0.05),
        ],
        3,
    )
    ctrl = FirstOrderController(basis, mu, u_max=U_MAX, dt=DT, obstacles=obs)
    x = np.array([[0.5, 1.25, 0.25], [0.05, 0.05, 0.05], [0.9, 1.9, 0.45]])
    for _ in range(200):
        u = ctrl.step(positions=x)
        assert np.all(np.linalg.norm(u, axis=1) <= U_MAX * (1 + 1e-12))
        x = x + u * DT
        dist = np.linalg.norm(x[:, None] - obs.centers[None], axis=2)
        assert np.all(dist >= obs.keepout[None])
        assert np.all((x >= 0.0) & (x <= np.asarray(lengths)))
