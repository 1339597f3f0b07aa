"""Second-order agents: eq. 21, the tracking law, safety, bounds and paper-fig7 (figures 7-8)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import ergocover
from ergocover.control.dynamics import DoubleIntegrator, SingleIntegrator, check_pair
from ergocover.control.first_order import FirstOrderController
from ergocover.control.second_order import SecondOrderController, ergodic_force
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError, ScenarioError
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet, clearance
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario, scenario_from_dict
from ergocover.sim.engine import loglog_slope, phi_at, simulate

EXAMPLES = 150 if os.environ.get("ERGOCOVER_SLOW") else 15


def test_eq21_is_the_descent_direction() -> None:
    """Eq. 21 minimises the u-dependent part (c v + B) . u of the second-order cost rate."""
    rng = np.random.default_rng(0)
    b = rng.normal(size=(500, 2))
    v = rng.normal(size=(500, 2))
    f_max, c = 100.0, 2.5
    u = ergodic_force(b, v, f_max, c)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), f_max)
    w = c * v + b
    best = np.einsum("ni,ni->n", w, u)
    np.testing.assert_allclose(best, -f_max * np.linalg.norm(w, axis=1))
    for _ in range(20):
        other = rng.normal(size=(500, 2))
        other *= (f_max * rng.uniform(0, 1, 500) / np.linalg.norm(other, axis=1))[:, None]
        assert np.all(best <= np.einsum("ni,ni->n", w, other) + 1e-9)
    # numerically: the cost J(v) = B.v + c/2 |v|^2 decreases along v + u dt, faster than
    # along any other admissible control
    dt = 1e-6

    def cost(vel: np.ndarray) -> np.ndarray:
        return np.einsum("ni,ni->n", b, vel) + 0.5 * c * np.einsum("ni,ni->n", vel, vel)

    drop = cost(v + u * dt) - cost(v)
    assert np.all(drop < 0)
    other = rng.normal(size=(500, 2))
    other *= (f_max / np.linalg.norm(other, axis=1))[:, None]
    assert np.all(drop <= cost(v + other * dt) - cost(v) + 1e-12)
    # zero denominator is deterministic, no NaN
    z = ergodic_force(np.zeros((1, 2)), np.zeros((1, 2)), f_max, c)
    assert np.array_equal(z, np.zeros((1, 2)))


def test_mismatched_pair_is_a_clear_error() -> None:
    dom = Domain((1.0, 1.0))
    basis = FourierBasis(dom, 6)
    mu = mu_coefficients(Uniform(), basis, 12)
    second = SecondOrderController(basis, mu, 100.0, 2.5, 30.0, 0.005)
    first = FirstOrderController(basis, mu, 5.0, 0.001)
    with pytest.raises(ConfigurationError, match=r"second-order .* cannot drive first-order"):
        check_pair(second, SingleIntegrator())
    with pytest.raises(ConfigurationError, match=r"first-order .* cannot drive second-order"):
        check_pair(first, DoubleIntegrator())
    check_pair(second, DoubleIntegrator())


def test_p_is_frozen_inside_the_band_and_released_outside() -> None:
    dom = Domain((1.0, 1.0))
    basis = FourierBasis(dom, 8)
    mu = mu_coefficients(Uniform(), basis, 16)
    obs = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.1)], 2)
    ctrl = SecondOrderController(basis, mu, 100.0, 2.5, 30.0, 0.005, obs)
    x = np.array([[0.5, 0.64], [0.1, 0.1]])  # first inside the band, second far
    v = np.zeros_like(x)
    ctrl.step(positions=x, velocities=v)
    assert ctrl._p is not None and ctrl._tracked is not None
    p0 = ctrl._p.copy()
    ctrl.metric.trajectory_sum += np.random.default_rng(1).normal(size=basis.shape)
    ctrl.step(positions=x, velocities=v)
    assert ctrl._p is not None and ctrl._tracked is not None
    np.testing.assert_array_equal(ctrl._p[0], p0[0])
    assert ctrl._tracked.tolist() == [0, -1]
    ctrl.step(positions=np.array([[0.5, 0.9], [0.1, 0.1]]), velocities=v)
    assert ctrl._tracked is not None
    assert ctrl._tracked.tolist() == [-1, -1]


@pytest.fixture(scope="module")
def fig7() -> ergocover.Result:
    return ergocover.run("paper-fig7")


def test_paper_fig7(fig7: ergocover.Result) -> None:
    res = fig7
    assert res.positions.shape == (6001, 4, 2)
    assert res.velocities is not None and res.velocities.shape == (6001, 4, 2)
    c = clearance(res.positions.reshape(-1, 2), res.obstacle_centers[0], res.obstacle_radii)
    assert c.min() >= 0.0
    assert np.all((res.positions >= 0) & (res.positions <= 1))
    assert np.linalg.norm(res.controls, axis=-1).max() <= 100.0 + 1e-9
    s = res.summary
    assert s["samples_inside_obstacles"] == 0 and s["samples_outside_domain"] == 0
    assert s["max_control_norm"] <= 100.0 + 1e-9
    assert s["max_speed"] <= s["speed_cap"] + 1e-9
    p1 = phi_at(res.t, res.phi, 1.0)
    assert res.phi[-1] < p1 / 5
    assert loglog_slope(res.t, res.phi, 1.0, 30.0) < 0
    # velocities integrate to positions (Euler, authors' order) and controls to velocities
    np.testing.assert_allclose(
        np.diff(res.positions, axis=0), res.velocities[:-1] * 0.005, atol=1e-14
    )
    np.testing.assert_allclose(np.diff(res.velocities, axis=0), res.controls * 0.005, atol=1e-12)


def test_validator_rejects_unsafe_second_order() -> None:
    base = load_scenario("paper-fig7").model_dump()
    base["agents"]["v_max"] = 5.0
    with pytest.raises(ScenarioError, match=r"braking distance .* exceeds margin \+ band"):
        scenario_from_dict(base)
    base["agents"]["v_max"] = None
    base["obstacles"][0]["margin"] = 0.0
    with pytest.raises(ScenarioError, match="need margin > 0"):
        scenario_from_dict(base)


def test_initial_velocity_that_cannot_brake_is_rejected() -> None:
    data = load_scenario("paper-fig7").model_dump()
    data["agents"]["positions"] = [[0.5, 0.35]]
    data["agents"]["velocities"] = [[0.0, 3.0]]  # straight at the big obstacle, 0.04 away
    with pytest.raises(ScenarioError, match="cannot brake"):
        build_problem(scenario_from_dict(data))


@st.composite
def second_order_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    lengths = [draw(st.floats(0.6, 1.5)) for _ in range(2)]
    obstacles: list[dict[str, Any]] = []
    for _ in range(draw(st.integers(1, 6))):
        r = draw(st.floats(0.03, 0.15))
        c = [draw(st.floats(0.0, L)) for L in lengths]
        if all(np.linalg.norm(np.subtract(c, o["center"])) > r + o["radius"] for o in obstacles):
            obstacles.append(
                {
                    "center": c,
                    "radius": r,
                    "margin": draw(st.sampled_from([0.005, 0.01, 0.02])),
                    "band": draw(st.floats(0.02, 0.1)),
                }
            )
    return {
        "domain": {"lengths": lengths},
        "basis": {"modes": 8},
        "target": {"resolution": 16},
        "agents": {
            "dynamics": "second-order",
            "count": draw(st.integers(1, 6)),
            "f_max": draw(st.floats(20.0, 200.0)),
            "damping": draw(st.floats(0.5, 5.0)),
            "gain": draw(st.floats(5.0, 60.0)),
        },
        "obstacles": obstacles,
        "simulation": {
            "dt": draw(st.floats(0.001, 0.01)),
            "duration": 1.0,
            "seed": draw(st.integers(0, 2**16)),
        },
    }


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(second_order_scenarios())
def test_random_second_order_scenarios_are_safe(data: dict[str, Any]) -> None:
    try:
        problem = build_problem(scenario_from_dict(data))
    except ScenarioError:
        assume(False)
        raise
    res = simulate(problem)
    x = res.positions
    c = clearance(x.reshape(-1, 2), res.obstacle_centers[0], res.obstacle_radii)
    assert c.min() >= 0.0
    assert np.all(x >= 0) and np.all(x <= np.asarray(data["domain"]["lengths"]))
    assert np.linalg.norm(res.controls, axis=-1).max() <= data["agents"]["f_max"] * (1 + 1e-12)
    assert res.summary["max_speed"] <= res.summary["speed_cap"] * (1 + 1e-12)
    assert np.all(np.isfinite(res.phi[1:]))
