"""The real ``ergocover sweep``, ``report`` and ``view`` commands, in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pyarrow", reason="the [sweep] extra (pyarrow) is not installed")

CLI = [sys.executable, "-m", "ergocover"]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    return subprocess.run(
        [*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=600, check=False, env=env
    )


@pytest.mark.long
def test_sweep_report_view_round_trip(tmp_path: Path) -> None:
    r = run_cli("sweep", "tiny", "--out", "s", "--workers", "0", "--keep-results", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "tiny: 10 runs (10 ok, 0 failed)" in r.stdout
    assert "10/10 runs  failed 0" in r.stderr  # the progress bar (not a terminal: lines)
    for name in ("runs.parquet", "runs.csv", "curves.parquet", "sweep.yaml"):
        assert (tmp_path / "s" / name).stat().st_size > 0, name
    assert len((tmp_path / "s" / "runs.csv").read_text().splitlines()) == 11
    assert len(list((tmp_path / "s" / "runs").iterdir())) == 10
    r = run_cli("sweep", "tiny", "--out", "s", "--workers", "0", cwd=tmp_path)
    assert r.returncode == 0 and "all 10 runs are already in the table (skipped)" in r.stderr
    r = run_cli("report", "s", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "s" / "report.html").read_text()
    assert "<script src" not in html and "http" not in html.replace("http://www.w3.org", "")
    r = run_cli("view", "s", "--run", "0", "--out", "v.html", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "v.html").read_text()
    assert "id='run-data'" in page and "ergocoverView" in page


def test_view_of_a_run_folder(tmp_path: Path) -> None:
    r = run_cli(
        "run",
        "paper-fig3",
        "--set",
        "simulation.duration=0.1",
        "-q",
        "--no-plots",
        "--out",
        "r",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    r = run_cli("view", "r", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("view.html") and (tmp_path / "r" / "view.html").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("sweep", "nope.yaml"), "no such file, and not a built-in sweep"),
        (("sweep",), "give a sweep file"),
        (("sweep", "tiny", "--workers", "-1"), "--workers must be >= 0"),
        (("report", "missing"), "no runs.parquet with runs"),
        (("view", "missing"), "no result.npz here"),
        (("view", ".", "--radius", "0"), "--radius must be > 0"),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    r = run_cli(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr


def test_a_bad_sweep_file_names_the_field(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text("base: paper-fig3\naxes:\n  method: [ergodic, boids]\n")
    r = run_cli("sweep", "bad.yaml", cwd=tmp_path)
    assert r.returncode == 2 and "unknown method(s) ['boids']" in r.stderr
    r = run_cli("sweep", "tiny", "--dry-run", cwd=tmp_path)
    assert r.returncode == 0 and "tiny: 10 points, valid" in r.stdout
    r = run_cli("sweep", "--list", cwd=tmp_path)
    assert "compare-100" in r.stdout and "tiny" in r.stdout


@pytest.mark.long
def test_an_interrupted_sweep_keeps_its_runs_and_resumes(tmp_path: Path) -> None:
    import signal
    import time

    (tmp_path / "slow.yaml").write_text(
        "name: slow\nbase: paper-fig3\n"
        "set: {simulation.duration: 1.0, basis.modes: 10, target.resolution: 20}\n"
        "axes: {simulation.seed: {from: 0, to: 23}, agents.count: [3]}\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    proc = subprocess.Popen(
        [*CLI, "sweep", "slow.yaml", "--out", "s", "--workers", "0"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "s" / "runs.parquet").exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted; the finished runs are in s/runs.parquet" in err
    assert "Traceback" not in err
    from ergocover.io.study import read_rows

    done = len(read_rows(tmp_path / "s"))
    assert 1 <= done < 24
    r = run_cli("sweep", "slow.yaml", "--out", "s", "--workers", "0", cwd=tmp_path)
    assert r.returncode == 0 and f"skipped {done}" in r.stderr
    assert len(read_rows(tmp_path / "s")) == 24


@pytest.mark.parametrize("command", ["sweep", "report", "view"])
def test_help_shows_the_defaults(command: str, tmp_path: Path) -> None:
    # rich reads an unescaped "[default: x]" as markup and drops it, leaving a stray " ."
    r = run_cli(command, "--help", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert "[default:" in text
    assert " ." not in text.replace("..", "")


@pytest.mark.long
def test_a_sweep_folder_holds_one_sweep(tmp_path: Path) -> None:
    (tmp_path / "other.yaml").write_text(
        "base: paper-fig3\nset: {simulation.duration: 0.02}\naxes: {agents.u_max: [4.0, 5.0]}\n"
    )
    r = run_cli("sweep", "tiny", "--out", "s", "--workers", "0", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = run_cli("sweep", "other.yaml", "--out", "s", "--workers", "0", "-q", cwd=tmp_path)
    assert r.returncode == 2
    assert "holds 10 run(s) that are not points of this sweep (from the sweep 'tiny')" in r.stderr
    assert "Traceback" not in r.stderr
    assert len((tmp_path / "s" / "runs.csv").read_text().splitlines()) == 11  # untouched
    # a file without a name is named after itself: its own default folder
    r = run_cli("sweep", "other.yaml", "--dry-run", cwd=tmp_path)
    assert "other: 2 points, valid; would write out/sweeps/other" in r.stdout


# --------------------------------------------------------------------------- errors
# Each case is a row of the "Sweeps, their tables and reports" section of docs/errors.md.
STUDIES = "## Sweeps, their tables and reports"
SMALL = (
    "name: small\nbase: paper-fig3\n"
    "set: {simulation.duration: 0.05, simulation.engine: numpy, basis.modes: 8,"
    " target.resolution: 16}\n"
    "metrics: {phi_times: [0.05], curve_points: 5}\naxes: {method: [ergodic, hedac]}\n"
)


def _record(case: str, fragment: str, r: subprocess.CompletedProcess[str], tmp: Path) -> None:
    from test_cli import record_row

    assert r.returncode == 2, (case, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stderr.startswith("error: "), r.stderr
    assert fragment in r.stderr, (case, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    record_row(case, fragment, r.stderr, tmp, section=STUDIES)


@pytest.mark.parametrize(
    ("case", "text", "fragment"),
    [
        (
            # found by a trial: the draws were made first, 24 GB for --dry-run
            "random draws of a sweep axis above the cap",
            "base: paper-fig3\naxes:\n  agents.u_max: {uniform: [1, 5], count: 1000000000}\n",
            "axes.agents.u_max: 1000000000 values, above the cap of 100000 values per axis",
        ),
        (
            # found by a trial: phi_at_100 of a 2 s run was filled with phi(2)
            "`metrics.phi_times` after the end of the runs",
            "base: paper-fig3\nset: {simulation.duration: 2.0}\nmetrics: {phi_times: [1, 100]}\n"
            "axes: {method: [ergodic, hedac]}\n",
            "metrics.phi_times: 100 after the end of the run at big point 0 (method=ergodic), "
            "whose simulation.duration is 2",
        ),
    ],
    ids=["draws above the cap", "phi_times after the end"],
)
def test_sweep_errors(tmp_path: Path, case: str, text: str, fragment: str) -> None:
    (tmp_path / "big.yaml").write_text(text)
    limit = (
        "import resource, runpy, sys\n"
        "resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))\n"
        "sys.argv = ['ergocover', *sys.argv[1:]]\n"
        "runpy.run_module('ergocover', run_name='__main__')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    r = subprocess.run(  # at most 3 GB of memory: the 24 GB of the draws fail fast
        [sys.executable, "-c", limit, "sweep", "big.yaml", "--dry-run"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    _record(case, fragment, r, tmp_path)


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of a real two-run sweep (numpy engine, 50 steps)."""
    root = tmp_path_factory.mktemp("sweep")
    (root / "small.yaml").write_text(SMALL)
    r = run_cli("sweep", "small.yaml", "--out", "s", "--workers", "0", "-q", cwd=root)
    assert r.returncode == 0, r.stderr
    return root / "s"


def _rewrite_runs(folder: Path, change: object) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(folder / "runs.parquet")
    pq.write_table(change(table, pa), folder / "runs.parquet")  # type: ignore[operator]


def _text_column(table: object, pa: object) -> object:
    i = table.column_names.index("phi_final")  # type: ignore[attr-defined]
    values = [str(v) for v in table.column("phi_final").to_pylist()]  # type: ignore[attr-defined]
    return table.set_column(i, "phi_final", pa.array(values))  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("case", "damage", "fragment"),
    [
        (
            # found by a trial: KeyError: 'method'
            "`report` on a runs.parquet without its `method` column",
            lambda s: _rewrite_runs(s, lambda t, pa: t.drop(["method"])),
            "s/runs.parquet: damaged, it has no column 'method'",
        ),
        (
            # found by a trial: a report of empty phi(t) and coverage(t) panels
            "`report` without curves.parquet",
            lambda s: (s / "curves.parquet").unlink(),
            "s: no curves.parquet",
        ),
        (
            # found by a trial: an empty panel "no run has a value"
            "`report` on a `phi_final` column of text",
            lambda s: _rewrite_runs(s, _text_column),
            "s/runs.parquet: damaged, column 'phi_final' holds str values, not numbers",
        ),
    ],
    ids=["no method column", "no curves", "phi_final of text"],
)
def test_report_errors(
    tmp_path: Path, sweep_dir: Path, case: str, damage: object, fragment: str
) -> None:
    import shutil

    shutil.copytree(sweep_dir, tmp_path / "s")
    damage(tmp_path / "s")  # type: ignore[operator]
    r = run_cli("report", "s", cwd=tmp_path)
    _record(case, fragment, r, tmp_path)
    assert not (tmp_path / "s" / "report.html").exists()
