"""The compiled engine loop: whole blocks of steps in one compiled call, bit for bit the same.

``FirstOrderController.run_block`` takes the steps of a block inside compiled code, with their
records and safety bookkeeping, and stops before any step where the per-step path would do
more than the compiled kernel. A run with blocks must therefore equal the same run with one
``step`` per step (``blocks=False``), array for array, counter for counter.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ergocover.api import prepare
from ergocover.sim.engine import Simulation, StopFlag
from ergocover.sim.problem import Problem

pytest.importorskip("numba")

ENGINE = "simulation.engine=numba"
CASES = [
    ("paper-fig3", ["simulation.duration=1.0"]),
    ("paper-fig3", ["simulation.duration=1.0", "simulation.record_every=7"]),
    ("paper-fig3", ["simulation.duration=1.0", "simulation.record_every=64"]),
    ("paper-fig4", ["simulation.duration=1.0"]),  # no avoidance: the bare law
    ("paper-fig9", ["simulation.duration=1.0"]),  # the filter acts inside the kernel
    ("swarm-32", ["simulation.duration=0.5"]),  # pairs close: the pair filter acts in blocks
    (
        "paper-fig3",
        [
            "simulation.duration=0.5",
            "domain.lengths=[1,1,1]",
            "basis.modes=8",
            "target.resolution=16",
            "agents.positions=null",
            "agents.count=4",
            "obstacles=[{center: [0.5, 0.5, 0.5], radius: 0.15}]",
        ],
    ),
    (
        # a crowd among obstacles: the filter, the guard's decisions and the pair filter
        "paper-fig3",
        [
            "simulation.duration=0.06",
            "simulation.record_every=10",
            "agents.positions=null",
            "agents.count=400",
            "obstacles=[{center: [0.5, 0.5], radius: 0.1}, {center: [0.2, 0.3], radius: 0.05},"
            " {center: [0.7, 0.2], radius: 0.08}, {center: [0.3, 0.8], radius: 0.05}]",
        ],
    ),
    ("paper-dynamic", ["simulation.duration=1.0"]),  # moving obstacles
    ("paper-dynamic", ["simulation.duration=1.0", "simulation.record_every=9"]),
    ("dynamic-random", ["simulation.duration=1.0"]),  # moving, the target re-masked
    (
        # a crowd among moving obstacles: the moving filter and the pair filter act (numpy)
        "paper-dynamic",
        ["simulation.duration=0.3", "agents.positions=null", "agents.count=60"],
    ),
]
IDS = [
    "fig3",
    "fig3-every7",
    "fig3-every64",
    "fig4",
    "fig9",
    "swarm-32",
    "fig3-3d",
    "crowd",
    "dynamic",
    "dynamic-every9",
    "dynamic-random",
    "dynamic-crowd",
]


def _problem(name: str, overrides: list[str], blocks: bool) -> Problem:
    p = prepare(name, [ENGINE, *overrides])
    p.controller.blocks = blocks  # type: ignore[attr-defined]
    return p


def _run(p: Problem, **kwargs: Any) -> Simulation:
    sim = Simulation(p)
    assert sim.run(**kwargs)
    return sim


def _assert_same(a: Simulation, b: Simulation) -> None:
    ra, rb = a.result(), b.result()
    for key, value in ra.arrays().items():
        np.testing.assert_array_equal(rb.arrays()[key], value, err_msg=key)
    assert a.ctrl.stats == b.ctrl.stats
    sa = {k: v for k, v in ra.summary.__dict__.items() if "wall" not in k and "per_step" not in k}
    sb = {k: v for k, v in rb.summary.__dict__.items() if "wall" not in k and "per_step" not in k}
    assert sa == sb


@pytest.mark.long
@pytest.mark.parametrize(("name", "overrides"), CASES, ids=IDS)
def test_blocks_equal_one_step_at_a_time(name: str, overrides: list[str]) -> None:
    fast = _run(_problem(name, overrides, True))
    slow = _run(_problem(name, overrides, False))
    assert slow.block_steps == 0
    # the fast path really ran, and the per-step path took the rest
    assert fast.block_steps > 0
    if fast.problem.moving:
        # the steps where the moving-obstacle filter or the pair filter acts run per step
        if len(fast.x) == 60:  # a crowd: pairs within reach most of the time
            assert fast.block_steps < fast.steps and fast.ctrl.stats.pair_acted > 0
        else:
            assert fast.block_steps > 0.5 * fast.steps
    else:
        assert fast.block_steps == fast.steps
    if name == "swarm-32":
        # pairs within the pair filter's reach: the compiled filter ran inside the blocks
        assert fast.ctrl.stats.pair_acted > 0
    if len(fast.x) == 400:
        # agents stopped on keep-out surfaces by the filter (the guard has nothing to do
        # there) and pairs held by the pair filter, all inside the blocks
        assert fast.ctrl.stats.filter_acted > 0
        assert fast.ctrl.stats.pair_held > 0
    _assert_same(fast, slow)


def test_blocks_steer_agents_out_of_a_margin_as_the_guard_does() -> None:
    # an agent measured inside a margin at the start: the compiled guard steers it out inside
    # the block, as the per-step path's guard does
    runs = []
    for blocks in (True, False):
        p = _problem("paper-fig9", ["simulation.duration=0.3"], blocks)
        obs = p.obstacles
        inside = obs.centers[0] + np.array([obs.radii[0] + 0.5 * obs.margins[0], 0.0])
        p.initial_positions[0] = inside
        runs.append(_run(p))
    fast, slow = runs
    assert fast.ctrl.stats.margin_exits > 0
    assert fast.block_steps == fast.steps
    _assert_same(fast, slow)


def test_an_agent_on_a_keepout_surface_stays_in_the_block() -> None:
    # the filter lets steps end on a keep-out surface; the guard has nothing to do there, so
    # the block goes on (it used to stop on any agent within rounding of a surface)
    runs = []
    for blocks in (True, False):
        p = _problem("paper-fig9", ["simulation.duration=0.3"], blocks)
        obs = p.obstacles
        x0 = obs.centers[0] + np.array([obs.keepout[0], 0.0])
        while np.hypot(*(x0 - obs.centers[0])) < obs.keepout[0]:
            x0[0] = np.nextafter(x0[0], np.inf)
        assert np.hypot(*(x0 - obs.centers[0])) <= obs.keepout[0] * (1 + 1e-15)
        p.initial_positions[0] = x0
        runs.append(_run(p))
    fast, slow = runs
    assert fast.ctrl.stats.margin_exits == 0
    assert fast.block_steps == fast.steps
    _assert_same(fast, slow)


def test_blocks_stop_where_the_guard_recovers_an_agent() -> None:
    # an agent inside an obstacle (a robot's measurement, recovered): the block stops, the
    # per-step path recovers it, and the blocks go on
    runs = []
    for blocks in (True, False):
        p = _problem("paper-fig9", ["simulation.duration=0.3"], blocks)
        ctrl = p.controller
        ctrl.on_unsafe = "recover"  # type: ignore[attr-defined]
        sim = Simulation(p)
        obs = p.obstacles
        sim.x[0] = obs.centers[0] + np.array([0.9 * obs.radii[0], 0.0])
        assert sim.run()
        runs.append(sim)
    fast, slow = runs
    assert fast.ctrl.stats.recoveries > 0
    assert 0 < fast.block_steps < fast.steps
    _assert_same(fast, slow)


def test_progress_and_checkpoints_see_the_same_states() -> None:
    seen: dict[bool, list[Any]] = {True: [], False: []}
    for blocks in (True, False):

        def progress(done: int, total: int, t: float, phi: float, b: bool = blocks) -> None:
            seen[b].append(("progress", done, t, phi))

        def checkpoint(state: dict[str, Any], b: bool = blocks) -> None:
            seen[b].append(("checkpoint", {k: np.array(v) for k, v in state.items()}))

        p = _problem("paper-fig3", ["simulation.duration=0.5"], blocks)
        _run(p, progress=progress, progress_every=37, checkpoint=checkpoint, checkpoint_every=101)
    assert len(seen[True]) == len(seen[False]) > 10
    for a, b in zip(seen[True], seen[False], strict=True):
        assert a[0] == b[0]
        if a[0] == "progress":
            assert a == b
        else:
            assert a[1].keys() == b[1].keys()
            for key in a[1].keys() - {"wall"}:  # the wall clock is the one thing that differs
                np.testing.assert_array_equal(a[1][key], b[1][key], err_msg=key)


def test_an_interrupted_run_with_blocks_resumes_bit_for_bit() -> None:
    over = [ENGINE, "simulation.duration=0.8", "simulation.record_every=3"]
    full = Simulation(prepare("paper-fig3", over))
    assert full.run()
    sim = Simulation(prepare("paper-fig3", over))
    flag = StopFlag()

    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        flag.stop = done >= 333

    assert not sim.run(progress=progress, stop=flag, progress_every=111)
    assert sim.done == 333 and sim.block_steps == 333
    state = {k: np.array(v) for k, v in sim.state().items()}
    resumed = Simulation.from_state(prepare("paper-fig3", over), state)
    assert resumed.run()
    assert resumed.block_steps == full.steps - 333
    a, b = full.result(), resumed.result()
    for key, value in a.arrays().items():
        np.testing.assert_array_equal(b.arrays()[key], value, err_msg=key)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        # an agent that joins only at the end: not every agent is active before
        ("paper-fig3", ["simulation.duration=0.2", "events=[{time: 0.2, kind: join}]"]),
        ("paper-fig7", ["simulation.duration=0.2", "simulation.engine=numpy"]),
        ("u-trap", ["simulation.duration=0.2", "simulation.engine=auto"]),  # shapes
        ("paper-fig3", ["simulation.duration=0.2", "simulation.engine=numpy"]),
    ],
)
def test_worlds_the_blocks_do_not_know_take_every_step_on_the_full_path(
    name: str, overrides: list[str]
) -> None:
    sim = _run(prepare(name, [ENGINE, *overrides]))
    assert sim.block_steps == 0


MOVING_2ND = (
    "obstacles=[{center: [0.5, 0.5], radius: 0.1, motion: {kind: sinusoid, amplitude: [0.15, "
    "0.1], period: [2.0, 1.5], phase: [0.0, 0.0]}}, {center: [0.2, 0.3], radius: 0.05}, "
    "{center: [0.7, 0.25], radius: 0.08, motion: {kind: sinusoid, amplitude: [0.0, 0.1], "
    "period: [1.0, 1.0], phase: [0.0, 0.0]}}]"
)
SECOND_ORDER = [
    ("paper-fig7", ["simulation.duration=2.0", MOVING_2ND]),  # moving obstacles
    # a crowd among moving obstacles: steps undone for the pair filter (and the escape fan)
    (
        "paper-fig7",
        ["simulation.duration=1.0", "agents.positions=null", "agents.count=30", MOVING_2ND],
    ),
    ("paper-fig7", ["simulation.duration=3.0"]),
    ("paper-fig7", ["simulation.duration=1.0", "simulation.record_every=7"]),
    ("paper-fig7", ["simulation.duration=1.0", "avoidance.enabled=false"]),
    ("swarm-16-second-order", ["simulation.duration=1.5"]),  # pairs within reach: undone steps
    (
        "paper-fig7",
        [
            "simulation.duration=0.5",
            "domain.lengths=[1,1,1]",
            "basis.modes=8",
            "target.resolution=16",
            "agents.positions=null",
            "agents.count=6",
            "obstacles=[{center: [0.5, 0.5, 0.5], radius: 0.15}]",
        ],
    ),
]


@pytest.mark.long
@pytest.mark.parametrize(
    ("name", "overrides"),
    SECOND_ORDER,
    ids=["moving", "moving-crowd", "fig7", "fig7-every7", "fig7-plain", "swarm16", "3d"],
)
def test_second_order_blocks_equal_one_step_at_a_time(name: str, overrides: list[str]) -> None:
    fast = _run(_problem(name, overrides, True))
    slow = _run(_problem(name, overrides, False))
    assert slow.block_steps == 0
    assert fast.block_steps > 0.5 * fast.steps
    if name == "swarm-16-second-order" or len(fast.x) == 30:
        # the numpy pair filter acted on the steps the blocks left to the per-step path
        assert fast.ctrl.stats.pair_acted > 0 and fast.block_steps < fast.steps
    if fast.problem.moving:
        assert fast.ctrl.stats.tracking > 0  # type: ignore[attr-defined]
        assert fast.ctrl.stats.filter_acted > 0
    _assert_same(fast, slow)


def test_second_order_blocks_leave_a_margin_exit_to_the_per_step_path() -> None:
    runs = []
    for blocks in (True, False):
        p = _problem("paper-fig7", ["simulation.duration=0.5"], blocks)
        obs = p.obstacles
        p.initial_positions[0] = obs.centers[0] + np.array([obs.radii[0] + 0.5 * obs.margins[0], 0])
        runs.append(_run(p))
    fast, slow = runs
    assert fast.ctrl.stats.margin_exits > 0
    assert 0 < fast.block_steps < fast.steps
    _assert_same(fast, slow)


EVENTS = [
    ("paper-fig3", ["simulation.duration=1.0", "events=[{time: 0.5, kind: fail, agent: 0}]"]),
    (
        "paper-fig3",
        [
            "simulation.duration=1.0",
            "simulation.record_every=7",
            "events=[{time: 0.25, kind: fail, agent: 2}, {time: 0.5, kind: fail, agent: 0}]",
        ],
    ),
    ("paper-fig3", ["simulation.duration=1.0", "events=[{time: 0.3, kind: join}]"]),
    (
        "swarm-16-second-order",
        ["simulation.duration=1.0", "events=[{time: 0.5, kind: fail, agent: 3}]"],
    ),
    ("swarm-16-second-order", ["simulation.duration=1.0", "events=[{time: 0.3, kind: join}]"]),
]


@pytest.mark.parametrize(
    ("name", "overrides"), EVENTS, ids=["fail", "fails-every7", "join", "fail-2nd", "join-2nd"]
)
def test_blocks_run_between_events_while_every_agent_is_active(
    name: str, overrides: list[str]
) -> None:
    # before a failure (and after a join) every agent is active: those steps run in blocks,
    # which end before each event's step; the rest takes the per-step path
    fast = _run(_problem(name, overrides, True))
    slow = _run(_problem(name, overrides, False))
    assert 0 < fast.block_steps < fast.steps
    events = [e.step for e in fast.problem.events]
    if "fail" in overrides[-1]:
        assert fast.block_steps < min(events)  # none after the first failure
    else:
        assert fast.block_steps > fast.steps - min(events) - 64  # after the join
    _assert_same(fast, slow)
