"""The lawnmower plans around walls: its routes keep the shapes' margins, through doors."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ergocover.control.peers.lawnmower import LawnmowerController, Walls
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.coverage import with_coverage
from ergocover.sim.engine import simulate


def _two_rooms(path: Path) -> Path:
    """1 m x 1 m, 2.5 cm cells: a wall at x = 0.5 from the south, a door in its top 0.2 m."""
    cells = np.zeros((40, 40), dtype=np.int8)
    cells[19:21, :32] = 100
    np.save(path, cells)
    return path


def _scenario(tmp_path: Path, duration: float) -> dict[str, Any]:
    return {
        "name": "lawnmower-two-rooms",
        "basis": {"modes": 8},
        "target": {"resolution": 24},
        "agents": {"dynamics": "first-order", "positions": [[0.2, 0.2], [0.8, 0.2]], "u_max": 1},
        "sensor": {"radius": 0.08},
        "map": {"path": str(_two_rooms(tmp_path / "rooms.npy")), "resolution": 0.025},
        "method": "lawnmower",
        "simulation": {"dt": 0.004, "duration": duration, "seed": 0},
    }


def _segments_clear(routes: list[np.ndarray], walls: Walls) -> bool:
    for r in routes:
        for p, q in itertools.pairwise(r):
            t = np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(q - p) / 0.002) + 1))
            if not walls.clear(p + t[:, None] * (q - p), 0.0).all():
                return False
    return True


def test_routes_go_around_walls_and_through_the_door(tmp_path: Path) -> None:
    problem = build_problem(scenario_from_dict(_scenario(tmp_path, 0.04)))
    ctrl = problem.controller
    assert isinstance(ctrl, LawnmowerController) and problem.shapes is not None
    simulate(problem)
    routes = ctrl.routes()
    assert len(routes) == 2 and all(len(r) > 2 for r in routes)
    walls = Walls(problem.shapes)
    # every segment keeps the wall's margin (before, lanes ran through the wall)
    assert _segments_clear(routes, walls)
    # the route of an agent that crosses between the rooms passes the door (y > 0.8)
    for r in routes:
        side = np.sign(r[:, 0] - 0.5)
        for k in np.flatnonzero(side[:-1] * side[1:] < 0):
            assert min(r[k, 1], r[k + 1, 1]) > 0.8 - 1e-9


@pytest.mark.long
def test_a_lawnmower_among_walls_keeps_moving_and_covers(tmp_path: Path) -> None:
    # before: agents pressed against the walls its lanes ran through (map-office: coverage 0.07
    # after 20 s, 46 stuck events); a route that keeps the margins needs no escape
    problem = build_problem(scenario_from_dict(_scenario(tmp_path, 2.0)))
    res = with_coverage(simulate(problem), 0.08, problem.shapes)
    s = res.summary
    assert s.samples_inside_obstacles == 0
    assert s.stuck_events == 0
    assert s["coverage_final"] > 0.3
