"""The simulation engine: recording, partial runs, summaries."""

from __future__ import annotations

import numpy as np

import ergocover
from ergocover.api import prepare
from ergocover.core.metric import phi_from_trajectory
from ergocover.sim.engine import StopFlag, loglog_slope, record_steps, simulate


def test_record_steps() -> None:
    np.testing.assert_array_equal(record_steps(10, 3), [0, 3, 6, 9, 10])
    np.testing.assert_array_equal(record_steps(10, 5), [0, 5, 10])
    np.testing.assert_array_equal(record_steps(4, 1), [0, 1, 2, 3, 4])


def test_record_every_shapes_and_means() -> None:
    full = ergocover.run("paper-fig3", overrides=["simulation.duration=0.1"])
    sparse = ergocover.run(
        "paper-fig3", overrides=["simulation.duration=0.1", "simulation.record_every=7"]
    )
    idx = record_steps(100, 7)
    assert sparse.positions.shape == (idx.size, 4, 2)
    np.testing.assert_array_equal(sparse.t, idx * 0.001)
    np.testing.assert_array_equal(sparse.positions, full.positions[idx])
    np.testing.assert_array_equal(sparse.phi[1:], full.phi[idx[1:]])
    # recorded controls are the mean control over each interval
    for i in range(idx.size - 1):
        mean = full.controls[idx[i] : idx[i + 1]].mean(axis=0)
        np.testing.assert_allclose(sparse.controls[i], mean, atol=1e-12)
    assert np.isnan(sparse.phi[0])


def test_phi_matches_direct_recomputation() -> None:
    problem = prepare("paper-fig3", ["simulation.duration=0.05", "basis.modes=12"])
    res = simulate(problem)
    direct = phi_from_trajectory(problem.basis, problem.mu, res.positions, 0.001)
    np.testing.assert_allclose(res.phi[1:], direct, rtol=1e-10, atol=1e-14)


def test_stop_flag_gives_partial_result() -> None:
    problem = prepare("paper-fig3", ["simulation.duration=1.0"])
    flag = StopFlag()
    calls = []

    # the engine calls progress(done, steps, t, phi); this one only needs done
    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        calls.append(done)
        if done >= 300:
            flag.stop = True

    res = simulate(problem, progress=progress, stop=flag, progress_every=100)
    assert res.summary["complete"] is False
    assert res.summary["steps_completed"] == 300
    assert res.positions.shape == (301, 4, 2)
    assert calls == [100, 200, 300]
    assert np.all(np.isfinite(res.phi[1:]))


def test_summary_fields() -> None:
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.5"])
    s = res.summary
    assert s["complete"] is True
    assert s["steps_completed"] == 500
    assert s["phi_final"] == res.phi[-1]
    assert s["min_clearance"] == res.clearance.min()
    assert s["samples_inside_obstacles"] == 0
    assert s["max_control_norm"] <= 5.0
    assert set(s["phi_at"]) == {"0.05", "0.25", "0.5"}
    assert s["loglog_slope"] == loglog_slope(res.t, res.phi, 0.05, 0.5)


def test_loglog_slope_of_power_law() -> None:
    t = np.linspace(0.1, 10, 200)
    assert abs(loglog_slope(t, 3 * t**-1.5, 0.1, 10) + 1.5) < 1e-12
