"""Tests of the agent dynamics and the controller/dynamics order check."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from ergocover.control.dynamics import DoubleIntegrator, SingleIntegrator, check_pair
from ergocover.control.first_order import FirstOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError, ErgocoverError


class _SecondOrderController:
    order: ClassVar[int] = 2


def _first_order_controller() -> FirstOrderController:
    basis = FourierBasis(Domain((1.0, 1.0)), 4)
    return FirstOrderController(basis, mu_coefficients(Uniform(), basis, 8), u_max=1.0, dt=0.01)


@pytest.mark.parametrize("n", [2, 3])
def test_single_integrator_step(n: int) -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(4, n))
    u = rng.normal(size=(4, n))
    dyn = SingleIntegrator()
    np.testing.assert_array_equal(dyn.step(x, u, 0.005), x + u * 0.005)
    np.testing.assert_allclose(
        dyn.step(np.array([[0.5, 0.25]]), np.array([[2.0, -4.0]]), 0.01), [[0.52, 0.21]]
    )
    assert dyn.order == 1 and dyn.name == "first-order"


@pytest.mark.parametrize("n", [2, 3])
def test_double_integrator_step(n: int) -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(size=(3, n))
    v = rng.normal(size=(3, n))
    u = rng.normal(size=(3, n)) * 10
    dyn = DoubleIntegrator()
    x1, v1 = dyn.step(x, v, u, 0.005)
    # explicit Euler in the authors' order: the position uses the old velocity
    np.testing.assert_array_equal(x1, x + v * 0.005)
    np.testing.assert_array_equal(v1, v + u * 0.005)
    x2, v2 = dyn.step(
        np.array([[0.5, 0.5]]), np.array([[1.0, 0.0]]), np.array([[0.0, 100.0]]), 0.01
    )
    np.testing.assert_allclose(x2, [[0.51, 0.5]])
    np.testing.assert_allclose(v2, [[1.0, 1.0]])
    assert dyn.order == 2 and dyn.name == "second-order"


def test_check_pair_accepts_matching_orders() -> None:
    check_pair(_first_order_controller(), SingleIntegrator())
    check_pair(_SecondOrderController(), DoubleIntegrator())


def test_check_pair_first_order_controller_on_second_order_dynamics() -> None:
    with pytest.raises(ConfigurationError) as info:
        check_pair(_first_order_controller(), DoubleIntegrator())
    msg = str(info.value)
    assert "first-order" in msg and "second-order" in msg
    assert "FirstOrderController" in msg and "DoubleIntegrator" in msg
    assert isinstance(info.value, ErgocoverError)


def test_check_pair_second_order_controller_on_first_order_dynamics() -> None:
    with pytest.raises(ConfigurationError) as info:
        check_pair(_SecondOrderController(), SingleIntegrator())
    msg = str(info.value)
    assert "first-order" in msg and "second-order" in msg
    assert "order 1" in msg
