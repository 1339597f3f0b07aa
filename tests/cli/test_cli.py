"""The real ``ergocover`` command, run in a subprocess in tmp_path."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

CLI = [sys.executable, "-m", "ergocover"]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )


@pytest.mark.long
def test_run_writes_every_file(tmp_path: Path) -> None:
    r = run_cli("run", "paper-fig3", "--set", "simulation.duration=0.2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out" / "paper-fig3"
    for name in ("result.npz", "scenario.yaml", "summary.json", "snapshots.png", "metric.png"):
        assert (out / name).stat().st_size > 0, name
    with np.load(out / "result.npz") as d:
        assert d["positions"].shape == (201, 4, 2)
        assert d["controls"].shape == (200, 4, 2)
        assert d["obstacle_centers"].shape == (201, 4, 2)
        assert d["obstacle_radii"].shape == (4,)
        assert d["clearance"].shape == (201,)
        assert np.isnan(d["phi"][0]) and d["t"][0] == 0.0
        first = {k: d[k] for k in d.files}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples_inside_obstacles"] == 0
    assert summary["complete"] is True
    assert "phi(T)=" in r.stdout
    # re-running the saved scenario gives the same arrays
    r2 = run_cli("run", str(out / "scenario.yaml"), "--out", "again", "-q", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    with np.load(tmp_path / "again" / "result.npz") as d:
        for k, v in first.items():
            np.testing.assert_array_equal(d[k], v, err_msg=k)
    # existing result needs --force
    r3 = run_cli("run", "paper-fig3", "--set", "simulation.duration=0.01", cwd=tmp_path)
    assert r3.returncode == 2 and "--force" in r3.stderr and "Traceback" not in r3.stderr
    # plot redraws from the saved result
    (out / "metric.png").unlink()
    r4 = run_cli("plot", str(out), cwd=tmp_path)
    assert r4.returncode == 0 and (out / "metric.png").exists()


def test_validate_and_scenarios(tmp_path: Path) -> None:
    r = run_cli("scenarios", cwd=tmp_path)
    assert r.returncode == 0
    assert {line.split()[0] for line in r.stdout.splitlines()} >= {
        "paper-fig3",
        "paper-fig4",
        "paper-fig9",
    }
    r = run_cli("validate", "paper-fig9", cwd=tmp_path)
    assert r.returncode == 0 and "valid" in r.stdout
    r = run_cli("scenarios", "--show", "paper-fig4", cwd=tmp_path)
    assert "enabled: false" in r.stdout


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (
            "agents: {positions: [[0.5, 0.5]]}\nobstacles: [{center: [0.5, 0.5], radius: 0.1}]\n",
            "inside the margin",
        ),
        ("agents: [unclosed\n", "YAML syntax error at line"),
        ("agnets: {count: 2}\n", "did you mean 'agents'"),
        ("", "empty"),
        ("agents: {count: 2, u_max: -1}\n", "agents.u_max"),
    ],
)
def test_bad_files_get_clear_errors(tmp_path: Path, content: str, fragment: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(content)
    for cmd in ("validate", "run"):
        r = run_cli(cmd, str(p), cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert fragment in r.stderr
        assert "Traceback" not in r.stderr
        assert r.stderr.startswith("error:")


def test_unknown_scenario_name(tmp_path: Path) -> None:
    r = run_cli("run", "paper-fig99", cwd=tmp_path)
    assert r.returncode == 2
    assert "not a built-in scenario" in r.stderr and "paper-fig3" in r.stderr


def test_run_reports_the_closest_agents_and_warns_below_the_keepout(tmp_path: Path) -> None:
    # the report line names the closest agents; a real run without close samples prints no
    # warning (whether a chaotic run has close samples differs across CPUs: the warning itself
    # is tested on constructed summaries below)
    r = run_cli("run", "paper-fig3", "--no-plots", "--set", "simulation.duration=0.3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "out" / "paper-fig3" / "summary.json").read_text())
    assert f"closest agents={summary['min_agent_distance']:.4f}" in r.stdout
    assert "warning:" not in r.stderr


def _summary(**changes: object) -> dict[str, object]:
    s: dict[str, object] = {
        "min_clearance": 0.03,
        "min_agent_distance": 0.05,
        "samples_inside_obstacles": 0,
        "cornered": 0,
        "samples_below_agent_keepout": 0,
        "pair_conflicts": 0,
    }
    s.update(changes)
    return s


def test_run_warnings_name_each_broken_figure() -> None:
    from ergocover.cli._report import run_warnings

    assert run_warnings(_summary(), 0.01) == []
    (below,) = run_warnings(
        _summary(samples_below_agent_keepout=7, pair_conflicts=2, min_agent_distance=0.015), 0.01
    )
    assert below.startswith("7 agent-steps closer than the agents' keep-out distance")
    assert "closest 0.015" in below and "could not resolve: 2" in below
    (pairs,) = run_warnings(_summary(pair_conflicts=3), 0.01)
    assert pairs.startswith("3 agent pairs the pair filter could not keep apart")
    (corner,) = run_warnings(_summary(cornered=4, min_clearance=0.005), 0.01)
    assert "4 agent-steps cornered" in corner and "inside the margin 0.01" in corner
    inside = run_warnings(_summary(samples_inside_obstacles=2, min_clearance=-0.001), 0.01)
    assert len(inside) == 1 and inside[0].startswith("2 agent-steps inside an obstacle")
    # found by a trial: paper-fig4 and the peers blamed a failed agent and a moving obstacle
    # with neither in the run; the cause is named only when both are there
    give_way = "a failed agent cannot give way to a moving obstacle"
    assert give_way not in inside[0]
    for moving, failures in ((True, 0), (False, 2)):
        s = _summary(samples_inside_obstacles=2, min_clearance=-0.001, moving_obstacles=moving)
        assert give_way not in run_warnings(s, 0.01, failures)[0]
    s = _summary(samples_inside_obstacles=2, min_clearance=-0.001, moving_obstacles=True)
    assert give_way in run_warnings(s, 0.01, 2)[0]


def test_broken_promise_names_each_promise_a_safe_run_broke() -> None:
    from ergocover.cli._report import broken_promise

    full = _summary(samples_outside_domain=0, agent_keepout=0.02)
    assert broken_promise(full, promised=True) is None
    line = broken_promise(
        {
            **full,
            "samples_inside_obstacles": 5,
            "min_clearance": -0.0125,
            "samples_outside_domain": 2,
            "samples_below_agent_keepout": 3,
            "min_agent_distance": 0.015,
        },
        promised=True,
    )
    assert line is not None and "\n" not in line
    assert line.startswith("safety promise broken (avoidance is on): ")
    assert "5 agent-steps inside an obstacle, min clearance -0.0125" in line
    assert "2 agent-steps outside the domain" in line
    assert "3 agent-steps closer than the agents' keep-out 0.02, closest 0.015" in line
    # the baseline without avoidance promises nothing
    bad = {**full, "samples_inside_obstacles": 5, "samples_outside_domain": 2}
    assert broken_promise(bad, promised=False) is None
    # failed agents run over by a moving obstacle are not steered: warned about, no promise
    failed = {**full, "samples_inside_obstacles": 4, "failed_inside_obstacles": 4}
    assert broken_promise(failed, promised=True) is None
    some = broken_promise({**failed, "samples_inside_obstacles": 6}, promised=True)
    assert some is not None and "2 agent-steps inside an obstacle" in some
    # no keep-out between agents (inter-agent avoidance off): no pair promise
    assert (
        broken_promise({**full, "agent_keepout": 0.0, "samples_below_agent_keepout": 3}, True)
        is None
    )


def _resumable(root: Path, scenario: str, counter: str, value: int) -> Path:
    """A partial run of ``scenario`` whose checkpoint says ``value`` agent-steps broke the
    promise that the engine's ``counter`` counts (a constructed violation: no chaotic run)."""
    from ergocover.api import prepare
    from ergocover.sim.engine import Simulation, StopFlag
    from ergocover.sim.results import save_checkpoint, save_result

    sim = Simulation(prepare(scenario, ["simulation.duration=0.1"]))
    flag = StopFlag()

    def stop(done: int, total: int, t: float, phi: float) -> None:
        flag.stop = done >= 50

    sim.run(progress=stop, stop=flag, progress_every=50)
    save_result(sim.result(), root)
    state = sim.state()
    state[counter] = np.asarray(value)
    save_checkpoint(root, state)
    return root


@pytest.mark.parametrize(
    ("counter", "says"),
    [
        ("inside", "7 agent-steps inside an obstacle"),
        ("outside", "7 agent-steps outside the domain"),
        ("below_agent", "7 agent-steps closer than the agents' keep-out 0.02"),
    ],
)
def test_a_safe_run_that_broke_a_promise_exits_3_with_one_line(
    tmp_path: Path, counter: str, says: str
) -> None:
    part = _resumable(tmp_path / "part", "paper-fig3", counter, 7)
    r = run_cli("run", "--resume", "part", "--no-plots", cwd=tmp_path)
    assert r.returncode == 3, r.stderr
    (line,) = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert line.startswith("error: safety promise broken (avoidance is on): ") and says in line
    # the result is written all the same
    assert json.loads((part / "summary.json").read_text())["complete"]


def test_the_baseline_without_avoidance_promises_nothing(tmp_path: Path) -> None:
    _resumable(tmp_path / "part", "paper-fig4", "inside", 7)
    r = run_cli("run", "--resume", "part", "--no-plots", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "safety promise" not in r.stderr
    assert "warning: " in r.stderr and "agent-steps inside an obstacle" in r.stderr


def test_run_warns_when_samples_are_inside_an_obstacle(tmp_path: Path) -> None:
    # failed agents cannot give way to a moving obstacle: counted, shown and warned about
    events = (
        "events=[{time: 0.5, kind: fail, agent: 0}, {time: 0.5, kind: fail, agent: 3},"
        " {time: 1.0, kind: join}, {time: 1.2, kind: join}]"
    )
    r = run_cli(
        "run",
        "paper-dynamic",
        "--no-plots",
        *("--set", "agents.positions=null", "--set", "agents.count=12"),
        *("--set", "simulation.duration=2.0", "--set", "simulation.engine=numpy"),
        *("--set", events),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    inside = json.loads((tmp_path / "out" / "paper-dynamic" / "summary.json").read_text())[
        "samples_inside_obstacles"
    ]
    assert inside > 0
    assert f"inside obstacles={inside}" in r.stdout
    assert f"warning: {inside} agent-steps inside an obstacle" in r.stderr
    assert "a failed agent cannot give way to a moving obstacle" in r.stderr


def test_run_help_is_complete(tmp_path: Path) -> None:
    r = run_cli("run", "--help", cwd=tmp_path)
    for flag in ("--out", "--seed", "--set", "--quiet", "--force"):
        assert flag in r.stdout


# --------------------------------------------------------------------------- help texts
COMMANDS = ("run", "validate", "scenarios", "plot", "summary", "animate")


@pytest.mark.parametrize("command", [None, *COMMANDS], ids=["top", *COMMANDS])
def test_every_help_text(tmp_path: Path, command: str | None) -> None:
    """No text lost to the help formatter: "[video]" and "[default: ...]" are shown, and no
    sentence ends in " ." where a bracketed part vanished."""
    args = ["--help"] if command is None else [command, "--help"]
    r = subprocess.run(
        [*CLI, *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "COLUMNS": "200"},  # one line per option: nothing split
    )
    assert r.returncode == 0, r.stderr
    text = r.stdout
    assert "Usage:" in text
    for line in text.splitlines():
        assert not re.search(r"\s\.(\s|$)", line), f"{command}: a lost bracket in {line!r}"
        assert "[]" not in line and "()" not in line, line
    expected = {
        "run": ["Output folder [default: out/<scenario>].", "[default: paper-fig3]"],
        "animate": [
            "pip install 'ergocover[video]'",
            "Output file [default: DIR/animation.mp4 or .gif].",
            "[default: mp4 if the video extra is installed, else gif]",
        ],
    }
    for fragment in expected.get(command or "", []):
        assert fragment in " ".join(text.split()), (command, fragment)


# --------------------------------------------------------------------------- read-back errors
# Each case: a damaged result folder, a run that cannot finish, or a refused option, through the
# real command. Each is a row of the "Result folders, ..." section of docs/errors.md (the test
# checks it is there); ERGOCOVER_WRITE_ERRORS_MD=1 rewrites the row's full message from this run.
ERRORS_MD = Path(__file__).resolve().parents[2] / "docs" / "errors.md"
SECTION = "## Result folders, runs that end early, and the machine"
SHORT = ["--set", "simulation.duration=0.2"]


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete result folder of a short paper-fig3 run, written by the real command."""
    root = tmp_path_factory.mktemp("result")
    r = run_cli("run", "paper-fig3", "--out", "res", "-q", *SHORT, cwd=root)
    assert r.returncode == 0, r.stderr
    return root / "res"


@pytest.fixture(scope="module")
def partial_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A partial result with its checkpoint, as an interrupted run leaves it."""
    from ergocover.api import prepare
    from ergocover.sim.engine import Simulation, StopFlag
    from ergocover.sim.results import save_checkpoint, save_result

    root = tmp_path_factory.mktemp("partial") / "part"
    sim = Simulation(prepare("paper-fig3", ["simulation.duration=0.4"]))
    flag = StopFlag()

    def stop(done: int, total: int, t: float, phi: float) -> None:
        flag.stop = done >= 150

    sim.run(progress=stop, stop=flag, progress_every=50)
    save_result(sim.result(), root)
    save_checkpoint(root, sim.state())
    return root


@contextmanager
def tmpfs(path: Path, size_kb: int, readonly: bool = False) -> Iterator[Path]:
    """A real small (or read-only) file system at ``path``; skips where mounting is not
    allowed (it needs root)."""
    path.mkdir(parents=True, exist_ok=True)
    opts = f"size={size_kb}k" + (",ro" if readonly else "")
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()}); needs root")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _pages(*paths: Path) -> int:
    return sum(-(-p.stat().st_size // 4096) for p in paths)


def _truncate(p: Path, n: int = 2000) -> None:
    p.write_bytes(p.read_bytes()[:n])


def _other_run_summary(res: Path) -> None:
    s = json.loads((res / "summary.json").read_text())
    s["steps_completed"] = 123
    (res / "summary.json").write_text(json.dumps(s))


def _wrong_arrays(res: Path) -> None:
    with np.load(res / "result.npz") as d:
        arrays = {k: d[k] for k in d.files}
    arrays["positions"] = arrays["positions"][:, :, :1]
    np.savez(res / "result.npz", **arrays)


def _nan_in(key: str, index: tuple[int, ...]) -> Callable[[Path], None]:
    """Put a NaN into one array of result.npz where a run writes a number."""

    def damage(res: Path) -> None:
        with np.load(res / "result.npz") as d:
            arrays = {k: d[k] for k in d.files}
        arrays[key][index] = np.nan
        np.savez(res / "result.npz", **arrays)

    return damage


def _reduced_summary(res: Path) -> None:
    (res / "summary.json").write_text('{"scenario": "x"}')


def _density_file(tmp: Path) -> list[str]:
    (tmp / "map.npy").write_bytes(b"")
    (tmp / "map.yaml").write_text(
        "agents: {positions: [[0.1, 0.1]]}\n"
        "target: {resolution: 16, density: {kind: image, path: map.npy}}\n"
        "basis: {modes: 8}\n"
    )
    return ["validate", "map.yaml"]


Setup = Callable[[Path, Path, Path], list[str]]


def _then(action: Callable[[], object], args: list[str]) -> list[str]:
    """Do ``action`` (damage a file), then return the command line ``args``."""
    action()
    return args


def _c(fn: Callable[[Path], Any], *args: str) -> Setup:
    """A setup that changes the result folder with ``fn``, then runs ``args``."""
    return lambda tmp, res, part: (fn(res), list(args))[1]


# (case, setup(tmp, res, part) -> CLI args, fragment of the message)
READBACK: list[tuple[str, Setup, str]] = [
    (
        "`plot` on a truncated result.npz",
        _c(lambda res: _truncate(res / "result.npz"), "plot", "res"),
        "res/result.npz: damaged, it is not a complete zip archive",
    ),
    (
        "`animate` on a truncated result.npz",
        _c(lambda res: _truncate(res / "result.npz"), "animate", "res"),
        "res/result.npz: damaged, it is not a complete zip archive",
    ),
    (
        "`plot` on a result.npz with arrays of the wrong shape",
        _c(_wrong_arrays, "plot", "res"),
        "'positions' has shape",
    ),
    (
        "`summary` on a corrupt summary.json",
        _c(lambda res: (res / "summary.json").write_text('{"a":'), "summary", "res"),
        "res/summary.json: damaged, not valid JSON",
    ),
    (
        "`plot` on a corrupt summary.json",
        _c(lambda res: (res / "summary.json").write_text("[1, 2"), "plot", "res"),
        "res/summary.json: damaged, not valid JSON",
    ),
    (
        # found by a trial: the NaN was drawn as a gap in phi(t) without a word
        "`plot` on a result.npz with a NaN in phi",
        _c(_nan_in("phi", (3,)), "plot", "res"),
        "res/result.npz: damaged, 'phi' holds nan at record 3",
    ),
    (
        # found by a trial: the agent's path was viewed with a hole
        "`view` on a result.npz with a NaN in an active agent's position",
        _c(_nan_in("positions", (5, 1, 0)), "view", "res"),
        "res/result.npz: damaged, 'positions' holds [nan, ",
    ),
    (
        # found by a trial: printed as if it were a run's summary
        "`summary` on a summary.json reduced to its scenario",
        _c(_reduced_summary, "summary", "res"),
        "res/summary.json: damaged, it lacks complete, dynamics, n_agents",
    ),
    (
        "`plot` on a summary.json reduced to its scenario",
        _c(_reduced_summary, "plot", "res"),
        "res/summary.json: damaged, it lacks complete, dynamics, n_agents",
    ),
    (
        "`view` on a summary.json reduced to its scenario",
        _c(_reduced_summary, "view", "res"),
        "res/summary.json: damaged, it lacks complete, dynamics, n_agents",
    ),
    (
        "`summary` without summary.json",
        _c(lambda res: (res / "summary.json").unlink(), "summary", "res"),
        "no summary.json here",
    ),
    (
        "result.npz and summary.json of different runs",
        _c(_other_run_summary, "plot", "res"),
        "are from different runs",
    ),
    (
        "`plot` with scenario.yaml missing",
        _c(lambda res: (res / "scenario.yaml").unlink(), "plot", "res"),
        "res/scenario.yaml: missing; it holds the scenario of the result",
    ),
    (
        "`plot` with a broken scenario.yaml",
        _c(lambda res: (res / "scenario.yaml").write_text("domain: [\n"), "plot", "res"),
        "res/scenario.yaml: damaged, YAML syntax error at line 2",
    ),
    (
        "`animate --out` through a regular file",
        lambda tmp, res, part: (
            (tmp / "file").write_text("x"),
            ["animate", "res", "--out", "file/a.gif"],
        )[1],
        "file/a.gif: cannot write there (file is a file, not a folder)",
    ),
    (
        "damaged checkpoint.npz on `--resume`",
        lambda tmp, res, part: _then(
            lambda: _truncate(part / "checkpoint.npz", 3000),
            ["run", "--resume", str(part.name)],
        ),
        "the checkpoint is damaged (it is not a complete zip archive",
    ),
    (
        "checkpoint.npz of another run on `--resume`",
        lambda tmp, res, part: (
            shutil.copy(res / "result.npz", part / "checkpoint.npz"),
            ["run", "--resume", str(part.name)],
        )[1],
        "the checkpoint is damaged ('x' is missing)",
    ),
    (
        "`--set` with `--resume`",
        lambda tmp, res, part: ["run", "--resume", "part", "--set", "simulation.duration=9"],
        "--resume part: --set cannot be combined with --resume",
    ),
    (
        "`--out` (and a scenario) with `--resume`",
        lambda tmp, res, part: ["run", "paper-fig3", "--resume", "part", "--out", "elsewhere"],
        "SCENARIO and --out cannot be combined with --resume",
    ),
    (
        "a run that needs more memory than the machine has",
        # the records stream to disk, so it is the controller's tables that do not fit:
        # 100,000 agents x 100^2 modes (a long run of a small team no longer needs the memory)
        lambda tmp, res, part: [
            "run",
            "paper-fig3",
            "--set",
            "simulation.duration=0.01",
            "--set",
            "agents.count=100000",
            "--set",
            "agents.positions=null",
            "--set",
            "basis.modes=100",
            # 100,000 agents do not fit the unit square their keep-out (0.02) apart: no pairs
            "--set",
            "avoidance.inter_agent=false",
        ],
        "of memory (recorded steps",
    ),
    (
        "a control character in a scenario file",
        lambda tmp, res, part: ((tmp / "nul.yaml").write_bytes(b"\x00"), ["validate", "nul.yaml"])[
            1
        ],
        "YAML syntax error at character 1: unacceptable character #x0000",
    ),
    (
        "an empty density .npy",
        lambda tmp, res, part: _density_file(tmp),
        "is not a readable .npy array (the file is empty)",
    ),
]


def _section_rows(section: str = SECTION) -> dict[str, str]:
    text = ERRORS_MD.read_text()
    assert section in text, f"docs/errors.md has no section {section!r}"
    body = text.split(section, 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in body.splitlines():
        if line.startswith("| ") and not line.startswith("| case") and not line.startswith("|---"):
            rows[line.split(" | ")[0][2:]] = line
    return rows


def record_row(
    case: str, fragment: str, message: str, tmp: Path, exit_code: int = 2, section: str = SECTION
) -> None:
    """Check ``case`` has its row in the table of ``section`` of docs/errors.md (or write it,
    when asked to)."""
    msg = message.strip().replace(f"{tmp}/", "").replace("\n", "<br>").replace("|", "\\|")
    row = f"| {case} | `{fragment}` | {exit_code} | {msg} |"
    if os.environ.get("ERGOCOVER_WRITE_ERRORS_MD"):
        text = ERRORS_MD.read_text()
        old = _section_rows(section).get(case)
        if old is not None:
            text = text.replace(old, row)
        else:
            head, tail = text.split(section, 1)
            start = tail.index("|---")
            table_end = tail.find("\n\n", start)
            table_end = len(tail.rstrip("\n")) if table_end < 0 else table_end
            text = head + section + tail[:table_end] + "\n" + row + tail[table_end:]
        ERRORS_MD.write_text(text)
    rows = _section_rows(section)
    assert case in rows, (
        f"docs/errors.md: no row for {case!r}; run with ERGOCOVER_WRITE_ERRORS_MD=1"
    )
    assert f"`{fragment}`" in rows[case], rows[case]


@pytest.mark.parametrize(("case", "setup", "fragment"), READBACK, ids=[c[0] for c in READBACK])
def test_readback_errors(
    tmp_path: Path, result_dir: Path, partial_dir: Path, case: str, setup: Setup, fragment: str
) -> None:
    res, part = tmp_path / "res", tmp_path / "part"
    shutil.copytree(result_dir, res)
    shutil.copytree(partial_dir, part)
    r = run_cli(*setup(tmp_path, res, part), cwd=tmp_path)
    assert r.returncode == 2, (case, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stderr.startswith("error: "), r.stderr
    assert fragment in r.stderr, (case, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "allow_pickle" not in r.stderr
    record_row(case, fragment, r.stderr, tmp_path)


def test_memory_refusal_writes_nothing(tmp_path: Path) -> None:
    # every step recorded: 3e2 GB of records, which stream to the disk (the memory stays flat),
    # more than the disk has
    big = ["--set", "simulation.duration=10000", "--set", "agents.count=1000"]
    big += ["--set", "agents.positions=null", "--set", "simulation.record_every=1"]
    for cmd in (["run", "paper-fig3", "--out", "big"], ["validate", "paper-fig3"]):
        r = run_cli(*cmd, *big, cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert "needs about" in r.stderr and "simulation.record_every >=" in r.stderr, r.stderr
        assert "fewer agents" in r.stderr and "shorter simulation.duration" in r.stderr
    assert not (tmp_path / "big").exists()


def test_animate_on_a_read_only_file_system(tmp_path: Path, result_dir: Path) -> None:
    with tmpfs(tmp_path / "ro", 64, readonly=True):
        for out in ("ro/a.gif", "ro/a.mp4", "ro"):
            r = run_cli("animate", str(result_dir), "--out", out, cwd=tmp_path)
            assert r.returncode == 2, r.stderr
            reason = "the file system is read-only"
            assert r.stderr == f"error: {out}: cannot write there ({reason}); nothing written\n"
        record_row(
            "`animate --out` on a read-only file system",
            "the file system is read-only",
            r.stderr,
            tmp_path,
        )


def test_disk_full_while_drawing_says_what_was_written(tmp_path: Path, result_dir: Path) -> None:
    """A real full disk: a tmpfs just large enough for the result files, not the figures."""
    files = [result_dir / n for n in ("result.npz", "scenario.yaml", "summary.json")]
    spare = 4  # pages free once the result is written: the temporaries of the replacements
    figures = [result_dir / n for n in ("snapshots.png", "metric.png")]
    if min(_pages(f) for f in figures) <= spare:
        pytest.skip("the figures are too small to overflow the spare pages")
    with tmpfs(tmp_path / "disk", 4 * (_pages(*files) + spare)) as disk:
        r = run_cli("run", "paper-fig3", "--out", "disk/run", "-q", *SHORT, cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr
        assert r.stderr.startswith(
            "error: disk/run: drawing the figures failed (no space left on the device); "
            "result.npz, scenario.yaml and summary.json are complete; "
        ), r.stderr
        assert "NOT written: snapshots.png, metric.png" in r.stderr
        assert "free some space, then redraw with `ergocover plot disk/run`" in r.stderr
        summary = json.loads((disk / "run" / "summary.json").read_text())
        assert summary["complete"] is True
        with np.load(disk / "run" / "result.npz") as d:
            assert d["positions"].shape == (201, 4, 2)
        assert not (disk / "run" / "snapshots.png").exists()
        assert not [p for p in (disk / "run").iterdir() if p.name.startswith(".")]
        case = "disk full while drawing the figures"
        record_row(case, "drawing the figures failed", r.stderr, tmp_path)


def test_a_first_step_that_compiles_is_announced(capsys: pytest.CaptureFixture[str]) -> None:
    # a run whose first step has not finished after the delay says it is compiling; one that
    # has stepped says nothing (the real delay is 3 s; the first compile takes 1-2 minutes)
    import time
    from types import SimpleNamespace

    from ergocover.cli import _CompileNotice

    waiting = SimpleNamespace(done=0)
    notice = _CompileNotice(waiting, True, after=0.01)
    time.sleep(0.3)
    notice.cancel()
    assert "note: compiling numba kernels" in capsys.readouterr().err
    stepping = SimpleNamespace(done=5)
    _CompileNotice(stepping, True, after=0.01)
    _CompileNotice(waiting, False, after=0.01)  # quiet, or the numpy engine
    time.sleep(0.3)
    assert capsys.readouterr().err == ""


def test_run_says_its_engine_and_takes_record_every(tmp_path: Path) -> None:
    """The report line names the engine that ran ('auto' resolved); --record-every N|auto sets
    simulation.record_every, is refused with --resume, and a bad value is one clear error."""
    import importlib.util

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return run_cli(*args, cwd=tmp_path)

    short = ["--set", "simulation.duration=0.2", "--no-plots"]
    r = cli("run", "paper-fig3", "--out", "a", "--record-every", "10", *short)
    assert r.returncode == 0, r.stderr
    engine = "numba" if importlib.util.find_spec("numba") else "numpy"
    assert f"engine={engine}  -> a" in r.stdout
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["steps_completed"] == 200
    assert "record_every: 10" in (tmp_path / "a" / "scenario.yaml").read_text()
    r = cli("run", "paper-fig3", "--out", "b", "--set", "simulation.engine=numpy", *short)
    assert "engine=numpy  -> b" in r.stdout
    r = cli("run", "--resume", "a", "--record-every", "5")
    assert r.returncode == 2 and "--record-every cannot be combined with --resume" in r.stderr
    r = cli("run", "paper-fig3", "--out", "c", "--record-every", "fast", *short)
    assert r.returncode == 2 and "simulation.record_every" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_floor_plan_command_writes_a_map(tmp_path: Path) -> None:
    r = run_cli("floor-plan", "3", "--out", "maps/p.yaml", "--size", "12", "9", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "maps" / "p.yaml").is_file() and (tmp_path / "maps" / "p.pgm").is_file()
    assert "rooms" in r.stdout
    again = run_cli("floor-plan", "3", "--out", "maps/p.yaml", cwd=tmp_path)
    assert again.returncode == 2 and "use --force" in again.stderr
    forced = run_cli("floor-plan", "4", "--out", "maps/p.yaml", "--force", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    bad = run_cli("floor-plan", "3", "--door", "2", "1", cwd=tmp_path)
    assert bad.returncode == 2 and "lo <= hi" in bad.stderr and "Traceback" not in bad.stderr
