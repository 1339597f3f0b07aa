"""The ``ergocover`` command line (typer): ``run``, ``validate``, ``scenarios``, ``plot``,
``summary`` and ``animate`` here, the studies in :mod:`~ergocover.cli.studies`.

Modules
-------
_app
    The Typer application and the one-message error helpers every command uses.
studies
    ``ergocover sweep``, ``ergocover report`` and ``ergocover view``.
_report
    The run's one-line report and its warnings, as functions of the summary.
_files
    Reading a result folder back and reporting what could not be written.
_signals
    What Ctrl-C (SIGINT) and SIGTERM do, phase by phase of a command.
_warm
    The first run's compile of the numba kernels, in a child process (progress; Ctrl-C acts
    at once).
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer

from ergocover._interrupt import first_message
from ergocover.cli import _signals
from ergocover.cli._app import _fail, _guard, app
from ergocover.cli._files import (
    FIGURES,
    RESULT_FILES,
    and_list,
    check_writable,
    domain_lengths,
    os_reason,
    write_figures,
)
from ergocover.cli._report import BROKEN_PROMISE, broken_promise, report_line, run_warnings
from ergocover.control.blocks import kernel_of
from ergocover.core.errors import UnprovenStepWarning

__all__ = ["app", "main"]


class _Progress:
    """A one-line progress bar on stderr with the current phi, throttled to ~10 Hz."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.last = 0.0
        self.shown = False

    def __call__(self, done: int, total: int, t: float, phi: float) -> None:
        now = time.monotonic()
        if not self.enabled or (now - self.last < 0.1 and done < total):
            return
        self.last = now
        frac = done / max(total, 1)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  t={t:8.3f}  phi={phi:.3e}")
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")


class _CompileNotice:
    """A line on stderr when the first step has not finished after a few seconds.

    The child of :mod:`ergocover.cli._warm` compiles what the first block needs; a kernel it
    did not reach (or all of them, if it failed) compiles in this process on first use, and
    without a word the run would look hung.
    """

    def __init__(self, sim: Any, enabled: bool, after: float = 3.0) -> None:
        import threading

        self.sim = sim
        self.timer = threading.Timer(after, self._fire)
        self.timer.daemon = True
        if enabled:
            self.timer.start()

    def _fire(self) -> None:
        if self.sim.done == 0:
            sys.stderr.write(
                "note: compiling numba kernels for this machine in this process (once; "
                "they are cached, later runs start at once)\n"
            )
            sys.stderr.flush()

    def cancel(self) -> None:
        self.timer.cancel()


def _compile_first(problem: Any, quiet: bool) -> None:
    """Compile the numba kernels in a child process when they are not cached (cli/_warm.py)."""
    if kernel_of(problem.controller) == "numba":
        from ergocover.cli._warm import compile_first

        compile_first(problem, show=not quiet)


def _check_memory(problem: Any) -> None:
    from ergocover.api import check_run_memory

    _guard(lambda: check_run_memory(problem, streamed=True))


def _check_disk(problem: Any, folder: Path) -> None:
    from ergocover.api import check_run_disk

    _guard(lambda: check_run_disk(problem, folder))


def _resume(folder: Path) -> tuple[Any, Any]:
    """The problem and the simulation continuing the checkpoint in ``folder``."""
    import copy

    import numpy as np

    from ergocover.api import prepare
    from ergocover.sim.engine import Simulation
    from ergocover.sim.records import RECORDS
    from ergocover.sim.results import CHECKPOINT, load_checkpoint

    if not (folder / CHECKPOINT).exists():
        _guard(lambda: load_checkpoint(folder))  # says there is nothing to resume
    scen = folder / "scenario.yaml"
    if not scen.is_file():
        _fail(
            f"{scen}: missing; the run cannot be resumed without the scenario it was started "
            "with (written when the run starts); start it again with `ergocover run SCENARIO "
            f"--out {folder} --force`"
        )
    problem = _guard(lambda: prepare(scen))
    _check_memory(problem)
    # what a checkpoint of this problem holds (shapes and kinds), from a fresh run of a copy
    # (a simulation changes its problem's controller); zero-stride arrays: no memory
    fresh = Simulation(copy.deepcopy(problem)).state()
    like = {
        k: np.broadcast_to(np.zeros((), v.dtype), v.shape)
        for k, v in fresh.items()
        if not k.startswith("records.")  # a streamed run's records are in DIR/records
    }
    del fresh
    state = _guard(lambda: load_checkpoint(folder, like))
    try:
        sim = _guard(lambda: Simulation.from_state(problem, state, folder / RECORDS))
    except (KeyError, ValueError, TypeError, IndexError) as err:
        _fail(
            f"{folder / CHECKPOINT}: the checkpoint is damaged ({type(err).__name__}: {err}), "
            f"so the run cannot be resumed; start it again with `ergocover run {scen} --out "
            f"{folder} --force`"
        )
    return problem, sim


def _open_resumed(
    folder: Path, given: list[str], quiet: bool
) -> tuple[Any, Any, Path, list[warnings.WarningMessage]]:
    """``run --resume``: the problem and simulation of the checkpoint in ``folder``."""
    if given:
        _fail(
            f"--resume {folder}: {and_list(given)} cannot be combined with --resume (the "
            "run continues with the scenario, overrides and folder it was started with); "
            f"for a different run use `ergocover run {folder / 'scenario.yaml'} --out "
            "NEW_DIR --set ...`"
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        problem, sim = _resume(folder)
    _compile_first(problem, quiet)
    return problem, sim, folder, caught


def _open_new(
    scenario: str | None,
    overrides: list[str],
    seed: int | None,
    out: Path | None,
    force: bool,
    quiet: bool,
) -> tuple[Any, Any, Path, list[warnings.WarningMessage]]:
    """A new run: the problem checked (memory, disk), compiled for, and its folder made."""
    from ergocover.api import prepare
    from ergocover.io import free_space
    from ergocover.sim.engine import Simulation
    from ergocover.sim.records import RECORDS
    from ergocover.sim.results import prepare_output_dir

    if not quiet:  # a free-space basis's first eigen-solve takes seconds: say so before it
        free_space.on_build = lambda line: typer.echo(line, err=True)
    try:
        problem = _guard(lambda: prepare(scenario or "paper-fig3", overrides, seed))
    finally:
        free_space.on_build = None
    _check_memory(problem)
    folder = out if out is not None else Path("out") / Path(problem.scenario.name).stem
    _check_disk(problem, folder)
    _compile_first(problem, quiet)  # before anything is written: Ctrl-C leaves nothing
    created = not folder.exists()
    try:
        _guard(lambda: prepare_output_dir(folder, force))
        # the records stream to DIR/records: memory stays flat, checkpoints hold the state
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sim = Simulation(problem, folder / RECORDS)
    except BaseException:
        if created and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # leave no empty folder behind: "nothing written"
        raise
    return problem, sim, folder, caught


def _simulate(
    problem: Any,
    sim: Any,
    folder: Path,
    caught: list[warnings.WarningMessage],
    quiet: bool,
    fresh: bool,
) -> bool:
    """The run itself, with progress, checkpoints and a signal that stops it after a step;
    returns whether it is complete."""
    from ergocover.sim.engine import StopFlag
    from ergocover.sim.results import save_checkpoint

    for text in dict.fromkeys(str(w.message) for w in caught):  # e.g. LargeRunWarning, once
        typer.echo(f"warning: {text}", err=True)
    if problem.engine_notice is not None and not quiet:
        typer.echo(problem.engine_notice, err=True)
    progress = _Progress(not quiet)
    every = problem.scenario.simulation.checkpoint_every

    def save_state(state: dict[str, Any]) -> None:
        _guard(lambda: save_checkpoint(folder, state))

    flag = StopFlag()
    # from here on a signal stops the run after the current step: a valid partial result
    _signals.stop_with(flag)
    if fresh:
        # the resolved scenario goes first, so that a checkpoint can always be resumed
        _guard(lambda: sim.save(folder))
    notice = _CompileNotice(sim, not quiet and kernel_of(problem.controller) == "numba")
    try:
        during: dict[str, None] = {}  # each distinct message once, not every repeat

        def keep(message: Any, category: type[Warning], *_: Any, **__: Any) -> None:
            if not issubclass(category, UnprovenStepWarning):  # said below, with clearances
                during.setdefault(str(message), None)

        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = keep
            complete = _guard(  # e.g. the disk fills up under the streamed records
                lambda: sim.run(
                    progress=progress,
                    stop=flag,
                    checkpoint=save_state,
                    checkpoint_every=every,
                )
            )
    finally:
        notice.cancel()
    progress.close()
    for text in during:
        typer.echo(f"warning: {text}", err=True)
    return bool(complete)


def _save_result(problem: Any, sim: Any, folder: Path, complete: bool) -> Any:
    """The result files, written whole (a signal waits), and the checkpoint kept or removed."""
    from ergocover.sim.results import CHECKPOINT, save_checkpoint

    _signals.defer()  # the result files are written whole, then the signal acts
    from ergocover.sim.coverage import with_coverage  # the share seen by the sensors

    radius = problem.scenario.sensor.radius
    result = _guard(
        lambda: sim.save(folder, amend=lambda r: with_coverage(r, radius, problem.shapes))
    )
    if complete:
        (folder / CHECKPOINT).unlink(missing_ok=True)
    else:
        _guard(lambda: save_checkpoint(folder, sim.state()))
    return result


def _draw(
    result: Any, folder: Path, complete: bool, plots: bool, animate_: bool, quiet: bool
) -> None:
    """The figures (and the animation), or a message saying which files are complete."""
    from ergocover.sim.results import CHECKPOINT

    if complete:
        kept = f"{and_list(RESULT_FILES)} are complete"
        again = [
            f"`ergocover {cmd} {folder}`"
            for cmd, on in (("plot", plots), ("animate", animate_))
            if on
        ]
        redo = f"redraw with {and_list(again or [f'`ergocover plot {folder}`'])}"
    else:
        kept = f"the partial result ({and_list(RESULT_FILES)}) and {CHECKPOINT} are saved"
        redo = f"continue the run with `ergocover run --resume {folder}`"
    late, count = _signals.pending()
    _signals.on_interrupt(f"interrupted while drawing figures; {kept}, {redo}")
    # the signal that stopped a partial run still gets its figures; one more (or one that came
    # as a complete run was ending) means: stop now
    if late is not None and count > int(not complete) and (plots or animate_):
        raise _signals.Interrupted(late, f"interrupted before drawing figures; {kept}, {redo}")
    names: list[str] = list(FIGURES) if plots else []
    if animate_:
        from ergocover.viz.animation import video_available

        names.append("animation.mp4" if video_available() else "animation.gif")

    def draw() -> Any:
        info = None
        if plots:
            from ergocover.viz.figures import plot_all

            plot_all(result, folder)
        if animate_:
            from ergocover.viz.animation import render_animation

            info = render_animation(result, folder)
        return info

    info = _guard(lambda: write_figures(folder, names, draw, kept, redo))
    if info is not None and not quiet:
        typer.echo(info.line())


def _finish(problem: Any, result: Any, folder: Path, quiet: bool) -> None:
    """The one-line report, the run's warnings and its exit code (3: a broken promise)."""
    name = problem.scenario.name
    s = result.summary
    # the engine that ran ("auto" resolved): the controller's kernel
    ran_on = kernel_of(problem.controller)  # the peers are numpy
    if not quiet:
        typer.echo(report_line(s, name, problem.config.dt, ran_on, folder))
        margins = problem.obstacles.margins
        failures = sum(e.kind == "fail" for e in problem.events)
        smallest = float(margins.min()) if margins.size else math.inf
        for text in run_warnings(s, smallest, failures):
            typer.echo(f"warning: {text}", err=True)
    avoid = problem.scenario.avoidance
    broken = broken_promise(s, avoid.enabled and avoid.safety_filter)
    if broken is not None:  # said even with --quiet: the exit code needs its reason
        typer.echo(f"error: {broken}", err=True)
    if not s["complete"]:
        typer.echo(
            f"interrupted after {s['steps_completed']} steps; partial result in {folder}; "
            f"continue with: ergocover run --resume {folder}",
            err=True,
        )
    if broken is not None:
        raise typer.Exit(BROKEN_PROMISE)
    if not s["complete"]:
        raise typer.Exit(1)


@app.command()
@_signals.handling
def run(
    scenario: Annotated[
        str | None,
        typer.Argument(
            help="Built-in scenario name (see `ergocover scenarios`) or YAML path "
            "\\[default: paper-fig3]."
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Output folder \\[default: out/<scenario>].")
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Random seed (random starts); sets simulation.seed.")
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Override a field, e.g. --set simulation.duration=1 --set agents.u_max=3 "
            "--set obstacles.0.radius=0.2 (values are YAML). Repeatable.",
        ),
    ] = None,
    record_every: Annotated[
        str | None,
        typer.Option(
            "--record-every",
            help="Record every N-th step, or 'auto' (at most about 10^5 records, the default "
            "of the built-ins' long runs); sets simulation.record_every.",
        ),
    ] = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar, no report.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing result.")] = False,
    plots: Annotated[bool, typer.Option(help="Write snapshots.png and metric.png.")] = True,
    animate_: Annotated[
        bool,
        typer.Option(
            "--animate",
            help="Also write animation.mp4 (or animation.gif without the video extra), "
            "with the defaults of `ergocover animate`.",
        ),
    ] = False,
    resume: Annotated[
        Path | None,
        typer.Option(
            "--resume",
            help="Continue the interrupted run in this folder from its checkpoint.npz (the "
            "result equals an uninterrupted run bit for bit), with the scenario and folder it "
            "was started with: SCENARIO, --set, --seed and --out are refused with it.",
        ),
    ] = None,
) -> None:
    """Run a scenario and write result.npz, scenario.yaml, summary.json and the figures.

    Long runs write checkpoint.npz every simulation.checkpoint_every steps. SIGINT or SIGTERM
    stops the run after the current step, writes a valid partial result (summary.json says
    "complete": false) and a checkpoint; `ergocover run --resume DIR` continues it.

    Exit codes: 0 done, 1 interrupted (partial result written), 2 bad input or a file that
    cannot be written, 3 a broken safety promise (avoidance on, and a sample inside an
    obstacle, outside the domain or closer than the agents' keep-out; the result is written
    and one line says which promise broke; it wins over 1), 130 (143 for SIGTERM) interrupted
    before the run started or while drawing the figures (the message says which files are
    complete).\f

    Parameters
    ----------
    scenario
        ``SCENARIO``: built-in name or YAML path (default ``paper-fig3``).
    out
        ``--out``/``-o``: output folder (default ``out/<scenario name>``).
    seed
        ``--seed``: sets ``simulation.seed``.
    set_
        ``--set FIELD=VALUE`` overrides (repeatable; values are YAML).
    record_every
        ``--record-every N|auto``: sets ``simulation.record_every``.
    quiet
        ``--quiet``/``-q``: no progress bar and no report line.
    force
        ``--force``: overwrite a result already in the folder.
    plots
        ``--plots/--no-plots``: write ``snapshots.png`` and ``metric.png``.
    animate_
        ``--animate``: also write the animation.
    resume
        ``--resume DIR``: continue the run in ``DIR`` from its checkpoint; refused together
        with ``SCENARIO``, ``--set``, ``--seed`` and ``--out``.
    """
    _signals.on_interrupt(
        "interrupted before the run started; nothing written"
        if resume is None
        else f"interrupted before the run resumed; {resume} is unchanged; resume it with "
        f"`ergocover run --resume {resume}`"
    )
    if resume is not None:
        given = [
            flag
            for flag, value in (
                ("SCENARIO", scenario),
                ("--set", set_),
                ("--record-every", record_every),
                ("--seed", seed),
                ("--out", out),
            )
            if value is not None
        ]
        problem, sim, folder, caught = _open_resumed(resume, given, quiet)
    else:
        overrides = list(set_ or [])
        if record_every is not None:
            overrides.append(f"simulation.record_every={record_every}")
        problem, sim, folder, caught = _open_new(scenario, overrides, seed, out, force, quiet)
    complete = _simulate(problem, sim, folder, caught, quiet, fresh=resume is None)
    result = _save_result(problem, sim, folder, complete)
    _draw(result, folder, complete, plots, animate_, quiet)
    _finish(problem, result, folder, quiet)


@app.command()
def validate(
    file: Annotated[str, typer.Argument(help="Scenario YAML path or built-in name.")],
    set_: Annotated[list[str] | None, typer.Option("--set", help="Overrides, as for run.")] = None,
) -> None:
    """Check a scenario file without running it (exit 0 if valid, 2 if not).\f

    The memory and disk checks of ``run`` are made too (disk: for its default ``--out``).

    Parameters
    ----------
    file
        ``FILE``: scenario YAML path or built-in name.
    set_
        ``--set FIELD=VALUE`` overrides, as for ``run``.
    """
    from ergocover.api import prepare

    problem = _guard(lambda: prepare(file, set_ or []))
    _check_memory(problem)
    _check_disk(problem, Path("out") / Path(problem.scenario.name).stem)  # run's default --out
    s = problem.scenario
    typer.echo(
        f"{file}: valid ({s.ndim}-D, {problem.initial_positions.shape[0]} {s.agents.dynamics} "
        f"agents, {len(s.obstacles)} obstacles, {s.simulation.steps} steps)"
    )


@app.command()
def scenarios(
    show: Annotated[
        str | None, typer.Option(help="Print the YAML of this built-in scenario.")
    ] = None,
) -> None:
    """List the built-in scenarios, one line each (or print one with --show).\f

    Parameters
    ----------
    show
        ``--show NAME``: print that built-in scenario's YAML instead (exit 2 if unknown).
    """
    from ergocover.io.loading import builtin_descriptions, builtin_dir, builtin_names

    if show is not None:
        if show not in builtin_names():
            _fail(f"no built-in scenario '{show}'; choose one of {', '.join(builtin_names())}")
        typer.echo((builtin_dir() / f"{show}.yaml").read_text(), nl=False)
        return
    desc = builtin_descriptions()
    width = max(len(k) for k in desc)
    for name, text in desc.items():
        typer.echo(f"{name:<{width}}  {text}")


@app.command()
@_signals.handling
def plot(
    folder: Annotated[Path, typer.Argument(help="A folder written by `ergocover run`.")],
) -> None:
    """Redraw snapshots.png and metric.png from a saved result.\f

    Parameters
    ----------
    folder
        ``FOLDER``: a result folder written by ``ergocover run``.
    """
    from ergocover.sim.results import load_result
    from ergocover.viz.figures import plot_all

    result = _guard(lambda: load_result(folder, require_summary=True))
    _guard(lambda: domain_lengths(folder))  # scenario.yaml readable: the domain to draw in
    kept = f"{and_list(RESULT_FILES)} are unchanged"
    redo = f"redraw with `ergocover plot {folder}`"
    _signals.on_interrupt(f"interrupted while drawing figures; {kept}, {redo}")
    paths = _guard(
        lambda: write_figures(folder, FIGURES, lambda: plot_all(result, folder), kept, redo)
    )
    for p in paths:
        typer.echo(str(p))


@app.command()
def summary(folder: Annotated[Path, typer.Argument(help="A result folder.")]) -> None:
    """Print the summary.json of a result.\f

    Parameters
    ----------
    folder
        ``FOLDER``: a result folder (exit 2 without a readable ``summary.json``).
    """
    from ergocover.sim.results import load_summary

    data = _guard(lambda: load_summary(folder, required=True))
    typer.echo(json.dumps(data, indent=2))


@app.command()
@_signals.handling
def animate(
    folder: Annotated[Path, typer.Argument(help="A folder written by `ergocover run`.")],
    fps: Annotated[float, typer.Option(help="Frames per second of the video.")] = 20.0,
    duration: Annotated[
        float, typer.Option(help="Video length in seconds (frames = fps x duration).")
    ] = 10.0,
    trail: Annotated[
        float, typer.Option(help="Length of the agents' fading trails, in simulated seconds.")
    ] = 0.5,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Output file \\[default: DIR/animation.mp4 or .gif]."),
    ] = None,
    format_: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="mp4 (needs `pip install 'ergocover\\[video]'`) or gif "
            "\\[default: mp4 if the video extra is installed, else gif].",
        ),
    ] = None,
) -> None:
    """Render a saved result as animation.mp4 (H.264) or animation.gif.

    Prints one line: the file, its frame count and size, and the render time.\f

    Parameters
    ----------
    folder
        ``FOLDER``: a result folder written by ``ergocover run``.
    fps
        ``--fps``: frames per second.
    duration
        ``--duration``: video length in seconds (at most one frame per record).
    trail
        ``--trail``: length of the fading trails, in simulated seconds.
    out
        ``--out``/``-o``: output file or folder (default ``FOLDER``).
    format_
        ``--format``: ``mp4`` or ``gif`` (default: MP4 with the video extra, else GIF).
    """
    from ergocover.sim.results import load_result
    from ergocover.viz.animation import animate_folder

    # read the folder first, so that a damaged one gets the same messages as for `plot`
    _guard(lambda: load_result(folder, require_summary=True))
    _guard(lambda: domain_lengths(folder))
    target = folder if out is None else out
    _guard(lambda: check_writable(target))
    message = f"interrupted while rendering the animation; nothing written, {folder} is unchanged"
    _signals.on_interrupt(message)

    def render() -> Any:
        try:
            return animate_folder(folder, out, fps=fps, duration=duration, trail=trail, fmt=format_)
        except BaseException as err:
            # a signal between creating the temporary file and entering its writer's cleanup
            # would leave it behind: "nothing written" means none
            _drop_temporaries(target)
            if isinstance(err, Exception):
                _signals.reraise_if_interrupted(message)  # a signal the drawing code turned
            raise  # into another exception: still an interruption

    try:
        info = _guard(render)
    except OSError as err:
        _fail(
            f"{target}: cannot write the animation there ({os_reason(err)}); nothing "
            "written; choose another --out"
        )
    typer.echo(info.line())


from ergocover.cli import studies as _studies  # noqa: E402, F401  (sweep, report, view)


def _drop_temporaries(target: Path) -> None:
    """Remove the temporary files of an unfinished animation at ``target`` (a folder, or the
    file asked for): ``.<name>.<random>.tmp``, as :func:`~ergocover.sim.results.atomic_write`
    names them."""
    folder, names = (
        (target, ("animation.mp4", "animation.gif"))
        if target.is_dir()
        else (target.parent, (target.name,))
    )
    for name in names:
        for tmp in folder.glob(f".{name}.*.tmp"):
            tmp.unlink(missing_ok=True)


def main() -> None:
    """Entry point of the ``ergocover`` script.

    Installs the signal handlers first (see :mod:`ergocover.cli._signals`; before this module
    is imported, :mod:`ergocover._startup` has a minimal one), so that Ctrl-C at any moment
    after start-up gives a message instead of a traceback, and turns the errors of the machine
    (no memory, a file that cannot be written) into one message.
    """
    _signals.install()
    from ergocover.control import _kernels

    _kernels.prefer_fast_compile()  # before anything compiles
    _signals.on_interrupt(first_message(sys.argv))  # until the command says more
    try:
        app()
    except _signals.Interrupted as stop:
        _stopped(stop)
    except Exception as err:
        late = _signals.interrupted()
        if late is not None:  # C code turned the signal into another error (see _signals)
            _stopped(late)
        if isinstance(err, MemoryError):
            typer.echo(
                "error: out of memory; the run needs more memory than this machine has free: "
                "record less often (simulation.record_every), use fewer agents or a shorter "
                "simulation.duration",
                err=True,
            )
            sys.exit(2)
        if isinstance(err, OSError):
            where = f"{err.filename}: " if err.filename else ""
            typer.echo(f"error: {where}{os_reason(err)}", err=True)
            sys.exit(2)
        raise


def _stopped(stop: _signals.Interrupted) -> None:
    typer.echo(f"error: {stop}", err=True)
    sys.exit(stop.exit_code)


if __name__ == "__main__":
    main()
