"""The controller contract: conformance of every controller, and what the checker catches."""

from __future__ import annotations

import copy
import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pytest

from ergocover.control.avoidance import AvoidanceOptions
from ergocover.control.contract import (
    ContractError,
    Controller,
    Observation,
    check_controller,
)
from ergocover.control.first_order import FirstOrderController
from ergocover.control.second_order import SecondOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform
from ergocover.core.domain import Domain
from ergocover.geometry.masking import masked_mu
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario
from ergocover.sim.engine import simulate

DOMAIN = Domain((1.0, 1.0))
BASIS = FourierBasis(DOMAIN, modes=20)
OBSTACLES = ObstacleSet.from_obstacles(
    [CircularObstacle((0.5, 0.5), 0.1), CircularObstacle((0.2, 0.75), 0.08)], ndim=2
)
MU = masked_mu(Uniform(), BASIS, OBSTACLES, resolution=100)


def first_order(kernel: str = "numpy") -> FirstOrderController:
    return FirstOrderController(
        BASIS,
        MU,
        u_max=5.0,
        dt=1e-3,
        obstacles=OBSTACLES,
        avoidance=AvoidanceOptions(),
        kernel=kernel,
    )


def second_order() -> SecondOrderController:
    return SecondOrderController(
        BASIS, MU, f_max=100.0, damping=2.5, gain=30.0, dt=0.005, obstacles=OBSTACLES
    )


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(first_order, id="first-order-numpy"),
        pytest.param(lambda: first_order("numba"), id="first-order-numba", marks=pytest.mark.long),
        pytest.param(second_order, id="second-order"),
        pytest.param(
            lambda: FirstOrderController(BASIS, MU, u_max=2.0, dt=1e-3, avoidance=None),
            id="mezic2011-baseline",
        ),
    ],
)
def test_every_controller_passes_the_contract(make: Callable[[], Controller]) -> None:
    pytest.importorskip("numba")
    ctrl = make()
    before = copy.deepcopy(ctrl.state())
    check_controller(ctrl, steps=30, n_agents=4)
    # the checker works on copies: the controller itself has not moved
    after = ctrl.state()
    assert before.keys() == after.keys()
    assert all(np.array_equal(before[k], after[k]) for k in before)


@pytest.mark.long
def test_contract_is_checked_on_a_built_scenario_controller() -> None:
    problem = build_problem(load_scenario("paper-fig7", ["simulation.duration=0.05"]))
    check_controller(problem.controller, steps=10)


def test_positional_array_is_refused_with_a_clear_message() -> None:
    ctrl = first_order()
    x = np.array([[0.1, 0.1], [0.9, 0.2]])
    with pytest.raises(TypeError, match=r"step\(positions=x"):
        ctrl.step(x)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="unknown observation field"):
        ctrl.step(position=x)
    with pytest.raises(TypeError, match="needs positions"):
        ctrl.step(velocities=x)
    with pytest.raises(TypeError, match="needs velocities"):
        second_order().step(positions=x)


def test_observation_and_keywords_give_the_same_controls() -> None:
    x = np.array([[0.1, 0.1], [0.9, 0.2], [0.35, 0.5]])
    a, b = first_order(), first_order()
    for _ in range(5):
        ua = a.step(Observation(positions=x))
        ub = b.step(positions=x)
        assert np.array_equal(ua, ub)
        x = x + ua * 1e-3


class _Unbounded(FirstOrderController):
    """Breaks the contract: returns twice the bound."""

    def step(self, observation: Observation | None = None, /, **fields: object) -> np.ndarray:
        return 2.0 * super().step(observation, **fields)


class _Forgetful(FirstOrderController):
    """Breaks the contract: its state does not carry the metric."""

    def state(self) -> dict[str, np.ndarray]:
        return {}


def test_checker_reports_a_bound_violation() -> None:
    ctrl = _Unbounded(BASIS, MU, u_max=5.0, dt=1e-3, obstacles=OBSTACLES)
    with pytest.raises(ContractError, match=r"\|u\| = .* > bound 5"):
        check_controller(ctrl, steps=5)


def test_checker_reports_a_broken_state_round_trip() -> None:
    ctrl = _Forgetful(BASIS, MU, u_max=5.0, dt=1e-3, obstacles=OBSTACLES)
    with pytest.raises(ContractError, match="does not continue exactly"):
        check_controller(ctrl, steps=6)


def test_checker_reports_missing_methods() -> None:
    class Bare:
        order = 1

    with pytest.raises(ContractError, match="missing method step"):
        check_controller(Bare())  # type: ignore[arg-type]


class _NegativeKeepout(FirstOrderController):
    @property
    def agent_keepout(self) -> float:
        return -0.01


def test_checker_reports_a_broken_block_protocol() -> None:
    ctrl = FirstOrderController(BASIS, MU, u_max=5.0, dt=1e-3, obstacles=OBSTACLES)
    ctrl.kernel = "fortran"  # after the constructor's own check
    with pytest.raises(ContractError, match="kernel must be 'numpy' or 'numba', got 'fortran'"):
        check_controller(ctrl, steps=4)


def test_checker_reports_a_negative_keepout() -> None:
    ctrl = _NegativeKeepout(BASIS, MU, u_max=5.0, dt=1e-3, obstacles=OBSTACLES)
    with pytest.raises(ContractError, match="agent_keepout must be finite and >= 0"):
        check_controller(ctrl, steps=4)


def test_every_check_is_a_small_function_of_its_own() -> None:
    from ergocover.control import contract

    names = [fn.__name__ for _, fn in contract.CHECKS]
    assert names == [
        "check_positional_refused",
        "check_rollouts",
        "check_round_trip",
        "check_team_changes",
        "check_block_stepping",
    ]
    ctrl = FirstOrderController(BASIS, MU, u_max=5.0, dt=1e-3, obstacles=OBSTACLES)
    case = contract.CheckCase(np.array([[0.2, 0.2], [0.8, 0.3]]), np.zeros((2, 2)), 4)
    assert all(fn(ctrl, case) == [] for _, fn in contract.CHECKS)


def test_engine_drives_any_contract_controller_the_same_way() -> None:
    """One engine path for both orders: a second-order run and a first-order run both finish."""
    for name in ("paper-fig3", "paper-fig7"):
        problem = build_problem(load_scenario(name, ["simulation.duration=0.05"]))
        res = simulate(problem)
        assert res.summary["complete"] is True
        assert res.summary["max_control_norm"] <= res.summary["control_bound"] * (1 + 1e-12)


def test_math_layers_import_no_io_or_plotting_package() -> None:
    code = (
        "import sys, ergocover.control, ergocover.core, ergocover.geometry, ergocover.sim; "
        "bad = [m for m in ('pydantic', 'yaml', 'matplotlib', 'typer') if m in sys.modules]; "
        "bad += [m for m in sys.modules if m.startswith(('ergocover.io', 'ergocover.viz', "
        "'ergocover.cli'))]; print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_package_root_is_lazy() -> None:
    code = (
        "import sys, ergocover; before = 'ergocover.io.build' in sys.modules; "
        "ergocover.FirstOrderController; ergocover.run; "
        "print(before, 'ergocover.control.first_order' in sys.modules, "
        "'ergocover.io.build' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "True"]


@pytest.mark.parametrize("method", ["ergodic", "second-order", "hedac", "lawnmower", "random-walk"])
def test_a_step_with_a_row_missing_is_refused_until_the_team_changes(method: str) -> None:
    from ergocover.api import prepare
    from ergocover.io.methods import with_method

    name = "paper-fig7" if method == "second-order" else "paper-fig3"
    p = prepare(name, ["simulation.duration=0.01"])
    problem = p if method in ("ergodic", "second-order") else with_method(p, method, {}, 0.05, 0)
    ctrl = problem.controller
    x = problem.initial_positions

    def extra(y: np.ndarray) -> dict[str, np.ndarray]:
        return {} if ctrl.order == 1 else {"velocities": np.zeros_like(y)}

    ctrl.step(positions=x, **extra(x))
    with pytest.raises(ValueError, match="positions has 3 rows, but the team has 4 agents"):
        ctrl.step(positions=x[1:], **extra(x[1:]))
    ctrl.remove_agents([0])
    assert ctrl.step(positions=x[1:], **extra(x[1:])).shape == (3, 2)
    saved = ctrl.state()
    ctrl.add_agents(1)
    assert ctrl.step(positions=x, **extra(x)).shape == (4, 2)
    ctrl.load_state(saved)  # back to three agents
    with pytest.raises(ValueError, match="the team has 3 agents"):
        ctrl.step(positions=x, **extra(x))
    ctrl.reset()  # a fresh start takes any team
    assert ctrl.step(positions=x[:2], **extra(x[:2])).shape == (2, 2)


@pytest.mark.parametrize("obstacles", [None, OBSTACLES], ids=["no obstacles", "obstacles"])
def test_unproven_pairs_are_described_by_what_is_there(obstacles: ObstacleSet | None) -> None:
    # found by a trial: two close agents and no obstacles were told of "an obstacle's path" and
    # to "slow the obstacles down"
    import warnings

    from ergocover.core.errors import UnprovenStepWarning, UnsafeStateWarning

    mu = MU if obstacles is not None else masked_mu(Uniform(), BASIS, None, resolution=100)
    ctrl = FirstOrderController(
        BASIS, mu, u_max=5.0, dt=1e-3, obstacles=obstacles, avoidance=AvoidanceOptions()
    )
    x = np.array([[0.85, 0.2], [0.855, 0.2]])  # closer than the keep-out 0.02, clear of both
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.simplefilter("ignore", UnsafeStateWarning)
        warnings.simplefilter("always", UnprovenStepWarning)
        ctrl.step(positions=x)
    (w,) = [str(c.message) for c in caught if issubclass(c.category, UnprovenStepWarning)]
    assert "1 pair of agents the pair filter could not keep apart" in w
    if obstacles is None:
        assert "obstacle" not in w
        assert "already closer than their keep-out distance" in w
        assert "keep the agents at least their keep-out distance" in w
    else:
        assert "without sending an agent into an obstacle's path" in w
