"""The numpy and numba second-order steps agree per step (short runs; no timings here)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from ergocover.api import prepare
from ergocover.control.dynamics import DoubleIntegrator
from ergocover.control.safety.braking import braking_distance, braking_length
from ergocover.control.second_order import SecondOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
from ergocover.geometry.shapes import Polygon, ShapeObstacle, ShapeSet

pytest.importorskip("numba")


def _second_order(name: str, overrides: list[str] | None = None) -> SecondOrderController:
    ctrl = prepare(name, overrides or []).controller
    assert isinstance(ctrl, SecondOrderController)
    return ctrl


def _pair(ctrl: SecondOrderController) -> tuple[SecondOrderController, SecondOrderController]:
    return dataclasses.replace(ctrl, kernel="numpy"), dataclasses.replace(ctrl, kernel="numba")


def _agree(ua: np.ndarray, ub: np.ndarray, a: SecondOrderController) -> None:
    # the harmonic sums run in another order (BLAS, fastmath): B_j agrees to rounding, and
    # the force's direction (c v + B)/|c v + B| to rounding relative to |B|, which is small
    # for an agent at rest where the metric is nearly balanced: 1e-11 of the force bound
    np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-11 * a.f_max)
    assert np.all(np.linalg.norm(ub, axis=1) <= a.f_max)


def _run(
    a: SecondOrderController,
    b: SecondOrderController,
    x: np.ndarray,
    v: np.ndarray,
    steps: int,
    motion: object = None,
) -> None:
    """Same measured states into both; controls, metric, frozen orientations and counts
    agree at every step (the numpy controls drive the state)."""
    dyn = DoubleIntegrator()
    for i in range(steps):
        kw = {}
        if motion is not None:
            kw = motion(i * a.dt)  # type: ignore[operator]
        ua = a.step(positions=x, velocities=v, **kw)
        ub = b.step(positions=x, velocities=v, **kw)
        _agree(ua, ub, a)
        np.testing.assert_allclose(
            b.metric.trajectory_sum, a.metric.trajectory_sum, rtol=0, atol=1e-12
        )
        assert b.metric.agent_time == a.metric.agent_time
        assert b.phi == pytest.approx(a.phi, rel=1e-10, abs=1e-14)
        if a._p is not None:
            assert b._p is not None and b._tracked is not None and a._tracked is not None
            np.testing.assert_allclose(b._p, a._p, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(b._tracked, a._tracked)
        x, v = dyn.step(x, v, ua, a.dt)
    assert dataclasses.asdict(a.stats) == pytest.approx(dataclasses.asdict(b.stats), rel=1e-12)


@pytest.mark.parametrize(("name", "steps"), [("paper-fig7", 1500), ("swarm-16-second-order", 600)])
def test_numba_matches_numpy_second_order(name: str, steps: int) -> None:
    ctrl = _second_order(name)
    assert ctrl.kernel == "numba"  # engine: auto builds the compiled step
    a, b = _pair(ctrl)
    problem = prepare(name)
    x = problem.initial_positions.copy()
    _run(a, b, x, np.zeros_like(x), steps)
    # the kernel took the steps itself, and the paths that only numpy has ran too
    assert b.kernel_paths[0] > 0.9 * steps
    assert a.stats.tracking > 0 and a.stats.filter_acted > 0
    if name == "swarm-16-second-order":
        assert a.stats.pair_acted > 0  # the numpy pair filter ran on the compiled controls


def test_numba_second_order_without_avoidance_and_one_agent() -> None:
    ctrl = _second_order("paper-fig7", ["agents.positions=[[0.35, 0.70]]"])
    a, b = _pair(dataclasses.replace(ctrl, avoidance=False))
    x = np.array([[0.35, 0.70]])
    _run(a, b, x, np.zeros_like(x), 800)
    assert b.kernel_paths[0] == 800


def test_numba_second_order_3d() -> None:
    basis = FourierBasis(Domain((1.0, 2.0, 0.5)), 6)
    mu = mu_coefficients(Uniform(), basis, resolution=12)
    obs = ObstacleSet.from_obstacles(
        [
            CircularObstacle((0.5, 1.0, 0.25), 0.15, margin=0.01, band=0.05),
            CircularObstacle((0.2, 0.4, 0.2), 0.1, margin=0.01, band=0.05),
        ],
        3,
    )
    a = SecondOrderController(
        basis, mu, f_max=20.0, damping=2.0, gain=20.0, dt=0.005, obstacles=obs, agent_keepout=0.02
    )
    b = dataclasses.replace(a, kernel="numba")
    x = np.array([[0.5, 1.3, 0.25], [0.05, 0.05, 0.05], [0.9, 1.9, 0.45], [0.52, 1.24, 0.3]])
    _run(a, b, x, np.zeros_like(x), 600)
    assert a.stats.tracking > 0


@pytest.mark.long
def test_numba_second_order_among_moving_obstacles() -> None:
    # obstacles sweep through the team: the braking filter acts, and agents for which
    # neither the proposal, the blend nor braking is clear take the numpy escape fan
    ctrl = _second_order("swarm-16-second-order", ["agents.count=24"])
    a, b = _pair(ctrl)
    obs = a.obstacles
    assert obs is not None
    base = obs.centers.copy()
    amp = np.array([[0.15, 0.0], [0.0, 0.1], [0.1, 0.1], [0.0, 0.15]])
    omega = 2.0 * np.pi * np.array([0.5, 0.7, 0.4, 0.6])

    def motion(t: float) -> dict[str, np.ndarray]:
        return {
            "obstacle_centers": base + amp * np.sin(omega * t)[:, None],
            "obstacle_velocities": amp * (omega * np.cos(omega * t))[:, None],
        }

    x = prepare("swarm-16-second-order", ["agents.count=24"]).initial_positions.copy()
    _run(a, b, x, np.zeros_like(x), 1200, motion)
    assert a.stats.filter_acted > 0 and a.stats.tracking > 0
    assert b.kernel_paths[0] > 0


def test_numba_second_order_escape_fan_path() -> None:
    # an agent running into an obstacle that comes at it faster than it can brake: the
    # compiled filter hands that step to the numpy filter's escape fan (status 2)
    basis = FourierBasis(Domain((1.0, 1.0)), 8)
    mu = mu_coefficients(Uniform(), basis, resolution=16)
    obs = ObstacleSet.from_obstacles([CircularObstacle((0.7, 0.5), 0.05, 0.01, 0.05)], 2)
    a = SecondOrderController(basis, mu, f_max=10.0, damping=2.0, gain=10.0, dt=0.01, obstacles=obs)
    b = dataclasses.replace(a, kernel="numba")
    x = np.array([[0.5, 0.5]])
    v = np.array([[0.5, 0.0]])
    kw = {
        "obstacle_centers": np.array([[0.62, 0.5]]),
        "obstacle_velocities": np.array([[-1.0, 0.0]]),
    }
    ua = a.step(positions=x, velocities=v, **kw)
    ub = b.step(positions=x, velocities=v, **kw)
    _agree(ua, ub, a)
    assert b.kernel_paths[2] == 1
    assert a.stats == b.stats


def test_numba_second_order_declines_what_the_guard_must_handle() -> None:
    # inside a margin, too fast (recovered), or beside a parked agent: the numpy step runs
    ctrl = _second_order("paper-fig7")
    a, b = _pair(dataclasses.replace(ctrl, on_unsafe="recover"))
    x = np.array([[0.5, 0.395], [0.05, 0.30], [0.10, 0.95], [0.83, 0.03]])  # first in the margin
    v = np.zeros_like(x)
    v[2] = [5.0 * float(a.scaling.v_max), 0.0]  # far above the cap
    for _ in range(3):
        ua = a.step(positions=x, velocities=v)
        ub = b.step(positions=x, velocities=v)
        _agree(ua, ub, a)
    assert list(b.kernel_paths) == [0, 3, 0]
    assert a.stats == b.stats and a.stats.margin_exits == 3 and a.stats.recoveries == 3
    parked = {"parked_agents": np.array([[0.6, 0.8]])}
    x = np.array([[0.35, 0.70], [0.05, 0.30], [0.10, 0.95], [0.83, 0.03]])
    ua = a.step(positions=x, velocities=np.zeros_like(x), **parked)
    ub = b.step(positions=x, velocities=np.zeros_like(x), **parked)
    _agree(ua, ub, a)
    assert list(b.kernel_paths) == [0, 3, 0]  # not even asked


@given(
    seed=st.integers(0, 2**32 - 1),
    n_agents=st.integers(1, 24),
    n_obs=st.integers(0, 5),
    moving=st.booleans(),
    keepout=st.sampled_from([0.0, 0.02]),
    avoidance=st.booleans(),
    ndim=st.sampled_from([2, 3]),
)
@settings(max_examples=60, deadline=None)
def test_numba_second_order_random_states(
    seed: int, n_agents: int, n_obs: int, moving: bool, keepout: float, avoidance: bool, ndim: int
) -> None:
    rng = np.random.default_rng(seed)
    basis = FourierBasis(Domain((1.0,) * ndim), 5)
    mu = mu_coefficients(Uniform(), basis, resolution=8)
    centres = rng.uniform(0.2, 0.8, (n_obs, ndim))
    radii = rng.uniform(0.03, 0.08, n_obs)
    obs = ObstacleSet.from_obstacles(
        [CircularObstacle(tuple(c), float(r), 0.01, 0.05) for c, r in zip(centres, radii)], ndim
    )
    a = SecondOrderController(
        basis,
        mu,
        f_max=20.0,
        damping=2.0,
        gain=20.0,
        dt=0.005,
        obstacles=obs,
        avoidance=avoidance,
        agent_keepout=keepout,
        on_unsafe="recover",
    )
    b = dataclasses.replace(a, kernel="numba")
    # free starts (some in a margin or close to each other: the numpy paths) at random speeds
    x = rng.uniform(0.02, 0.98, (n_agents, ndim))
    for j in range(n_agents):
        for _ in range(100):
            gap = np.linalg.norm(x[j] - centres, axis=1) - obs.keepout
            if np.all(gap > 0):
                break
            x[j] = rng.uniform(0.02, 0.98, ndim)
    cap = float(a.scaling.v_max) if np.isfinite(a.scaling.v_max) else 2.0
    v = rng.normal(size=(n_agents, ndim)) * 0.2 * cap * rng.uniform(0, 1, (n_agents, 1))
    kw: dict[str, np.ndarray] = {}
    if moving and n_obs:
        kw = {"obstacle_centers": centres, "obstacle_velocities": rng.normal(size=(n_obs, ndim))}
    for _ in range(3):
        ua = a.step(positions=x, velocities=v, **kw)
        ub = b.step(positions=x, velocities=v, **kw)
        _agree(ua, ub, a)
        x, v = DoubleIntegrator().step(x, v, ua, a.dt)
        x = np.clip(x, 0.0, 1.0)
    assert dataclasses.asdict(a.stats) == pytest.approx(dataclasses.asdict(b.stats), rel=1e-12)


def test_braking_length_is_braking_distance() -> None:
    speeds = np.linspace(0.0, 5.0, 101)
    for s in speeds:
        assert braking_length(float(s), 10.0, 0.01) == braking_distance(s, 10.0, 0.01)


def test_numba_second_order_refuses_shapes() -> None:
    ctrl = _second_order("paper-fig7")
    tri = Polygon(np.array([[0.1, 0.1], [0.2, 0.1], [0.2, 0.2]]))
    shapes = ShapeSet((ShapeObstacle(tri, 0.01, 0.05),), 2)
    with pytest.raises(ConfigurationError, match="circular obstacles only"):
        dataclasses.replace(ctrl, kernel="numba", shapes=shapes)
    with pytest.raises(ConfigurationError, match="kernel"):
        dataclasses.replace(ctrl, kernel="cuda")


@given(
    seed=st.integers(0, 2**32 - 1),
    n_agents=st.integers(2, 48),
    ndim=st.sampled_from([2, 3]),
    spread=st.floats(0.05, 1.0),
    speed=st.floats(0.0, 3.0),
)
@settings(max_examples=200, deadline=None)
def test_compiled_pair_tests_imply_the_filter_has_nothing_to_do(
    seed: int, n_agents: int, ndim: int, spread: float, speed: float
) -> None:
    from ergocover.control._kernels import second_order as kernel
    from ergocover.control.safety.team import second_order_team_filter
    from ergocover.core._tolerances import PAIR_INFLATE

    rng = np.random.default_rng(seed)
    f_max, dt, keepout = 50.0, 0.005, 0.02
    x = rng.uniform(0.0, spread, (n_agents, ndim))
    v = rng.normal(size=(n_agents, ndim)) * speed
    u = rng.normal(size=(n_agents, ndim))
    u *= (f_max * rng.uniform(0, 1, (n_agents, 1))) / np.linalg.norm(u, axis=1, keepdims=True)
    keep = keepout * PAIR_INFLATE
    res = second_order_team_filter(x, v, u, f_max, dt, keepout, np.ones(ndim))
    if kernel.team_is_apart(x, v, f_max, dt, keep):
        assert not res.acted.any() and res.conflicts == 0
        assert kernel.pairs_are_safe(x, v, u, f_max, dt, keep)
    if kernel.pairs_are_safe(x, v, u, f_max, dt, keep):
        assert not res.acted.any() and res.conflicts == 0
        assert res.controls is u or np.array_equal(res.controls, u)
    elif not res.acted.any() and res.conflicts == 0:
        # the other way only within the slack: a candidate pair within 1e-12 of its limit
        # (the keep-out, or for a pair already closer its distance, as for a pair at rest)
        event("refused within the slack")
