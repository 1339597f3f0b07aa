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
