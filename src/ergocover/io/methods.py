"""Which controller runs a problem: ``ergodic`` (ours) or one of the peer methods.

:func:`with_method` takes a built :class:`~ergocover.sim.problem.Problem` (whose controller is
the ergodic one of its scenario, first or second order) and returns the same problem driven by
another method, with the same basis and target (so ``phi`` is measured the same way), the same
obstacles (circles, shapes and maps) and the same safety layer.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from ergocover.control.contract import Controller
from ergocover.control.dynamics import SingleIntegrator
from ergocover.control.peers.hedac import HedacController
from ergocover.control.peers.lawnmower import LawnmowerController
from ergocover.control.peers.mezic2011 import Mezic2011Controller
from ergocover.control.peers.random_walk import RandomWalkController
from ergocover.core.errors import ConfigurationError
from ergocover.core.free_space import FreeSpaceBasis
from ergocover.io.schema import METHOD_NAMES
from ergocover.sim.problem import Problem

METHODS = METHOD_NAMES
_PEERS: dict[str, type] = {
    "hedac": HedacController,
    "mezic2011": Mezic2011Controller,
    "lawnmower": LawnmowerController,
    "random-walk": RandomWalkController,
}
# Options each peer accepts (the dataclass fields after the common ones).
_COMMON = {"basis", "mu", "u_max", "dt", "obstacles", "agent_keepout", "shapes"}


def method_options(method: str) -> list[str]:
    """The options a method accepts (its controller's keyword parameters).

    Parameters
    ----------
    method
        One of :data:`METHODS`.

    Returns
    -------
    list of str
        Sorted option names, without those every peer gets from the problem; empty for
        ``ergodic``.
    """
    if method == "ergodic":
        return []
    cls = _PEERS[method]
    return sorted(
        f.name
        for f in dataclasses.fields(cls)
        if f.init and f.name not in _COMMON and not f.name.startswith("_")
    )


def agent_keepout(ctrl: Controller) -> float:
    """The inter-agent keep-out distance of an ergodic controller's safety layer (0: none).

    The peers get the same pair filter as the controller they replace: on when its avoidance
    has the safety filter and inter-agent avoidance, with ``D = agent_radius + agent_margin``.

    Parameters
    ----------
    ctrl
        The controller of a built problem.

    Returns
    -------
    float
        ``D``, or 0 when the pair filter is off (or the controller has no avoidance options).
    """
    return float(ctrl.agent_keepout)


def make_controller(
    method: str,
    problem: Problem,
    options: Mapping[str, Any] | None = None,
    sensor_radius: float | None = None,
    seed: int = 0,
) -> Controller:
    """The controller of ``method`` for ``problem``.

    Parameters
    ----------
    method
        One of :data:`METHODS`.
    problem
        A built problem; ``ergodic`` returns its own controller.
    options
        Keyword options of the peer's controller (see :func:`method_options`).
    sensor_radius
        The footprint radius: the lane spacing of ``lawnmower`` and the footprint of
        ``hedac`` (``sigma = radius / 2``) unless their options say otherwise.
    seed
        Seed of ``random-walk`` (unless given in the options).

    Returns
    -------
    Controller
        A new peer controller with the problem's basis, target, bound, period, obstacles and
        shapes (polygons, ellipses, rectangles and maps, static or moving).

    Raises
    ------
    ConfigurationError
        For an unknown method or option, or a peer on a second-order problem.
    """
    opts = dict(options or {})
    if method == "ergodic":
        if opts:
            raise ConfigurationError(f"method ergodic takes no options, got {sorted(opts)}")
        return problem.controller
    if method not in _PEERS:
        raise ConfigurationError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if problem.controller.order != 1:
        raise ConfigurationError(
            f"method {method} drives first-order agents; set agents.dynamics: first-order"
        )
    allowed = method_options(method)
    bad = sorted(set(opts) - set(allowed))
    if bad:
        raise ConfigurationError(
            f"method {method}: unknown option(s) {', '.join(bad)}; "
            f"its options are {', '.join(allowed) or 'none'}"
        )
    if method == "hedac":
        if isinstance(problem.basis, FreeSpaceBasis):  # the density at the basis's own cells
            cells = problem.basis.cell_centres()
            opts.setdefault("target_grid", np.asarray(problem.density.evaluate(cells)))
        else:
            opts.setdefault("target_grid", problem.density_grid)
        if sensor_radius is not None:
            opts.setdefault("sigma", 0.5 * sensor_radius)
    elif method == "lawnmower" and sensor_radius is not None:
        opts.setdefault("sensor_radius", sensor_radius)
    elif method == "random-walk":
        opts.setdefault("seed", seed)
    ctrl = problem.controller
    try:
        peer = _PEERS[method](
            problem.basis,
            problem.mu,
            float(ctrl.bound),
            float(ctrl.dt),
            problem.obstacles,
            agent_keepout=agent_keepout(ctrl),
            shapes=problem.shapes,
            **opts,
        )
    except TypeError as err:
        raise ConfigurationError(f"method {method}: {err}") from None
    return peer


def with_method(
    problem: Problem,
    method: str,
    options: Mapping[str, Any] | None = None,
    sensor_radius: float | None = None,
    seed: int = 0,
) -> Problem:
    """``problem`` driven by ``method``.

    Parameters
    ----------
    problem
        A built problem.
    method, options, sensor_radius, seed
        As for :func:`make_controller`.

    Returns
    -------
    Problem
        ``problem`` itself for ``ergodic`` without options, else a copy with the peer's
        controller and single-integrator dynamics.

    Raises
    ------
    ConfigurationError
        As for :func:`make_controller`.
    """
    if method == "ergodic" and not options:
        return problem
    ctrl = make_controller(method, problem, options, sensor_radius, seed)
    return dataclasses.replace(problem, controller=ctrl, dynamics=SingleIntegrator())
