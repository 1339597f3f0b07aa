"""The first run's compile, in a child process: Ctrl-C acts at once, and progress is shown.

numba compiles a kernel in C (LLVM) for minutes on a small machine the first time, and a
signal only reaches Python code between two of its calls: an in-process compile can hold
Ctrl-C back for over a minute. So, when the scenario's block loop is not in numba's cache yet
(:func:`ergocover.control._kernels.compiled_on_disk`), :func:`compile_first` runs the scenario
for one block in a child process (``python -m ergocover.cli._warm``, the scenario on its
stdin), which compiles exactly the kernels the run needs into the cache. The parent waits in
steps of 0.1 s, shows what the child reports (each function as numba finishes it), and kills
the child on a signal. The run then loads the kernels from the cache. A child that fails
changes nothing: the run compiles in-process, as before.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

#: Lines of the child's stdout: ``start NAME`` and ``end NAME SECONDS``.
_START, _END = "start", "end"


@dataclass
class _Seen:
    """What the child reported so far (written by the reader thread)."""

    done: int = 0
    current: list[str] = field(default_factory=list)


def _read(stream: IO[str], seen: _Seen) -> None:
    for line in stream:
        parts = line.split()
        if len(parts) >= 2 and parts[0] == _START:
            seen.current.append(parts[1])
        elif len(parts) == 3 and parts[0] == _END:
            seen.done += 1
            if parts[1] in seen.current:
                seen.current.remove(parts[1])


def _line(seen: _Seen, elapsed: float) -> str:
    now = seen.current[-1] if seen.current else "linking"
    return (
        "compiling the numba kernels for this machine (once; cached for later runs): "
        f"{seen.done} functions, {elapsed:.0f} s, now {now[:40]}"
    )


class _Display:
    """The progress line: redrawn in place on a terminal when it changes (at most 4 times a
    second), one line every 15 s otherwise (a log)."""

    def __init__(self, show: bool) -> None:
        self.show, self.tty = show, sys.stderr.isatty()
        self.last, self.text, self.width = 0.0, "", 0

    def update(self, seen: _Seen, elapsed: float) -> None:
        text = _line(seen, elapsed)
        every = 0.25 if self.tty else 15.0
        if not self.show or text == self.text or elapsed - self.last < every:
            return
        self.last, self.text = elapsed, text
        if self.tty:
            sys.stderr.write("\r" + text.ljust(self.width))
            self.width = len(text)
        else:
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def close(self, seen: _Seen, elapsed: float, ok: bool) -> None:
        if not self.show:
            return
        end = "done" if ok else "stopped; the run compiles what is left"
        text = (
            f"compiled the numba kernels for this machine: {seen.done} functions in "
            f"{elapsed:.0f} s, {end}"
        )
        sys.stderr.write(("\r" + text.ljust(self.width) if self.tty else text) + "\n")
        sys.stderr.flush()


def _kill(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the child leads its own process group
        except (ProcessLookupError, PermissionError):
            proc.kill()
    proc.wait()


def compile_first(problem: Any, show: bool) -> bool:
    """Compile the kernels ``problem`` needs in a child process, if they are not cached yet.

    Parameters
    ----------
    problem
        A :class:`~ergocover.api.ScenarioProblem` whose controller runs on the ``numba``
        engine.
    show
        Show progress on stderr.

    Returns
    -------
    bool
        Whether a child compiled (``False``: cached already, or the child failed, and the run
        compiles what it still needs in-process).

    Notes
    -----
    A signal raises from the 0.1 s wait (the command line's handler), and the ``finally``
    kills the child: the command ends within a fraction of a second.
    """
    from ergocover.control import _kernels

    kind = "second_order" if problem.dynamics.has_velocity else "first_order"
    if _kernels.compiled_on_disk(kind):
        return False
    proc = subprocess.Popen(
        [sys.executable, "-m", "ergocover.cli._warm"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,  # a terminal's Ctrl-C reaches the parent, which kills it
    )
    seen, display = _Seen(), _Display(show)
    try:
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(problem.config.scenario_yaml)
        proc.stdin.close()
        threading.Thread(target=_read, args=(proc.stdout, seen), daemon=True).start()
        t0 = time.perf_counter()
        while proc.poll() is None:
            time.sleep(0.1)
            display.update(seen, time.perf_counter() - t0)
        display.close(seen, time.perf_counter() - t0, proc.returncode == 0)
        return proc.returncode == 0
    finally:
        _kill(proc)


def _child() -> int:
    """Run the scenario on stdin for one block, printing each numba compile to stdout."""
    import warnings

    from ergocover.api import prepare
    from ergocover.control import _kernels
    from ergocover.sim.engine import Simulation, StopFlag

    _kernels.prefer_fast_compile()  # as the parent (cli.main), so the cache holds the same

    def say(*words: object) -> None:
        print(*words, flush=True)

    _kernels.watch_compiles(lambda n: say(_START, n), lambda n, s: say(_END, n, f"{s:.2f}"))
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory(prefix="ergocover-warm-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_text(sys.stdin.read())
        sim = Simulation(prepare(path), Path(tmp) / "records")
        flag = StopFlag()

        def stop_after_first(*_: object) -> None:
            flag.stop = True

        sim.run(progress=stop_after_first, stop=flag, progress_every=1)
    return 0


if __name__ == "__main__":
    sys.exit(_child())
