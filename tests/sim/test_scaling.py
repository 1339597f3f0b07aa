"""Memory linear in the number of agents: neighbour searches and the engine's bookkeeping."""

from __future__ import annotations

import functools
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from ergocover.control.avoidance import agent_pairs
from ergocover.control.safety.team import _candidate_pairs
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario_dict, scenario_from_dict
from ergocover.sim.engine import Simulation, closest_pair


def _peak(fn: Callable[[], Any]) -> int:
    """Peak bytes traced by tracemalloc while ``fn`` runs (numpy reports its buffers)."""
    fn()  # warm caches (imports, lru caches) outside the measurement
    tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _points(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` uniform points at a constant density of 1000 per unit area."""
    side = float(np.sqrt(n / 1000.0))
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, side, size=(n, 2)), np.array([side, side])


@pytest.mark.parametrize("search", ["agent_pairs", "team_candidates", "closest_pair"])
def test_neighbour_search_memory_is_linear(search: str) -> None:
    def call(x: np.ndarray, upper: np.ndarray) -> Any:
        n = x.shape[0]
        if search == "agent_pairs":  # the band of inter-agent avoidance (0.01 + 0.01 + 0.05)
            return agent_pairs(x, 0.07, upper)
        if search == "team_candidates":  # the team filter: steps of 0.005, keep-out 0.02
            return _candidate_pairs(x, np.full(n, 0.005), 0.02, upper, n)
        return closest_pair(x, n, 0.02, upper)

    peaks = []
    for n in (2000, 8000):
        x, upper = _points(n)
        peaks.append(_peak(functools.partial(call, x, upper)))
    # 4x the agents at the same density: ~4x the memory (all pairs would be 16x)
    assert 2.5 < peaks[1] / peaks[0] < 6.0, peaks


def test_closest_pair_is_exact() -> None:
    rng = np.random.default_rng(3)
    upper = np.array([1.0, 2.0])
    for n_team, n_parked, keep in ((300, 0, 0.02), (200, 40, 0.05), (60, 5, 0.0)):
        x = rng.uniform(0.0, 1.0, size=(n_team + n_parked, 2)) * upper
        d = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1))
        d[np.arange(len(x)), np.arange(len(x))] = np.inf
        d[n_team:, n_team:] = np.inf  # two parked agents are not a pair
        dmin, below = closest_pair(x, n_team, keep, upper)
        assert dmin == pytest.approx(d.min(), rel=1e-15)
        assert below == int((d.min(axis=1) < keep).sum())
    # two agents far apart: the search radius grows until it finds them
    far = np.array([[0.01, 0.01], [0.99, 1.99]])
    dmin, below = closest_pair(far, 2, 0.02, upper)
    assert dmin == pytest.approx(np.hypot(0.98, 1.98)) and below == 0


def _big_team(n: int) -> Any:
    side = float(np.sqrt(n / 1000.0))
    data, _, _ = load_scenario_dict("paper-fig3")
    data["domain"] = {"lengths": [side, side]}
    data["agents"].update({"positions": None, "count": n})
    data["basis"]["modes"] = 6
    data["target"]["resolution"] = 20
    data["obstacles"] = [
        {"center": [0.5 * side, 0.5 * side], "radius": 0.1 * side},
        {"center": [0.2 * side, 0.3 * side], "radius": 0.05 * side},
    ]
    data["simulation"].update({"duration": 0.03, "engine": "numpy", "record_every": 1})
    return build_problem(scenario_from_dict(data))


def test_engine_bookkeeping_memory_is_linear() -> None:
    """A 30-step run (clearance and pair checks, records) of 1500 vs 6000 agents."""
    peaks = []
    for n in (1500, 6000):
        problem = _big_team(n)

        def run(p: Any = problem) -> bool:
            return Simulation(p).run()

        peaks.append(_peak(run))
    assert 2.5 < peaks[1] / peaks[0] < 6.0, peaks
