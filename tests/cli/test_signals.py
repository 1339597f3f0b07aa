"""A real subprocess, a real signal: the run stops cleanly and can be resumed bit for bit."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ergocover

CLI = [sys.executable, "-m", "ergocover"]
SHORT = ["--set", "simulation.duration=0.3"]
ARGS = [
    "--set",
    # 200,000 steps, a few seconds compiled: still running when the signal comes (20,000 took
    # 0.24 s, and a CI run once finished inside the 0.3 s the test waits before signalling)
    "simulation.duration=200",
    "--set",
    "simulation.record_every=10",
    "--set",
    "simulation.checkpoint_every=2000",
    "--no-plots",
    "-q",
]


def _start(out: Path, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "ergocover", "run", "paper-fig3", "--out", str(out), *ARGS],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_running(out: Path, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 60
    while not (out / "result.npz").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.3)


@pytest.mark.long
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_cleanly_and_resume_is_exact(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "run"
    proc = _start(out, tmp_path)
    _wait_running(out, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err and "--resume" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    done = summary["steps_completed"]
    assert 0 < done < 200000
    with np.load(out / "result.npz") as d:
        assert d["positions"].shape[0] == d["t"].shape[0]
        assert d["t"][-1] == pytest.approx(done * 0.001)
        assert np.all(np.isfinite(d["positions"]))
    assert (out / "checkpoint.npz").exists()
    assert not list(out.glob(".*.tmp"))
    if sig != signal.SIGINT:
        return
    r = subprocess.run(
        [sys.executable, "-m", "ergocover", "run", "--resume", str(out), "-q", "--no-plots"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert not (out / "checkpoint.npz").exists()
    resumed = ergocover.load_result(out)
    assert resumed.summary["complete"] is True
    full = ergocover.run("paper-fig3", overrides=[a for a in ARGS[1::2] if "=" in a])
    for key, value in full.arrays().items():
        np.testing.assert_array_equal(getattr(resumed, key), value, err_msg=key)


def test_resume_without_checkpoint_is_a_clear_error(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "ergocover", "run", "--resume", str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "no checkpoint.npz" in r.stderr and "Traceback" not in r.stderr


def _handlers_installed(proc: subprocess.Popen[str]) -> None:
    """Wait until ergocover's own handlers are in place: SIGTERM is caught (Python alone
    catches only SIGINT), read from the kernel's SigCgt mask of the process."""
    deadline = time.monotonic() + 60
    bit = 1 << (signal.SIGTERM - 1)
    while True:
        assert proc.poll() is None, proc.communicate()
        with open(f"/proc/{proc.pid}/status") as fh:
            mask = next(int(ln.split()[1], 16) for ln in fh if ln.startswith("SigCgt:"))
        if mask & bit:
            return
        assert time.monotonic() < deadline
        time.sleep(0.005)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_while_building_says_nothing_was_written(
    tmp_path: Path, sig: signal.Signals
) -> None:
    # a 2000 x 2000 target grid: the build takes seconds, the signal comes at its start
    proc = subprocess.Popen(
        [*CLI, "run", "paper-fig3", "--out", "out", "--set", "target.resolution=2000"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _handlers_installed(proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    assert err == "error: interrupted before the run started; nothing written\n"
    assert not (tmp_path / "out").exists()


def test_ctrl_c_while_drawing_says_the_result_is_complete(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*CLI, "run", "paper-fig3", "--out", "run", "-q", "--animate", *SHORT],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    # the summary says complete once the result is written; the 200-frame animation follows
    while '"complete": true' not in (
        (out / "summary.json").read_text() if (out / "summary.json").exists() else ""
    ):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    # on a busy machine the signal can land between the last result file and the first
    # figure ("before"), or during the drawing ("while"); the guarantee is the same
    assert err in {
        f"error: interrupted {when} drawing figures; result.npz, scenario.yaml and summary.json "
        "are complete, redraw with `ergocover plot run` and `ergocover animate run`\n"
        for when in ("while", "before")
    }, err
    result = ergocover.load_result(out)
    assert result.summary["complete"] is True and result.positions.shape == (301, 4, 2)
    assert not list(out.glob(".*"))  # the figure being drawn left no temporary file
    assert not (out / "checkpoint.npz").exists()
    r = subprocess.run([*CLI, "plot", "run"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0 and (out / "metric.png").exists(), r.stderr


def test_ctrl_c_while_rendering_an_animation(tmp_path: Path) -> None:
    r = subprocess.run(
        [*CLI, "run", "paper-fig3", "--out", "run", "-q", "--no-plots", *SHORT],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    proc = subprocess.Popen(
        [*CLI, "animate", "run", "--format", "gif", "--duration", "60"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # rendering has begun once the GIF's temporary file exists
    deadline = time.monotonic() + 120
    while not list((tmp_path / "run").glob(".animation.gif.*")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err == (
        "error: interrupted while rendering the animation; nothing written, run is unchanged\n"
    )
    assert not [p.name for p in (tmp_path / "run").iterdir() if "animation" in p.name]


def test_a_signal_that_c_code_turned_into_another_error_is_still_an_interruption() -> None:
    # matplotlib's converters turn the exception raised by the handler inside a draw call
    # into "ValueError: Invalid affine transformation matrix" (seen once in CI, while an
    # animation rendered); the command must still end as interrupted (exit 130)
    from ergocover.cli import _signals

    with _signals.handled():
        _signals.on_interrupt("interrupted while rendering")
        with pytest.raises(_signals.Interrupted) as got:
            try:
                try:
                    _signals._handler(signal.SIGINT, None)  # what the signal would do
                except _signals.Interrupted:
                    raise ValueError("Invalid affine transformation matrix") from None
            except ValueError:
                _signals.reraise_if_interrupted("interrupted while rendering")
                raise
        assert got.value.exit_code == 130 and str(got.value) == "interrupted while rendering"
        # without a signal, the error is the error
        _signals.on_interrupt("interrupted while rendering")
        with pytest.raises(ValueError):
            try:
                raise ValueError("a real bug")
            except ValueError:
                _signals.reraise_if_interrupted("interrupted while rendering")
                raise


# A sitecustomize that sends this process a signal as the import of one module begins: a
# deterministic "Ctrl-C 20-50 ms after start", while the command line is still being imported
# (an audit hook sees every import; the handler runs as soon as the hook returns).
_SIGNAL_AT_IMPORT = """
import os, signal, sys
_at, _sig = os.environ["ERGOCOVER_TEST_IMPORT"], int(os.environ["ERGOCOVER_TEST_SIGNAL"])
_fired = []
def _hook(event, args):
    if event == "import" and args[0] == _at and not _fired:
        _fired.append(1)
        os.kill(os.getpid(), _sig)
sys.addaudithook(_hook)
"""


@pytest.mark.parametrize(
    ("module", "sig", "command"),
    [
        ("typer", signal.SIGINT, "run"),
        ("typer.main", signal.SIGTERM, "run"),
        ("ergocover.cli._files", signal.SIGINT, "validate"),
    ],
    ids=["SIGINT importing typer", "SIGTERM importing typer.main", "SIGINT, validate"],
)
def test_a_signal_while_the_command_line_is_imported(
    tmp_path: Path, module: str, sig: signal.Signals, command: str
) -> None:
    # found by signalling `ergocover run` 20-50 ms after its start: Python's default handler
    # was still in place while ergocover.cli (typer, click, rich) was imported, and printed a
    # KeyboardInterrupt traceback; ergocover._startup now handles the signals first
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_SIGNAL_AT_IMPORT)
    src = Path(__file__).resolve().parents[2] / "src"
    env = {
        **os.environ,
        "PYTHONPATH": f"{hook}{os.pathsep}{src}",
        "ERGOCOVER_TEST_IMPORT": module,
        "ERGOCOVER_TEST_SIGNAL": str(int(sig)),
    }
    r = subprocess.run(
        [*CLI, command, "paper-fig3", *(["--out", "out"] if command == "run" else [])],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    said = " before the run started; nothing written" if command == "run" else "; nothing written"
    assert (r.returncode, r.stderr, r.stdout) == (128 + sig, f"error: interrupted{said}\n", "")
    assert not (tmp_path / "out").exists()


# The command with its build replaced by one that receives a real SIGINT and then raises what
# pybind11 makes of the exception the handler raised (scipy's and matplotlib's compiled
# modules: "ImportError: initialization failed", seen once in ~55 Ctrl-Cs at 2 s).
_SIGNAL_IN_AN_EXTENSION = """
import os, signal, sys
import ergocover.api as api
def build(scenario):
    try:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100000):  # the handler runs at the loop's first jump
            pass
    except BaseException:
        raise ImportError("initialization failed") from None
    raise AssertionError("no signal arrived")
api.build_problem = build
sys.argv = ["ergocover", *sys.argv[1:]]
import runpy
runpy.run_module("ergocover", run_name="__main__")  # python -m ergocover
"""


@pytest.mark.parametrize(
    ("command", "message"),
    [
        ("run", "interrupted before the run started; nothing written"),
        ("validate", "interrupted; nothing written"),  # a command without its own phases
    ],
)
def test_a_signal_that_an_import_turned_into_an_import_error(
    tmp_path: Path, command: str, message: str
) -> None:
    src = Path(__file__).resolve().parents[2] / "src"
    args = [command, "paper-fig3", *(["--out", "out"] if command == "run" else [])]
    r = subprocess.run(
        [sys.executable, "-c", _SIGNAL_IN_AN_EXTENSION, *args],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(src)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (r.returncode, r.stderr, r.stdout) == (130, f"error: {message}\n", "")
    assert not (tmp_path / "out").exists()


def test_an_interrupted_animation_leaves_no_temporary_file(tmp_path: Path) -> None:
    # a signal can land between the temporary file's creation and its writer's cleanup
    from ergocover.cli import _drop_temporaries

    for name in (".animation.gif.ab12.tmp", ".animation.mp4.x9.tmp", "animation.gif", "x.tmp"):
        (tmp_path / name).write_text("")
    _drop_temporaries(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["animation.gif", "x.tmp"]
    (tmp_path / ".movie.mp4.q.tmp").write_text("")
    _drop_temporaries(tmp_path / "movie.mp4")
    assert not (tmp_path / ".movie.mp4.q.tmp").exists()
