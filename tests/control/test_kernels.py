"""The numpy and numba step kernels agree per step (short runs; no timings here)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ergocover.api import prepare
from ergocover.control.avoidance import AvoidanceOptions
from ergocover.control.first_order import KERNELS, FirstOrderController
from ergocover.core.basis import FourierBasis, StepWorkspace
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
from ergocover.sim.problem import Problem


def test_unknown_kernel_is_rejected() -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 4)
    mu = mu_coefficients(Uniform(), basis, resolution=8)
    assert KERNELS == ("numpy", "numba")
    with pytest.raises(ConfigurationError, match="kernel"):
        FirstOrderController(basis, mu, 1.0, 1e-3, kernel="cuda")


def _first_order(problem: Problem) -> FirstOrderController:
    """The problem's controller, which these scenarios make first order."""
    ctrl = problem.controller
    assert isinstance(ctrl, FirstOrderController)
    return ctrl


def _pair(ctrl: FirstOrderController) -> tuple[FirstOrderController, FirstOrderController]:
    # built problems default to engine: auto (numba when it imports): pin both kernels
    return dataclasses.replace(ctrl, kernel="numpy"), dataclasses.replace(ctrl, kernel="numba")


def _compare(a: FirstOrderController, b: FirstOrderController, x: np.ndarray, steps: int) -> None:
    """Same measured states into both; controls and metric agree to 1e-10 at every step."""
    for _ in range(steps):
        ua = a.step(positions=x)
        ub = b.step(positions=x)
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-10)
        np.testing.assert_allclose(
            b.metric.trajectory_sum, a.metric.trajectory_sum, rtol=0, atol=1e-12
        )
        assert b.phi == pytest.approx(a.phi, rel=1e-10, abs=1e-14)
        x = x + ua * a.dt
    assert a.stats == b.stats


def test_numba_matches_numpy_fig3() -> None:
    pytest.importorskip("numba")
    problem = prepare("paper-fig3")
    a, b = _pair(_first_order(problem))
    _compare(a, b, problem.initial_positions.copy(), 400)


def test_numba_matches_numpy_one_agent() -> None:
    # one agent takes the kernel's one-pass harmonic sums instead of the BLAS products
    pytest.importorskip("numba")
    problem = prepare("paper-fig3", ["agents.positions=[[0.35, 0.70]]"])
    a, b = _pair(_first_order(problem))
    _compare(a, b, problem.initial_positions.copy(), 400)


@pytest.mark.parametrize(
    "positions",
    [
        "[[0.35, 0.70], [0.62, 0.25]]",
        "[[0.35, 0.70], [0.62, 0.25], [0.9, 0.9]]",
        "[[0.35, 0.70], [0.62, 0.25], [0.9, 0.9], [0.1, 0.4], [0.5, 0.05]]",
    ],
    ids=["2-agents", "3-agents", "5-agents-blas"],
)
def test_numba_matches_numpy_small_teams(positions: str) -> None:
    # small teams: one agent has its own pass, the others the BLAS products
    pytest.importorskip("numba")
    problem = prepare("paper-fig3", [f"agents.positions={positions}"])
    a, b = _pair(_first_order(problem))
    _compare(a, b, problem.initial_positions.copy(), 300)


@pytest.mark.parametrize("agents", [2, 3, 4])
def test_compiled_sums_do_not_drift_over_a_whole_run(agents: int) -> None:
    # the sums grow with t (the constant mode to N t): each step's increment must be rounded
    # once at their size, or the kernels part by 3e-13 of S over a run (a four-lane pass that
    # folded S into its products did, after 2,700 steps)
    pytest.importorskip("numba")
    positions = [[0.35, 0.70], [0.62, 0.25], [0.9, 0.9], [0.1, 0.4]][:agents]
    problem = prepare("paper-fig3", [f"agents.positions={positions}"])
    a, b = _pair(_first_order(problem))
    x = problem.initial_positions.copy()
    for _ in range(5000):
        u = a.step(positions=x)
        b.step(positions=x)
        x = x + u * a.dt
    np.testing.assert_allclose(b.metric.trajectory_sum, a.metric.trajectory_sum, rtol=0, atol=1e-12)


@pytest.mark.parametrize("agents", [0, 1, 2, 3, 4, 5])
def test_compiled_harmonic_sums_of_every_small_team(agents: int) -> None:
    # no agents (every agent failed) and 2 to 5 take the BLAS products, one agent its own pass
    pytest.importorskip("numba")
    from ergocover.control._kernels import first_order as _numba

    basis = FourierBasis(Domain((1.0, 1.5)), 7)
    mu = np.ascontiguousarray(mu_coefficients(Uniform(), basis, resolution=14))
    rng = np.random.default_rng(agents)
    x = rng.uniform(0.0, 1.0, (agents, 2)) * (1.0, 1.5)
    traj = rng.normal(size=basis.shape)
    ker = _numba.NumbaStep(
        basis,
        agents,
        dt=1e-3,
        u_max=1.0,
        avoidance=None,
        keepout=np.zeros(0),
        outer_sq=np.zeros(0),
        reach_sq=np.zeros(0),
        table=np.zeros((5, 1)),
        agent_outer=0.0,
    )
    sp = ker.spec
    _numba.tables(x, sp.omega1, sp.cos_t, sp.sin_t)
    got = traj.copy()
    # B_j is a view into a larger array: a write before or after it shows in the guard rows
    frame = np.full((agents + 2, 2), 12345.0)
    b = frame[1 : agents + 1]
    head = (sp.cos_t, sp.sin_t, sp.a, sp.fd, sp.lam, mu, got, 0.7, 1e-3)
    _numba.spectral2(*head, sp.tmp, sp.g, b, sp.work)
    assert np.all(frame[0] == 12345.0) and np.all(frame[-1] == 12345.0)
    ws = StepWorkspace(basis, agents)
    ws.tables(x)
    want = traj + ws.sum_f(1e-3)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
    ref = FirstOrderController(basis, mu, 1.0, 1e-3)
    ref.metric.trajectory_sum[...] = want
    ref.metric.agent_time = 0.7
    np.testing.assert_allclose(b, ref.gradient_B(x), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "avoidance",
    [
        None,
        AvoidanceOptions(inter_agent=False),
        AvoidanceOptions(bump="cubic"),
        AvoidanceOptions(bump="exponential", safety_filter=False),
        AvoidanceOptions(bump="linear"),
        AvoidanceOptions(bump="quadratic"),
    ],
)
def test_numba_matches_numpy_options(avoidance: AvoidanceOptions | None) -> None:
    pytest.importorskip("numba")
    problem = prepare("paper-fig3", ["agents.positions=null", "agents.count=40", "basis.modes=20"])
    ctrl = dataclasses.replace(_first_order(problem), avoidance=avoidance)
    a, b = _pair(ctrl)
    _compare(a, b, problem.initial_positions.copy(), 60)


def test_numba_matches_numpy_3d() -> None:
    pytest.importorskip("numba")
    lengths = (1.0, 2.0, 0.5)
    basis = FourierBasis(Domain(lengths), 6)
    mu = mu_coefficients(Uniform(), basis, resolution=12)
    obs = ObstacleSet.from_obstacles(
        [
            CircularObstacle((0.5, 1.0, 0.25), 0.15, margin=0.01, band=0.05),
            CircularObstacle((0.2, 0.4, 0.2), 0.1, margin=0.01, band=0.05),
        ],
        3,
    )
    a = FirstOrderController(basis, mu, u_max=5.0, dt=1e-3, obstacles=obs)
    b = dataclasses.replace(a, kernel="numba")
    x = np.array([[0.5, 1.25, 0.25], [0.05, 0.05, 0.05], [0.9, 1.9, 0.45], [0.52, 1.24, 0.26]])
    _compare(a, b, x, 150)


def test_numba_moving_obstacle_centres() -> None:
    pytest.importorskip("numba")
    problem = prepare("paper-fig3", ["simulation.duration=0.05"])
    a, b = _pair(_first_order(problem))
    x = problem.initial_positions.copy()
    centers = problem.obstacles.centers
    for i in range(40):
        moved = centers + 0.05 * np.sin(0.1 * i)
        ua = a.step(positions=x, obstacle_centers=moved)
        ub = b.step(positions=x, obstacle_centers=moved)
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-10)
        x = x + ua * a.dt


@pytest.mark.parametrize("name", ["paper-dynamic", "dynamic-random"])
def test_numba_matches_numpy_among_moving_obstacles(name: str) -> None:
    # the compiled law, then the moving-obstacle filter (or the compiled test that it has
    # nothing to do): the same controls to rounding, the same counts
    pytest.importorskip("numba")
    problem = prepare(name)
    a, b = _pair(_first_order(problem))
    motion = problem.motion
    assert motion is not None and motion.moving
    x = problem.initial_positions.copy()
    dt = a.dt
    until = 20_000
    for i in range(20_000):
        if a.stats.filter_acted and until == 20_000:
            until = i + 100  # a hundred steps past the filter's first act
        if i == until:
            break
        now, nxt = motion.centers(i * dt), motion.centers((i + 1) * dt)
        ua = a.step(positions=x, obstacle_centers=now, next_obstacle_centers=nxt)
        ub = b.step(positions=x, obstacle_centers=now, next_obstacle_centers=nxt)
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-10)
        assert b.phi == pytest.approx(a.phi, rel=1e-10, abs=1e-14)
        x = x + ua * dt
    assert a.stats == b.stats
    assert a.stats.filter_acted > 0  # the filter's own path ran too


@given(
    seed=st.integers(0, 2**32 - 1),
    n_agents=st.integers(1, 40),
    n_obs=st.integers(0, 6),
    ndim=st.sampled_from([2, 3]),
    spread=st.floats(0.05, 1.0),
)
@settings(max_examples=150, deadline=None)
def test_quick_safety_tests_imply_nothing_to_do(
    seed: int, n_agents: int, n_obs: int, ndim: int, spread: float
) -> None:
    """The compiled "nothing to do" tests never skip work the numpy guard or pair filter would
    do: when they say clear, check_state returns None and the pair filter changes nothing."""
    from ergocover.control._kernels import first_order as _numba
    from ergocover.control.safety.guard import check_state
    from ergocover.control.safety.team import first_order_team_filter

    rng = np.random.default_rng(seed)
    upper = np.ones(ndim)
    # some agents slightly outside, some inside keep-out balls, some close pairs
    x = rng.uniform(-0.02, 1.02, (n_agents, ndim)) * spread + (1 - spread) / 2
    centers = rng.uniform(0, 1, (n_obs, ndim))
    radii = rng.uniform(0.01, 0.1, n_obs)
    keepout = radii + rng.uniform(0.0, 0.05, n_obs)
    u = rng.normal(size=(n_agents, ndim))
    u *= 1.0 / np.maximum(1.0, np.linalg.norm(u, axis=1))[:, None]
    dt, keep = 0.01, 0.02
    if _numba.state_is_clear(x, centers, keepout, upper):
        assert check_state(x, centers, radii, keepout, upper, "recover") is None
    else:
        outside = np.any((x < 0) | (x > upper), axis=1)
        d = np.linalg.norm(x[:, None] - centers[None], axis=2) if n_obs else np.zeros((n_agents, 0))
        # only near the boundary (the slack) may the quick test be more cautious than needed
        assert outside.any() or (d < keepout * (1 + 1e-11)).any()
    if _numba.pairs_are_apart(x, u, dt, keep * (1 + 1e-9)):
        res = first_order_team_filter(x, u, dt, keep, upper)
        np.testing.assert_array_equal(res.controls, u)
        assert not res.acted.any()
    else:
        gaps = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(n_agents) * 1e9
        reach = 2 * np.linalg.norm(u, axis=1).max() * dt
        assert gaps.min() < (keep * (1 + 1e-9) + reach) * (1 + 1e-11)


def test_quick_safety_tests_catch_the_unsafe_cases() -> None:
    from ergocover.control._kernels import first_order as _numba

    upper = np.ones(2)
    centers, keepout = np.array([[0.5, 0.5]]), np.array([0.1])
    assert _numba.state_is_clear(np.array([[0.1, 0.1]]), centers, keepout, upper)
    assert not _numba.state_is_clear(np.array([[0.55, 0.5]]), centers, keepout, upper)
    assert not _numba.state_is_clear(np.array([[1.01, 0.1]]), centers, keepout, upper)
    assert not _numba.state_is_clear(
        np.array([[0.1, 0.1]]), np.array([[np.nan, 0.5]]), keepout, upper
    )
    u = np.zeros((2, 2))
    assert _numba.pairs_are_apart(np.array([[0.1, 0.1], [0.2, 0.1]]), u, 0.01, 0.05)
    assert not _numba.pairs_are_apart(np.array([[0.1, 0.1], [0.12, 0.1]]), u, 0.01, 0.05)
    # the reach of the steps counts: 0.1 apart, keep 0.05, two steps of 0.03 each
    fast = np.array([[3.0, 0.0], [-3.0, 0.0]])
    assert not _numba.pairs_are_apart(np.array([[0.1, 0.1], [0.2, 0.1]]), fast, 0.01, 0.05)


# ------------------------------------------------------------ the compiled neighbour search
def _brute_pairs(x: np.ndarray, radius: float) -> set[tuple[int, int]]:
    a, b = np.triu_indices(x.shape[0], k=1)
    d2 = ((x[a] - x[b]) ** 2).sum(axis=1)
    keep = d2 < radius * radius
    return set(zip(a[keep].tolist(), b[keep].tolist(), strict=True))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 300),
    st.sampled_from([2, 3]),
    st.floats(0.001, 0.5),
    st.sampled_from(["uniform", "clustered", "one point", "a line"]),
    st.integers(0, 2**16),
)
def test_compiled_close_pairs_are_exactly_the_close_pairs(
    n_points: int, ndim: int, radius: float, layout: str, seed: int
) -> None:
    k = pytest.importorskip("ergocover.control._kernels.first_order")
    rng = np.random.default_rng(seed)
    x = rng.random((n_points, ndim))
    if layout == "clustered":
        x = 0.5 + 0.01 * rng.standard_normal((n_points, ndim))
    elif layout == "one point":
        x[:] = x[0]
    elif layout == "a line":
        x[:, 1:] = 0.25
    pa, pb = k._close_pairs(x, radius * radius)
    got = list(zip(pa.tolist(), pb.tolist(), strict=True))
    assert len(got) == len(set(got))  # each pair once
    assert set(got) == _brute_pairs(x, radius)
    assert all(a < b for a, b in got)
    assert k._apart(x, radius * radius) == (not got)


def test_compiled_grid_memory_is_linear_in_the_agents() -> None:
    k = pytest.importorskip("ergocover.control._kernels.first_order")
    rng = np.random.default_rng(0)
    for n_points in (100, 10_000):
        # a huge, sparse world: cells as wide as the radius would be 10^10 of them
        x = rng.random((n_points, 2)) * 1e4
        ncell, lin, starts, order = k._grid(x, 0.1)
        assert starts.size == int(np.prod(ncell)) + 1 <= 4 * n_points + 2
        assert lin.size == order.size == n_points
        assert sorted(order.tolist()) == list(range(n_points))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 400),
    st.sampled_from([2, 3]),
    st.floats(0.2, 3.0),
    st.floats(0.0, 20.0),
    st.integers(0, 2**16),
)
def test_compiled_pair_filter_is_the_numpy_one_bit_for_bit(
    n_points: int, ndim: int, spread: float, speed: float, seed: int
) -> None:
    k = pytest.importorskip("ergocover.control._kernels.first_order")
    from ergocover.control.safety.team import first_order_team_filter

    rng = np.random.default_rng(seed)
    keep, dt = 0.02, 0.001
    # starts keep-out apart: a jittered lattice, `spread` times the keep-out wide per cell
    side = int(np.ceil(n_points ** (1 / ndim)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * ndim), -1).reshape(-1, ndim)[:n_points]
    x = grid * keep * (1.0 + spread) + rng.random((n_points, ndim)) * keep * spread * 0.5
    u = rng.standard_normal((n_points, ndim)) * speed
    u[rng.random(n_points) < 0.1] = 0.0  # some agents stand still
    a = first_order_team_filter(x, u, dt, keep, x.max(axis=0) + 1.0)
    b = k.first_order_team_filter(x, u, dt, keep)
    np.testing.assert_array_equal(b.controls, a.controls)
    np.testing.assert_array_equal(b.acted, a.acted)
    np.testing.assert_array_equal(b.held, a.held)
    assert b.conflicts == a.conflicts


@settings(max_examples=80, deadline=None)
@given(
    st.integers(1, 200),
    st.sampled_from([2, 3]),
    st.integers(1, 12),
    st.sampled_from(["margins", "surfaces", "inside", "outside", "centre"]),
    st.integers(0, 2**16),
)
def test_compiled_guard_decides_and_steers_as_check_state(
    n_points: int, ndim: int, n_obs: int, layout: str, seed: int
) -> None:
    k = pytest.importorskip("ergocover.control._kernels.first_order")
    from ergocover.control.safety.guard import check_state
    from ergocover.core.errors import UnsafeStateError

    rng = np.random.default_rng(seed)
    upper = np.full(ndim, rng.uniform(0.5, 3.0))
    centers = rng.random((n_obs, ndim)) * upper
    radii = rng.uniform(0.01, 0.2, n_obs)
    keepout = radii + rng.uniform(0.001, 0.1, n_obs)
    owner = rng.integers(0, n_obs, n_points)
    way = rng.standard_normal((n_points, ndim))
    way /= np.sqrt((way * way).sum(axis=1))[:, None]
    depth = rng.uniform(1.001, 1.5, n_points) * keepout[owner]
    if layout == "surfaces":  # ends of steps the filter let stop on a keep-out surface
        depth = keepout[owner].copy()
    elif layout == "inside":
        depth[0] = 0.5 * radii[owner[0]]
    x = centers[owner] + way * depth[:, None]
    x = np.clip(x, 0.0, upper)
    if layout == "outside":
        x[0, 0] = -1e-9
    elif layout == "centre":
        x[0] = centers[owner[0]]
    directions = np.full_like(x, np.nan)
    steered = k.margin_exits(x, centers, radii, keepout, upper, directions)
    try:
        guard = check_state(x, centers, radii, keepout, upper)
    except UnsafeStateError:
        assert steered == -1  # the full path's: it raises (or recovers)
        return
    assert steered >= 0
    if guard is None:
        assert steered == 0
        assert not directions.any()
    else:
        assert steered == int(guard.in_margin.sum())
        np.testing.assert_array_equal(directions, guard.directions)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 300),
    st.integers(0, 20),
    st.sampled_from([2, 3]),
    st.floats(0.0, 0.2),
    st.sampled_from(["uniform", "clustered", "one point", "far apart"]),
    st.integers(0, 2**16),
)
def test_compiled_closest_pair_is_the_numpy_one_bit_for_bit(
    n_team: int, n_parked: int, ndim: int, keep: float, layout: str, seed: int
) -> None:
    pytest.importorskip("numba")
    from ergocover.sim.engine import closest_pair

    rng = np.random.default_rng(seed)
    upper = np.ones(ndim)
    points = rng.random((n_team + n_parked, ndim))
    if layout == "clustered":
        points = 0.5 + 0.01 * rng.standard_normal(points.shape)
    elif layout == "one point":
        points[:] = points[0]
    elif layout == "far apart":
        points = points * 1e-3 + np.arange(points.shape[0])[:, None] * 0.3
        upper = points.max(axis=0) + 1.0
    numpy_answer = closest_pair(points, n_team, keep, upper)
    compiled_answer = closest_pair(points, n_team, keep, upper, compiled=True)
    assert compiled_answer == numpy_answer
    d = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    d[np.arange(d.shape[0]), np.arange(d.shape[0])] = np.inf
    d[n_team:, n_team:] = np.inf  # two parked agents are not a pair
    assert numpy_answer[0] == pytest.approx(d.min(), rel=1e-12)


@pytest.mark.long
def test_compiled_directions_of_a_team_with_vanishing_rows() -> None:
    # the rare branches of the batch primitives (B_j = 0, V* = 0) as the kernel compiles them
    import numba

    from ergocover.control import avoidance

    pytest.importorskip("ergocover.control._kernels.first_order")

    @numba.njit
    def both(b, x, centers, keepout):  # type: ignore[no-untyped-def]
        p, zero = avoidance.ergodic_direction(b)
        # V* vanishes for the agents whose B_j does not: the fallback tangent there
        d, vanish = avoidance.unit_direction(p * zero[:, None], x, p, centers, keepout)
        return p, zero, d, vanish

    rng = np.random.default_rng(0)
    b = rng.standard_normal((6, 2))
    b[[1, 4]] = 0.0
    x = rng.random((6, 2))
    centers = np.array([[0.5, 0.5], [0.1, 0.9]])
    keepout = np.array([0.1, 0.05])
    got = both(b, x, centers, keepout)
    p, zero = avoidance.ergodic_direction(b)
    d, vanish = avoidance.unit_direction(p * zero[:, None], x, p, centers, keepout)
    for a, e in zip(got, (p, zero, d, vanish), strict=True):
        np.testing.assert_array_equal(a, e)
    assert zero.sum() == 2 and vanish.sum() == 4


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 60),
    st.sampled_from([2, 3]),
    st.floats(0.0, 0.1),
    st.floats(0.0, 20.0),
    st.integers(0, 2**16),
)
def test_numpy_quick_pair_test_is_the_compiled_one(
    n_points: int, ndim: int, keep: float, speed: float, seed: int
) -> None:
    k = pytest.importorskip("ergocover.control._kernels.first_order")
    from ergocover.control.safety.team import pairs_are_apart

    rng = np.random.default_rng(seed)
    x = rng.random((n_points, ndim))
    u = rng.standard_normal((n_points, ndim)) * speed
    got = pairs_are_apart(x, u, 1e-3, keep)
    if n_points > 48:
        assert got is False  # large teams: the filter's grid decides
    else:
        assert got == k.pairs_are_apart(x, u, 1e-3, keep)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("paper-fig3", ["simulation.duration=0.5"]),  # a small team: all pairs per step
        ("paper-dynamic", ["simulation.duration=0.5"]),  # moving centres per step
        ("agent-failure", []),  # parked agents in the pairs
        ("swarm-32", ["simulation.duration=0.3", "agents.count=40"]),  # the grid per step
    ],
)
def test_compiled_bookkeeping_counts_as_numpy_does(name: str, overrides: list[str]) -> None:
    pytest.importorskip("numba")
    from ergocover.sim.engine import Simulation

    runs = []
    for compiled in (True, False):
        sim = Simulation(prepare(name, ["simulation.engine=numba", *overrides]))
        assert sim._kernel is not None
        if not compiled:
            sim._kernel = None  # the numpy bookkeeping on the same run
        assert sim.run()
        runs.append(sim)
    fast, slow = runs
    ra, rb = fast.result(), slow.result()
    for key in ("clearance", "agent_distance"):
        np.testing.assert_allclose(ra.arrays()[key], rb.arrays()[key], rtol=1e-12, atol=1e-15)
    for key in (
        "samples_inside_obstacles",
        "samples_outside_domain",
        "samples_below_agent_keepout",
    ):
        assert ra.summary.__dict__[key] == rb.summary.__dict__[key], key
    for key in ("min_clearance", "min_agent_distance"):
        assert ra.summary.__dict__[key] == pytest.approx(rb.summary.__dict__[key], rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 12),
    st.integers(1, 40),
    st.integers(0, 5),
    st.sampled_from([2, 3]),
    st.booleans(),
    st.integers(0, 2**16),
)
def test_compiled_block_checks_against_brute_force(
    n_steps: int, n_team: int, n_parked: int, ndim: int, moving: bool, seed: int
) -> None:
    k = pytest.importorskip("ergocover.control._kernels.first_order")
    rng = np.random.default_rng(seed)
    x = rng.random((n_steps, n_team + n_parked, ndim))
    centers = rng.random((n_steps if moving else 1, 3, ndim))
    radii = rng.uniform(0.05, 0.3, 3)  # some samples inside
    per, inside = k.block_clearance(np.ascontiguousarray(x[:, :n_team]), centers, radii)
    d = np.sqrt(((x[:, :n_team, None, :] - centers[:, None]) ** 2).sum(-1))  # (T, N, M)
    np.testing.assert_allclose(per, (d - radii).min(axis=(1, 2)), rtol=0, atol=1e-15)
    assert inside == int((d < radii).any(axis=2).sum())
    if n_team + n_parked < 2:
        return
    keep = 0.15
    per, below = k.block_agent_distances(x, n_team, keep)
    pd = np.sqrt(((x[:, :, None, :] - x[:, None, :, :]) ** 2).sum(-1))
    idx = np.arange(n_team + n_parked)
    pd[:, idx, idx] = np.inf
    pd[:, n_team:, n_team:] = np.inf  # two parked agents are not a pair
    nearest = pd.min(axis=2)
    np.testing.assert_allclose(per, nearest.min(axis=1), rtol=0, atol=1e-15)
    assert below == int((nearest < keep).sum())


@pytest.mark.parametrize("ndim", [2, 3])
def test_compiled_phi_is_the_metric_phi_bit_for_bit(ndim: int) -> None:
    # one primitive for both engines: the compiled phi is phi_value compiled, not a twin
    pytest.importorskip("numba")
    from ergocover.control._kernels import first_order as _numba
    from ergocover.core.metric import ErgodicMetric

    basis = FourierBasis(Domain((1.0, 1.5, 0.8)[:ndim]), 5)
    mu = np.ascontiguousarray(mu_coefficients(Uniform(), basis, resolution=10))
    metric = ErgodicMetric(basis, mu)
    rng = np.random.default_rng(ndim)
    for _ in range(5):
        x = rng.uniform(0.0, 0.8, (3, ndim))
        metric.accumulate(basis.sum_f(basis.tables(x)), n_agents=3, dt=0.01)
        compiled = _numba.CompiledPhi(basis.lambdas)
        assert compiled(metric.trajectory_sum, metric.agent_time, metric.mu) == metric.phi()
