"""Studies at scale: ``ergocover sweep``, ``ergocover report`` and ``ergocover view``.

Importing this module registers the three commands on :data:`ergocover.cli.app`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from ergocover.cli import _signals
from ergocover.cli._app import _fail, _guard, app


class _SweepProgress:
    """A progress bar over runs on stderr: done, failed, skipped, ETA (a line per 5 % if not a
    terminal)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = 0.0
        self.last_line = -1
        self.shown = False

    @staticmethod
    def _eta(seconds: float) -> str:
        if seconds != seconds:  # NaN
            return "--"
        m, s = divmod(int(round(seconds)), 60)
        h, m = divmod(m, 60)
        return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")

    def __call__(self, p: Any) -> None:
        if not self.enabled:
            return
        finished = p.done + p.failed
        total = max(p.total, 1)
        if p.total == 0:
            # a finished sweep run again: nothing to run, nothing to estimate
            if self.last_line != -2:
                sys.stderr.write(f"all {p.skipped} runs are already in the table (skipped)\n")
                sys.stderr.flush()
                self.last_line = -2
            return
        text = (
            f"{finished}/{p.total} runs  failed {p.failed}  skipped {p.skipped}  "
            f"elapsed {self._eta(p.elapsed)}  ETA {self._eta(p.eta)}"
        )
        if self.tty:
            now = time.monotonic()
            if now - self.last < 0.1 and finished < p.total:
                return
            self.last = now
            bar = "#" * int(30 * finished / total)
            sys.stderr.write(f"\r[{bar:<30}] {text}   ")
            sys.stderr.flush()
            self.shown = True
        else:
            step = max(1, p.total // 20)
            if finished // step != self.last_line or finished == p.total:
                self.last_line = finished // step
                sys.stderr.write(text + "\n")
                sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()


@app.command()
def sweep(
    sweep_file: Annotated[
        str | None,
        typer.Argument(
            metavar="SWEEP", help="Sweep YAML path or built-in sweep name (see --list)."
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Sweep folder \\[default: out/sweeps/<name>]."),
    ] = None,
    workers: Annotated[
        int,
        typer.Option(
            help="Processes of the local Dask cluster; 0 runs in this process without Dask."
        ),
    ] = 2,
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="Address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 "
            "(dask-jobqueue, dask-kubernetes); --workers is then ignored."
        ),
    ] = None,
    keep_results: Annotated[
        bool,
        typer.Option(
            "--keep-results",
            help="Also write every run's result folder to DIR/runs/<run_id> (for `view`).",
        ),
    ] = False,
    retry_failed: Annotated[
        bool, typer.Option("--retry-failed", help="Run the points that failed before again.")
    ] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Expand and validate the sweep, run nothing.")
    ] = False,
    list_: Annotated[bool, typer.Option("--list", help="List the built-in sweeps.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Run every point of a sweep and write runs.parquet, runs.csv and curves.parquet.

    Points already in DIR's table are skipped, so running the same command again resumes an
    interrupted sweep. A point that fails becomes a row with its error and does not stop the
    others. Exit codes: 0 done (failed points are in the table), 2 bad input, 130 / 143
    interrupted by SIGINT / SIGTERM (the finished runs are kept).\f

    Parameters
    ----------
    sweep_file
        ``SWEEP``: sweep YAML path or built-in sweep name.
    out
        ``--out``/``-o``: sweep folder (default ``out/sweeps/<name>``).
    workers
        ``--workers``: processes of the local Dask cluster; 0 runs in this process.
    scheduler
        ``--scheduler``: address of an existing Dask scheduler (``--workers`` is ignored).
    keep_results
        ``--keep-results``: also write each run's result folder to ``DIR/runs/<run_id>``.
    retry_failed
        ``--retry-failed``: run the points whose row says ``failed`` again.
    dry_run
        ``--dry-run``: expand and validate the sweep, run nothing.
    list_
        ``--list``: list the built-in sweeps and exit.
    quiet
        ``--quiet``/``-q``: no progress bar.
    """
    from ergocover.io.sweep import (
        builtin_sweep_dir,
        builtin_sweep_names,
        expand,
        load_sweep,
        sweep_notes,
    )

    if list_:
        import yaml

        for name in builtin_sweep_names():
            data = yaml.safe_load((builtin_sweep_dir() / f"{name}.yaml").read_text())
            typer.echo(f"{name:<14}  {data.get('description', '')}")
        return
    if sweep_file is None:
        _fail("give a sweep file or a built-in sweep name (see `ergocover sweep --list`)")
        return
    if workers < 0:
        _fail(f"--workers must be >= 0, got {workers}")
    spec, base = _guard(lambda: load_sweep(sweep_file))
    points = _guard(lambda: expand(spec, base))
    for note in _guard(lambda: sweep_notes(spec, points, base)):
        typer.echo(note, err=True)
    folder = out if out is not None else Path("out") / "sweeps" / spec.name
    if dry_run:
        typer.echo(f"{spec.name}: {len(points)} points, valid; would write {folder}")
        return
    from ergocover.io.study import RUNS_FILE, run_sweep

    resume_hint = (
        f"interrupted; the finished runs are in {folder / RUNS_FILE}; run the same command "
        "again to resume"
    )
    # Ctrl-C / SIGTERM: the table is flushed and the cluster closed on the way out
    _signals.on_interrupt(resume_hint)
    progress = _SweepProgress(not quiet)
    start = time.perf_counter()
    try:
        rows = _guard(
            lambda: run_sweep(
                points,
                folder,
                workers=workers,
                scheduler=scheduler,
                progress=progress,
                keep_results=keep_results,
                retry_failed=retry_failed,
                spec=spec,
            )
        )
    except KeyboardInterrupt:  # in-process callers without the CLI's signal handlers
        progress.close()
        typer.echo(resume_hint, err=True)
        raise typer.Exit(1) from None
    progress.close()
    ok = sum(r.get("status") == "ok" for r in rows)
    failed = len(rows) - ok
    typer.echo(
        f"{spec.name}: {len(rows)} runs ({ok} ok, {failed} failed) in "
        f"{time.perf_counter() - start:.1f} s -> {folder / RUNS_FILE}"
    )
    if failed:
        first = next(r for r in rows if r.get("status") != "ok")
        typer.echo(
            f"{failed} runs failed; the first (run {first.get('index')}): "
            f"{str(first.get('error', '')).splitlines()[0]}",
            err=True,
        )


@app.command()
def report(
    folder: Annotated[Path, typer.Argument(help="A folder written by `ergocover sweep`.")],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Output file \\[default: DIR/report.html].")
    ] = None,
) -> None:
    """Write report.html: distributions and medians per method, one self-contained page.\f

    Parameters
    ----------
    folder
        ``FOLDER``: a sweep folder written by ``ergocover sweep``.
    out
        ``--out``/``-o``: output file (default ``FOLDER/report.html``).
    """
    from ergocover.viz.report import write_report

    typer.echo(str(_guard(lambda: write_report(folder, out))))


@app.command()
def view(
    folder: Annotated[
        Path,
        typer.Argument(
            help="A run folder (`ergocover run`), or a sweep folder run with --keep-results."
        ),
    ],
    run: Annotated[
        str | None,
        typer.Option(help="In a sweep folder: the run id or row index \\[default: the first]."),
    ] = None,
    radius: Annotated[
        float | None,
        typer.Option(help="Sensor radius of the coverage layer \\[default: the sweep's, or 0.05]."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Output file \\[default: RUN/view.html].")
    ] = None,
) -> None:
    """Write view.html: the run with a time slider, layers and linked phi(t), coverage(t).\f

    Parameters
    ----------
    folder
        ``FOLDER``: a run folder, or a sweep folder run with ``--keep-results``.
    run
        ``--run``: in a sweep folder, the run id or row index (default: the first kept run).
    radius
        ``--radius``: sensor radius of the coverage layer (default: the run's, else 0.05);
        must be > 0.
    out
        ``--out``/``-o``: output file (default ``RUN/view.html``).
    """
    from ergocover.viz.view import write_view

    if radius is not None and not radius > 0:
        _fail(f"--radius must be > 0, got {radius}")
    typer.echo(str(_guard(lambda: write_view(folder, out, radius, run))))


@app.command("floor-plan")
def floor_plan_command(
    seed: Annotated[int, typer.Argument(help="Seeds the plan: the same seed, the same plan.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The map YAML to write.")] = Path(
        "plan.yaml"
    ),
    size: Annotated[tuple[float, float], typer.Option(help="Width and height (metres).")] = (
        20.0,
        15.0,
    ),
    resolution: Annotated[float, typer.Option(help="Cell size (metres).")] = 0.05,
    room_min: Annotated[float, typer.Option(help="Smallest side of a room.")] = 3.0,
    door: Annotated[tuple[float, float], typer.Option(help="Door widths, lo hi.")] = (1.0, 1.4),
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing map.")] = False,
) -> None:
    """Write a random floor plan as a ROS map_server map (YAML + PGM).\f

    Rooms by recursive division, one door per dividing wall, desks and pillars
    (:func:`~ergocover.geometry.floor_plans.floor_plan`); use it as ``map: {path: plan.yaml}``
    or give the same parameters inline as ``map: {floor_plan: {seed: ...}}``.

    Parameters
    ----------
    seed
        The plan's seed.
    out
        The YAML file (its image is the same name with ``.pgm``).
    size
        ``width height``.
    resolution
        Cell size.
    room_min
        Smallest room side.
    door
        Door widths ``lo hi``.
    force
        Overwrite the YAML and its image if they exist.
    """
    from ergocover.geometry.floor_plans import floor_plan
    from ergocover.io.map_files import write_map

    if seed < 0:
        _fail(f"floor-plan: the seed must be >= 0, got {seed}")
    try:
        plan = floor_plan(seed, size[0], size[1], resolution, room_min=room_min, door=door)
    except ValueError as err:
        _fail(str(err))
    if out.suffix.lower() not in (".yaml", ".yml"):
        _fail(f"floor-plan: --out must be a .yaml file, got {out}")
    existing = [p for p in (out, out.with_suffix(".pgm")) if p.exists()]
    if existing and not force:
        _fail(f"floor-plan: {existing[0]} exists; use --force to overwrite it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_map(out, plan.occupied, plan.resolution)
    except OSError as err:
        _fail(f"floor-plan: cannot write {out}: {err.strerror or err}")
    typer.echo(
        f"{out} (+ {out.with_suffix('.pgm').name}): {size[0]:g} x {size[1]:g} m, "
        f"{len(plan.rooms)} rooms, {len(plan.doors)} doors"
    )
