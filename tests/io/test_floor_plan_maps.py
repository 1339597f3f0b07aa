"""Generated floor plans as maps: ``map: {floor_plan: {...}}`` in a scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ergocover.core.errors import ScenarioError
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.engine import simulate


def _plan(**extra: Any) -> dict[str, Any]:
    return {
        "name": "plan",
        "map": {"floor_plan": {"seed": 5, "size": [12.0, 9.0], "room_min": 3.0}, **extra},
        "basis": {"kind": "free-space", "modes": 60, "cell": 0.15},
        "agents": {"dynamics": "first-order", "count": 4, "u_max": 1.0},
        "avoidance": {"agent_radius": 0.1, "agent_margin": 0.05, "agent_band": 0.25},
        "sensor": {"radius": 0.5},
        "simulation": {"dt": 0.02, "duration": 2.0, "seed": 1},
    }


def test_a_generated_plan_starts_its_agents_in_free_space_and_keeps_them_there() -> None:
    problem = build_problem(scenario_from_dict(_plan()))
    assert problem.shapes is not None
    d, _ = problem.shapes.distance_normal(problem.initial_positions)
    assert (d - problem.shapes.margins[None]).min() > 0
    res = simulate(problem)
    assert res.summary.samples_inside_obstacles == 0
    pos = res.positions.reshape(-1, 2) - np.asarray(res.origin)[:2]
    d, _ = problem.shapes.distance_normal(pos)
    assert (d - problem.shapes.margins[None]).min() >= -1e-9
    assert problem.domain.upper.tolist() == [12.0, 9.0]


def test_the_same_scenario_gives_the_same_plan() -> None:
    a = build_problem(scenario_from_dict(_plan()))
    b = build_problem(scenario_from_dict(_plan()))
    assert np.array_equal(a.initial_positions, b.initial_positions)
    assert np.array_equal(a.basis.eigenvalues, b.basis.eigenvalues)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"path": "office.yaml"}, "exactly one of path"),
        ({"resolution": 0.05}, "a floor plan has its own"),
    ],
)
def test_a_map_is_a_file_or_a_plan(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(_plan(**change))


def test_an_impossible_plan_says_why() -> None:
    data = _plan()
    data["map"]["floor_plan"]["door"] = [1.0, 3.9]
    with pytest.raises(ScenarioError, match=r"map\.floor_plan: .*room_min"):
        build_problem(scenario_from_dict(data))


def test_a_plan_written_as_a_ros_map_reads_back_the_same(tmp_path: Path) -> None:
    from ergocover.geometry.floor_plans import floor_plan
    from ergocover.io.map_files import load_map, write_map
    from ergocover.io.world import scenario_map

    plan = floor_plan(9, 12.0, 9.0)
    path = write_map(tmp_path / "plan.yaml", plan.occupied, plan.resolution)
    grid = load_map(path)
    assert grid.resolution == plan.resolution
    assert np.array_equal(grid.cells == 1, plan.occupied)
    inline = scenario_from_dict(_plan(floor_plan={"seed": 9, "size": [12.0, 9.0]}))
    assert inline.map is not None
    assert np.array_equal(scenario_map(inline.map).cells, grid.cells)
