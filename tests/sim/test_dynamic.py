"""Moving obstacles: the section-4C scenario, random walks, and the two density modes."""

from __future__ import annotations

import numpy as np
import pytest

import ergocover
from ergocover.api import prepare
from ergocover.geometry.obstacles import clearance
from ergocover.sim.engine import Simulation, phi_at


@pytest.fixture(scope="module")
def dynamic() -> ergocover.Result:
    return ergocover.run("paper-dynamic")


def test_paper_dynamic_is_safe_at_current_obstacle_positions(dynamic: ergocover.Result) -> None:
    res = dynamic
    assert res.positions.shape == (5001, 4, 2)
    for i in range(res.t.size):
        c = clearance(res.positions[i], res.obstacle_centers[i], res.obstacle_radii)
        assert c.min() >= 0.0, res.t[i]
    assert np.all((res.positions >= 0) & (res.positions <= 1))
    assert res.summary["samples_inside_obstacles"] == 0
    assert res.summary["cornered"] == 0
    assert res.phi[-1] < phi_at(res.t, res.phi, 0.5) / 5
    assert np.linalg.norm(res.controls, axis=-1).max() <= 5.0


def test_paper_dynamic_obstacles_follow_the_authors_sinusoids(dynamic: ergocover.Result) -> None:
    t = dynamic.t
    c = dynamic.obstacle_centers
    np.testing.assert_allclose(c[:, 0, 0], 0.5 + 0.1 * np.cos(2 * np.pi * t / 3), atol=1e-12)
    np.testing.assert_allclose(c[:, 0, 1], 0.5 + 0.2 * np.sin(2 * np.pi * t), atol=1e-12)
    np.testing.assert_allclose(c[:, 1, 1], 0.6 + 0.2 * np.sin(np.pi * t), atol=1e-12)
    np.testing.assert_allclose(c[:, 2, 0], 0.3 + 0.2 * np.sin(2 * np.pi * t), atol=1e-12)
    np.testing.assert_allclose(dynamic.obstacle_radii, [0.10, 0.05, 0.05])


def test_dynamic_random_is_safe_and_seeded() -> None:
    a = ergocover.run("dynamic-random", overrides=["simulation.duration=1.0"])
    b = ergocover.run("dynamic-random", overrides=["simulation.duration=1.0"])
    c = ergocover.run("dynamic-random", overrides=["simulation.duration=1.0"], seed=5)
    np.testing.assert_array_equal(a.obstacle_centers, b.obstacle_centers)
    assert not np.array_equal(a.obstacle_centers, c.obstacle_centers)
    assert np.ptp(a.obstacle_centers[:, 0, 0]) > 0.05  # they really move
    for res in (a, c):
        for i in range(res.t.size):
            assert (
                clearance(res.positions[i], res.obstacle_centers[i], res.obstacle_radii).min() >= 0
            )
        # keep-out balls stay inside the domain
        keep = res.obstacle_radii + 0.01
        assert np.all(res.obstacle_centers >= keep[None, :, None] - 1e-12)
        assert np.all(res.obstacle_centers <= 1 - keep[None, :, None] + 1e-12)


def test_masked_mode_remasks_the_target() -> None:
    over = ["simulation.duration=0.2", "target.remask_every=50"]
    masked = Simulation(prepare("dynamic-random", over))
    mu0 = masked.ctrl.metric.mu.copy()
    masked.run()
    assert not np.array_equal(masked.ctrl.metric.mu, mu0)  # re-masked as the obstacles moved
    static = Simulation(prepare("dynamic-random", [*over, "target.moving_mask=static"]))
    mu_s = static.ctrl.metric.mu.copy()
    static.run()
    np.testing.assert_array_equal(static.ctrl.metric.mu, mu_s)
    # static mode: moving obstacles are not masked, so the target is the uniform one
    assert abs(mu_s[0, 0] - 1.0) < 1e-12 and np.abs(mu_s.ravel()[1:]).max() < 1e-12


def test_second_order_among_moving_obstacles() -> None:
    res = ergocover.run(
        "paper-dynamic",
        overrides=[
            "agents.dynamics=second-order",
            "simulation.dt=0.004",
            "simulation.duration=3",
        ],
    )
    for i in range(res.t.size):
        assert clearance(res.positions[i], res.obstacle_centers[i], res.obstacle_radii).min() >= 0
    assert np.all((res.positions >= 0) & (res.positions <= 1))
    assert res.summary["max_control_norm"] <= 100.0
