"""ergocover: multi-agent ergodic coverage with guaranteed obstacle avoidance.

Implements Salman, Ayvali & Choset, "Multi-Agent Ergodic Coverage with Obstacle Avoidance"
(ICAPS 2017): the spectral ergodic metric and feedback laws of Mathew & Mezić (2011), blended
with Panagou's navigation vector fields around obstacles.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]

from ergocover.api import prepare, run
from ergocover.results import Result, load_result, save_result
from ergocover.scenario import Scenario, load_scenario

__all__ += ["Result", "Scenario", "load_result", "load_scenario", "prepare", "run", "save_result"]
