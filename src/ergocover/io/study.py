"""Running a sweep: one table row per run, on Dask, resumable.

:func:`run_point` runs one :class:`~ergocover.io.sweep.RunSpec` (build the problem, swap in the
method's controller, simulate, compute the metrics) and never raises: a failure becomes a row
with ``status = "failed"`` and the error message. :func:`run_sweep` runs the points that are not
in the table yet, on

* nothing but this process (``workers=0``, no Dask needed),
* a ``LocalCluster`` of ``workers`` single-threaded processes (the default), or
* an existing Dask cluster at ``scheduler`` (``tcp://HOST:PORT``; dask-jobqueue or
  dask-kubernetes users point it at their scheduler), or any ``distributed.Client`` passed in,

and writes, atomically and every few seconds as runs finish:

* ``runs.parquet`` (and ``runs.csv``): one row per run, every varied parameter plus every metric;
* ``curves.parquet``: ``phi(t)`` and ``coverage(t)`` of every run on ``curve_points`` times;
* ``sweep.yaml``: the sweep as it was run.

Rows are keyed by ``run_id`` (a hash of everything the run depends on), so running the same
sweep into the same folder again skips the finished runs; ``retry_failed`` runs the failed ones
again. The columns in :data:`TIMING_COLUMNS` (wall times, worker, and ``engine``: the step
kernel ``simulation.engine: auto`` resolved to, which the time per step is the time of) are the
only ones that depend on where and when a run happened.
"""

from __future__ import annotations

import importlib
import io
import json
import math
import os
import socket
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

from ergocover.control.blocks import kernel_of
from ergocover.core.errors import ConfigurationError, ErgocoverError, OutputError
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.io.sweep import RunSpec, SweepSpec, dump_sweep
from ergocover.sim.coverage import run_metrics, shape_blocker
from ergocover.sim.engine import simulate
from ergocover.sim.problem import Problem
from ergocover.sim.results import atomic_write, save_result
from ergocover.sim.summary import Summary

RUNS_FILE = "runs.parquet"
CURVES_FILE = "curves.parquet"
CSV_FILE = "runs.csv"
SWEEP_FILE = "sweep.yaml"
TIMING_COLUMNS = (
    "wall_time_s",
    "time_per_step_us",
    "engine",
    "run_wall_s",
    "run_cpu_s",
    "worker",
)
# The table is rewritten at most this often while runs finish (and always at the end).
_FLUSH_SECONDS = 2.0

ProgressFn = Callable[["Progress"], None]


@dataclass(frozen=True)
class Progress:
    """State of a sweep for a progress bar.

    Parameters
    ----------
    done
        Runs finished with status ``ok`` in this call.
    failed
        Runs finished with status ``failed`` in this call.
    total
        Runs to do in this call (the points not skipped).
    skipped
        Points already in the table, not run again.
    elapsed
        Seconds since the sweep started.
    """

    done: int
    failed: int
    total: int
    skipped: int
    elapsed: float

    @property
    def eta(self) -> float:
        """Seconds left at the mean rate so far (NaN before the first run ends)."""
        finished = self.done + self.failed
        if finished == 0:
            return float("nan")
        return self.elapsed / finished * (self.total - finished)


def _plain(value: Any) -> Any:
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    return json.dumps(value, sort_keys=True)


def _sample_curves(t: np.ndarray, phi: np.ndarray, cov: np.ndarray, points: int) -> dict[str, Any]:
    """``phi`` and ``coverage`` at ``points`` evenly spaced times (last record at or before)."""
    grid = np.linspace(0.0, float(t[-1]), points)
    idx = np.clip(
        np.searchsorted(t, grid + 1e-12 * max(float(t[-1]), 1.0), side="right") - 1, 0, None
    )
    return {
        "t": grid.tolist(),
        "phi": [None if not math.isfinite(v) else float(v) for v in phi[idx]],
        "coverage": [float(v) for v in cov[idx]],
    }


def run_point(
    spec: RunSpec, results_dir: str | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run one point and measure it. Never raises: a failure is a row with ``status: failed``.

    Parameters
    ----------
    spec
        The point.
    results_dir
        If given, the run's ``result.npz``, ``scenario.yaml`` and ``summary.json`` are written
        to ``results_dir/<run_id>/`` as well.

    Returns
    -------
    (dict, dict)
        The table row (the point's parameters, ``status``, ``error``, the figures of
        :func:`~ergocover.sim.coverage.run_metrics` and the engine's counters, timings) and the
        curves (``run_id``, ``t``, ``phi``, ``coverage`` at ``spec.curve_points`` times).
    """
    start = time.perf_counter()
    cpu = time.process_time()
    row: dict[str, Any] = {"run_id": spec.run_id, "index": spec.index}
    row.update({k: _plain(v) for k, v in spec.params.items()})
    row["method"] = spec.method
    row["sensor_radius"] = spec.sensor_radius
    curves: dict[str, Any] = {"run_id": spec.run_id, "t": [], "phi": [], "coverage": []}
    try:
        scenario = scenario_from_dict(spec.scenario, spec.scenario.get("name", "run"))
        problem: Problem = build_problem(scenario)  # with the scenario's method
        result = simulate(problem)
        # the coverage grid is the engine's [0, L]: shapes and map walls take their cells away
        shift = np.zeros(problem.domain.ndim)
        if getattr(result, "origin", None) is not None:
            shift = np.asarray(result.origin, dtype=float)[: problem.domain.ndim]
        metrics, series = run_metrics(
            result.t,
            result.positions - shift,
            result.phi,
            problem.domain.upper,
            result.obstacle_centers - shift,
            result.obstacle_radii,
            spec.sensor_radius,
            spec.phi_times,
            spec.coverage_resolution,
            agent_radius=scenario.avoidance.agent_radius,
            blocked=shape_blocker(problem.shapes, result.shape_offsets),
        )
        summary = result.summary
        engine_clear = summary.min_clearance
        if problem.shapes is not None and engine_clear is not None:
            # the engine's clearance covers shapes and map walls too
            metrics["min_obstacle_clearance"] = min(
                float(metrics["min_obstacle_clearance"]), float(engine_clear)
            )
        row.update(
            {
                "status": "ok",
                "error": "",
                "basis_kind": scenario.basis.kind,
                "n_agents": int(summary.n_agents),
                "n_obstacles": int(summary.n_obstacles),
                "u_max": float(summary.control_bound),
                "dt": float(summary.dt),
                "duration": float(summary.t_final),
                "steps": int(summary.steps_completed),
                **metrics,
                "collision": bool(
                    metrics["samples_inside_obstacles"] > 0 or metrics["agent_collisions"] > 0
                ),
                # the engine checks every step, recorded or not
                "samples_inside_every_step": int(summary.samples_inside_obstacles),
                "samples_below_agent_keepout": int(summary.samples_below_agent_keepout),
                "samples_outside_domain": int(summary.samples_outside_domain),
                "safety_filter_acted": int(summary.safety_filter_acted),
                "safety_filter_held": int(summary.safety_filter_held),
                "pair_filter_acted": int(summary.pair_filter_acted),
                "cornered": int(summary.cornered),
                "stuck_events": int(summary.stuck_events),
                "wall_time_s": float(summary.wall_time_s),
                "time_per_step_us": float(summary.time_per_step_us),
                # the step kernel that ran ("auto" resolved), as the CLI reports it
                "engine": kernel_of(problem.controller),
            }
        )
        curves.update(
            _sample_curves(series["t"], series["phi"], series["coverage"], spec.curve_points)
        )
        if results_dir is not None:
            result.summary = Summary.from_dict(
                {
                    **summary.to_dict(),
                    "sweep_run_id": spec.run_id,
                    "method": spec.method,
                    "sensor_radius": spec.sensor_radius,
                    **metrics,
                }
            )
            save_result(result, Path(results_dir) / spec.run_id, force=True)
    except ErgocoverError as err:
        row.update(status="failed", error=str(err))
    except Exception as err:  # a bug or a resource problem: keep the sweep going, keep the trace
        tb = traceback.format_exception_only(type(err), err)[-1].strip()
        row.update(status="failed", error=f"{tb} (internal error)")
    row["run_wall_s"] = time.perf_counter() - start
    row["run_cpu_s"] = time.process_time() - cpu  # this process's CPU: robust to a busy host
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row, curves


# ---------------------------------------------------------------------------- the table
def _arrow(module: str) -> Any:
    """A pyarrow module (untyped, so held as ``Any``), with a clear error if it is missing."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigurationError(
            "sweep tables need the optional pyarrow package; install it with "
            "`pip install 'ergocover[sweep]'`"
        ) from None


def _table(pa: Any, rows: list[dict[str, Any]]) -> Any:
    """The rows as a pyarrow table with every column any row has, in order of first appearance
    (``Table.from_pylist`` takes the first row's keys only: a failed first run, which has no
    metrics, dropped every metric column of the sweep); missing cells are null."""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    return pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in rows])


def _write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    pa, pq = _arrow("pyarrow"), _arrow("pyarrow.parquet")
    table = _table(pa, rows)
    atomic_write(path, lambda fh: pq.write_table(table, fh))


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    pa, pcsv = _arrow("pyarrow"), _arrow("pyarrow.csv")
    table = _table(pa, rows)

    def writer(fh: Any) -> None:
        buf = io.BytesIO()
        pcsv.write_csv(table, buf)
        fh.write(buf.getvalue())

    atomic_write(path, writer)


def read_rows(out: Path, name: str = RUNS_FILE) -> list[dict[str, Any]]:
    """The rows of a sweep table.

    Parameters
    ----------
    out
        The sweep folder.
    name
        The table's file name in it.

    Returns
    -------
    list of dict
        One dict per row; empty if there is no table yet.

    Raises
    ------
    ConfigurationError
        If pyarrow is not installed.
    OutputError
        If the table cannot be read.
    """
    path = Path(out) / name
    if not path.exists():
        return []
    pq = _arrow("pyarrow.parquet")
    try:
        return list(pq.read_table(path).to_pylist())
    except Exception as err:
        raise OutputError(f"{path}: cannot read the sweep table ({err})") from None


# Columns every row of runs.parquet has, and the figures of a run that finished (numbers, or
# empty): what report.html reads.
KEY_COLUMNS = ("run_id", "index", "method", "status")
METRIC_COLUMNS = (
    "phi_final",
    "coverage_final",
    "t_cov50",
    "t_cov90",
    "min_obstacle_clearance",
    "min_agent_distance",
    "samples_inside_obstacles",
    "agent_collisions",
    "time_per_step_us",
)


def _recreate(out: Path) -> str:
    return (
        "re-create the tables by running the sweep again, into a new folder (`ergocover sweep "
        f"SWEEP --out NEW_DIR`) or into {out} after removing its {RUNS_FILE}, {CSV_FILE} and "
        f"{CURVES_FILE}"
    )


def read_sweep(out: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The rows of ``runs.parquet`` and ``curves.parquet`` of a sweep folder, checked.

    A table that lost a column, a figure stored as text or a missing ``curves.parquet`` would
    be drawn as empty or wrong panels; they are refused instead, naming the file and the column.

    Parameters
    ----------
    out
        The sweep folder.

    Returns
    -------
    (list of dict, list of dict)
        The rows of the runs and of their curves.

    Raises
    ------
    ConfigurationError
        If pyarrow is not installed.
    OutputError
        If there is no table with runs, if it lacks one of :data:`KEY_COLUMNS` (or, with
        finished runs, of :data:`METRIC_COLUMNS`), if a figure is not a number, or if there is
        no ``curves.parquet`` (or it lacks ``run_id``, ``t``, ``phi`` or ``coverage``).
    """
    out = Path(out)
    path = out / RUNS_FILE
    first = f"run `ergocover sweep SWEEP --out {out}` first"
    if not path.exists():
        raise OutputError(f"{out}: no {RUNS_FILE} with runs; {first}")
    pa, pq = _arrow("pyarrow"), _arrow("pyarrow.parquet")
    try:
        table = pq.read_table(path)
    except Exception as err:
        raise OutputError(f"{path}: cannot read the sweep table ({err})") from None
    if table.num_rows == 0:
        raise OutputError(f"{path}: no runs; {first}")
    names = list(table.column_names)
    have = f"it has {len(names)} columns: {', '.join(names[:6])}{', ...' if len(names) > 6 else ''}"
    statuses = table.column("status").to_pylist() if "status" in names else []
    need = KEY_COLUMNS + (METRIC_COLUMNS if "ok" in statuses else ())
    for col in need:
        if col not in names:
            raise OutputError(
                f"{path}: damaged, it has no column {col!r} ({have}); {_recreate(out)}"
            )
    for col in METRIC_COLUMNS:
        if col not in names:
            continue
        kind = table.schema.field(col).type
        if pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_null(kind):
            continue
        values = table.column(col).to_pylist()
        i = next((k for k, v in enumerate(values) if v is not None), 0)
        run = table.column("index")[i].as_py()
        raise OutputError(
            f"{path}: damaged, column {col!r} holds {type(values[i]).__name__} values, not "
            f"numbers ({values[i]!r} for run {run}); {_recreate(out)}"
        )
    curves_path = out / CURVES_FILE
    if not curves_path.exists():
        raise OutputError(
            f"{out}: no {CURVES_FILE} (phi(t) and coverage(t) of the runs in {RUNS_FILE}); "
            f"{_recreate(out)}"
        )
    curves = read_rows(out, CURVES_FILE)
    missing = sorted({"run_id", "t", "phi", "coverage"} - set(curves[0] if curves else ()))
    if curves and missing:
        raise OutputError(
            f"{curves_path}: damaged, it has no column {missing[0]!r}; {_recreate(out)}"
        )
    return list(table.to_pylist()), curves


def read_table(out: Path) -> Any:
    """``runs.parquet`` as a pyarrow table.

    Parameters
    ----------
    out
        The sweep folder.

    Returns
    -------
    pyarrow.Table
        The table.

    Raises
    ------
    ConfigurationError
        If pyarrow is not installed.
    OutputError
        If the folder has no table.
    """
    pq = _arrow("pyarrow.parquet")
    path = Path(out) / RUNS_FILE
    if not path.exists():
        raise OutputError(f"{out}: no {RUNS_FILE}; run `ergocover sweep SWEEP --out {out}` first")
    return pq.read_table(path)


class _Table:
    """The rows and curves of a sweep folder, written atomically."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.rows = {r["run_id"]: r for r in read_rows(out)}
        self.curves = {r["run_id"]: r for r in read_rows(out, CURVES_FILE)}
        self.dirty = False
        # the first finished run reaches the disk at once; later ones every _FLUSH_SECONDS
        self.last = -math.inf

    def add(self, row: dict[str, Any], curves: dict[str, Any]) -> None:
        self.rows[row["run_id"]] = row
        self.curves[row["run_id"]] = curves
        self.dirty = True

    def flush(self, force: bool = False) -> None:
        if not self.dirty or (not force and time.monotonic() - self.last < _FLUSH_SECONDS):
            return
        rows = sorted(self.rows.values(), key=lambda r: (r.get("index", 0), r["run_id"]))
        curves = [self.curves[r["run_id"]] for r in rows if r["run_id"] in self.curves]
        try:
            _write_parquet(self.out / RUNS_FILE, rows)
            _write_csv(self.out / CSV_FILE, rows)
            _write_parquet(self.out / CURVES_FILE, curves)
        except OSError as err:
            raise OutputError(f"{self.out}: writing the sweep table failed ({err})") from None
        self.dirty = False
        self.last = time.monotonic()


# ---------------------------------------------------------------------------- running
def _client(workers: int, scheduler: str | None, timeout: float = 30.0) -> tuple[Any, Any]:
    try:
        dist: Any = importlib.import_module("distributed")
    except ImportError:
        raise ConfigurationError(
            "sweeps on Dask need the optional dask packages; install them with "
            "`pip install 'ergocover[sweep]'`, or run in this process with --workers 0"
        ) from None
    if scheduler is not None:
        try:
            return dist.Client(scheduler, timeout=timeout), None
        except (OSError, TimeoutError) as err:
            raise ConfigurationError(
                f"cannot reach the Dask scheduler at {scheduler} ({err}); start one with "
                "`dask scheduler` or check the address"
            ) from None
    cluster = dist.LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=40,
    )
    return dist.Client(cluster), cluster


def _stored_name(out: Path) -> str:
    """`` (from the sweep 'NAME')`` of the folder's ``sweep.yaml``, or nothing."""
    try:
        data = yaml.safe_load((out / SWEEP_FILE).read_text())
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return ""
    name = data.get("name") if isinstance(data, dict) else None
    return f" (from the sweep {name!r})" if isinstance(name, str) else ""


def run_sweep(
    points: Sequence[RunSpec],
    out: Path,
    workers: int = 2,
    scheduler: str | None = None,
    client: Any = None,
    progress: ProgressFn | None = None,
    keep_results: bool = False,
    retry_failed: bool = False,
    spec: SweepSpec | None = None,
    connect_timeout: float = 30.0,
) -> list[dict[str, Any]]:
    """Run the points not yet in ``out``'s table and return all rows, in point order.

    Parameters
    ----------
    points
        From :func:`~ergocover.io.sweep.expand`.
    out
        The sweep folder (created if needed).
    workers
        Processes of the ``LocalCluster``; ``0`` runs every point in this process, without Dask.
    scheduler
        Address of an existing Dask scheduler (then ``workers`` is ignored).
    client
        An existing ``distributed.Client`` (overrides ``workers`` and ``scheduler``).
    progress
        Called with a :class:`Progress` after every finished run (and once at the start).
    keep_results
        Also write each run's result folder under ``out/runs/`` (the folder must be shared with
        the workers).
    retry_failed
        Run the points whose row says ``failed`` again.
    spec
        The sweep, written to ``out/sweep.yaml``.
    connect_timeout
        Seconds to wait for the scheduler at ``scheduler``.

    Returns
    -------
    list of dict
        The table row of every point in ``points`` that has one, in point order.

    Raises
    ------
    OutputError
        If the folder cannot be created, or holds runs of another sweep.
    ConfigurationError
        If two points have the same run id.
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{out}: cannot create the sweep folder ({err})") from None
    table = _Table(out)
    ids = {p.run_id for p in points}
    if len(ids) != len(points):
        raise ConfigurationError("the sweep has duplicate points (two runs with the same id)")
    foreign = [rid for rid in table.rows if rid not in ids]
    if foreign:
        # resuming (or extending) a sweep is fine; pooling two sweeps' runs in one table is not
        raise OutputError(
            f"{out}: holds {len(foreign)} run(s) that are not points of this sweep"
            f"{_stored_name(out)}; use another --out, or delete the folder to start over"
        )
    if spec is not None:
        text = dump_sweep(spec).encode()

        def write_spec(fh: IO[bytes]) -> None:
            fh.write(text)

        atomic_write(out / SWEEP_FILE, write_spec)
    todo = [
        p
        for p in points
        if p.run_id not in table.rows
        or (retry_failed and table.rows[p.run_id].get("status") != "ok")
    ]
    skipped = len(points) - len(todo)
    results_dir = str(out / "runs") if keep_results else None
    started = time.monotonic()
    done = failed = 0

    def report() -> None:
        if progress is not None:
            progress(Progress(done, failed, len(todo), skipped, time.monotonic() - started))

    def record(row: dict[str, Any], curves: dict[str, Any]) -> None:
        nonlocal done, failed
        table.add(row, curves)
        if row.get("status") == "ok":
            done += 1
        else:
            failed += 1
        table.flush()
        report()

    report()
    try:
        if todo and client is None and scheduler is None and workers == 0:
            for p in todo:
                record(*run_point(p, results_dir))
        elif todo:
            _run_on_dask(todo, workers, scheduler, client, results_dir, record, connect_timeout)
    finally:
        table.flush(force=True)
    by_id = table.rows
    return [by_id[p.run_id] for p in points if p.run_id in by_id]


def _run_on_dask(
    todo: Iterable[RunSpec],
    workers: int,
    scheduler: str | None,
    client: Any,
    results_dir: str | None,
    record: Callable[[dict[str, Any], dict[str, Any]], None],
    timeout: float,
) -> None:
    as_completed = importlib.import_module("distributed").as_completed

    own = client is None
    cluster = None
    if own:
        client, cluster = _client(max(1, workers), scheduler, timeout)
    try:
        by_key: dict[str, RunSpec] = {}
        futures = []
        for p in todo:
            fut = client.submit(
                run_point, p, results_dir, key=f"ergocover-run-{p.run_id}", pure=False
            )
            by_key[fut.key] = p
            futures.append(fut)
        for fut in as_completed(futures):
            p = by_key[fut.key]
            try:
                row, curves = fut.result()
            except Exception as err:  # the worker died or the task could not be shipped
                row = {
                    "run_id": p.run_id,
                    "index": p.index,
                    **{k: _plain(v) for k, v in p.params.items()},
                    "method": p.method,
                    "sensor_radius": p.sensor_radius,
                    "status": "failed",
                    "error": f"{type(err).__name__}: {err} (worker lost)",
                }
                curves = {"run_id": p.run_id, "t": [], "phi": [], "coverage": []}
            record(row, curves)
            fut.release()
    finally:
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
