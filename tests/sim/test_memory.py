"""The memory estimate of a run, and the refusal above what the machine has."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.api import check_run_memory, prepare
from ergocover.core.errors import ConfigurationError
from ergocover.sim.engine import Simulation
from ergocover.sim.memory import available_memory, check_memory, estimate_memory, human_bytes


def test_estimate_counts_the_recorded_arrays() -> None:
    # 1001 records of 4 agents in 2-D with 3 obstacles, first order:
    # positions + controls 2 x 4 x 2 x 8 B, phi + clearance 16 B, centres 3 x 2 x 8 B, activity 4 B
    est = estimate_memory(1001, 4, 2, 3)
    assert est.records == 1001 * (128 + 16 + 48 + 4)
    assert est.result == est.records
    second = estimate_memory(1001, 4, 2, 3, second_order=True)
    assert second.records - est.records == 1001 * 64  # velocities
    assert est.total == est.records + est.result + est.working + est.base


def test_estimate_is_at_least_what_the_engine_allocates() -> None:
    problem = prepare("paper-fig7", ["simulation.duration=3"])
    sim = Simulation(problem)  # records in memory
    sim.run()
    history = sim.state()  # an in-memory run's records are in its state ("records." keys)
    arrays = ("positions", "velocities", "controls", "phi", "clearance", "obstacle_centers")
    allocated = sum(history[f"records.{name}"].nbytes for name in arrays)
    n_records = history["records.t"].shape[0]
    est = estimate_memory(
        n_records, problem.total_agents, 2, len(problem.obstacles), second_order=True, modes=50
    )
    assert allocated <= est.records <= 1.05 * allocated


def test_refusal_gives_the_figure_and_the_fix() -> None:
    est = estimate_memory(10_000_001, 1000, 2, 4)
    with pytest.raises(ConfigurationError) as info:
        check_memory(est, 10_000_000, 1, where="big", available=16 * 2**30)
    msg = str(info.value)
    assert msg.startswith(f"big: needs about {human_bytes(est.total)} of memory")
    assert "this machine has 16.0 GB available" in msg
    every = int(msg.split("simulation.record_every >= ")[1].split()[0])
    # the suggested interval fits: records and their copy within what is available
    fitted = estimate_memory(10_000_000 // every + 2, 1000, 2, 4)
    assert fitted.total <= 16 * 2**30
    assert "fewer agents" in msg and "shorter simulation.duration" in msg


def test_small_runs_pass_and_unknown_memory_is_not_a_refusal() -> None:
    est = estimate_memory(5001, 4, 2, 4, modes=50)
    check_memory(est, 5000, 1, available=2 * est.total)
    with pytest.raises(ConfigurationError):
        check_memory(est, 5000, 1, available=est.total - 1)
    check_run_memory(prepare("paper-fig3"))


def test_available_memory_is_plausible() -> None:
    free = available_memory()
    assert free is None or 2**20 < free < 2**50
    assert human_bytes(1536) == "1.5 kB" and human_bytes(3 * 2**30) == "3.0 GB"
    assert np.isfinite(float(free or 0))
