"""The scenario keys ``method``, ``method_options`` and ``sensor``: which controller runs."""

from __future__ import annotations

from typing import Any

import pytest

from ergocover.control.contract import check_controller
from ergocover.control.first_order import FirstOrderController
from ergocover.control.peers.hedac import HedacController
from ergocover.control.peers.lawnmower import LawnmowerController
from ergocover.control.peers.mezic2011 import Mezic2011Controller
from ergocover.control.peers.random_walk import RandomWalkController
from ergocover.core.errors import ScenarioError
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario
from ergocover.io.methods import METHODS, method_options
from ergocover.sim.engine import simulate

SHORT = ["simulation.duration=0.05", "basis.modes=10", "target.resolution=20"]


@pytest.mark.parametrize(
    ("method", "cls"),
    [
        ("ergodic", FirstOrderController),
        ("hedac", HedacController),
        ("mezic2011", Mezic2011Controller),
        ("lawnmower", LawnmowerController),
        ("random-walk", RandomWalkController),
    ],
)
def test_the_method_key_picks_the_controller(method: str, cls: type) -> None:
    problem = build_problem(load_scenario("paper-fig3", [*SHORT, f"method={method}"]))
    assert type(problem.controller) is cls
    ctrl: Any = problem.controller  # a peer's own attributes are checked below
    assert ctrl.bound == 5.0 and ctrl.dt == 0.001
    if method != "ergodic":
        assert ctrl.agent_keepout == pytest.approx(0.02)  # the scenario's pair filter
        check_controller(ctrl)
    result = simulate(problem)
    assert result.summary["samples_inside_obstacles"] == 0
    assert result.summary.get("method", "ergodic") == method


def test_sensor_radius_and_options_reach_the_peer() -> None:
    s = load_scenario(
        "paper-fig3",
        [*SHORT, "method=lawnmower", "sensor.radius=0.03", "method_options={overlap: 0.2}"],
    )
    ctrl = build_problem(s).controller
    assert isinstance(ctrl, LawnmowerController)
    assert ctrl.sensor_radius == 0.03 and ctrl.overlap == 0.2
    hedac = build_problem(load_scenario("paper-fig3", [*SHORT, "method=hedac"])).controller
    assert isinstance(hedac, HedacController)
    assert hedac.sigma == pytest.approx(0.025)  # half the default sensor radius 0.05
    walk = build_problem(
        load_scenario("paper-fig3", [*SHORT, "method=random-walk", "simulation.seed=9"])
    ).controller
    assert isinstance(walk, RandomWalkController)
    assert walk.seed == 9


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["method=boids"], "method"),
        (["method=hedac", "method_options={gamma: 1}"], "unknown option(s) gamma"),
        (["method=hedac", "method_options={alpha: -1}"], "hedac: alpha must be finite and > 0"),
        (["method_options={beta: 1}"], "method ergodic takes no options"),
        (
            ["method=lawnmower", "agents.dynamics=second-order"],
            "drives first-order agents; set agents.dynamics: first-order",
        ),
        (["sensor.radius=0"], "sensor.radius"),
    ],
)
def test_bad_method_settings_are_one_clear_error(overrides: list[str], message: str) -> None:
    with pytest.raises(ScenarioError, match="paper-fig3") as err:
        build_problem(load_scenario("paper-fig3", [*SHORT, *overrides]))
    assert message in str(err.value)


def test_every_method_lists_its_options() -> None:
    assert METHODS[0] == "ergodic" and method_options("ergodic") == []
    assert set(method_options("hedac")) >= {"alpha", "beta", "sigma", "sink", "solve_every"}
    assert set(method_options("lawnmower")) == {"cell", "overlap", "sensor_radius"}
    assert set(method_options("random-walk")) == {"seed", "turn"}
    assert method_options("mezic2011") == []
