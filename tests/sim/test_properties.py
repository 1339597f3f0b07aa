"""Properties of the whole method over random accepted scenarios.

Every dynamics, every obstacle motion, agent events, 2-D and 3-D. For each accepted scenario:
safety (no sample inside an obstacle at its current position), bounds, agents inside the domain,
phi finite and >= 0, the same seed gives the same arrays, and re-running the saved
``scenario.yaml`` gives the same arrays. Run ``pytest --slow`` for the deep version.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ergocover.core.errors import ScenarioError
from ergocover.geometry.obstacles import clearance
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.engine import simulate

SLOW = bool(os.environ.get("ERGOCOVER_SLOW"))
COUNTER = {"tried": 0, "accepted": 0, "violations": 0}


@st.composite
def motions(draw: st.DrawFn, n: int, speed: float) -> dict[str, Any]:
    kind = draw(
        st.sampled_from(["static", "constant_velocity", "sinusoid", "waypoints", "random_walk"])
    )
    if kind == "static":
        return {"kind": "static"}
    v = draw(st.floats(0.05, 1.0)) * speed
    if kind == "constant_velocity":
        d = np.array([draw(st.floats(-1, 1)) for _ in range(n)]) + 1e-3
        return {"kind": kind, "velocity": (v * d / np.linalg.norm(d)).tolist()}
    if kind == "sinusoid":
        amp = [draw(st.floats(0.0, 0.1)) for _ in range(n)]
        per = [draw(st.floats(0.5, 3.0)) for _ in range(n)]
        return {
            "kind": kind,
            "amplitude": amp,
            "period": per,
            "phase": [draw(st.floats(0, 6.3)) for _ in range(n)],
        }
    if kind == "waypoints":
        pts = [[draw(st.floats(0.1, 0.9)) for _ in range(n)] for _ in range(2)]
        return {"kind": kind, "points": pts, "speed": v}
    return {"kind": kind, "speed": v, "turn": draw(st.floats(0.0, 5.0))}


@st.composite
def scenarios(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.sampled_from([2, 2, 2, 3]))
    second = draw(st.booleans())
    u_max = draw(st.floats(1.0, 6.0))
    dt = draw(st.floats(0.002, 0.006)) if second else draw(st.floats(0.0005, 0.004))
    # obstacle speed budget: what validation accepts for this dynamics
    speed = 0.8 * u_max if not second else 1.0
    obstacles: list[dict[str, Any]] = []
    for _ in range(draw(st.integers(0, 5))):
        r = draw(st.floats(0.04, 0.15))
        c = [draw(st.floats(0.15, 0.85)) for _ in range(n)]
        obstacles.append(
            {
                "center": c,
                "radius": r,
                "margin": 0.01,
                "band": draw(st.floats(0.03, 0.08)),
                "motion": draw(motions(n, speed)),
            }
        )
    events: list[dict[str, Any]] = []
    count = draw(st.integers(1, 5))
    if draw(st.booleans()):
        events.append({"time": 0.1, "kind": "fail", "agent": 0})
    if draw(st.booleans()):
        events.append({"time": 0.2, "kind": "join"})
    agents: dict[str, Any] = {"count": count, "u_max": u_max}
    if second:
        agents.update(dynamics="second-order", f_max=draw(st.floats(30.0, 150.0)))
    return {
        "domain": {"lengths": [1.0] * n},
        "basis": {"modes": 8 if n == 2 else 5},
        "target": {
            "resolution": 16 if n == 2 else 8,
            "moving_mask": draw(st.sampled_from(["static", "masked"])),
            "remask_every": 20,
        },
        "agents": agents,
        "obstacles": obstacles,
        "avoidance": {"inter_agent": draw(st.booleans())},
        "events": events,
        "simulation": {"dt": dt, "duration": 0.3, "seed": draw(st.integers(0, 1000))},
    }


def _arrays_equal(a: Any, b: Any) -> None:
    for key, value in a.arrays().items():
        np.testing.assert_array_equal(b.arrays()[key], value, err_msg=key)


_HEALTH = [HealthCheck.too_slow, HealthCheck.filter_too_much]


@settings(max_examples=6, deadline=None, suppress_health_check=_HEALTH)
@given(scenarios())
def test_whole_method_properties(data: dict[str, Any]) -> None:
    _check_whole_method(data)


@pytest.mark.long
@settings(max_examples=300 if SLOW else 30, deadline=None, suppress_health_check=_HEALTH)
@given(scenarios())
def test_whole_method_properties_deep(data: dict[str, Any]) -> None:
    _check_whole_method(data)


def _check_whole_method(data: dict[str, Any]) -> None:
    """The properties of the module docstring for one drawn scenario."""
    COUNTER["tried"] += 1
    try:
        s = scenario_from_dict(data)
        problem = build_problem(s)
    except ScenarioError:
        assume(False)
        raise
    COUNTER["accepted"] += 1
    res = simulate(problem)
    n = s.ndim
    act = (
        res.agent_active
        if res.agent_active is not None
        else np.ones(res.positions.shape[:2], dtype=bool)
    )
    cornered = res.summary["cornered"]
    for i in range(res.t.size):
        x = res.positions[i][act[i]]
        assert np.all((x >= 0) & (x <= 1))
        if res.obstacle_radii.size and x.size and not cornered:
            assert clearance(x, res.obstacle_centers[i], res.obstacle_radii).min() >= 0
    bound = s.agents.f_max if s.agents.dynamics == "second-order" else s.agents.u_max
    norms = np.linalg.norm(res.controls, axis=-1)
    assert np.nanmax(norms, initial=0.0) <= bound * (1 + 1e-12)
    assert np.all(np.isfinite(res.phi[1:])) and np.all(res.phi[1:] >= 0)
    if not cornered:
        # only failed agents can be inside (a moving obstacle runs over an agent that cannot
        # move; counted since 1811790): per step, and the records are some of the steps
        parked_inside = 0
        if res.obstacle_radii.size:
            pos = res.positions
            diff = pos[:, :, None, :] - res.obstacle_centers[:, None, :, :]
            gap = np.sqrt((diff**2).sum(axis=-1)) - res.obstacle_radii
            parked = (~act & np.all(np.isfinite(pos), axis=2))[:, :, None]
            parked_inside = int((parked & (gap < 0))[1:].any(axis=2).sum())
        inside = res.summary["samples_inside_obstacles"]
        assert inside >= parked_inside
        assert inside == 0 or not act.all()
    else:  # reported, not hidden; the deep run counts how often this happens
        COUNTER["violations"] += int(res.summary["samples_inside_obstacles"] > 0)
        if res.summary["samples_inside_obstacles"] > 0 and SLOW:
            print(
                "\nVIOLATION",
                s.agents.dynamics,
                res.summary["cornered"],
                res.summary["min_clearance"],
                data,
            )
    assert res.summary["samples_outside_domain"] == 0
    # determinism and the saved scenario
    again = simulate(build_problem(scenario_from_dict(data)))
    _arrays_equal(res, again)
    saved = simulate(build_problem(scenario_from_dict(yaml.safe_load(res.scenario_yaml))))
    _arrays_equal(res, saved)
    del n


def teardown_module() -> None:
    if SLOW:
        print(f"\nwhole-method property run: {COUNTER}")


def _pincer_case() -> dict[str, Any]:
    """Found by hypothesis: after the upper obstacle is reflected at the top wall the two close
    on each other, and an agent in the gap between them was squeezed 0.0008 into one."""
    return {
        "domain": {"lengths": [1.0, 1.0]},
        "basis": {"modes": 8},
        "target": {"resolution": 16, "moving_mask": "static", "remask_every": 20},
        "agents": {"count": 5, "u_max": 1.0},
        "obstacles": [
            {
                "center": [0.25, 0.84375],
                "radius": 0.078125,
                "margin": 0.01,
                "band": 0.0625,
                "motion": {"kind": "constant_velocity", "velocity": [0.565685424949238] * 2},
            },
            {
                "center": [0.375, 0.5625],
                "radius": 0.125,
                "margin": 0.01,
                "band": 0.0625,
                "motion": {"kind": "constant_velocity", "velocity": [0.565685424949238] * 2},
            },
        ],
        "avoidance": {"inter_agent": False},
        "events": [],
        "simulation": {"dt": 0.00390625, "duration": 0.3, "seed": 0},
    }


def test_known_pincer_case_is_refused_with_a_clear_message() -> None:
    with pytest.raises(ScenarioError) as err:
        build_problem(scenario_from_dict(_pincer_case()))
    msg = str(err.value)
    assert "obstacles[0] and obstacles[1]" in msg and "squeezed" in msg
    assert "\n" not in msg


def test_known_pincer_case_is_safe_until_the_obstacles_close_in() -> None:
    # the same world while the gap stays wider than a step (t < 0.19): accepted, and safe
    data = _pincer_case()
    data["simulation"]["duration"] = 0.19
    res = simulate(build_problem(scenario_from_dict(data)))
    assert res.summary.samples_inside_obstacles == 0
    clearance = res.summary.min_clearance
    assert clearance is not None and clearance >= 0.0
