"""The online controller never fails silently: unsafe measured states raise or are recovered."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ergocover.control.avoidance import AvoidanceOptions
from ergocover.control.first_order import FirstOrderController
from ergocover.control.safety.braking import braking_distance, braking_path_clear
from ergocover.control.second_order import SecondOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.densities import Uniform
from ergocover.core.domain import Domain
from ergocover.core.errors import ErgocoverError, UnsafeStateError
from ergocover.geometry.masking import masked_mu
from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet

DOCS = Path(__file__).resolve().parents[3] / "docs" / "errors.md"
TABLE_HEAD = "| case | message (`UnsafeStateError`) |\n"
BASIS = FourierBasis(Domain((1.0, 1.0)), modes=12)
OBSTACLES = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.1, 0.01, 0.05)], ndim=2)
MU = masked_mu(Uniform(), BASIS, OBSTACLES, resolution=64)


def first(on_unsafe: str = "raise", dt: float = 1e-3) -> FirstOrderController:
    return FirstOrderController(
        BASIS, MU, 5.0, dt, OBSTACLES, AvoidanceOptions(), on_unsafe=on_unsafe
    )


def second(on_unsafe: str = "raise", v_max: float | None = None) -> SecondOrderController:
    return SecondOrderController(
        BASIS, MU, 100.0, 2.5, 30.0, 0.005, OBSTACLES, v_max=v_max, on_unsafe=on_unsafe
    )


AT_REST = np.zeros((2, 2))
CASES: list[tuple[str, Callable[[], object]]] = [
    (
        "first order: a measured position inside an obstacle",
        lambda: first().step(positions=[[0.52, 0.5], [0.1, 0.1]]),
    ),
    (
        "second order: a measured position inside an obstacle",
        lambda: second().step(positions=[[0.52, 0.5], [0.1, 0.1]], velocities=AT_REST),
    ),
    (
        "a measured position outside the domain",
        lambda: first().step(positions=[[0.1, 0.1], [1.2, 0.3]]),
    ),
    (
        "a non-finite obstacle centre",
        lambda: first().step(positions=[[0.1, 0.1]], obstacle_centers=[[np.nan, 0.5]]),
    ),
    (
        "second order: faster than it can brake from (20 m/s, cap 3.2)",
        lambda: second().step(positions=[[0.2, 0.5]], velocities=[[20.0, 0.0]]),
    ),
    (
        "second order: full braking would run into an obstacle (speed 3, 0.03 from it)",
        lambda: second().step(positions=[[0.37, 0.5]], velocities=[[3.0, 0.0]]),
    ),
    (
        "second order: full braking would leave the domain (speed 3, 0.02 from the wall)",
        lambda: second().step(positions=[[0.98, 0.2]], velocities=[[3.0, 0.0]]),
    ),
    (
        "a measured position that is NaN",
        lambda: first().step(positions=[[np.nan, 0.2]]),
    ),
    ("first order: dt = 0.1 too long for the bands", lambda: first(dt=0.1)),
    ("second order: v_max larger than can brake in the bands", lambda: second(v_max=20.0)),
]


def message(make: Callable[[], object]) -> str:
    with pytest.raises(UnsafeStateError) as info:
        make()
    return str(info.value)


@pytest.mark.parametrize(("case", "make"), CASES, ids=[c for c, _ in CASES])
def test_unsafe_states_raise_a_clear_error(case: str, make: Callable[[], object]) -> None:
    text = message(make)
    assert isinstance(UnsafeStateError(text), ErgocoverError)
    assert "\n" not in text and len(text) < 400, case
    # each message says what to do
    assert any(w in text for w in ("use ", "check the measurements", "pass its")), text


def docs_table() -> str:
    rows = [TABLE_HEAD, "|---|---|\n"]
    rows += [f"| {case} | `{message(make).replace('|', '/')}` |\n" for case, make in CASES]
    return "".join(rows)


def test_docs_list_every_unsafe_state_message() -> None:
    table = docs_table()
    text = DOCS.read_text()
    if os.environ.get("ERGOCOVER_WRITE_DOCS") and TABLE_HEAD not in text:
        DOCS.write_text(
            text.rstrip("\n")
            + "\n\n## Online controller: unsafe measured states\n\n"
            + "Raised by `step()` (or the constructor) of both controllers, "
            + '`ergocover.UnsafeStateError`; `on_unsafe="recover"` pushes the agents out '
            + "instead (see `ergocover.control.safety.guard`).\n\n"
            + table
        )
        return
    start = text.index(TABLE_HEAD)
    end = text.find("\n\n", start)
    end = len(text) if end < 0 else end + 1
    if os.environ.get("ERGOCOVER_WRITE_DOCS"):
        DOCS.write_text(text[:start] + table + text[end:])
        return
    assert text[start:end].rstrip("\n") + "\n" == table, (
        "docs/errors.md is out of date: "
        "ERGOCOVER_WRITE_DOCS=1 pytest tests/control/safety/test_guard.py"
    )


def test_first_order_steers_out_of_a_margin_along_the_normal() -> None:
    ctrl = first()
    # 0.105 from the centre: outside the obstacle (0.1), inside its keep-out (0.11)
    x = np.array([[0.5 + 0.105, 0.5], [0.1, 0.1]])
    u = ctrl.step(positions=x)
    assert u[0, 0] == pytest.approx(5.0, rel=1e-9) and abs(u[0, 1]) < 1e-9
    assert ctrl.stats.margin_exits == 1 and ctrl.stats.recoveries == 0
    # a few steps later the agent is out of the margin and the law takes over again
    for _ in range(3):
        x = x + ctrl.step(positions=x) * ctrl.dt
    assert np.linalg.norm(x[0] - 0.5) >= 0.11
    assert 2 <= ctrl.stats.margin_exits <= 3  # 0.005 to go at 0.005 per step, plus rounding


def test_second_order_pushes_out_of_a_margin_at_full_force() -> None:
    ctrl = second()
    x = np.array([[0.5, 0.5 - 0.105], [0.9, 0.9]])
    u = ctrl.step(positions=x, velocities=np.zeros((2, 2)))
    assert u[0] == pytest.approx([0.0, -100.0], abs=1e-6)
    assert ctrl.stats.margin_exits == 1


def test_recover_pushes_agents_out_of_obstacles_and_back_into_the_domain() -> None:
    ctrl = first("recover")
    x = np.array([[0.52, 0.5], [1.02, 0.3], [0.1, 0.1]])
    for _ in range(40):
        x = x + ctrl.step(positions=x) * ctrl.dt
    assert np.linalg.norm(x[0] - 0.5) >= 0.1  # out of the obstacle
    assert np.all((x[1] >= 0) & (x[1] <= 1))  # back in the domain
    assert ctrl.stats.recoveries > 0


def test_recover_brakes_a_second_order_agent_that_is_too_fast() -> None:
    ctrl = second("recover")
    x, v = np.array([[0.2, 0.5]]), np.array([[20.0, 0.0]])
    u = ctrl.step(positions=x, velocities=v)
    assert u[0, 0] == pytest.approx(-100.0) and ctrl.stats.recoveries == 1


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_second_order_guard_tests_the_braking_invariant_of_the_measured_state(
    kernel: str,
) -> None:
    """A measured state from which full braking runs into an obstacle or out of the box raises
    on both kernels; the same speed along the obstacle, or away from it, does not; and a state
    whose braking just stops short of the obstacle is accepted."""
    f_max, dt = 100.0, 0.005
    d_stop = float(braking_distance(3.0, f_max, dt))
    body = 0.5 - 0.1  # left edge of the obstacle on the line y = 0.5
    cases = [
        ([[0.37, 0.5]], [[3.0, 0.0]], "obstacle 0"),
        ([[0.5, 0.37]], [[0.0, 3.0]], "obstacle 0"),
        ([[0.98, 0.2], [0.1, 0.1]], [[3.0, 0.0], [0.0, 0.0]], "agent 0 .*domain's boundary"),
        ([[0.1, 0.1], [0.2, 0.03]], [[0.0, 0.0], [0.0, -3.0]], "agent 1 .*domain's boundary"),
    ]
    for x, v, match in cases:
        ctrl = second()
        ctrl.kernel = kernel
        with pytest.raises(UnsafeStateError, match=match):
            ctrl.step(positions=x, velocities=v)
    for x, v in [
        ([[0.37, 0.5]], [[0.0, 3.0]]),  # along the obstacle
        ([[0.37, 0.5]], [[-3.0, 0.0]]),  # away from it
        ([[body - d_stop - 2e-3, 0.5]], [[3.0, 0.0]]),  # stops short (inside the band)
    ]:
        ctrl = second()
        ctrl.kernel = kernel
        u = ctrl.step(positions=x, velocities=v)
        assert np.linalg.norm(u, axis=1).max() <= 100.0
    # a fraction of a millimetre too close: the test is sharp (2e-3 is about v dt / 8)
    ctrl = second()
    ctrl.kernel = kernel
    with pytest.raises(UnsafeStateError, match="obstacle 0"):
        ctrl.step(positions=[[body - d_stop + 1e-4, 0.5]], velocities=[[3.0, 0.0]])


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_recover_lets_the_filter_brake_an_agent_that_cannot_stop_in_time(kernel: str) -> None:
    ctrl = second("recover")
    ctrl.kernel = kernel
    u = ctrl.step(positions=[[0.37, 0.5], [0.1, 0.1]], velocities=[[3.0, 0.0], [0.0, 0.0]])
    assert u[0] == pytest.approx([-100.0, 0.0]) and ctrl.stats.recoveries == 1


@pytest.mark.filterwarnings("ignore::ergocover.core.errors.UnprovenStepWarning")
def test_a_moving_obstacle_is_left_to_the_filter() -> None:
    """Where a moving obstacle will be is unknown, so the guard does not test braking against
    it (the filter grows its ball instead); the same state against a static one raises."""
    ctrl = second()
    x, v = [[0.37, 0.5]], [[3.0, 0.0]]
    u = ctrl.step(
        positions=x, velocities=v, obstacle_centers=[[0.5, 0.5]], obstacle_velocities=[[0.0, 0.5]]
    )
    assert np.linalg.norm(u[0]) <= 100.0 * (1 + 1e-12)
    with pytest.raises(UnsafeStateError, match="obstacle 0"):
        second().step(
            positions=x,
            velocities=v,
            obstacle_centers=[[0.5, 0.5]],
            obstacle_velocities=[[0.0, 0.0]],
        )


def test_bad_on_unsafe_value_is_a_configuration_error() -> None:
    with pytest.raises(ErgocoverError, match="on_unsafe must be one of raise, recover"):
        first("ignore")


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_steering_out_at_a_wall_never_goes_deeper(engine: str) -> None:
    """An agent in the margin between a keep-out ball and the wall below it is steered out
    along the wall, not reflected back into the margin (world 75 of compare-100 had an agent
    step from clearance 0.010 to 0.005 there)."""
    from ergocover.control.first_order import FirstOrderController
    from ergocover.core.basis import FourierBasis
    from ergocover.core.densities import Uniform, mu_coefficients
    from ergocover.core.domain import Domain
    from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet

    domain = Domain((1.0, 1.0))
    basis = FourierBasis(domain, 10)
    obstacle = CircularObstacle((0.2857, 0.1199), 0.1099, margin=0.01, band=0.05)
    obs = ObstacleSet.from_obstacles([obstacle], 2)
    ctrl = FirstOrderController(
        basis, mu_coefficients(Uniform(), basis, 40), 5.0, 0.001, obs, kernel=engine
    )
    keep = 0.1099 + 0.01
    # on the wall, just inside the keep-out ball (a rounding inside), left and right of the foot
    for dx in (-0.02, -0.005, 0.005, 0.02):
        foot = np.array([0.2857 + dx, 0.0])
        x = foot[None].copy()
        x[0, 1] = 0.1199 - np.sqrt(max(keep**2 - dx**2, 0.0)) + 1e-12
        x[0, 1] = max(x[0, 1], 0.0)
        before = np.linalg.norm(x[0] - obstacle.center)
        u = ctrl.step(positions=x)
        after = np.linalg.norm(x[0] + u[0] * 0.001 - obstacle.center)
        assert after >= before - 1e-15
        assert np.all(x[0] + u[0] * 0.001 >= 0.0)
        assert np.linalg.norm(u[0]) <= 5.0


@pytest.mark.parametrize("on_unsafe", ["raise", "recover"])
@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_agents_closer_than_their_keepout_are_pushed_apart(kernel: str, on_unsafe: str) -> None:
    """Coincident agents (which the pair filter alone would keep together for good) and a
    pair 0.005 apart are pushed apart and counted, with a warning unless recovering is asked
    for; the others keep their distance."""
    import warnings

    from ergocover.core.errors import UnsafeStateWarning

    ctrl = FirstOrderController(
        BASIS, MU, 5.0, 1e-3, OBSTACLES, AvoidanceOptions(), on_unsafe=on_unsafe, kernel=kernel
    )
    # agents 0 and 2 coincide (two even indices), as do 1 and 4; 3 and 5 are 0.005 apart
    x = np.array([[0.2, 0.2], [0.8, 0.8], [0.2, 0.2], [0.8, 0.2], [0.8, 0.8], [0.805, 0.2]])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctrl.step(positions=x)
    from ergocover.core.errors import UnprovenStepWarning

    # the coincident pairs cannot be proven apart after this step either: said separately
    unproven = [w for w in caught if issubclass(w.category, UnprovenStepWarning)]
    assert len(unproven) == 1 and "pairs of agents the pair filter" in str(unproven[0].message)
    warned = [w for w in caught if w.category is UnsafeStateWarning]
    assert len(warned) == (1 if on_unsafe == "raise" else 0)
    if warned:
        assert "0 and 2 (0 apart)" in str(warned[0].message)
        assert warned[0].filename == __file__  # the caller's line, not the library's
    assert unproven[0].filename == __file__
    for _ in range(30):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnsafeStateWarning)
            u = ctrl.step(positions=x)
        assert np.all(np.linalg.norm(u, axis=1) <= 5.0)
        x = x + u * 1e-3
    d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(6)
    assert d.min() >= 0.02
    assert ctrl.stats.recoveries >= 6
    # pushed apart, never into the obstacle or out of the box
    assert np.all(np.linalg.norm(x - 0.5, axis=1) >= 0.11) and np.all((x >= 0) & (x <= 1))


def test_non_finite_positions_are_an_unsafe_state_and_a_value_error() -> None:
    from ergocover.core.errors import NonFiniteStateError

    with pytest.raises(NonFiniteStateError) as info:
        first().step(positions=[[np.inf, 0.2]])
    assert isinstance(info.value, ValueError) and isinstance(info.value, ErgocoverError)


def test_agents_pushed_apart_among_shapes_stay_clear_of_them() -> None:
    """Among shaped obstacles the pushed-apart steps go through the shape filter too."""
    import warnings

    from ergocover.api import prepare
    from ergocover.core.errors import UnsafeStateWarning

    problem = prepare("shapes-mixed", ["simulation.duration=0.01"])
    ctrl = problem.controller
    shapes = problem.shapes
    assert shapes is not None
    # two agents at one point just right of the L polygon's edge x = 0.2 (margin 0.01): agent 1
    # leaves at the golden angle, up and to the left, into the polygon's margin unless filtered
    x = np.array([[0.2101, 0.7], [0.2101, 0.7], [0.9, 0.1]])
    for _ in range(20):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnsafeStateWarning)
            u = ctrl.step(positions=x)
        x = x + u * ctrl.dt
        d, _ = shapes.distance_normal(x)
        assert (d - shapes.margins[None]).min() >= -1e-9
    assert np.linalg.norm(x[0] - x[1]) >= 0.02


def test_second_order_steering_out_of_a_margin_at_a_wall_stays_in_the_box() -> None:
    # the obstacle's outward normal at the agent points into the wall below: heading along
    # it at the speed cap would leave the box; the agent drops that part, or brakes
    from ergocover.control.safety.braking import segment_safe

    near_wall = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.13), 0.1, 0.01, 0.05)], ndim=2)
    ctrl = SecondOrderController(BASIS, MU, 100.0, 2.5, 30.0, 0.005, near_wall, on_unsafe="raise")
    x = np.array([[0.5, 0.025], [0.9, 0.9]])
    v = np.array([[0.3, -0.2], [0.0, 0.0]])
    for _ in range(30):
        u = ctrl.step(positions=x, velocities=v)
        assert np.all(np.linalg.norm(u, axis=1) <= 100.0)
        x, v = x + v * 0.005, v + u * 0.005
        assert np.all((x >= 0.0) & (x <= 1.0)), x
        assert np.all(np.linalg.norm(v, axis=1) <= float(ctrl.scaling.v_max) * (1 + 1e-9))
        none = np.zeros((0, 2))
        assert segment_safe(x + v * 0.005, v, 100.0, 0.005, BASIS.domain, none, np.zeros(0)).all()
    assert ctrl.stats.margin_exits > 0
    gap = np.linalg.norm(x[0] - near_wall.centers[0]) - near_wall.keepout[0]
    assert gap > -0.01  # it is leaving the margin, along the obstacle


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_a_cornered_agent_is_reported_at_the_step(kernel: str) -> None:
    """Among moving obstacles an agent can be cornered (no control can be proven clear): the
    step warns (UnprovenStepWarning, a kind of UnsafeStateWarning), on both orders and both
    kernels, and a clear step does not."""
    import warnings

    from ergocover.core.errors import UnprovenStepWarning, UnsafeStateWarning

    assert issubclass(UnprovenStepWarning, UnsafeStateWarning)
    x = np.array([[0.02, 0.02], [0.8, 0.8]])
    one = first()
    one.kernel = kernel
    two = second()
    two.kernel = kernel

    # a ball that will cover the corner the agent is in, and one bearing down on it
    def check(ctrl: FirstOrderController | SecondOrderController, step: Callable[[], Any]) -> None:
        with pytest.warns(UnprovenStepWarning, match=r"step 1 \(t = .*\): 1 agent cornered"):
            u = step()
        assert ctrl.stats.cornered == 1
        assert np.linalg.norm(u, axis=1).max() <= ctrl.bound * (1 + 1e-12)

    check(
        one,
        lambda: one.step(
            positions=x, obstacle_centers=[[0.14, 0.14]], next_obstacle_centers=[[0.09, 0.09]]
        ),
    )
    check(
        two,
        lambda: two.step(
            positions=x,
            velocities=np.zeros((2, 2)),
            obstacle_centers=[[0.12, 0.12]],
            obstacle_velocities=[[-4.0, -4.0]],
        ),
    )
    # far from the obstacle nothing is said; turned off, nothing either
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnprovenStepWarning)
        first().step(
            positions=x, obstacle_centers=[[0.5, 0.5]], next_obstacle_centers=[[0.5, 0.49]]
        )
        quiet = first()
        quiet.warn_unproven = False
        quiet.step(
            positions=x, obstacle_centers=[[0.14, 0.14]], next_obstacle_centers=[[0.09, 0.09]]
        )
        assert quiet.stats.cornered == 1


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    near_wall=st.booleans(),
    speed=st.floats(0.0, 1.0),
)
def test_an_accepted_measured_state_stays_safe(
    kernel: str, seed: int, near_wall: bool, speed: float
) -> None:
    """The guard's promise for second-order agents: a measured state it accepts (anywhere
    outside the obstacle, margins included, at up to ``v_max`` in any direction) is kept out
    of the obstacle and in the box by the steps that follow; one it rejects is one whose full
    braking runs into the obstacle or out of the box. Without the braking test 186 of 3,000
    such states near the obstacle were accepted and then driven into it."""
    rng = np.random.default_rng(seed)
    ctrl = second()
    ctrl.kernel = kernel
    v_max = float(ctrl.scaling.v_max)
    if near_wall:
        x = np.array([rng.uniform(0.0, 0.06), rng.uniform(0.05, 0.95)])
        x = x if rng.random() < 0.5 else 1.0 - x
    else:
        angle = rng.uniform(0.0, 2.0 * np.pi)
        x = 0.5 + rng.uniform(0.1 + 1e-6, 0.19) * np.array([np.cos(angle), np.sin(angle)])
    v = rng.normal(size=2)
    v *= speed * v_max / max(float(np.linalg.norm(v)), 1e-12)
    xs, vs = x[None].copy(), v[None].copy()
    try:
        u = ctrl.step(positions=xs, velocities=vs)
    except UnsafeStateError:
        domain = BASIS.domain
        clear = braking_path_clear(xs, vs, 100.0, 0.005, domain, OBSTACLES.centers, OBSTACLES.radii)
        assert not clear[0]
        return
    for _ in range(60):
        xs, vs = xs + vs * ctrl.dt, vs + u * ctrl.dt
        assert np.linalg.norm(xs[0] - 0.5) >= 0.1
        assert np.all((xs >= 0.0) & (xs <= 1.0))
        u = ctrl.step(positions=xs, velocities=vs)
        assert np.linalg.norm(u[0]) <= 100.0 * (1.0 + 1e-12)


POCKET = ObstacleSet.from_obstacles(
    [CircularObstacle((0.6, 0.5), 0.1, 0.02, 0.05), CircularObstacle((0.6, 0.76), 0.1, 0.02, 0.05)],
    ndim=2,
)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_the_way_out_of_a_margin_does_not_run_into_the_next_obstacle(kernel: str) -> None:
    """Two discs whose bodies are 0.06 apart: an agent at rest in one margin used to leave it
    at full speed towards the other and, unable to brake, run into it (step 9) or, with the
    braking test of the measured state, be rejected by its own next step (step 6). The exit
    now brakes short of the other keep-out ball; every start in the strip stays safe."""
    mu = masked_mu(Uniform(), BASIS, POCKET, resolution=64)
    rng = np.random.default_rng(0)
    starts = [np.array([0.6, 0.656])] + [
        np.array([rng.uniform(0.57, 0.63), rng.uniform(0.6, 0.66)]) for _ in range(30)
    ]
    for x0 in starts:
        ctrl = SecondOrderController(BASIS, mu, 100.0, 2.5, 30.0, 0.005, POCKET)
        ctrl.kernel = kernel
        x, v = x0[None].copy(), np.zeros((1, 2))
        for _ in range(60):
            u = ctrl.step(positions=x, velocities=v)  # never raises: the state is its own
            x, v = x + v * ctrl.dt, v + u * ctrl.dt
            gaps = np.linalg.norm(x[0] - POCKET.centers, axis=1) - POCKET.radii
            assert gaps.min() >= 0.0


def test_the_braking_error_names_the_static_obstacle_among_moving_ones() -> None:
    """Moving obstacles are left out of the test, but the message keeps the obstacles' own
    numbers: here obstacle 1 (static), not 0 (moving)."""
    obs = ObstacleSet.from_obstacles(
        [
            CircularObstacle((0.2, 0.8), 0.05, 0.01, 0.05),
            CircularObstacle((0.5, 0.5), 0.1, 0.01, 0.05),
        ],
        ndim=2,
    )
    mu = masked_mu(Uniform(), BASIS, obs, resolution=64)
    ctrl = SecondOrderController(BASIS, mu, 100.0, 2.5, 30.0, 0.005, obs)
    with pytest.raises(UnsafeStateError, match=r"into obstacle 1, 0.02 away"):
        ctrl.step(
            positions=[[0.38, 0.5]],
            velocities=[[3.0, 0.0]],
            obstacle_centers=obs.centers,
            obstacle_velocities=[[0.3, 0.0], [0.0, 0.0]],
        )
