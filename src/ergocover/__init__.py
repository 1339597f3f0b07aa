"""ergocover: multi-agent ergodic coverage with guaranteed obstacle avoidance.

Implements Salman, Ayvali & Choset, "Multi-Agent Ergodic Coverage with Obstacle Avoidance"
(ICAPS 2017): the spectral ergodic metric and feedback laws of Mathew & Mezić (2011), blended
with Panagou's navigation vector fields around obstacles.

The package is layered; each subpackage imports only those listed before it:

``core``
    domain, Fourier basis, ergodic metric, target densities, errors.
``geometry``
    obstacles, their motion, Panagou's vector fields, bump functions.
``control``
    the controller contract, both controllers, avoidance blending, dynamics, safety filters.
``sim``
    the simulation engine, its configuration and its results.
``io``
    scenario files, their checks, and building a simulation from one.
``viz``
    figures, animations and the HTML pages (matplotlib, imported lazily).
``api``
    :func:`~ergocover.api.run` and :func:`~ergocover.api.prepare`, the Python entry points.
``cli``
    the ``ergocover`` command (``python -m ergocover`` runs it through ``__main__``).

``_version`` holds the version string; ``_startup`` is the entry point of the command (signals
handled before ``cli`` is imported) and ``_interrupt`` the message of an early signal.

The names below are re-exported lazily (PEP 562), so ``import ergocover`` stays cheap and
``import ergocover.control`` never loads pydantic, YAML or matplotlib.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ergocover._version import __version__

# public name -> module that defines it
_EXPORTS: dict[str, str] = {
    # core
    "Domain": "ergocover.core.domain",
    "FourierBasis": "ergocover.core.basis",
    "FreeSpaceBasis": "ergocover.core.free_space",
    "ErgodicMetric": "ergocover.core.metric",
    "Uniform": "ergocover.core.densities",
    "Boxes": "ergocover.core.densities",
    "GaussianMixture": "ergocover.core.densities",
    "GridDensity": "ergocover.core.densities",
    "ObstacleMask": "ergocover.core.densities",
    "mu_coefficients": "ergocover.core.densities",
    "ErgocoverError": "ergocover.core.errors",
    "ConfigurationError": "ergocover.core.errors",
    "ArgumentError": "ergocover.core.errors",
    "DensityError": "ergocover.core.errors",
    "OutputError": "ergocover.core.errors",
    "ScenarioError": "ergocover.core.errors",
    "UnsafeStateError": "ergocover.core.errors",
    "UnsafeStateWarning": "ergocover.core.errors",
    "UnprovenStepWarning": "ergocover.core.errors",
    "NonFiniteStateError": "ergocover.core.errors",
    "NoAgentsLeftWarning": "ergocover.core.errors",
    # geometry
    "CircularObstacle": "ergocover.geometry.obstacles",
    "ObstacleSet": "ergocover.geometry.obstacles",
    "masked_mu": "ergocover.geometry.masking",
    # control
    "Controller": "ergocover.control.contract",
    "Observation": "ergocover.control.contract",
    "check_controller": "ergocover.control.contract",
    "AvoidanceOptions": "ergocover.control.avoidance",
    "FirstOrderController": "ergocover.control.first_order",
    "SecondOrderController": "ergocover.control.second_order",
    # sim
    "Result": "ergocover.sim.results",
    "Summary": "ergocover.sim.summary",
    "LargeRunWarning": "ergocover.sim.records",
    "load_result": "ergocover.sim.results",
    "save_result": "ergocover.sim.results",
    # io and the API on top
    "Scenario": "ergocover.io.schema",
    "load_scenario": "ergocover.io.loading",
    "prepare": "ergocover.api",
    "run": "ergocover.api",
}

# a literal for static tools; tests/test_exports.py keeps it, _EXPORTS and the TYPE_CHECKING
# block below naming the same public names
__all__ = [
    "ArgumentError",
    "AvoidanceOptions",
    "Boxes",
    "CircularObstacle",
    "ConfigurationError",
    "Controller",
    "DensityError",
    "Domain",
    "ErgocoverError",
    "ErgodicMetric",
    "FirstOrderController",
    "FourierBasis",
    "FreeSpaceBasis",
    "GaussianMixture",
    "GridDensity",
    "LargeRunWarning",
    "NoAgentsLeftWarning",
    "NonFiniteStateError",
    "Observation",
    "ObstacleMask",
    "ObstacleSet",
    "OutputError",
    "Result",
    "Scenario",
    "ScenarioError",
    "SecondOrderController",
    "Summary",
    "Uniform",
    "UnprovenStepWarning",
    "UnsafeStateError",
    "UnsafeStateWarning",
    "__version__",
    "check_controller",
    "load_result",
    "load_scenario",
    "masked_mu",
    "mu_coefficients",
    "prepare",
    "run",
    "save_result",
]


def __getattr__(name: str) -> Any:
    """Import a re-exported name on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ergocover' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from ergocover.api import prepare, run
    from ergocover.control.avoidance import AvoidanceOptions
    from ergocover.control.contract import Controller, Observation, check_controller
    from ergocover.control.first_order import FirstOrderController
    from ergocover.control.second_order import SecondOrderController
    from ergocover.core.basis import FourierBasis
    from ergocover.core.densities import (
        Boxes,
        GaussianMixture,
        GridDensity,
        ObstacleMask,
        Uniform,
        mu_coefficients,
    )
    from ergocover.core.domain import Domain
    from ergocover.core.errors import (
        ArgumentError,
        ConfigurationError,
        DensityError,
        ErgocoverError,
        NoAgentsLeftWarning,
        NonFiniteStateError,
        OutputError,
        ScenarioError,
        UnprovenStepWarning,
        UnsafeStateError,
        UnsafeStateWarning,
    )
    from ergocover.core.free_space import FreeSpaceBasis
    from ergocover.core.metric import ErgodicMetric
    from ergocover.geometry.masking import masked_mu
    from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
    from ergocover.io.loading import load_scenario
    from ergocover.io.schema import Scenario
    from ergocover.sim.records import LargeRunWarning
    from ergocover.sim.results import Result, load_result, save_result
    from ergocover.sim.summary import Summary
