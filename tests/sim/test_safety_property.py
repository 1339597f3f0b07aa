"""Property: every scenario the validator accepts is safe in discrete time.

Random 2-D and 3-D scenarios (1-8 agents, 1-8 non-overlapping obstacles, random bumps, random
dt up to the validator's limit). No recorded position may lie inside an obstacle or outside the
domain, and no control may exceed its bound.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ergocover.core.errors import ScenarioError
from ergocover.geometry.obstacles import clearance
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.engine import simulate

EXAMPLES = 200 if os.environ.get("ERGOCOVER_SLOW") else 25


@st.composite
def scenarios(draw: st.DrawFn, ndim: int = 2) -> dict[str, Any]:
    lengths = [draw(st.floats(0.6, 2.0)) for _ in range(ndim)]
    m = draw(st.integers(1, 8))
    obstacles: list[dict[str, Any]] = []
    for _ in range(m):
        r = draw(st.floats(0.02, 0.2))
        c = [draw(st.floats(0.0, L)) for L in lengths]
        margin = draw(st.sampled_from([0.0, 0.005, 0.01, 0.02]))
        band = draw(st.floats(0.01, 0.1))
        if all(np.linalg.norm(np.subtract(c, o["center"])) > r + o["radius"] for o in obstacles):
            obstacles.append({"center": c, "radius": r, "margin": margin, "band": band})
    u_max = draw(st.floats(0.5, 10.0))
    limit = min(o["margin"] + o["band"] for o in obstacles) / u_max
    dt = draw(st.floats(0.05, 1.0)) * min(limit, 0.5 * min(lengths) / u_max)
    return {
        "domain": {"lengths": lengths},
        "basis": {"modes": 8},
        "target": {"resolution": 16, "mask_obstacles": draw(st.booleans())},
        "agents": {"count": draw(st.integers(1, 8)), "u_max": u_max},
        "obstacles": obstacles,
        "avoidance": {
            "bump": draw(
                st.sampled_from(["linear_b", "linear", "quadratic", "cubic", "exponential"])
            ),
            "inter_agent": draw(st.booleans()),
        },
        "simulation": {"dt": dt, "duration": 300 * dt, "seed": draw(st.integers(0, 2**16))},
    }


def _check(data: dict[str, Any]) -> None:
    try:
        s = scenario_from_dict(data)
        problem = build_problem(s)
    except ScenarioError:
        assume(False)
        raise
    res = simulate(problem)
    x = res.positions
    n = s.ndim
    c = clearance(x.reshape(-1, n), res.obstacle_centers[0], res.obstacle_radii)
    assert c.min() >= 0.0, c.min()
    assert np.all(x >= 0.0) and np.all(x <= np.asarray(s.domain.lengths))
    assert np.linalg.norm(res.controls, axis=-1).max() <= s.agents.u_max
    assert res.summary["samples_inside_obstacles"] == 0
    assert res.summary["samples_outside_domain"] == 0
    assert np.all(np.isfinite(res.phi[1:])) and np.all(res.phi[1:] >= 0)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(2))
def test_random_2d_scenarios_are_safe(data: dict[str, Any]) -> None:
    _check(data)


@settings(
    max_examples=max(EXAMPLES // 3, 5), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(scenarios(3))
def test_random_3d_scenarios_are_safe(data: dict[str, Any]) -> None:
    data["basis"]["modes"] = 5
    data["target"]["resolution"] = 8
    _check(data)
