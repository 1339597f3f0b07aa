"""Agents that fail or join mid-run: the metric stays consistent with its definition."""

from __future__ import annotations

import numpy as np
import pytest

import ergocover
from ergocover.api import prepare
from ergocover.core.metric import phi_from_trajectory
from ergocover.sim.engine import Simulation, phi_at
from ergocover.sim.problem import Problem


@pytest.fixture(scope="module")
def failure() -> tuple[ergocover.Result, Problem]:
    problem = prepare("agent-failure")
    sim = Simulation(problem)
    sim.run()
    return sim.result(), problem


def test_active_mask_and_positions(failure: tuple[ergocover.Result, Problem]) -> None:
    res, _ = failure
    act = res.agent_active
    assert act is not None and act.shape == (6001, 5)
    assert act[:2000].sum(axis=1).tolist() == [4] * 2000
    assert act[2000:4000].sum(axis=1).tolist() == [2] * 2000
    assert act[4000:].sum(axis=1).tolist() == [3] * 2001
    assert not act[2000:, 0].any() and not act[2000:, 1].any()
    assert act[4000:, 4].all() and not act[:4000, 4].any()
    # failed agents stop where they failed; the new agent does not exist before it joins
    assert np.all(res.positions[2000:, 0] == res.positions[2000, 0])
    assert np.all(np.isnan(res.positions[:4000, 4]))
    assert np.all(np.isfinite(res.positions[4000:, 4]))
    assert res.summary["samples_inside_obstacles"] == 0


def test_metric_matches_direct_recomputation(failure: tuple[ergocover.Result, Problem]) -> None:
    res, problem = failure
    direct = phi_from_trajectory(
        problem.basis, problem.mu, res.positions, 0.001, active=res.agent_active
    )
    np.testing.assert_allclose(res.phi[1:], direct, rtol=1e-9, atol=1e-15)


def test_phi_recovers_after_each_event(failure: tuple[ergocover.Result, Problem]) -> None:
    res, _ = failure
    for t_event, t_after in ((2.0, 4.0), (4.0, 6.0)):
        assert phi_at(res.t, res.phi, t_after) < phi_at(res.t, res.phi, t_event)
    assert res.phi[-1] < phi_at(res.t, res.phi, 0.6) / 5


def test_online_add_remove_second_order() -> None:
    problem = prepare("paper-fig7", ["simulation.duration=0.05"])
    ctrl = problem.controller
    x = problem.initial_positions
    v = np.zeros_like(x)
    ctrl.step(positions=x, velocities=v)
    ctrl.remove_agents([1])
    u = ctrl.step(positions=np.delete(x, 1, axis=0), velocities=np.delete(v, 1, axis=0))
    assert u.shape == (3, 2)
    ctrl.add_agents(2)
    u = ctrl.step(
        positions=np.vstack([np.delete(x, 1, axis=0), [[0.9, 0.9], [0.9, 0.1]]]),
        velocities=np.zeros((5, 2)),
    )
    assert u.shape == (5, 2) and np.all(np.linalg.norm(u, axis=1) <= 100.0)


def test_a_failed_agent_run_over_by_a_moving_obstacle_is_counted() -> None:
    # found by a fresh-clone trial: a failed agent cannot give way, and a moving obstacle ran
    # over one for 103 records while the summary, counting active agents only, showed a
    # clearance of 0.0100 and nothing inside
    import warnings

    from ergocover.sim.engine import simulate

    problem = prepare(
        "paper-dynamic",
        [
            "agents.positions=null",
            "agents.count=12",
            "simulation.duration=2.0",
            "simulation.engine=numpy",
            "events=[{time: 0.5, kind: fail, agent: 0}, {time: 0.5, kind: fail, agent: 3},"
            " {time: 1.0, kind: join}, {time: 1.2, kind: join}]",
        ],
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pair conflicts among moving obstacles (counted)
        result = simulate(problem)
    s = result.summary
    assert s.samples_inside_obstacles > 0
    assert s.min_clearance is not None and s.min_clearance < 0
    # the records show it where it happened: the failed agent 0 is inside an obstacle there
    rec = result.arrays()
    bad = np.flatnonzero(rec["clearance"] < 0)
    assert bad.size > 0
    t = bad[0]
    pos, centers = rec["positions"][t], rec["obstacle_centers"][t]
    gap = np.sqrt(((pos[:, None] - centers[None]) ** 2).sum(-1)) - problem.obstacles.radii
    inside = (gap < 0).any(axis=1)
    assert inside.any()
    assert not rec["agent_active"][t][inside].any()  # only failed agents are inside


def _failing(events: str) -> Problem:
    return prepare(
        "paper-fig3",
        [
            "simulation.duration=0.1",
            "simulation.engine=numpy",
            "basis.modes=8",
            "target.resolution=16",
            f"events={events}",
        ],
    )


def test_a_team_that_fails_entirely_is_warned_about() -> None:
    # found by a trial: every agent failed at t = 0.05 and phi(t) stayed frozen without a word
    import warnings

    from ergocover.sim.engine import simulate

    fails = ", ".join(f"{{time: 0.05, kind: fail, agent: {i}}}" for i in range(4))
    with pytest.warns(
        ergocover.NoAgentsLeftWarning, match=r"every agent has failed by t = 0.05"
    ) as w:
        result = simulate(_failing(f"[{fails}]"))
    assert w[0].filename == __file__  # the caller's line, not the engine's
    phi = result.phi
    assert np.all(phi[result.t > 0.05 + 1e-9] == phi[-1])  # what the warning is about
    # a join after the failures, or one agent left: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", ergocover.NoAgentsLeftWarning)
        simulate(_failing(f"[{fails}, {{time: 0.08, kind: join}}]"))
        simulate(_failing(f"[{fails.rsplit(', {', 1)[0]}]"))
