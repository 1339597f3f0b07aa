"""Second-order controllers: pairs measured too close, moving obstacles' speed bounds, and bad
observations (found by a fresh-clone trial); both kernels."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from ergocover.api import prepare
from ergocover.control.dynamics import DoubleIntegrator
from ergocover.control.safety.braking import braking_distance, max_safe_speed, stopping_time
from ergocover.control.second_order import SecondOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.errors import NonFiniteStateError, UnsafeStateWarning
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet

KERNELS = [
    "numpy",
    pytest.param(
        "numba",
        marks=pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="no numba"),
    ),
]


MOVING = (
    "obstacles=["
    + ", ".join(
        f"{{center: {c}, radius: {r}, margin: 0.01, band: 0.05, motion: {{kind: sinusoid, "
        f"amplitude: [0.1, {ay}], period: [2.0, 3.0], phase: [0.0, 0.0]}}}}"
        for c, r, ay in [
            ([0.5, 0.5], 0.1, 0.1),
            ([0.2, 0.3], 0.05, 0.1),
            ([0.7, 0.2], 0.08, 0.09),
            ([0.3, 0.8], 0.05, 0.1),
        ]
    )
    + "]"
)


def _controller(kernel: str, **kw: object) -> SecondOrderController:
    basis = FourierBasis(Domain((1.0, 1.0)), 8)
    mu = mu_coefficients(Uniform(), basis, resolution=16)
    obs = ObstacleSet.from_obstacles(
        [CircularObstacle((0.3, 0.3), 0.1, 0.01, 0.05), CircularObstacle((0.7, 0.6), 0.08)], 2
    )
    return SecondOrderController(
        basis,
        mu,
        f_max=20.0,
        damping=2.0,
        gain=20.0,
        dt=0.005,
        obstacles=obs,
        kernel=kernel,
        **kw,  # type: ignore[arg-type]
    )


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_pair_measured_too_close_parts_and_is_reported(kernel: str) -> None:
    # before: both agents braked for good (0.015 apart after 1000 steps, no warning)
    ctrl = _controller(kernel, agent_keepout=0.02)
    x = np.array([[0.80, 0.80], [0.815, 0.80]])
    v = np.zeros_like(x)
    dyn = DoubleIntegrator()
    with pytest.warns(UnsafeStateWarning, match="closer than their keep-out distance 0.02"):
        ctrl.step(positions=x, velocities=v)
    gaps = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnsafeStateWarning)
        for _ in range(400):
            u = ctrl.step(positions=x, velocities=v)
            x, v = dyn.step(x, v, u, ctrl.dt)
            gaps.append(float(np.linalg.norm(x[0] - x[1])))
    assert min(gaps) >= 0.015 * (1 - 1e-9)  # never closer than measured
    assert gaps[-1] >= 0.02  # parted
    assert ctrl.stats.recoveries >= 2


def test_the_speed_cap_leaves_room_for_moving_obstacles() -> None:
    room, f_max, dt, speed = 0.06, 100.0, 0.005, 0.4
    static = max_safe_speed(room, f_max, dt)
    moving = max_safe_speed(room, f_max, dt, speed)
    assert 0 < moving < static
    used = braking_distance(moving, f_max, dt) + speed * (stopping_time(moving, f_max, dt) + dt)
    assert used <= room
    problem = prepare("paper-fig7", [MOVING])
    ctrl = problem.controller
    assert isinstance(ctrl, SecondOrderController)
    assert problem.motion is not None
    np.testing.assert_array_equal(ctrl.obstacle_max_speeds, problem.motion.max_speeds)
    assert ctrl.v_max < prepare("paper-fig7").controller.v_max  # type: ignore[attr-defined]


@pytest.mark.parametrize("kernel", KERNELS)
def test_the_braking_filter_takes_the_speed_bound_not_the_speed_now(kernel: str) -> None:
    # at a sinusoid's turning point an obstacle is at rest, but speeds up at once
    ctrl = _controller(kernel, obstacle_max_speeds=np.array([0.5, 0.0]))
    speeds = ctrl._obstacle_speeds(np.array([[0.0, 0.0], [0.3, 0.4]]))
    np.testing.assert_array_equal(speeds, [0.5, 0.5])
    with pytest.raises(ValueError, match="obstacle_max_speeds must be 2 finite speeds"):
        _controller(kernel, obstacle_max_speeds=np.array([0.5]))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize(
    ("field", "value", "error", "match"),
    [
        (
            "obstacle_centers",
            np.zeros((1, 2)),
            ValueError,
            r"obstacle_centers must have shape \(2, 2\)",
        ),
        ("obstacle_centers", np.zeros((2, 3)), ValueError, "obstacle_centers must have shape"),
        ("obstacle_centers", np.zeros(4), ValueError, "obstacle_centers must have shape"),
        (
            "obstacle_velocities",
            np.full((2, 2), np.nan),
            NonFiniteStateError,
            "obstacle_velocities",
        ),
        ("obstacle_velocities", np.zeros((2, 3)), ValueError, "obstacle_velocities must have"),
        ("parked_agents", np.zeros((1, 3)), ValueError, r"parked_agents must have shape \(K, 2\)"),
        ("parked_agents", np.array([[np.nan, 0.5]]), NonFiniteStateError, "parked_agents"),
    ],
)
def test_bad_observations_get_one_clear_error(
    kernel: str, field: str, value: np.ndarray, error: type[Exception], match: str
) -> None:
    ctrl = _controller(kernel, agent_keepout=0.02)
    x = np.array([[0.6, 0.2], [0.1, 0.9]])
    with pytest.raises(error, match=match):
        ctrl.step(positions=x, velocities=np.zeros_like(x), **{field: value})


@pytest.mark.parametrize("kernel", KERNELS)
def test_non_contiguous_measurements_give_the_same_controls(kernel: str) -> None:
    a, b = _controller(kernel), _controller(kernel)
    x = np.array([[0.6, 0.2], [0.1, 0.9], [0.5, 0.8]])
    v = np.array([[0.1, 0.0], [0.0, -0.2], [0.05, 0.05]])
    ua = a.step(positions=x, velocities=v)
    ub = b.step(positions=np.asfortranarray(x), velocities=np.asfortranarray(v))
    np.testing.assert_array_equal(ua, ub)


def test_the_first_order_controller_checks_its_observations_too() -> None:
    ctrl = prepare("paper-fig3").controller
    x = np.array([[0.35, 0.70], [0.05, 0.30], [0.10, 0.95], [0.83, 0.03]])
    with pytest.raises(ValueError, match=r"next_obstacle_centers must have shape \(4, 2\)"):
        ctrl.step(positions=x, next_obstacle_centers=np.zeros((3, 2)))


def test_the_cli_warns_about_cornered_agents(tmp_path: Path) -> None:
    # second order among moving obstacles: what the braking filter cannot protect is said
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "ergocover",
            "run",
            "paper-fig7",
            "--no-plots",
            "--seed",
            "1",
            "--set",
            "agents.positions=null",
            "--set",
            "agents.count=4",
            "--set",
            "simulation.engine=numpy",
            "--set",
            "simulation.duration=4",
            "--set",
            MOVING,
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["cornered"] > 0 and s["samples_inside_obstacles"] == 0
    assert f"warning: {s['cornered']} agent-steps cornered" in r.stderr
    assert "Traceback" not in r.stderr
    assert "UnprovenStepWarning" not in r.stderr  # said once, in the CLI's own words


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_run_reports_its_cornered_steps_once(kernel: str) -> None:
    """The engine turns the per-step warning off while it runs and gives the total once, at
    the caller's line; the controller warns per step again afterwards."""
    from ergocover.core.errors import UnprovenStepWarning
    from ergocover.sim.engine import Simulation

    sets = ["agents.positions=null", "agents.count=4", "simulation.duration=1", MOVING]
    problem = prepare("paper-fig7", [*sets, f"simulation.engine={kernel}"], 1)
    sim = Simulation(problem)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim.run()
    cornered = sim.ctrl.stats.cornered
    assert cornered > 0
    unproven = [w for w in caught if issubclass(w.category, UnprovenStepWarning)]
    assert len(unproven) == 1
    assert f"steps 1-200: {cornered} agent-step" in str(unproven[0].message)
    assert unproven[0].filename == __file__
    assert isinstance(sim.ctrl, SecondOrderController) and sim.ctrl.warn_unproven
    # through the one-call API too, the warning points at the user's line
    from ergocover.sim.engine import simulate

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        simulate(prepare("paper-fig7", [*sets, f"simulation.engine={kernel}"], 1))
    unproven = [w for w in caught if issubclass(w.category, UnprovenStepWarning)]
    assert len(unproven) == 1 and unproven[0].filename == __file__
    # a run with nothing cornered says nothing
    quiet = Simulation(prepare("paper-fig7", ["simulation.duration=1"], 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnprovenStepWarning)
        quiet.run()
    assert quiet.ctrl.stats.cornered == 0


@pytest.mark.parametrize("kernel", KERNELS)
def test_recover_brings_an_agent_outside_the_box_back_in(kernel: str) -> None:
    # before: u = 0 for good (its way back in failed the braking segment's wall test)
    ctrl = _controller(kernel, on_unsafe="recover")
    x = np.array([[1.02, 0.5], [0.5, -0.01]])
    v = np.zeros_like(x)
    dyn = DoubleIntegrator()
    for _ in range(40):
        u = ctrl.step(positions=x, velocities=v)
        assert np.all(np.linalg.norm(u, axis=1) <= ctrl.f_max)
        x, v = dyn.step(x, v, u, ctrl.dt)
    assert np.all((x >= 0.0) & (x <= 1.0))
    assert ctrl.stats.recoveries > 0


def test_read_only_and_strided_measurements_reach_the_kernels_as_plain_arrays() -> None:
    # read-only buffers (e.g. decoded from a message) made numba compile a new specialisation
    # of every kernel on the first step (25-80 s); they are copied to plain C arrays first
    from ergocover.control.contract import Observation, check_observation

    x = np.array([[0.6, 0.2], [0.1, 0.9]])
    ro = np.frombuffer(x.tobytes()).reshape(2, 2)
    assert not ro.flags.writeable
    centers = np.array([[0.3, 0.3], [0.7, 0.6]])
    centers.setflags(write=False)
    ob = check_observation(
        Observation.of(positions=ro, velocities=np.asfortranarray(x), obstacle_centers=centers),
        2,
        2,
    )
    for a in (ob.positions, ob.velocities, ob.obstacle_centers):
        assert a is not None and a.flags.c_contiguous and a.flags.writeable
    np.testing.assert_array_equal(ob.positions, x)
    plain = Observation.of(positions=x, velocities=np.zeros_like(x))
    assert check_observation(plain, 2, 2) is plain  # nothing to copy: the same object


@pytest.mark.parametrize("kernel", KERNELS)
def test_recover_says_when_no_braking_keeps_an_agent_out(kernel: str) -> None:
    # in the margin, 0.001 above the surface of the obstacle at (0.3, 0.3) and heading into it:
    # full braking needs more room than that, so no control is proven safe; recover acts and
    # says so
    x = np.array([[0.3, 0.3 + 0.1 + 0.001], [0.8, 0.2]])
    v = np.array([[0.0, -0.3], [0.0, 0.0]])
    ctrl = _controller(kernel, on_unsafe="recover")
    assert braking_distance(np.array([0.3]), ctrl.f_max, ctrl.dt)[0] > 0.001
    with pytest.warns(UnsafeStateWarning, match="agent 0 is not kept clear of a static obstacle"):
        u = ctrl.step(positions=x, velocities=v)
    assert np.all(np.linalg.norm(u, axis=1) <= ctrl.f_max * (1 + 1e-12))
    assert ctrl.stats.recoveries >= 1
    # without recover the same state is refused
    strict = _controller(kernel)
    from ergocover.core.errors import UnsafeStateError

    with pytest.raises(UnsafeStateError):
        strict.step(positions=x, velocities=v)
