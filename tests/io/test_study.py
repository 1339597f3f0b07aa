"""Tests of the sweep runner: the same table in-process, on a LocalCluster and on a real
``dask scheduler`` + ``dask worker`` pair; resume; failing points."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import ergocover
from ergocover.io.study import (
    CURVES_FILE,
    TIMING_COLUMNS,
    Progress,
    _write_parquet,
    read_rows,
    run_point,
    run_sweep,
)
from ergocover.io.sweep import expand, load_sweep, sweep_from_dict

distributed = pytest.importorskip("distributed", reason="the [sweep] extra (dask) is not installed")
pytest.importorskip("pyarrow", reason="the [sweep] extra (pyarrow) is not installed")

METHODS = ["ergodic", "hedac", "mezic2011", "lawnmower", "random-walk"]


def _small() -> Any:
    return sweep_from_dict(
        {
            "name": "small",
            "base": "paper-fig3",
            "set": {
                "simulation.duration": 0.08,
                "basis.modes": 8,
                "target.resolution": 16,
                "agents.count": 2,
            },
            "world": {"seed": 3, "count": 2, "obstacles": {"count": [1, 2], "radius": 0.06}},
            "axes": {"method": METHODS},
            "metrics": {"phi_times": [0.04], "curve_points": 5},
        }
    )


def _comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows without the timing columns, NaN as a marker (NaN != NaN)."""
    out = []
    for r in rows:
        out.append(
            {
                k: ("nan" if isinstance(v, float) and math.isnan(v) else v)
                for k, v in r.items()
                if k not in TIMING_COLUMNS
            }
        )
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict[str, Any]], Path]:
    out = tmp_path_factory.mktemp("serial")
    spec = _small()
    rows = run_sweep(expand(spec), out, workers=0, spec=spec)
    return rows, out


def test_a_serial_sweep_writes_every_row(reference: tuple[list[dict[str, Any]], Path]) -> None:
    rows, out = reference
    assert len(rows) == 10
    assert [r["index"] for r in rows] == list(range(10))
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows), rows
    assert [r["method"] for r in rows[:5]] == METHODS
    for r in rows:
        assert 0 < r["coverage_final"] <= 1 and r["phi_final"] > 0
        assert r["min_obstacle_clearance"] >= 0.01 - 1e-9  # nobody enters a margin
        assert r["samples_inside_obstacles"] == 0 and not r["collision"]
        assert r["n_agents"] == 2 and r["world_seed"] == 3 and r["steps"] == 80
        assert r["phi_at_0.04"] > r["phi_final"] * 0  # present and finite
    assert (out / "runs.parquet").exists() and (out / "runs.csv").exists()
    assert (out / "sweep.yaml").read_text().startswith("name: small")
    header = (out / "runs.csv").read_text().splitlines()[0]
    assert '"coverage_final"' in header and '"method"' in header
    curves = read_rows(out, CURVES_FILE)
    assert [c["run_id"] for c in curves] == [r["run_id"] for r in rows]
    assert len(curves[0]["t"]) == 5 and curves[0]["phi"][0] is None
    assert curves[0]["coverage"][-1] == pytest.approx(rows[0]["coverage_final"])


def test_the_same_table_on_an_in_process_client(
    reference: tuple[list[dict[str, Any]], Path], tmp_path: Path
) -> None:
    from distributed import Client

    # distributed ships no type hints
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0") as c:  # type: ignore[no-untyped-call]
        rows = run_sweep(expand(_small()), tmp_path, client=c)
    assert _comparable(rows) == _comparable(reference[0])
    assert read_rows(tmp_path, CURVES_FILE) == read_rows(reference[1], CURVES_FILE)


@pytest.mark.long
def test_the_same_table_on_a_local_cluster(
    reference: tuple[list[dict[str, Any]], Path], tmp_path: Path
) -> None:
    seen: list[Progress] = []
    rows = run_sweep(expand(_small()), tmp_path, workers=2, progress=seen.append)
    assert _comparable(rows) == _comparable(reference[0])
    assert _comparable(read_rows(tmp_path)) == _comparable(reference[0])
    assert seen[0].done == 0 and seen[-1].done == 10 and seen[-1].failed == 0
    assert seen[-1].eta == 0.0
    assert len({r["worker"] for r in rows}) >= 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """A real ``dask scheduler`` and ``dask worker`` on 127.0.0.1, always cleaned up."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    src = str(Path(ergocover.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    logs = [open(tmp_path / name, "wb") for name in ("scheduler.log", "worker.log")]
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "distributed.cli.dask_scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--no-dashboard",
                ],
                env=env,
                stdout=logs[0],
                stderr=subprocess.STDOUT,
            )
        )
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "distributed.cli.dask_worker",
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nworkers",
                    "2",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--local-directory",
                    str(tmp_path / "worker-space"),
                ],
                env=env,
                stdout=logs[1],
                stderr=subprocess.STDOUT,
            )
        )
        from distributed import Client

        deadline = time.monotonic() + 90
        while True:
            try:
                with Client(address, timeout=5) as c:  # type: ignore[no-untyped-call]
                    c.wait_for_workers(2, timeout=60)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                    log = "".join(p.read_text(errors="replace") for p in tmp_path.glob("*.log"))
                    pytest.fail(f"the dask cluster did not start:\n{log[-3000:]}")
                time.sleep(0.5)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        for f in logs:
            f.close()


def test_the_same_table_on_a_real_scheduler_and_worker(
    reference: tuple[list[dict[str, Any]], Path], tmp_path: Path, dask_cluster: str
) -> None:
    rows = run_sweep(expand(_small()), tmp_path / "out", scheduler=dask_cluster)
    assert _comparable(rows) == _comparable(reference[0])
    assert read_rows(tmp_path / "out", CURVES_FILE) == read_rows(reference[1], CURVES_FILE)


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    from ergocover.core.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="cannot reach the Dask scheduler"):
        run_sweep(
            expand(_small())[:1],
            tmp_path,
            scheduler=f"tcp://127.0.0.1:{_free_port()}",
            connect_timeout=2,
        )


def test_resume_skips_finished_rows(
    reference: tuple[list[dict[str, Any]], Path], tmp_path: Path
) -> None:
    rows = [dict(r) for r in read_rows(reference[1])]
    kept = rows[:3] + rows[6:]
    _write_parquet(tmp_path / "runs.parquet", kept)
    _write_parquet(
        tmp_path / CURVES_FILE,
        [
            c
            for c in read_rows(reference[1], CURVES_FILE)
            if c["run_id"] in {r["run_id"] for r in kept}
        ],
    )
    seen: list[Progress] = []
    again = run_sweep(expand(_small()), tmp_path, workers=0, progress=seen.append)
    assert seen[-1].skipped == 7 and seen[-1].total == 3 and seen[-1].done == 3
    assert _comparable(again) == _comparable(reference[0])
    # finished rows are not rerun: their wall time is the stored one
    assert [r["run_wall_s"] for r in again[:3]] == [r["run_wall_s"] for r in rows[:3]]
    seen.clear()
    run_sweep(expand(_small()), tmp_path, workers=0, progress=seen.append)
    assert seen[-1].total == 0 and seen[-1].skipped == 10


def test_a_failing_point_is_a_row_and_the_rest_finish(tmp_path: Path) -> None:
    spec = sweep_from_dict(
        {
            "base": "paper-fig3",
            "set": {"simulation.duration": 0.05, "basis.modes": 8, "target.resolution": 16},
            "method": "hedac",
            "axes": {"methods.hedac.alpha": [1.0, -1.0, 2.0]},
        }
    )
    points = expand(spec)
    rows = run_sweep(points, tmp_path, workers=0)
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert "hedac: alpha must be finite and > 0, got -1.0" in rows[1]["error"]
    assert math.isnan(read_rows(tmp_path)[1]["phi_final"] or math.nan)
    # on resume the failed point is skipped, unless asked to retry
    seen: list[Progress] = []
    run_sweep(points, tmp_path, workers=0, progress=seen.append)
    assert seen[-1].total == 0
    run_sweep(points, tmp_path, workers=0, retry_failed=True, progress=seen.append)
    assert seen[-1].total == 1 and seen[-1].failed == 1


def test_run_point_never_raises_and_keeps_results(tmp_path: Path) -> None:
    point = expand(_small())[1]
    row, curves = run_point(point, str(tmp_path))
    assert row["status"] == "ok" and row["method"] == "hedac"
    assert (tmp_path / point.run_id / "result.npz").exists()
    broken = type(point)(**{**point.__dict__, "scenario": {"agents": {"count": 0}}})
    row, curves = run_point(broken)
    assert row["status"] == "failed" and "agents.count" in row["error"] and curves["t"] == []


def test_the_builtin_tiny_sweep_runs(tmp_path: Path) -> None:
    spec, base = load_sweep("tiny")
    rows = run_sweep(expand(spec, base), tmp_path, workers=0, spec=spec)
    assert len(rows) == 10 and all(r["status"] == "ok" for r in rows)
    assert {r["method"] for r in rows} == set(METHODS)


@pytest.mark.parametrize("engine", ["numpy", "numba", "auto"])
def test_each_row_names_the_engine_it_ran_on(engine: str) -> None:
    """The time per step is the time of an engine: every row says which (``auto`` resolved as
    the CLI reports it; the peers always run numpy)."""
    if engine == "numba":
        pytest.importorskip("numba", reason="the numba engine needs the numba package")
    from ergocover.io.build import build_problem
    from ergocover.io.loading import scenario_from_dict

    for point in expand(_small())[:2]:  # ergodic, hedac
        scenario = {**point.scenario, "simulation": {**point.scenario["simulation"]}}
        scenario["simulation"]["engine"] = engine
        point = type(point)(**{**point.__dict__, "scenario": scenario})
        row, _ = run_point(point)
        assert row["status"] == "ok", row["error"]
        expected = build_problem(scenario_from_dict(scenario, "run")).controller
        resolved = getattr(expected, "kernel", "numpy")
        assert row["engine"] == (resolved if point.method == "ergodic" else "numpy")
        if point.method == "ergodic" and engine != "auto":
            assert row["engine"] == engine
    assert "engine" in TIMING_COLUMNS  # where the run happened decides what auto resolves to


def test_a_failed_first_row_keeps_every_column(tmp_path: Path) -> None:
    """pyarrow takes a table's columns from its first row: a failed first run (no metrics)
    dropped the metrics and the engine of every other row."""
    rows = [
        {"run_id": "a", "index": 0, "status": "failed", "error": "boom"},
        {
            "run_id": "b",
            "index": 1,
            "status": "ok",
            "error": "",
            "phi_final": 0.1,
            "engine": "numba",
        },
    ]
    _write_parquet(tmp_path / "runs.parquet", rows)
    back = read_rows(tmp_path)
    assert back[1] == rows[1]
    assert back[0] == {**rows[0], "phi_final": None, "engine": None}
