"""The real ``ergocover`` command, run in a subprocess in tmp_path."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

CLI = [sys.executable, "-m", "ergocover"]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )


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


def test_run_help_is_complete(tmp_path: Path) -> None:
    r = run_cli("run", "--help", cwd=tmp_path)
    for flag in ("--out", "--seed", "--set", "--quiet", "--force"):
        assert flag in r.stdout
