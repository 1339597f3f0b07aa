"""Checkpoints: an interrupted and resumed run equals an uninterrupted one, bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ergocover.api import prepare
from ergocover.sim.engine import Simulation, StopFlag

CASES = [
    ("paper-fig3", ["simulation.duration=0.6", "simulation.record_every=7"]),
    ("paper-fig7", ["simulation.duration=1.5"]),
    (
        "agent-failure",
        ["simulation.duration=0.9", "events.0.time=0.3", "events.1.time=0.3", "events.2.time=0.6"],
    ),
]


def _interrupted(name: str, overrides: list[str], at: int) -> Simulation:
    sim = Simulation(prepare(name, overrides))
    flag = StopFlag()

    # the engine calls progress(done, steps, t, phi); this one only needs done
    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        if done >= at:
            flag.stop = True

    assert not sim.run(progress=progress, stop=flag, progress_every=1)
    assert sim.done == at
    state = {k: np.array(v) for k, v in sim.state().items()}  # as if saved and reloaded
    resumed = Simulation.from_state(prepare(name, overrides), state)
    assert resumed.run()
    return resumed


@pytest.mark.parametrize(("name", "overrides"), CASES, ids=[c[0] for c in CASES])
def test_resume_is_bit_for_bit(name: str, overrides: list[str]) -> None:
    full = Simulation(prepare(name, overrides))
    assert full.run()
    a = full.result()
    b = _interrupted(name, overrides, at=full.steps // 2 + 3).result()
    for key, value in a.arrays().items():
        np.testing.assert_array_equal(b.arrays()[key], value, err_msg=key)
    for key in ("phi_final", "min_clearance", "safety_filter_acted", "samples_inside_obstacles"):
        assert a.summary[key] == b.summary[key], key


def test_partial_result_is_valid() -> None:
    sim = Simulation(prepare("paper-fig3", ["simulation.duration=1.0"]))
    flag = StopFlag()
    flag.stop = False

    # the engine calls progress(done, steps, t, phi); this one only needs done
    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        if done == 250:
            flag.stop = True

    sim.run(progress=progress, stop=flag, progress_every=50)
    res = sim.result()
    assert res.summary["complete"] is False and res.summary["steps_completed"] == 250
    assert res.positions.shape == (251, 4, 2) and np.all(np.isfinite(res.positions))


# --------------------------------------------------------------------------- damaged checkpoints
def _checkpointed(folder: Path, at: int = 120) -> Simulation:
    from ergocover.sim.results import save_checkpoint, save_result

    sim = Simulation(prepare("paper-fig3", ["simulation.duration=0.3"]))
    flag = StopFlag()

    def progress(done: int, total: int, t: float, phi: float) -> None:
        flag.stop = done >= at

    sim.run(progress=progress, stop=flag, progress_every=10)
    save_result(sim.result(), folder)
    save_checkpoint(folder, sim.state())
    return sim


def _fresh_state() -> dict[str, np.ndarray]:
    return Simulation(prepare("paper-fig3", ["simulation.duration=0.3"])).state()


def _as_single_npy(path: Path, array: np.ndarray) -> None:
    """Replace ``path`` by a plain ``.npy`` file (not an archive)."""
    np.save(path.with_suffix(".npy"), array)
    path.with_suffix(".npy").rename(path)


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda p, s: p.write_bytes(p.read_bytes()[:4000]), "not a complete zip archive"),
        (lambda p, s: p.write_bytes(b""), "the file is empty"),
        (
            lambda p, s: np.savez(p, **{**s, "x": np.array([None], dtype=object)}),
            "pickled Python objects",
        ),
        (lambda p, s: np.savez(p, **{**s, "x": s["x"][:2]}), "'x' has shape (2, 2)"),
        (lambda p, s: np.savez(p, **{**s, "active": s["x"]}), "'active' has shape"),
        (
            lambda p, s: np.savez(p, **{**s, "done": np.asarray(1.5)}),
            "'done' holds float64 values, this run needs int64",
        ),
        (lambda p, s: np.savez(p, **{k: v for k, v in s.items() if k != "k"}), "'k' is missing"),
        (
            lambda p, s: _as_single_npy(p, s["x"]),
            "a single .npy array",
        ),
        (lambda p, s: p.write_bytes(bytes(range(256)) * 8), "it is not an .npz file"),
        (lambda p, s: p.write_text("done: 12\n"), "it is not an .npz file"),
    ],
    ids=[
        "truncated",
        "empty",
        "pickled",
        "shape",
        "other array",
        "kind",
        "missing",
        "npy",
        "random bytes",
        "text",
    ],
)
def test_damaged_checkpoint_is_named_not_pickle_advice(
    tmp_path: Path, damage: Any, reason: str
) -> None:
    from ergocover.core.errors import OutputError
    from ergocover.sim.results import CHECKPOINT, load_checkpoint

    folder = tmp_path / "run"
    sim = _checkpointed(folder)
    damage(folder / CHECKPOINT, {k: np.asarray(v) for k, v in sim.state().items()})
    with pytest.raises(OutputError) as info:
        load_checkpoint(folder, _fresh_state())
    message = str(info.value)
    assert "the checkpoint is damaged" in message and reason in message, message
    assert "allow_pickle" not in message and "\n" not in message
    assert f"ergocover run {folder / 'scenario.yaml'} --out {folder} --force" in message


def test_good_checkpoint_fits_its_run(tmp_path: Path) -> None:
    from ergocover.sim.results import load_checkpoint

    sim = _checkpointed(tmp_path / "run")
    state = load_checkpoint(tmp_path / "run", _fresh_state())
    assert int(state["done"]) == sim.done == 120


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ergocover", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.long
def test_resume_refuses_options_that_would_be_ignored(tmp_path: Path) -> None:
    _checkpointed(tmp_path / "run")
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()}
    for extra, named in [
        (["--set", "simulation.duration=1"], "--set"),
        (["--out", "other"], "--out"),
        (["--seed", "3"], "--seed"),
        (["paper-fig4"], "SCENARIO"),
        (["paper-fig4", "--set", "agents.u_max=3"], "SCENARIO and --set"),
    ]:
        r = _cli("run", *extra, "--resume", "run", "-q", cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert r.stderr.startswith(f"error: --resume run: {named} cannot be combined"), r.stderr
        assert "ergocover run run/scenario.yaml --out NEW_DIR" in r.stderr
    assert not (tmp_path / "other").exists()
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()} == before
    r = _cli("run", "--resume", "run", "-q", "--no-plots", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["complete"] is True


def test_resume_needs_the_scenario_of_the_run(tmp_path: Path) -> None:
    _checkpointed(tmp_path / "run")
    (tmp_path / "run" / "scenario.yaml").unlink()
    r = _cli("run", "--resume", "run", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("error: run/scenario.yaml: missing; the run cannot be resumed")


def test_a_checkpoint_of_an_earlier_version_without_the_failed_agents_count_resumes() -> None:
    # failed_inside_obstacles is newer than the first checkpoints: absent, it starts at 0
    overrides = ["simulation.duration=0.05"]
    sim = Simulation(prepare("paper-fig3", overrides))
    flag = StopFlag()

    def progress(done: int, _total: int, _t: float, _phi: float) -> None:
        flag.stop = done >= 20

    assert not sim.run(progress=progress, stop=flag, progress_every=1)
    state = {k: np.array(v) for k, v in sim.state().items() if k != "inside_failed"}
    resumed = Simulation.from_state(prepare("paper-fig3", overrides), state)
    assert resumed.run()
    assert resumed.summary(resumed.result()).failed_inside_obstacles == 0
