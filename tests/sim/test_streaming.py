"""Streamed records: memory, files and checkpoints that do not grow with the duration."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ergocover.api import prepare
from ergocover.io.build import resolve_engine
from ergocover.io.loading import load_scenario
from ergocover.sim.engine import ProgressFn, Simulation, StopFlag
from ergocover.sim.records import (
    MAX_RECORDS,
    RECORDS,
    LargeRunWarning,
    auto_record_every,
    record_bytes,
    record_count,
)
from ergocover.sim.results import Result, load_checkpoint, load_result, save_checkpoint

CASES = [
    # record_every 7: mean controls over intervals, and a last record off the grid
    ("paper-fig3", ["simulation.duration=0.6", "simulation.record_every=7"]),
    ("paper-fig7", ["simulation.duration=0.4"]),  # second order: velocities
    ("paper-dynamic", ["simulation.duration=0.3"]),  # moving obstacles: their centres
    (
        "agent-failure",  # events: activity, parked agents, a join
        ["simulation.duration=0.9", "events.0.time=0.3", "events.1.time=0.3", "events.2.time=0.6"],
    ),
]
IDS = [c[0] for c in CASES]


def _same(a: Result, b: Result) -> None:
    arrays_a, arrays_b = a.arrays(), b.arrays()
    assert sorted(arrays_a) == sorted(arrays_b)
    for key, value in arrays_a.items():
        np.testing.assert_array_equal(arrays_b[key], value, err_msg=key)
    for key in ("phi_final", "min_clearance", "min_agent_distance", "samples_inside_obstacles"):
        assert a.summary[key] == b.summary[key], key


def _stop_at(at: int) -> tuple[StopFlag, ProgressFn]:
    flag = StopFlag()

    def progress(done: int, total: int, t: float, phi: float) -> None:
        if done >= at:
            flag.stop = True

    return flag, progress


@pytest.mark.parametrize(("name", "overrides"), CASES, ids=IDS)
def test_streamed_run_equals_in_memory_run(name: str, overrides: list[str], tmp_path: Path) -> None:
    memory = Simulation(prepare(name, overrides))
    assert memory.run()
    # windows of 5 records: many appends, and windows that end mid-block of the safety checks
    streamed = Simulation(prepare(name, overrides), tmp_path / RECORDS, chunk_records=5)
    assert streamed.run()
    _same(memory.result(), streamed.result())
    # the files are plain .npy arrays; after a checkpoint they hold every record
    streamed.state()
    positions = np.load(tmp_path / RECORDS / "positions.npy")
    assert positions.shape == memory.result().positions.shape


@pytest.mark.parametrize(("name", "overrides"), CASES, ids=IDS)
def test_resumed_streamed_run_is_bit_for_bit(
    name: str, overrides: list[str], tmp_path: Path
) -> None:
    full = Simulation(prepare(name, overrides))
    assert full.run()
    records = tmp_path / RECORDS
    first = Simulation(prepare(name, overrides), records, chunk_records=4)
    at = full.steps // 2 + 3
    flag, progress = _stop_at(at)
    assert not first.run(progress=progress, stop=flag, progress_every=1)
    save_checkpoint(tmp_path, first.state())
    first.result()  # a partial result appends its extra record; the resume drops it
    # the interrupted process went on writing records after its checkpoint (then died)
    flag.stop = False
    flag2, progress2 = _stop_at(at + 40)
    first.run(progress=progress2, stop=flag2, progress_every=1)
    first.state()
    assert np.load(records / "t.npy").shape[0] > first.k - 20
    resumed = Simulation.from_state(
        prepare(name, overrides), load_checkpoint(tmp_path), records, chunk_records=3
    )
    assert resumed.done == at
    assert resumed.run()
    _same(full.result(), resumed.result())


def test_checkpoint_holds_the_state_not_the_history(tmp_path: Path) -> None:
    sizes = []
    for duration in (0.2, 1.0):
        over = [f"simulation.duration={duration}"]
        sim = Simulation(prepare("paper-fig3", over), tmp_path / f"r{duration}")
        flag, progress = _stop_at(150)
        sim.run(progress=progress, stop=flag, progress_every=1)
        state = sim.state()
        sizes.append(sum(np.asarray(v).nbytes for v in state.values()))
        assert not any(k.startswith("records.") or k == "positions" for k in state)
    assert sizes[0] == sizes[1]
    # four agents and 50x50 modes: the controller's sums dominate, some tens of kB
    assert sizes[0] < 100_000
    # a run in memory has no other copy of its records: they are in its state
    sim = Simulation(prepare("paper-fig3", ["simulation.duration=0.2"]))
    sim.run()
    assert sim.state()["records.positions"].shape == (201, 4, 2)


def test_large_records_stay_as_the_result(tmp_path: Path) -> None:
    over = ["simulation.duration=0.3", "simulation.record_every=2"]
    memory = Simulation(prepare("paper-fig7", over))
    memory.run()
    sim = Simulation(prepare("paper-fig7", over), tmp_path / RECORDS)
    sim.run()
    sim.save(tmp_path, merge_bytes=0)  # too large to merge: records/ is the result
    assert not (tmp_path / "result.npz").exists()
    assert (tmp_path / RECORDS / "obstacle_radii.npy").exists()
    loaded = load_result(tmp_path)
    # read lazily: views of memory maps of the files, not arrays of their own
    assert isinstance(loaded.positions.base, np.memmap) and not loaded.positions.flags.owndata
    expected = memory.result()
    for key, value in expected.arrays().items():
        np.testing.assert_array_equal(loaded.arrays()[key], value, err_msg=key)
    # small records are merged into result.npz and the folder removed
    other = tmp_path / "small"
    sim = Simulation(prepare("paper-fig7", over), other / RECORDS)
    sim.run()
    sim.save(other)
    assert (other / "result.npz").exists() and not (other / RECORDS).exists()
    np.testing.assert_array_equal(load_result(other).velocities, expected.velocities)


def test_records_are_readable_while_the_run_goes(tmp_path: Path) -> None:
    sim = Simulation(prepare("paper-fig3", ["simulation.duration=0.5"]), tmp_path, 16)
    flag, progress = _stop_at(100)
    sim.run(progress=progress, stop=flag, progress_every=1)
    # records 0..95 are on disk in six full windows of 16; 96..100 wait in memory
    assert np.load(tmp_path / "positions.npy").shape == (96, 4, 2)
    assert np.load(tmp_path / "controls.npy").shape == (95, 4, 2)
    assert np.load(tmp_path / "t.npy", mmap_mode="r")[-1] == pytest.approx(0.095)


def test_resume_refuses_records_of_another_run(tmp_path: Path) -> None:
    from ergocover.core.errors import OutputError

    over = ["simulation.duration=0.3"]
    sim = Simulation(prepare("paper-fig3", over), tmp_path / "a")
    flag, progress = _stop_at(200)
    sim.run(progress=progress, stop=flag, progress_every=1)
    state = sim.state()
    short = Simulation(prepare("paper-fig3", over), tmp_path / "b")  # only its record 0
    short.state()
    with pytest.raises(OutputError, match="fewer than the 201 records"):
        Simulation.from_state(prepare("paper-fig3", over), state, tmp_path / "b")
    other = prepare("paper-fig3", [*over, "agents.positions=null", "agents.count=5"])
    with pytest.raises(OutputError, match=r"rows of shape \(4, 2\), this run records .*\(5, 2\)"):
        Simulation.from_state(other, state, tmp_path / "a")


def test_record_every_auto() -> None:
    assert auto_record_every(5000) == 1
    assert auto_record_every(MAX_RECORDS) == 1
    assert auto_record_every(MAX_RECORDS + 1) == 2
    assert auto_record_every(20_000_000) == 200
    assert record_count(20_000_000, 200) == MAX_RECORDS + 1
    assert record_count(10, 3) == 5  # 0, 3, 6, 9, 10
    s = load_scenario("paper-fig3", ["simulation.duration=20000", "simulation.force=true"])
    assert s.simulation.record_every == "auto" and s.simulation.record_interval == 200
    s = load_scenario("paper-fig3", ["simulation.record_every=3"])
    assert s.simulation.record_interval == 3
    # the stored scenario says what was run
    p = prepare("paper-fig3", ["simulation.duration=150"])
    assert p.config.record_every == 2
    assert "record_every: 2\n" in p.config.scenario_yaml


def test_large_runs_warn() -> None:
    # positions and controls of 4 agents in 2-D, t, phi, clearances, 4 obstacle centres
    assert record_bytes(10, 4, 2, 4, False, False) == 10 * (2 * 64 + 32 + 64)
    with pytest.warns(LargeRunWarning, match=r"records 6,000,001 samples .* 1\.3 GB"):
        Simulation(
            prepare(
                "paper-fig3",
                [
                    "agents.positions=null",
                    "agents.count=4",
                    "basis.modes=4",
                    "simulation.duration=6000",
                    "simulation.record_every=1",
                ],
            )
        )


def test_auto_engine_is_compiled_when_numba_imports() -> None:
    pytest.importorskip("numba")
    assert resolve_engine("auto") == ("numba", None)
    assert resolve_engine("numpy") == ("numpy", None)
    problem = prepare("paper-fig3")
    assert problem.scenario.simulation.engine == "auto"
    assert problem.controller.kernel == "numba"  # type: ignore[attr-defined]
    assert problem.engine_notice is None
    assert "engine: numba\n" in problem.config.scenario_yaml


def test_auto_engine_falls_back_with_one_notice(tmp_path: Path) -> None:
    # a process in which `import numba` fails, as without the package
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "from ergocover.cli import main\n"
        f"sys.argv = ['ergocover', 'run', 'paper-fig3', '--out', {str(tmp_path)!r}, "
        "'--no-plots', '--set', 'simulation.duration=0.05']\n"
        "main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "running the numpy engine" in notes[0]
    assert "engine: numpy\n" in (tmp_path / "scenario.yaml").read_text()


def test_records_that_do_not_fit_the_disk_are_refused(tmp_path: Path) -> None:
    from ergocover.core.errors import OutputError
    from ergocover.sim.records import check_record_disk, free_disk

    # 10,000,001 records of 32 kB (1000 agents in 2-D) on a disk with 10 GB free
    nbytes = record_bytes(10_000_001, 1000, 2, 4, False, False)
    with pytest.raises(OutputError) as info:
        check_record_disk(nbytes, 10_000_001, 10_000_000, 1, tmp_path / "new", "big", 10 * 2**30)
    msg = str(info.value)
    assert msg.startswith("big: needs about 298.9 GB of disk space for its 10,000,001 records")
    assert "10.0 GB free" in msg and "fewer agents or a shorter simulation.duration" in msg
    every = int(msg.split("record_every >= ")[1].split()[0])
    assert record_bytes(record_count(10_000_000, every), 1000, 2, 4, False, False) <= 10 * 2**30
    check_record_disk(nbytes, 10_000_001, 10_000_000, 1, tmp_path, "big", nbytes)  # just fits
    free = free_disk(tmp_path / "does" / "not" / "exist")  # asks the nearest existing parent
    assert free is not None and free > 0


def test_memory_check_counts_the_resident_window_of_streamed_runs() -> None:
    from ergocover.api import check_run_memory
    from ergocover.core.errors import ConfigurationError

    # 1000 agents, every step of 1e7: 3e2 GB of records; in memory that is refused, streamed
    # only a window and at most MERGE_BYTES at the end are held
    over = ["agents.positions=null", "agents.count=1000", "basis.modes=4"]
    over += ["simulation.duration=10000", "simulation.record_every=1"]
    problem = prepare("paper-fig3", over)
    with pytest.raises(ConfigurationError, match="needs about"):
        check_run_memory(problem)
    check_run_memory(problem, streamed=True)


def _moving_shapes(order: str) -> dict[str, object]:
    return {
        "name": f"streamed-shapes-{order}",
        "basis": {"modes": 8},
        "target": {"resolution": 30},
        "agents": {"positions": [[0.1, 0.1], [0.9, 0.9], [0.1, 0.9]], "dynamics": order},
        "obstacles": [
            {
                "shape": "rectangle",
                "center": [0.5, 0.5],
                "size": [0.2, 0.08],
                "angle": 0.4,
                "margin": 0.02,
                "motion": {"kind": "sinusoid", "amplitude": [0.2, 0.0], "period": [2.0, 1.0]},
            },
            {"center": [0.3, 0.7], "radius": 0.05},
        ],
        "simulation": {"dt": 0.004, "duration": 1.0, "record_every": 3},
    }


@pytest.mark.parametrize("case", ["map-office", "first-order", "second-order"])
def test_streamed_shapes_and_map_frame_equal_in_memory(case: str, tmp_path: Path) -> None:
    """Moving shapes record their translations, and a map's results are in its frame, whether
    the records stream to disk in windows or stay in memory."""
    from ergocover.io.build import build_problem
    from ergocover.io.loading import scenario_from_dict

    def problem() -> object:
        if case == "map-office":
            return prepare(case, ["simulation.duration=4.0", "simulation.record_every=2"])
        return build_problem(scenario_from_dict(_moving_shapes(case)))

    memory = Simulation(problem())  # type: ignore[arg-type]
    assert memory.run()
    streamed = Simulation(problem(), tmp_path / RECORDS, chunk_records=4)  # type: ignore[arg-type]
    assert streamed.run()
    a, b = memory.result(), streamed.result()
    _same(a, b)
    if case == "map-office":
        assert a.origin is not None and np.all(a.origin[:2] < 0)
        # positions are in the map's frame: inside [origin, origin + lengths]
        assert a.domain is not None
        lo, hi = a.origin[:2], a.origin[:2] + a.domain.lengths
        assert np.all(a.positions >= lo) and np.all(a.positions <= hi)
    else:
        assert a.shape_offsets is not None and a.shape_offsets.shape[:2] == (a.t.size, 1)
        assert np.ptp(a.shape_offsets[:, 0, 0]) > 0.0
    # the stopped run's partial result has the same frame and translations
    flag, progress = _stop_at(memory.steps // 2 + 1)
    part = Simulation(problem(), tmp_path / "part", chunk_records=4)  # type: ignore[arg-type]
    assert not part.run(progress=progress, stop=flag, progress_every=1)
    p = part.result()
    n = p.t.size
    np.testing.assert_array_equal(p.positions[: n - 1], a.positions[: n - 1])
