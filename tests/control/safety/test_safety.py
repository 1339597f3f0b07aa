"""Tests of the wall reflection and the discrete-time safety filter."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import Phase, assume, given, settings
from hypothesis import strategies as st

from ergocover.control.safety.static import (
    FilterResult,
    filter_step,
    first_contact,
    reflect_walls,
)
from ergocover.core.domain import Domain

SETTINGS = settings(max_examples=50, deadline=None, database=None, derandomize=True)
# no shrinking: a failure is reported as found, which keeps a failing run fast
NO_SHRINK = settings(SETTINGS, phases=[Phase.explicit, Phase.generate])
DT = 0.001

# Scenarios: (domain lengths, centres, keep-out radii). Several obstacles touch walls.
SCENARIOS = {
    "unit-square": (
        (1.0, 1.0),
        np.array(
            [[0.5, 0.5], [0.2, 0.3], [0.7, 0.2], [0.3, 0.8], [0.1, 0.55], [0.92, 0.92]],
        ),
        np.array([0.11, 0.06, 0.09, 0.06, 0.1, 0.08]),
    ),
    "box-2x1.5": (
        (2.0, 1.5),
        np.array([[1.0, 0.75], [0.15, 0.15], [1.9, 0.4], [1.2, 1.35]]),
        np.array([0.3, 0.15, 0.1, 0.15]),
    ),
    "box-3d": (
        (1.0, 2.0, 0.5),
        np.array([[0.5, 1.0, 0.25], [0.1, 0.3, 0.25], [0.8, 1.7, 0.4], [0.5, 0.5, 0.1]]),
        np.array([0.2, 0.1, 0.1, 0.1]),
    ),
}


def _dist(points: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Centre distances computed the same way as the module does, shape (N, M)."""
    q = points[:, None, :] - centers[None, :, :]
    return np.sqrt(np.einsum("nmi,nmi->nm", q, q))


def _safe(
    points: np.ndarray, lengths: tuple[float, ...], centers: np.ndarray, keepout: np.ndarray
) -> np.ndarray:
    inside_box = np.all((points >= 0.0) & (points <= np.asarray(lengths)), axis=-1)
    return inside_box & np.all(_dist(points, centers) >= keepout[None, :], axis=1)


def _state(n: int) -> st.SearchStrategy[tuple[np.ndarray, np.ndarray]]:
    frac = st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n)
    direction = st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n)
    speed = st.one_of(st.floats(0.0, 10.0), st.floats(10.0, 500.0), st.just(5.0))
    return st.tuples(frac, direction, speed).map(
        lambda t: (np.array(t[0]), np.array(t[1]) * t[2] / max(float(np.linalg.norm(t[1])), 1e-12))
    )


def _near_surface_state(
    n: int, m: int
) -> st.SearchStrategy[tuple[int, np.ndarray, float, np.ndarray]]:
    """Obstacle index, outward direction, gap to its keep-out surface, and a velocity.

    The speed is up to 6 (one step of at most 0.006, like u_max = 5 with dt = 0.001).
    """

    def build(
        t: tuple[int, list[float], float, list[float], float],
    ) -> tuple[int, np.ndarray, float, np.ndarray]:
        i, u, gap, w, speed = t
        wv = np.array(w)
        return i, np.array(u), gap, wv * speed / max(float(np.linalg.norm(wv)), 1e-12)

    return st.tuples(
        st.integers(0, m - 1),
        st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n),
        st.one_of(st.just(0.0), st.floats(0.0, 1e-4), st.floats(0.0, 0.01)),
        st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n),
        st.floats(0.0, 6.0),
    ).map(build)


def _check_result(
    x: np.ndarray,
    v: np.ndarray,
    res: FilterResult,
    lengths: tuple[float, ...],
    centers: np.ndarray,
    keepout: np.ndarray,
) -> None:
    out = res.velocities
    assert out.shape == v.shape
    # never faster than the proposal
    assert np.all(np.linalg.norm(out, axis=1) <= np.linalg.norm(v, axis=1))
    # the end point is inside the box and outside every keep-out ball
    end = x + out * DT
    assert np.all((end >= 0.0) & (end <= np.asarray(lengths)))
    assert np.all(_dist(end, centers) >= keepout[None, :])
    # held agents do not move
    assert np.all(out[res.held] == 0.0)


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_filter_end_point_safe_random(scenario: str) -> None:
    lengths, centers, keepout = SCENARIOS[scenario]
    n = len(lengths)
    domain = Domain(lengths)

    @SETTINGS
    @given(state=_state(n))
    def check(state: tuple[np.ndarray, np.ndarray]) -> None:
        frac, vel = state
        x = (frac * np.asarray(lengths))[None, :]
        assume(_safe(x, lengths, centers, keepout)[0])
        v = vel[None, :]
        res = filter_step(x, v, DT, domain, centers, keepout)
        _check_result(x, v, res, lengths, centers, keepout)

    check()


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_filter_near_surfaces_random(scenario: str) -> None:
    # starts in a thin shell around each keep-out ball, where the filter has to act
    lengths, centers, keepout = SCENARIOS[scenario]
    n = len(lengths)
    domain = Domain(lengths)

    @SETTINGS
    @given(state=_near_surface_state(n, centers.shape[0]))
    def check(state: tuple[int, np.ndarray, float, np.ndarray]) -> None:
        i, u, gap, vel = state
        assume(np.linalg.norm(u) > 0.5)
        x = (centers[i] + (keepout[i] + gap) * u / np.linalg.norm(u))[None, :]
        assume(_safe(x, lengths, centers, keepout)[0])
        v = vel[None, :]
        res = filter_step(x, v, DT, domain, centers, keepout)
        _check_result(x, v, res, lengths, centers, keepout)

    check()


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_filter_many_agents_vectorised(scenario: str) -> None:
    # a large batch through one call: every agent independently safe
    lengths, centers, keepout = SCENARIOS[scenario]
    n = len(lengths)
    domain = Domain(lengths)
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(20000, n)) * np.asarray(lengths)
    x = x[_safe(x, lengths, centers, keepout)]
    v = rng.normal(size=x.shape)
    v *= rng.choice([5.0, 50.0], size=(x.shape[0], 1)) / np.linalg.norm(v, axis=1, keepdims=True)
    res = filter_step(x, v, DT, domain, centers, keepout)
    _check_result(x, v, res, lengths, centers, keepout)
    assert res.acted.sum() > 20  # the sample exercises the filter
    # agents are independent: filtering one at a time gives the same velocities
    for j in rng.choice(x.shape[0], size=30, replace=False):
        single = filter_step(x[j : j + 1], v[j : j + 1], DT, domain, centers, keepout)
        np.testing.assert_array_equal(single.velocities[0], res.velocities[j])


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_filter_segment_does_not_cross_keepout(scenario: str) -> None:
    # Starts on or just outside a keep-out surface, with steps that are mostly tangential
    # (tilted inward by up to ~3 degrees) or random; 50 sub-points of each step are checked.
    lengths, centers, keepout = SCENARIOS[scenario]
    n = len(lengths)
    domain = Domain(lengths)
    s = np.linspace(0.0, 1.0, 51)[:, None]

    @NO_SHRINK
    @given(
        state=_near_surface_state(n, centers.shape[0]),
        tilt=st.one_of(st.floats(0.0, 0.05), st.none()),
    )
    def check(state: tuple[int, np.ndarray, float, np.ndarray], tilt: float | None) -> None:
        i, u, gap, vel = state
        assume(np.linalg.norm(u) > 0.5)
        normal = u / np.linalg.norm(u)
        x = (centers[i] + (keepout[i] + gap) * normal)[None, :]
        assume(_safe(x, lengths, centers, keepout)[0])
        if tilt is not None:
            tangent = vel - (vel @ normal) * normal
            assume(np.linalg.norm(tangent) > 1e-3)
            direction = tangent / np.linalg.norm(tangent) - tilt * normal
            vel = np.linalg.norm(vel) * direction / np.linalg.norm(direction)
        res = filter_step(x, vel[None, :], DT, domain, centers, keepout)
        pts = x + s * (res.velocities * DT)
        assert np.all(_dist(pts, centers) >= keepout[None, :] * (1 - 1e-12))

    check()


def test_filter_segment_grazing_step_does_not_cross_keepout() -> None:
    # Both ends of this step are outside the keep-out ball (by 1.8e-5) but its middle is
    # 1e-5 inside: the step grazes the ball with u_max = 5, dt = 0.001.
    domain = Domain((1.0, 1.0))
    centers = np.array([[0.5, 0.5]])
    keepout = np.array([0.11])
    x = np.array([[0.5 - 0.0025, 0.5 + 0.11 - 1e-5]])
    v = np.array([[5.0, 0.0]])
    assert _dist(x, centers)[0, 0] > keepout[0]
    assert _dist(x + v * DT, centers)[0, 0] > keepout[0]
    res = filter_step(x, v, DT, domain, centers, keepout)
    pts = x + np.linspace(0.0, 1.0, 51)[:, None] * (res.velocities * DT)
    assert _dist(pts, centers).min() >= keepout[0]


def test_filter_large_step_does_not_tunnel_through_obstacle() -> None:
    # A long step whose end point is beyond the obstacle must not jump across it.
    domain = Domain((1.0, 1.0))
    centers = np.array([[0.5, 0.5]])
    keepout = np.array([0.11])
    x = np.array([[0.2, 0.5]])
    v = np.array([[600.0, 0.0]])  # end point (0.8, 0.5), outside the ball
    res = filter_step(x, v, DT, domain, centers, keepout)
    pts = x + np.linspace(0.0, 1.0, 51)[:, None] * (res.velocities * DT)
    assert _dist(pts, centers).min() >= keepout[0]


# ---------------------------------------------------------------- deterministic behaviour
def test_filter_does_not_act_when_clear() -> None:
    lengths, centers, keepout = SCENARIOS["unit-square"]
    domain = Domain(lengths)
    x = np.array([[0.5, 0.9], [0.8, 0.5], [0.999, 0.5], [0.5, 0.001]])
    v = np.array([[3.0, -4.0], [-5.0, 0.0], [4.0, 3.0], [1.0, -3.0]])
    res = filter_step(x, v, DT, domain, centers, keepout)
    assert not res.acted.any()
    assert not res.held.any()
    # interior steps unchanged, wall steps reflected in the out-going component only
    expected = np.array([[3.0, -4.0], [-5.0, 0.0], [-4.0, 3.0], [1.0, 3.0]])
    np.testing.assert_array_equal(res.velocities, expected)


def test_filter_without_obstacles() -> None:
    domain = Domain((2.0, 1.5, 0.5))
    x = np.array([[1.0, 0.7, 0.499], [0.0005, 1.0, 0.2]])
    v = np.array([[1.0, 2.0, 2.0], [-1.0, 0.0, 0.0]])
    res = filter_step(x, v, DT, domain, np.zeros((0, 3)), np.zeros(0))
    np.testing.assert_array_equal(res.velocities, [[1.0, 2.0, -2.0], [1.0, 0.0, 0.0]])
    assert not res.acted.any() and not res.held.any()


def test_filter_removes_inward_normal_component() -> None:
    # Diagonal approach to the ball: the radial component is removed, the tangential kept.
    domain = Domain((1.0, 1.0))
    centers = np.array([[0.5, 0.5]])
    keepout = np.array([0.11])
    x = np.array([[0.5 + 0.11 + 0.001, 0.5]])
    v = np.array([[-3.0, 4.0]])
    res = filter_step(x, v, DT, domain, centers, keepout)
    assert res.acted[0] and not res.held[0]
    np.testing.assert_allclose(res.velocities, [[0.0, 4.0]], atol=1e-12)


def test_filter_shortens_step_to_contact() -> None:
    # The projection against the worst ball (0) leaves a step along +x that still runs into
    # ball 1, straight along the line of centres; the line search stops it at the contact.
    domain = Domain((1.0, 1.0))
    x = np.array([[0.5, 0.6005]])  # 0.0005 above ball 0
    centers = np.array([[0.5, 0.5], [0.5 + 0.003 + 0.09, 0.6005]])  # ball 1: 0.003 to the right
    keepout = np.array([0.1, 0.09])
    v = np.array([[4.0, -3.0]])  # end point 0.0025 deep in ball 0 and 0.001 deep in ball 1
    res = filter_step(x, v, DT, domain, centers, keepout)
    assert res.acted[0]
    # The contact point lies exactly on ball 1's surface, so rounding decides whether the
    # guard then holds the agent; either way the outcome is exact.
    expected = [[0.0, 0.0]] if res.held[0] else [[3.0, 0.0]]
    np.testing.assert_allclose(res.velocities, expected, rtol=0, atol=1e-9)
    assert np.all(_dist(x + res.velocities * DT, centers) >= keepout)
    # the line search itself: first contact at s = 0.75 with ball 1, none with ball 0
    q = x[:, None, :] - centers[None]
    w = np.broadcast_to(np.array([0.004, 0.0]), q.shape)
    np.testing.assert_allclose(first_contact(q, w, keepout), [[1.0, 0.75]], rtol=1e-12)
    # head on into ball 0: nothing is left after the projection
    res = filter_step(x, np.array([[0.0, -5.0]]), DT, domain, centers, keepout)
    assert res.acted[0]
    np.testing.assert_allclose(res.velocities, [[0.0, 0.0]], atol=1e-12)


def test_first_contact_closed_form() -> None:
    rng = np.random.default_rng(5)
    q = rng.normal(size=(200, 3, 2)) * 0.3
    w = rng.normal(size=(200, 3, 2)) * 0.2
    rho = np.array([0.1, 0.2, 0.05])
    ok = np.linalg.norm(q, axis=2) >= rho[None]
    s = first_contact(q, w, rho)
    assert np.all((s >= 0.0) & (s <= 1.0))
    fine = np.linspace(0.0, 1.0, 2001)
    for j, m in zip(*np.nonzero(ok)):
        path = np.linalg.norm(q[j, m][None] + fine[:, None] * w[j, m][None], axis=1)
        inside = np.nonzero(path < rho[m])[0]
        expected = fine[inside[0]] if inside.size else 1.0
        # contact between the last outside and the first inside sample
        assert expected - 5e-4 - 1e-12 <= s[j, m] <= expected + 1e-12
    assert np.sum(s[ok] < 1.0) > 20


def test_filter_holds_when_nothing_safe() -> None:
    # A huge step pointing out of a wall and back through it: the guard keeps the agent.
    domain = Domain((1.0, 1.0))
    centers = np.array([[0.5, 0.5]])
    keepout = np.array([0.11])
    x = np.array([[0.9, 0.9]])
    v = np.array([[3000.0, 0.0]])  # x + v dt = 3.9, reflected: -2.1, outside either way
    res = filter_step(x, v, DT, domain, centers, keepout)
    assert res.held[0]
    np.testing.assert_array_equal(res.velocities, [[0.0, 0.0]])


@pytest.mark.parametrize("lengths", [(1.0, 1.0), (2.0, 1.5), (1.0, 2.0, 0.5)])
def test_reflect_walls_flips_exactly_outgoing(lengths: tuple[float, ...]) -> None:
    n = len(lengths)
    domain = Domain(lengths)
    upper = np.asarray(lengths)
    rng = np.random.default_rng(4)
    x = rng.uniform(size=(500, n)) * upper
    x[:100] = np.where(rng.uniform(size=(100, n)) < 0.5, 1e-4, upper - 1e-4)
    v = rng.normal(size=x.shape) * 2.0
    got = reflect_walls(x, v, 0.001, domain)
    nxt = x + v * 0.001
    out = (nxt < 0.0) | (nxt > upper)
    assert out.sum() > 20
    np.testing.assert_array_equal(got[out], -v[out])
    np.testing.assert_array_equal(got[~out], v[~out])


def test_reflect_walls_explicit() -> None:
    domain = Domain((2.0, 1.5))
    x = np.array([[1.999, 0.0005], [1.0, 0.75], [0.0, 1.5]])
    v = np.array([[2.0, -1.0], [2.0, -1.0], [-1.0, 1.0]])
    np.testing.assert_array_equal(
        reflect_walls(x, v, 0.001, domain), [[-2.0, 1.0], [2.0, -1.0], [1.0, -1.0]]
    )
    # a point exactly on the wall moving along it is not reflected
    np.testing.assert_array_equal(
        reflect_walls(np.array([[2.0, 0.5]]), np.array([[0.0, 1.0]]), 0.001, domain),
        [[0.0, 1.0]],
    )
