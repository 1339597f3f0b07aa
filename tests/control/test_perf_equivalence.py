"""The optimised step gives the numbers of the straightforward math (no timings here).

The reference below evaluates ``f_k`` and ``grad f_k`` from the textbook formula as full
``(N, K)`` / ``(N, K, n)`` tensors, and blends densely over every (agent, obstacle) pair, as
eq. 16-18, 24-25 and 29 are written. The controller's step (separable tables, the
angle-addition split for large tables, pair lists, the cell grid for many agents, the
prefiltered safety filter) must agree with it to 1e-12.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ergocover.control.avoidance import AvoidanceOptions, agent_pairs, blend
from ergocover.control.first_order import FirstOrderController
from ergocover.control.safety.static import filter_step
from ergocover.core.basis import FourierBasis, StepWorkspace
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import UnsafeStateError
from ergocover.geometry.bumps import BUMP_NAMES, bump
from ergocover.geometry.fields import unit_field
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet

LENGTHS = {2: (1.0, 1.5), 3: (1.0, 1.5, 0.8)}


def _direct_f_grad(x: np.ndarray, lengths: tuple[float, ...], m: int) -> tuple[np.ndarray, ...]:
    """``f_k(x_j)`` (N, K) and ``grad f_k(x_j)`` (N, K, n) from the textbook formula."""
    n = len(lengths)
    ks = np.array(list(itertools.product(range(m), repeat=n)), dtype=float)  # (K, n)
    h = np.sqrt(np.prod(lengths) * np.prod(np.where(ks != 0, 0.5, 1.0), axis=1))
    w = ks * np.pi / np.asarray(lengths)
    ang = x[:, None, :] * w[None]
    c, s = np.cos(ang), np.sin(ang)
    f = np.prod(c, axis=2) / h
    grad = np.empty(ang.shape)
    for i in range(n):
        grad[..., i] = -w[:, i] * s[..., i] * np.prod(np.delete(c, i, axis=2), axis=2) / h
    return f, grad


def _reference_step(
    ctrl: FirstOrderController, traj: np.ndarray, agent_time: float, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of the law from the trajectory sum before it; returns (u, new traj, B)."""
    basis = ctrl.basis
    f, grad = _direct_f_grad(x, basis.domain.lengths, basis.modes)
    traj = traj + f.sum(axis=0).reshape(basis.shape) * ctrl.dt
    agent_time = agent_time + x.shape[0] * ctrl.dt
    g = (basis.lambdas * (traj - agent_time * ctrl.mu)).ravel()
    b = np.einsum("k,jki->ji", g, grad)
    p = b / np.linalg.norm(b, axis=1, keepdims=True)
    opts = ctrl.avoidance
    obs = ctrl.obstacles
    assert obs is not None
    if opts is None:
        u = -ctrl.u_max * p
    else:
        centers, inner, outer = obs.centers, obs.keepout, obs.influence
        n_agents, m_static = x.shape[0], centers.shape[0]
        if opts.inter_agent and n_agents > 1:
            keep = opts.agent_radius + opts.agent_margin
            centers = np.concatenate([centers, x])
            inner = np.concatenate([inner, np.full(n_agents, keep)])
            outer = np.concatenate([outer, np.full(n_agents, keep + opts.agent_band)])
        r = x[:, None, :] - centers[None]
        alpha = bump(opts.bump, np.linalg.norm(r, axis=2), inner[None], outer[None])
        if centers.shape[0] > m_static:
            alpha[np.arange(n_agents), m_static + np.arange(n_agents)] = 1.0
        field = unit_field(r, p)
        v = np.prod(alpha, axis=1)[:, None] * -p + np.einsum("nm,nmi->ni", 1 - alpha, field)
        u = ctrl.u_max * v / np.linalg.norm(v, axis=1, keepdims=True)
    u = u * (1.0 - 4.0 * np.finfo(float).eps)
    if opts is None or not opts.safety_filter:
        nxt = x + u * ctrl.dt
        u = np.where((nxt < 0) | (nxt > basis.domain.upper), -u, u)
    else:
        u = filter_step(x, u, ctrl.dt, basis.domain, obs.centers, obs.keepout).velocities
    return u, traj, b


def _controller(
    n: int, m: int, avoidance: AvoidanceOptions | None, n_obstacles: int = 3
) -> FirstOrderController:
    lengths = LENGTHS[n]
    basis = FourierBasis(Domain(lengths), m)
    mu = mu_coefficients(Uniform(), basis, resolution=2 * m)
    rng = np.random.default_rng(7)
    obs = []
    for _ in range(n_obstacles):
        c = rng.uniform(0.2, 0.8, size=n) * np.asarray(lengths)
        obs.append(CircularObstacle(tuple(c), 0.08, margin=0.01, band=0.05))
    return FirstOrderController(
        basis,
        mu,
        u_max=5.0,
        dt=1e-3,
        obstacles=ObstacleSet.from_obstacles(obs, n),
        avoidance=avoidance,
    )


def _states(ctrl: FirstOrderController, n_agents: int, seed: int) -> np.ndarray:
    """Random agent positions outside every keep-out ball, some of them inside the bands."""
    rng = np.random.default_rng(seed)
    obs = ctrl.obstacles
    assert obs is not None
    upper = ctrl.basis.domain.upper
    out: list[np.ndarray] = []
    while len(out) < n_agents:
        if len(out) % 2 == 0 and len(obs):
            i = rng.integers(len(obs))
            d = rng.normal(size=upper.size)
            y = obs.centers[i] + d / np.linalg.norm(d) * rng.uniform(
                obs.keepout[i] + 1e-3, obs.influence[i]
            )
        else:
            y = rng.uniform(size=upper.size) * upper
        dist = np.linalg.norm(obs.centers - y, axis=1) if len(obs) else np.array([np.inf])
        # agents far enough apart that the pair filter (a later, separate stage) never acts
        spaced = not out or np.linalg.norm(np.array(out) - y, axis=1).min() > 0.02 + 2 * 5e-3
        if np.all((y > 0) & (y < upper)) and np.all(dist > obs.keepout + 1e-4) and spaced:
            out.append(y)
    return np.array(out)


CONFIGS = [
    pytest.param(2, 12, AvoidanceOptions(), 6, id="2d-avoid-inter"),
    pytest.param(2, 12, AvoidanceOptions(inter_agent=False), 6, id="2d-avoid"),
    pytest.param(2, 12, None, 6, id="2d-baseline"),
    pytest.param(2, 10, AvoidanceOptions(bump="cubic"), 80, id="2d-80-agents-grid"),
    pytest.param(
        2,
        20,
        AvoidanceOptions(bump="exponential"),
        200,
        id="2d-200-agents-split",
        marks=pytest.mark.long,
    ),
    pytest.param(3, 6, AvoidanceOptions(), 5, id="3d-avoid-inter"),
    pytest.param(
        3, 6, AvoidanceOptions(bump="quadratic", safety_filter=False), 5, id="3d-nofilter"
    ),
    pytest.param(3, 10, AvoidanceOptions(), 60, id="3d-60-agents-grid-split"),
]


@pytest.mark.parametrize(("n", "m", "avoidance", "n_agents"), CONFIGS)
def test_step_matches_reference(
    n: int, m: int, avoidance: AvoidanceOptions | None, n_agents: int
) -> None:
    ctrl = _controller(n, m, avoidance)
    traj = np.zeros(ctrl.basis.shape)
    agent_time = 0.0
    # four steps (the metric's memory builds up); one for the large teams, whose reference
    # step in plain loops takes most of a minute
    for step in range(4 if n_agents < 100 else 1):
        x = _states(ctrl, n_agents, seed=step)
        u_ref, traj, b_ref = _reference_step(ctrl, traj, agent_time, x)
        agent_time += n_agents * ctrl.dt
        u = ctrl.step(positions=x)
        np.testing.assert_allclose(ctrl.metric.trajectory_sum, traj, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ctrl.gradient_B(x), b_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-12 * ctrl.u_max)  # 1e-12 relative


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("method", ["direct", "split"])
@pytest.mark.parametrize("n_agents", [3, 257])
def test_workspace_matches_direct_formula(n: int, method: str, n_agents: int) -> None:
    m = 12 if n == 2 else 6
    lengths = LENGTHS[n]
    basis = FourierBasis(Domain(lengths), m)
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(n_agents, n)) * np.asarray(lengths)
    s_k = rng.normal(size=basis.shape)
    ws = StepWorkspace(basis, n_agents, method)
    assert ws.method == method
    ws.tables(x)
    f, grad = _direct_f_grad(x, lengths, m)
    sf = f.sum(axis=0)  # a sum of N terms: compare to 1e-12 relative to its largest entry
    np.testing.assert_allclose(ws.sum_f().ravel(), sf, rtol=0, atol=1e-12 * np.abs(sf).max())
    b_ref = np.einsum("k,jki->ji", (basis.lambdas * s_k).ravel(), grad)
    np.testing.assert_allclose(ws.gradient(s_k), b_ref, rtol=0, atol=1e-12 * np.abs(b_ref).max())


@pytest.mark.parametrize("n", [2, 3])
def test_agent_pairs_are_all_close_pairs(n: int) -> None:
    rng = np.random.default_rng(11)
    upper = np.asarray(LENGTHS[n])
    x = rng.uniform(size=(500, n)) * upper
    x[:3] = x[3]  # coincident agents are still pairs
    a, b, r, q = agent_pairs(x, 0.09, upper)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    iu = np.triu_indices(x.shape[0], 1)
    expected = {(i, j) for i, j in zip(*iu) if d[i, j] < 0.09}
    got = {(min(i, j), max(i, j)) for i, j in zip(a.tolist(), b.tolist())}
    assert got == expected and len(got) == a.size
    np.testing.assert_array_equal(r, x[a] - x[b])
    np.testing.assert_allclose(q, np.sum(r * r, axis=1), rtol=1e-15)


@pytest.mark.parametrize("name", BUMP_NAMES)
def test_pair_blend_matches_dense_blend(name: str) -> None:
    # blend() only visits pairs within the influence radius; the dense formula visits all
    rng = np.random.default_rng(5)
    centers = rng.uniform(size=(7, 2))
    inner = rng.uniform(0.05, 0.1, size=7)
    outer = inner + 0.06
    x = rng.uniform(size=(60, 2))
    p = rng.normal(size=x.shape)
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    bl = blend(x, -p, p, centers, inner, outer, name)
    r = x[:, None] - centers[None]
    alpha = bump(name, np.linalg.norm(r, axis=2), inner[None], outer[None])
    dense = np.prod(alpha, axis=1)[:, None] * -p + np.einsum(
        "nm,nmi->ni", 1 - alpha, unit_field(r, p)
    )
    np.testing.assert_allclose(bl.direction, dense, rtol=0, atol=1e-14)
    np.testing.assert_allclose(bl.alpha, np.prod(alpha, axis=1), rtol=1e-15)


# ---------------------------------------------------------------- the dense step's shortcut
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    n_agents=st.integers(1, 12),
    n_obstacles=st.integers(0, 4),
    crowded=st.booleans(),
)
def test_shortcut_changes_no_bit(seed: int, n_agents: int, n_obstacles: int, crowded: bool) -> None:
    """The clearance tables of the dense numpy step only skip checks with nothing to do.

    Two controllers, one with the shortcut switched off, are driven through the same
    positions: agents near the walls, in obstacles' margins and bands, in close pairs and in
    pairs closer than the keep-out. Every control and every counter is equal, bit for bit.
    """
    rng = np.random.default_rng(seed)
    basis = FourierBasis(Domain((1.0, 1.5)), 8)
    mu = mu_coefficients(Uniform(), basis, resolution=16)
    obs = ObstacleSet.from_obstacles(
        [
            CircularObstacle(tuple(rng.uniform(0.2, 0.8, 2) * (1.0, 1.5)), 0.08, 0.01, 0.05)
            for _ in range(n_obstacles)
        ],
        2,
    )
    opts = AvoidanceOptions(agent_band=0.03)

    def make() -> FirstOrderController:
        return FirstOrderController(
            basis, mu, u_max=5.0, dt=1e-3, obstacles=obs, avoidance=opts, on_unsafe="recover"
        )

    lean, full = make(), make()
    full._clearance = lambda *a: None  # type: ignore[method-assign]
    spread = 0.05 if crowded else 1.0
    x = rng.uniform(0.0, spread, (n_agents, 2)) * (1.0, 1.5)
    if crowded:  # a cluster at a random place, near a wall or not
        x += rng.uniform(0.0, 0.95, 2) * (1.0, 1.5)
    # half the agents just outside an obstacle: in its margin (0.08-0.09), band or beyond
    near = rng.random(n_agents) < 0.5
    for j in np.flatnonzero(near) if n_obstacles else ():
        i = rng.integers(n_obstacles)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        gap = rng.uniform(1e-3, 0.1)
        x[j] = obs.centers[i] + (obs.radii[i] + gap) * np.array([np.cos(angle), np.sin(angle)])
    # some agents within a step (u_max dt = 0.005) of a wall
    wall = np.flatnonzero(rng.random(n_agents) < 0.3)
    axis = rng.integers(2, size=wall.size)
    off = rng.uniform(0.0, 0.006, wall.size)
    x[wall, axis] = np.where(rng.random(wall.size) < 0.5, off, np.array([1.0, 1.5])[axis] - off)
    x = np.clip(x, 0.0, (1.0, 1.5))
    inside = (np.linalg.norm(x[:, None] - obs.centers[None], axis=2) < obs.radii).any(axis=1)
    x = x[~inside] if (~inside).any() else np.array([[0.01, 0.01]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(25):
            u = lean.step(positions=x)
            np.testing.assert_array_equal(u, full.step(positions=x))
            x = x + u * 1e-3
    assert lean.stats == full.stats
    np.testing.assert_array_equal(lean.metric.trajectory_sum, full.metric.trajectory_sum)


def test_shortcut_runs_in_the_common_step() -> None:
    """A team far from everything takes the shortcut (the test above would pass without it)."""
    ctrl = _controller(2, 8, AvoidanceOptions(), n_obstacles=1)
    x = np.array([[0.2, 0.2], [0.8, 0.3], [0.5, 1.3]])
    ctrl.step(positions=x)
    lean = ctrl._clearance(x, ctrl.obstacles.centers, ctrl._geo)  # type: ignore[union-attr, arg-type]
    assert lean is not None and lean.nothing_near
    near = ctrl._clearance(x * 0.0 + 0.21, ctrl.obstacles.centers, ctrl._geo)  # type: ignore[union-attr, arg-type]
    assert near is not None and not near.nothing_near and not near.pairs_free


@pytest.mark.parametrize("bad", [np.inf, -np.inf, np.nan])
def test_shortcut_leaves_non_finite_centres_to_the_guard(bad: float) -> None:
    # an infinite distance passes every ">=" test of the tables: such centres skip them
    ctrl = _controller(2, 8, AvoidanceOptions(), n_obstacles=2)
    x = np.array([[0.2, 0.2], [0.8, 0.3], [0.5, 1.3]])
    centers = ctrl.obstacles.centers.copy()  # type: ignore[union-attr]
    centers[1, 0] = bad
    with pytest.raises(UnsafeStateError, match="not finite"):
        ctrl.step(positions=x, obstacle_centers=centers)


def test_shortcut_tables_follow_dt_and_u_max() -> None:
    ctrl = _controller(2, 8, AvoidanceOptions(), n_obstacles=1)
    x = np.array([[0.2, 0.2], [0.8, 0.3], [0.5, 1.3]])
    ctrl.step(positions=x)
    before = ctrl._buf
    ctrl.dt = 2e-3
    ctrl.step(positions=x)
    assert ctrl._buf is not before
    assert ctrl._buf is not None and ctrl._buf.clear.lo == pytest.approx(ctrl.u_max * 2e-3)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_controller_follows_dt_and_u_max_set_after_a_step(kernel: str) -> None:
    # the same product u_max dt with other factors (found by a fresh-clone re-check: the
    # compiled step kept u_max = 5 and dt = 0.001)
    if kernel == "numba":
        pytest.importorskip("numba")
    ctrl = dataclasses.replace(_controller(2, 8, AvoidanceOptions()), kernel=kernel)
    x = np.array([[0.2, 0.2], [0.8, 0.3], [0.5, 1.3]])
    ctrl.step(positions=x)
    ctrl.dt, ctrl.u_max = 2e-3, 2.5
    fresh = dataclasses.replace(_controller(2, 8, AvoidanceOptions()), kernel=kernel)
    fresh.dt, fresh.u_max = 2e-3, 2.5
    fresh.step(positions=x * 0.0 + 0.5)  # a first step elsewhere, as the other had
    fresh.metric.load_state(ctrl.metric.state())
    for _ in range(20):
        u = ctrl.step(positions=x)
        np.testing.assert_array_equal(u, fresh.step(positions=x))
        assert np.linalg.norm(u, axis=1).max() <= 2.5
        x = x + u * 2e-3
