"""A problem holds each physical quantity once: parts that disagree are refused."""

from __future__ import annotations

import dataclasses

import pytest

from ergocover.api import prepare
from ergocover.control.avoidance import AvoidanceOptions
from ergocover.core.errors import ConfigurationError
from ergocover.sim.engine import Simulation


def test_a_controller_with_another_dt_is_refused_naming_both_values() -> None:
    p = prepare("paper-fig3", ["simulation.duration=0.01"])
    ctrl = dataclasses.replace(p.controller, dt=0.002)  # type: ignore[type-var]
    with pytest.raises(ConfigurationError) as err:
        dataclasses.replace(p, controller=ctrl)
    text = str(err.value)
    assert "0.002" in text and repr(p.config.dt) in text and "dt" in text


def test_a_controller_with_another_keepout_is_refused_naming_both_values() -> None:
    p = prepare("swarm-32", ["simulation.duration=0.01"])
    opts = AvoidanceOptions(agent_radius=0.02, agent_margin=0.01)
    ctrl = dataclasses.replace(p.controller, avoidance=opts)  # type: ignore[type-var]
    assert ctrl.agent_keepout == pytest.approx(0.03)
    with pytest.raises(ConfigurationError) as err:
        dataclasses.replace(p, controller=ctrl)
    text = str(err.value)
    assert repr(ctrl.agent_keepout) in text and repr(p.config.agent_keepout) in text


def test_a_dt_changed_after_the_problem_was_built_is_refused_by_the_engine() -> None:
    p = prepare("paper-fig3", ["simulation.duration=0.01"])
    p.controller.dt = 0.5 * p.config.dt  # type: ignore[misc]
    with pytest.raises(ConfigurationError, match="differs from the simulation's dt"):
        Simulation(p)


def test_the_engine_may_check_a_keepout_that_nothing_keeps() -> None:
    # the safety filter off: the distance is counted, not guaranteed (summary.json shows it)
    p = prepare("swarm-32", ["simulation.duration=0.01", "avoidance.safety_filter=false"])
    assert p.controller.agent_keepout == 0.0 and p.config.agent_keepout > 0.0


@pytest.mark.parametrize("name", ["paper-fig3", "paper-fig7", "swarm-32", "map-office"])
def test_every_keepout_is_the_one_sum(name: str) -> None:
    p = prepare(name, ["simulation.duration=0.1"])
    s = p.scenario.avoidance
    assert p.config.agent_keepout == s.checked_keepout
    assert p.controller.agent_keepout == s.team_keepout
    if s.enabled and s.inter_agent:
        assert s.checked_keepout == s.agent_radius + s.agent_margin


def test_a_maps_starts_are_in_the_engine_frame_and_the_readme_says_so() -> None:
    # found by a trial: the README said to subtract problem.origin from map-frame poses, and
    # prepare("map-office").initial_positions, already in the engine's frame, were shifted twice
    from pathlib import Path

    import numpy as np

    p = prepare("map-office")
    assert p.origin is not None and np.any(p.origin)
    given = np.asarray(p.scenario.agents.positions)  # the file's map frame
    assert np.allclose(p.to_engine_frame(given), p.initial_positions)
    assert np.allclose(p.to_user_frame(p.initial_positions), given)
    lower, upper = np.zeros(2), np.asarray(p.domain.upper)
    assert np.all((p.initial_positions >= lower) & (p.initial_positions <= upper))
    p.controller.step(positions=p.initial_positions)  # as they are: no shift
    plain = prepare("paper-fig3")
    assert plain.origin is None
    assert np.array_equal(plain.to_engine_frame(plain.initial_positions), plain.initial_positions)
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    text = " ".join(readme.split())
    assert "so do `problem.initial_positions` (pass them to `step` as they are)" in text
    assert "`problem.to_engine_frame(poses)`" in text
