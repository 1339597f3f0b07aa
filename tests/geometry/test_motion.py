"""Obstacle motion models: positions and velocities match their definitions."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.geometry.motion import (
    ConstantVelocity,
    Motion,
    ObstacleMotion,
    RandomWalk,
    Sinusoid,
    Static,
    Track,
    Waypoints,
    random_walks_apart,
)

UPPER = np.array([1.0, 1.0])


def fd_velocity(m: Motion, t: float, h: float = 1e-6) -> np.ndarray:
    return (m.position(t + h) - m.position(t - h)) / (2 * h)


def test_static() -> None:
    m = Static(np.array([0.3, 0.4]))
    assert np.array_equal(m.position(12.3), [0.3, 0.4])
    assert np.array_equal(m.velocity(1.0), [0.0, 0.0])
    assert not m.moves and m.max_speed == 0


def test_sinusoid_matches_the_authors_o1() -> None:
    m = Sinusoid(
        np.array([0.5, 0.5]), np.array([0.1, 0.2]), np.array([3.0, 1.0]), np.array([np.pi / 2, 0.0])
    )
    for t in np.linspace(0, 5, 23):
        expected = [0.5 + 0.1 * np.cos(2 * np.pi * t / 3), 0.5 + 0.2 * np.sin(2 * np.pi * t)]
        np.testing.assert_allclose(m.position(t), expected, atol=1e-15)
        np.testing.assert_allclose(m.velocity(t), fd_velocity(m, t), atol=1e-7)
        assert np.linalg.norm(m.velocity(t)) <= m.max_speed + 1e-12


def test_constant_velocity_reflects_at_walls() -> None:
    m = ConstantVelocity(np.array([0.5, 0.5]), np.array([0.3, -0.1]), UPPER)
    np.testing.assert_allclose(m.position(1.0), [0.8, 0.4])
    np.testing.assert_allclose(m.position(2.0), [0.9, 0.3])  # bounced off x = 1 at t = 5/3
    np.testing.assert_allclose(m.velocity(2.0), [-0.3, -0.1])
    for t in np.linspace(0, 40, 101):
        p = m.position(t)
        assert np.all((p >= 0) & (p <= 1))
    for t in [0.3, 2.0, 7.1]:
        np.testing.assert_allclose(m.velocity(t), fd_velocity(m, t), atol=1e-7)


def test_waypoints_constant_speed_and_loop() -> None:
    m = Waypoints(np.array([0.2, 0.2]), np.array([[0.8, 0.2], [0.8, 0.8]]), speed=0.6)
    np.testing.assert_allclose(m.position(0.5), [0.5, 0.2])
    np.testing.assert_allclose(m.position(1.5), [0.8, 0.5])
    np.testing.assert_allclose(m.velocity(1.5), [0.0, 0.6])
    total = 0.6 + 0.6 + np.hypot(0.6, 0.6)
    np.testing.assert_allclose(m.position(total / 0.6 + 0.5), m.position(0.5), atol=1e-12)
    once = Waypoints(np.array([0.2, 0.2]), np.array([[0.8, 0.2]]), speed=0.6, loop=False)
    np.testing.assert_allclose(once.position(5.0), [0.8, 0.2])
    np.testing.assert_allclose(once.velocity(5.0), [0.0, 0.0])


def test_random_walk_reproducible_bounded_and_inside() -> None:
    def walk(seed: int) -> RandomWalk:
        return RandomWalk(
            center=np.array([0.5, 0.5]),
            speed=1.5,
            turn=4.0,
            dt=0.001,
            steps=5000,
            upper=UPPER,
            seed=seed,
        )

    a, b, c = walk(3), walk(3), walk(4)
    ts = np.arange(0, 5001) * 0.001
    pa = np.array([a.position(t) for t in ts])
    assert np.array_equal(pa, np.array([b.position(t) for t in ts]))
    assert not np.array_equal(pa, np.array([c.position(t) for t in ts]))
    assert np.all((pa >= 0) & (pa <= 1))
    steps = np.linalg.norm(np.diff(pa, axis=0), axis=1)
    assert steps.max() <= 1.5 * 0.001 * (1 + 1e-12)
    speeds = np.linalg.norm([a.velocity(t) for t in ts], axis=1)
    np.testing.assert_allclose(speeds, 1.5)
    # it really wanders: it covers more than a small patch
    assert np.ptp(pa[:, 0]) > 0.3 or np.ptp(pa[:, 1]) > 0.3


def test_obstacle_motion_arrays() -> None:
    om = ObstacleMotion(
        (
            Static(np.array([0.1, 0.1])),
            ConstantVelocity(np.array([0.5, 0.5]), np.array([0.1, 0.0]), UPPER),
        ),
        2,
    )
    assert om.moving
    np.testing.assert_allclose(om.centers(1.0), [[0.1, 0.1], [0.6, 0.5]])
    np.testing.assert_allclose(om.velocities(1.0), [[0.0, 0.0], [0.1, 0.0]])
    assert om.path([0.0, 1.0]).shape == (2, 2, 2)
    np.testing.assert_allclose(om.max_speeds, [0.0, 0.1])


@pytest.mark.parametrize("t", [0.0, 0.7, 2.2])
def test_sinusoid_3d(t: float) -> None:
    m = Sinusoid(
        np.array([0.5, 0.5, 0.5]), np.array([0.1, 0.0, 0.2]), np.array([1.0, 1.0, 2.0]), np.zeros(3)
    )
    np.testing.assert_allclose(m.velocity(t), fd_velocity(m, t), atol=1e-7)


def _walkers(steps: int = 3000) -> list[Motion]:
    starts = [[0.5, 0.5], [0.2, 0.3], [0.7, 0.2], [0.3, 0.8]]
    return [
        RandomWalk(np.array(c), 1.2, 3.0, 11 + i, 0.001, steps, UPPER - 0.1, np.full(2, 0.1))
        for i, c in enumerate(starts)
    ]


def _pair_gaps(models: list[Motion] | tuple[Motion, ...], keep: np.ndarray, steps: int) -> float:
    c = np.stack([[m.position(k * 0.001) for m in models] for k in range(steps + 1)])
    i, j = np.triu_indices(len(models), 1)
    return float((np.linalg.norm(c[:, i] - c[:, j], axis=-1) - keep[i] - keep[j]).min())


def test_random_walks_apart_keep_every_gap_while_independent_walks_cross() -> None:
    walks = _walkers()
    keep = np.array([0.11, 0.06, 0.09, 0.06])
    gap = 0.005
    assert _pair_gaps(walks, keep, 3000) < 0  # independent walks sweep over each other
    apart = random_walks_apart(walks, keep, gap)
    assert all(isinstance(m, Track) for m in apart)
    assert _pair_gaps(apart, keep, 3000) >= gap * (1 - 1e-9)
    c = np.stack([[m.position(k * 0.001) for m in apart] for k in range(3001)])
    assert np.all((c >= 0.1 - 1e-12) & (c <= 0.9 + 1e-12))  # still in their box
    step = np.linalg.norm(np.diff(c, axis=0), axis=-1)
    assert step.max() <= 1.2 * 0.001 * (1 + 1e-12)  # never faster than the walk
    # the velocity is the step that follows
    v = np.stack([[m.velocity(k * 0.001) for m in apart] for k in range(3000)])
    np.testing.assert_allclose(v * 0.001, np.diff(c, axis=0), atol=1e-15)
    # they still wander
    assert min(np.ptp(c[:, w, 0]) + np.ptp(c[:, w, 1]) for w in range(4)) > 0.3


def test_random_walks_apart_give_way_to_a_static_obstacle() -> None:
    walk = _walkers()[0]
    static = Static(np.array([0.5, 0.62]))
    keep = np.array([0.11, 0.05])
    apart = random_walks_apart([walk, static], keep, 0.004)
    assert apart[1] is static
    c = np.array([apart[0].position(k * 0.001) for k in range(3001)])
    gap = np.linalg.norm(c - static.center, axis=-1) - keep.sum()
    assert gap[0] < 0.004  # it starts too close: it only leaves, then keeps the gap
    first = int(np.argmax(gap >= 0.004))
    assert 0 < first and np.all(np.diff(gap[: first + 1]) >= -1e-12)
    assert gap[first:].min() >= 0.004 * (1 - 1e-9)
    assert np.linalg.norm(c[-1] - c[first]) > 0.1  # and goes on walking


def test_a_walker_that_meets_no_one_follows_its_own_walk() -> None:
    walk = RandomWalk(
        np.array([0.3, 0.3]), 0.2, 2.0, 5, 0.001, 2000, UPPER - 0.05, np.full(2, 0.05)
    )
    far = Static(np.array([0.9, 0.9]))
    track = random_walks_apart([walk, far], np.array([0.05, 0.01]), 0.001)[0]
    for k in range(0, 2001, 97):
        np.testing.assert_allclose(track.position(k * 0.001), walk.position(k * 0.001), atol=1e-12)
    # alone, a walk is left as it is
    assert random_walks_apart([walk], np.array([0.05]), 0.001)[0] is walk
