"""Agent dynamics, separate from the controllers that drive them.

A dynamics model advances a state by one explicit Euler step of length ``dt``. Its ``order`` must
match the controller's: a first-order controller returns velocities, a second-order one returns
accelerations. :func:`check_pair` turns a mismatch into a clear error; :func:`step_length` is
the longest step of a first-order agent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from ergocover.core.errors import ConfigurationError

FloatArray = NDArray[np.float64]


def step_length(u_max: float, dt: float) -> float:
    """The longest step ``u_max dt`` of a first-order agent, the one place for the product.

    :attr:`~ergocover.control.first_order.FirstOrderController.step_length` and
    :attr:`~ergocover.control.peers._base.PeerController.step_length` read it.

    Parameters
    ----------
    u_max
        The speed bound.
    dt
        The control period.

    Returns
    -------
    float
        ``u_max * dt``.
    """
    return float(u_max * dt)


class Dynamics(Protocol):
    """What the engine needs of a dynamics model.

    Attributes
    ----------
    order
        1: the control is the velocity; 2: the control is the acceleration.
    name
        ``"first-order"`` or ``"second-order"``, as in scenario files.
    has_velocity
        Whether the velocity is a state of its own (recorded), rather than the control.
    """

    order: ClassVar[int]
    name: ClassVar[str]
    has_velocity: ClassVar[bool]

    def advance(
        self, positions: FloatArray, velocities: FloatArray, controls: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """One explicit Euler step of the full state ``(x, v)``.

        Parameters
        ----------
        positions
            Positions ``x``, shape ``(N, n)``.
        velocities
            Velocities ``v``, shape ``(N, n)`` (ignored by first-order dynamics).
        controls
            The controller's output ``u``, shape ``(N, n)``.
        dt
            Step length.

        Returns
        -------
        positions, velocities : FloatArray
            The state after the step.
        """
        ...


class HasOrder(Protocol):
    """Anything with a dynamical order (controllers)."""

    order: ClassVar[int]


@dataclass(frozen=True)
class SingleIntegrator:
    """First-order agents ``x' = u`` (eq. 7)."""

    order: ClassVar[int] = 1
    name: ClassVar[str] = "first-order"
    has_velocity: ClassVar[bool] = False

    def step(self, positions: FloatArray, controls: FloatArray, dt: float) -> FloatArray:
        """Explicit Euler: ``x + u dt``.

        Parameters
        ----------
        positions
            Positions ``x``, shape ``(N, n)``.
        controls
            Velocities ``u``, shape ``(N, n)``.
        dt
            Step length.

        Returns
        -------
        FloatArray
            The new positions.
        """
        return positions + controls * dt

    def advance(
        self, positions: FloatArray, velocities: FloatArray, controls: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`step` on the full state; the velocity (the control) is not a state.

        Parameters
        ----------
        positions
            Positions ``x``, shape ``(N, n)``.
        velocities
            Returned unchanged.
        controls
            Velocities ``u``, shape ``(N, n)``.
        dt
            Step length.

        Returns
        -------
        positions, velocities : FloatArray
            ``x + u dt`` and ``velocities``.
        """
        return self.step(positions, controls, dt), velocities


@dataclass(frozen=True)
class DoubleIntegrator:
    """Second-order agents ``x'' = u`` (eq. 19-20)."""

    order: ClassVar[int] = 2
    name: ClassVar[str] = "second-order"
    has_velocity: ClassVar[bool] = True

    def step(
        self, positions: FloatArray, velocities: FloatArray, controls: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """Explicit Euler in the authors' order: ``x + v dt``, then ``v + u dt``.

        Parameters
        ----------
        positions
            Positions ``x``, shape ``(N, n)``.
        velocities
            Velocities ``v``, shape ``(N, n)``.
        controls
            Accelerations ``u``, shape ``(N, n)``.
        dt
            Step length.

        Returns
        -------
        positions, velocities : FloatArray
            ``x + v dt`` and ``v + u dt``.
        """
        return positions + velocities * dt, velocities + controls * dt

    # the state is (x, v): advancing it is exactly one step
    advance = step


def check_pair(controller: HasOrder, dynamics: HasOrder) -> None:
    """Check that a controller can drive a dynamics model.

    Parameters
    ----------
    controller
        The controller (anything with an ``order``).
    dynamics
        The dynamics model.

    Raises
    ------
    ConfigurationError
        Unless the two have the same order, naming both and the order to use.
    """
    if controller.order != dynamics.order:
        kinds = {1: "first-order (velocity)", 2: "second-order (acceleration)"}
        raise ConfigurationError(
            f"a {kinds.get(controller.order, controller.order)} controller "
            f"({type(controller).__name__}) cannot drive "
            f"{kinds.get(dynamics.order, dynamics.order)} "
            f"dynamics ({type(dynamics).__name__}); use a controller of order {dynamics.order}"
        )
