"""Hard cases stay safe (issue: reliability). Each is a scenario run to completion.

Every case: zero samples inside obstacles or outside the domain, no NaN, controls within their
bounds; for both dynamics where the case makes sense.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ergocover.geometry.obstacles import clearance
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario, scenario_from_dict
from ergocover.sim.engine import simulate


def scenario(
    obstacles: list[dict[str, Any]],
    positions: list[list[float]],
    *,
    second: bool = False,
    inter_agent: bool = True,
    duration: float = 1.0,
    bands: float = 0.05,
) -> dict[str, Any]:
    agents: dict[str, Any] = {"positions": positions}
    if second:
        agents.update(dynamics="second-order", f_max=100.0)
    for o in obstacles:
        o.setdefault("band", bands)
    return {
        "basis": {"modes": 20},
        "target": {"resolution": 60},
        "agents": agents,
        "obstacles": obstacles,
        "avoidance": {"inter_agent": inter_agent},
        "simulation": {"dt": 0.005 if second else 0.001, "duration": duration},
    }


rng = np.random.default_rng(30)


def _dense() -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    while len(out) < 30:
        c = rng.uniform(0.05, 0.95, 2)
        if all(np.linalg.norm(c - o["center"]) > 0.09 for o in out):
            out.append({"center": c.tolist(), "radius": 0.03, "margin": 0.005, "band": 0.02})
    return out


DENSE = _dense()

CASES: dict[str, dict[str, Any]] = {
    # 0.125 + 0.125 = 0.25 exactly in binary: the start is exactly on the margin
    "start on the margin": dict(
        obstacles=[{"center": [0.5, 0.5], "radius": 0.125, "margin": 0.125}],
        positions=[[0.75, 0.5], [0.5, 0.25]],
    ),
    # on the axis of symmetry B_j has no x part: the agent drives straight at the obstacle
    "head-on approach": dict(
        obstacles=[{"center": [0.5, 0.5], "radius": 0.15}],
        positions=[[0.5, 0.05]],
        inter_agent=False,
    ),
    "agent in a corner": dict(
        obstacles=[{"center": [0.2, 0.2], "radius": 0.1}],
        positions=[[0.0, 0.0], [1.0, 1.0]],
    ),
    "obstacles touching the walls": dict(
        obstacles=[
            {"center": [0.1, 0.5], "radius": 0.1},
            {"center": [0.5, 0.9], "radius": 0.1},
            {"center": [1.0, 0.0], "radius": 0.2},
        ],
        positions=[[0.3, 0.3], [0.6, 0.5]],
    ),
    "overlapping bands, narrow gap": dict(
        obstacles=[
            {"center": [0.35, 0.5], "radius": 0.12},
            {"center": [0.65, 0.5], "radius": 0.12},
        ],
        positions=[[0.5, 0.1], [0.5, 0.9]],
    ),
    "between two obstacles, fields cancel": dict(
        obstacles=[
            {"center": [0.35, 0.5], "radius": 0.12},
            {"center": [0.65, 0.5], "radius": 0.12},
        ],
        positions=[[0.5, 0.5]],
        inter_agent=False,
    ),
    "dense field of 30 obstacles": dict(
        obstacles=DENSE,
        positions=[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
    ),
    "all agents at one point": dict(
        obstacles=[{"center": [0.5, 0.5], "radius": 0.1}],
        positions=[[0.2, 0.2]] * 4,
        inter_agent=False,
    ),
}


def _run(case: dict[str, Any], second: bool) -> tuple[Any, Any]:
    import copy

    spec = copy.deepcopy(case)
    if second and spec["obstacles"] is DENSE:
        spec["obstacles"] = copy.deepcopy(DENSE)
    data = scenario(spec.pop("obstacles"), spec.pop("positions"), second=second, **spec)
    s = scenario_from_dict(data)
    return s, simulate(build_problem(s))


@pytest.mark.parametrize("second", [False, True], ids=["first-order", "second-order"])
@pytest.mark.parametrize("name", list(CASES))
def test_hard_case_is_safe(name: str, second: bool) -> None:
    case = CASES[name]
    s, res = _run(case, second)
    x = res.positions
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(res.phi[1:]))
    c = clearance(x.reshape(-1, 2), res.obstacle_centers[0], res.obstacle_radii)
    assert c.min() >= 0.0, name
    assert np.all((x >= 0) & (x <= 1)), name
    bound = s.agents.f_max if second else s.agents.u_max
    assert np.linalg.norm(res.controls, axis=-1).max() <= bound, name
    assert res.summary["samples_inside_obstacles"] == 0
    assert res.summary["samples_outside_domain"] == 0
    # everyone moves away from where they started (nobody is frozen)
    moved = np.linalg.norm(x[-1] - x[0], axis=1)
    assert np.all(moved > 0), name


def test_head_on_goes_around() -> None:
    _, res = _run(CASES["head-on approach"], False)
    x = res.positions[:, 0]
    # it reaches the obstacle's band and leaves the symmetry axis there (deterministic tangent)
    near = np.linalg.norm(x - [0.5, 0.5], axis=1) < 0.15 + 0.01 + 0.05
    assert near.any()
    assert np.abs(x[near, 0] - 0.5).max() > 0.01


CUP = [[0.40, 0.55], [0.45, 0.47], [0.5, 0.45], [0.55, 0.47], [0.60, 0.55]]


def _trap(escape: bool) -> Any:
    """The canonical trap: a cup of overlapping obstacles with the target right below it."""
    data = {
        "basis": {"modes": 20},
        "target": {
            "resolution": 100,
            "density": {
                "kind": "gaussian_mixture",
                "components": [{"mean": [0.5, 0.1], "cov": [[0.002, 0], [0, 0.002]]}],
            },
        },
        "agents": {"positions": [[0.5, 0.6]], "u_max": 2.0},
        "obstacles": [{"center": c, "radius": 0.06} for c in CUP],
        "avoidance": {"inter_agent": False, "escape": escape},
        "simulation": {"dt": 0.002, "duration": 3.0},
    }
    return simulate(build_problem(scenario_from_dict(data)))


def test_escape_frees_the_canonical_trap() -> None:
    stuck = _trap(escape=False)
    freed = _trap(escape=True)
    # without the escape the agent sits in the bottom of the cup for good
    x = stuck.positions[:, 0]
    assert np.ptp(x[stuck.t > 1.0], axis=0).max() < 1e-9
    assert stuck.summary["stuck_events"] >= 4
    # with it, the agent follows the cup out and reaches the target below
    y = freed.positions[:, 0, 1]
    assert y[freed.t > 1.0].min() < 0.2
    assert freed.summary["escape_steps"] > 0
    assert freed.summary["stuck_events"] < stuck.summary["stuck_events"]
    assert freed.phi[-1] < stuck.phi[-1] / 2
    for res in (stuck, freed):
        assert res.summary["samples_inside_obstacles"] == 0
        assert res.summary["min_clearance"] >= 0.01 - 1e-12


SHAPES_OUT_OF_THE_BOX = Path(__file__).resolve().parents[1] / "data" / "shapes-outside-domain.yaml"


def test_an_agent_the_pair_filter_holds_among_shapes_stays_in_the_box() -> None:
    # A random shape world without circles (3 of 300 ended in UnsafeStateError "agent 4 is
    # outside the domain"): an agent the pair filter held against the right wall stepped away
    # from its neighbours, and that evasion was checked against the walls only when there were
    # circles. Run to completion, every sample keeps the box, the shapes and the keep-out.
    s = load_scenario(SHAPES_OUT_OF_THE_BOX)
    problem = build_problem(s)
    assert problem.shapes is not None and not len(problem.obstacles)
    res = simulate(problem)
    x = res.positions
    assert res.summary["complete"]
    assert np.all((x >= 0.0) & (x <= 1.0))
    flat = x.reshape(-1, 2)
    for item in problem.shapes.items:
        assert item.shape.distance(flat).min() >= item.margin - 1e-9
    assert np.linalg.norm(res.controls, axis=-1).max() <= s.agents.u_max
    for key in ("samples_inside_obstacles", "samples_outside_domain"):
        assert res.summary[key] == 0, key
    assert res.summary["samples_below_agent_keepout"] == 0
