"""The controllers take their arguments in the forms people pass them, or say what to pass.

A list of obstacles is packed, a density given as ``mu`` is projected onto the basis, and
anything else (obstacles where the target goes, a state without its keys) is one
:class:`~ergocover.core.errors.ArgumentError` naming the argument, never an ``AttributeError``
or ``KeyError`` from deep inside. Each message is a row of docs/errors.md
(``ERGOCOVER_WRITE_DOCS=1 pytest tests/control/test_arguments.py`` rewrites the table).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ergocover as ec
from ergocover.control.first_order import FirstOrderController
from ergocover.control.second_order import SecondOrderController
from ergocover.core.errors import ArgumentError, ConfigurationError, ErgocoverError

DOCS = Path(__file__).resolve().parents[2] / "docs" / "errors.md"
TABLE_HEAD = "| case | message (`ArgumentError`, also a `TypeError` and a `ValueError`) |\n"
BASIS = ec.FourierBasis(ec.Domain((1.0, 1.0)), modes=8)
DISK = ec.CircularObstacle((0.5, 0.5), 0.1)
OBSTACLES = ec.ObstacleSet.from_obstacles([DISK], ndim=2)
MU = ec.masked_mu(ec.Uniform(), BASIS, OBSTACLES, resolution=200)
X = np.array([[0.2, 0.2], [0.8, 0.3]])
NOT_A_STATE: Any = {"x": 1}
UNIFORM: Any = ec.Uniform()  # accepted where the annotations say coefficients


def first(mu: Any = MU, obstacles: Any = OBSTACLES) -> FirstOrderController:
    return FirstOrderController(BASIS, mu, u_max=1.0, dt=0.01, obstacles=obstacles)


def second(mu: Any = MU, obstacles: Any = OBSTACLES) -> SecondOrderController:
    return SecondOrderController(BASIS, mu, 10.0, 2.5, 30.0, 0.01, obstacles=obstacles)


def step(ctrl: Any) -> Any:
    if ctrl.order == 2:
        return ctrl.step(positions=X, velocities=np.zeros_like(X))
    return ctrl.step(positions=X)


@pytest.mark.parametrize("make", [first, second], ids=["first order", "second order"])
def test_a_list_of_obstacles_is_an_obstacle_set(make: Callable[..., Any]) -> None:
    # found by an API trial: obstacles=[CircularObstacle(...)] gave AttributeError: 'list'
    # object has no attribute 'margins'
    given = make(obstacles=[DISK])
    reference = make()
    assert isinstance(given.obstacles, ec.ObstacleSet) and len(given.obstacles) == 1
    np.testing.assert_array_equal(given.obstacles.centers, OBSTACLES.centers)
    np.testing.assert_array_equal(step(given), step(reference))
    assert len(make(obstacles=DISK).obstacles) == 1  # one obstacle alone
    assert len(make(obstacles=[]).obstacles) == 0


@pytest.mark.parametrize("make", [first, second], ids=["first order", "second order"])
def test_a_density_as_mu_is_projected_with_the_obstacles_masked(make: Callable[..., Any]) -> None:
    # found by an API trial: ec.Uniform() as mu gave TypeError: float() argument must be ...
    ctrl = make(mu=ec.Uniform())
    np.testing.assert_allclose(ctrl.metric.mu, MU, atol=1e-12)
    np.testing.assert_array_equal(step(ctrl), step(make()))


CASES: list[tuple[str, Callable[[], object]]] = [
    ("obstacles (an ObstacleSet) where mu goes", lambda: first(mu=OBSTACLES)),
    ("a list of obstacles where mu goes", lambda: second(mu=[DISK])),
    ("mu that is not numbers", lambda: first(mu="uniform")),
    ("obstacles that are not obstacles", lambda: first(obstacles=[(0.5, 0.5, 0.1)])),
    (
        "an obstacle of another dimension",
        lambda: first(obstacles=[ec.CircularObstacle((0.5, 0.5, 0.5), 0.1)]),
    ),
    ("load_state with a dictionary of other keys", lambda: first().load_state(NOT_A_STATE)),
    ("load_state(None)", lambda: second().load_state(None)),  # type: ignore[arg-type]
    (
        "load_state with the state of another basis",
        lambda: first().load_state(
            FirstOrderController(
                ec.FourierBasis(ec.Domain((1.0, 1.0)), modes=4), UNIFORM, 1.0, 0.01
            ).state()
        ),
    ),
]


def message(make: Callable[[], object]) -> str:
    with pytest.raises(ArgumentError) as info:
        make()
    return str(info.value)


@pytest.mark.parametrize(("case", "make"), CASES, ids=[c for c, _ in CASES])
def test_wrong_arguments_are_one_clear_error(case: str, make: Callable[[], object]) -> None:
    # before: TypeError from numpy's float(), AttributeError 'list' object has no attribute,
    # KeyError 'trajectory_sum', AttributeError 'NoneType' object has no attribute 'items'
    for kind in (ErgocoverError, ConfigurationError, TypeError, ValueError):
        with pytest.raises(kind):
            make()
    text = message(make)
    assert "\n" not in text and len(text) < 400, text
    assert text.startswith(("FirstOrderController: ", "SecondOrderController: ", "load_state: "))


def test_the_state_messages_name_the_keys() -> None:
    assert "has no 'metric.trajectory_sum', 'metric.agent_time', 'metric.time' (it has 'x')" in (
        message(lambda: first().load_state(NOT_A_STATE))
    )
    assert "state must be a dictionary, got NoneType" in message(
        lambda: first().load_state(None)  # type: ignore[arg-type]
    )
    ctrl = first()
    step(ctrl)
    again = first()
    again.load_state(ctrl.state())  # the real state still loads
    assert again.phi == ctrl.phi


def docs_table() -> str:
    rows = [TABLE_HEAD, "|---|---|\n"]
    rows += [f"| {case} | `{message(make).replace('|', '/')}` |\n" for case, make in CASES]
    return "".join(rows)


def test_docs_list_every_argument_message() -> None:
    table = docs_table()
    text = DOCS.read_text()
    start = text.index(TABLE_HEAD)
    end = text.find("\n\n", start)
    end = len(text) if end < 0 else end + 1
    if os.environ.get("ERGOCOVER_WRITE_DOCS"):
        DOCS.write_text(text[:start] + table + text[end:])
        return
    assert text[start:end].rstrip("\n") + "\n" == table, (
        "docs/errors.md is out of date: "
        "ERGOCOVER_WRITE_DOCS=1 pytest tests/control/test_arguments.py"
    )
