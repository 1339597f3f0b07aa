"""The first-order safety filter among moving obstacles."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ergocover.control.safety.moving import escape_directions, filter_step_moving
from ergocover.core.domain import Domain


def test_fan() -> None:
    for n, count in ((2, 16), (3, 26)):
        d = escape_directions(n)
        assert d.shape == (count, n)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)


def test_clear_step_is_untouched() -> None:
    dom = Domain((1.0, 1.0))
    x = np.array([[0.1, 0.1]])
    v = np.array([[1.0, 0.0]])
    c = np.array([[0.8, 0.8]])
    res = filter_step_moving(x, v, 0.01, dom, c, c + 0.001, np.array([0.1]), 5.0)
    assert np.array_equal(res.velocities, v) and not res.acted.any()


def test_approaching_obstacle_is_escaped() -> None:
    dom = Domain((1.0, 1.0))
    x = np.array([[0.5, 0.3]])
    v = np.zeros((1, 2))  # standing still would be hit
    c_now = np.array([[0.5, 0.5]])
    c_next = np.array([[0.5, 0.49]])  # moving down at 1.0 per 0.01
    keep = np.array([0.2])
    res = filter_step_moving(x, v, 0.01, dom, c_now, c_next, keep, 5.0)
    end = x + res.velocities * 0.01
    assert res.acted[0] and not res.cornered[0]
    assert np.linalg.norm(end - c_next) >= 0.2
    assert np.linalg.norm(res.velocities) <= 5.0


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.5, 10.0))
def test_random_states_safe_unless_cornered(seed: int, u_max: float) -> None:
    rng = np.random.default_rng(seed)
    dom = Domain((1.0, 1.0))
    dt = 0.002
    centers = rng.uniform(0.1, 0.9, size=(3, 2))
    keep = rng.uniform(0.03, 0.1, size=3)
    vel = rng.normal(size=(3, 2))
    vel *= (rng.uniform(0, 0.8 * u_max, 3) / np.linalg.norm(vel, axis=1))[:, None]
    c_next = centers + vel * dt
    x = rng.uniform(0, 1, size=(300, 2))
    d = np.linalg.norm(x[:, None] - centers[None], axis=-1)
    x = x[np.all(d >= keep, axis=1)]
    v = rng.normal(size=x.shape)
    v *= (u_max / np.linalg.norm(v, axis=1))[:, None]
    res = filter_step_moving(x, v, dt, dom, centers, c_next, keep, u_max)
    end = x + res.velocities * dt
    ok = np.all(np.linalg.norm(end[:, None] - c_next[None], axis=-1) >= keep, axis=1)
    ok &= np.all((end >= 0) & (end <= 1), axis=1)
    assert np.all(ok | res.cornered)
    assert np.linalg.norm(res.velocities, axis=1).max() <= u_max * (1 + 1e-12)
    # a lone agent near a single slower obstacle is never cornered
    assert res.cornered.mean() < 0.05
