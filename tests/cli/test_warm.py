"""The first run's compile in a child process (cli/_warm.py): progress, Ctrl-C, the cache."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ergocover.cli import _warm

pytest.importorskip("numba")

RUN = [sys.executable, "-m", "ergocover", "run", "paper-fig3", "--no-plots"]
SHORT = ["--set", "simulation.duration=0.01"]


def _env(cache: Path) -> dict[str, str]:
    # an empty numba cache: this process starts as on a machine that never compiled
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONUNBUFFERED": "1"}


def _children_using(cache: Path) -> list[int]:
    """Live processes of this user whose environment names ``cache`` (the warm child's)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            env = (proc / "environ").read_bytes()
            state = (proc / "stat").read_text().split()[2]
        except OSError:
            continue
        if str(cache).encode() in env and state != "Z":
            found.append(int(proc.name))
    return found


def test_the_child_reports_are_read_into_progress() -> None:
    seen = _warm._Seen()
    stream = io.StringIO("start block\nstart _avoid\nend _avoid 2.50\nnoise\nend block 9.00\n")
    _warm._read(stream, seen)
    assert seen.done == 2
    assert seen.current == []
    text = _warm._line(seen, 12.0)
    assert "2 functions" in text and "12 s" in text


def test_a_line_names_the_function_being_compiled() -> None:
    seen = _warm._Seen()
    _warm._read(io.StringIO("start block\nstart _blend\n"), seen)
    assert seen.current[-1] == "_blend"
    assert "now _blend" in _warm._line(seen, 1.0)


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_ctrl_c_while_compiling_ends_the_command_and_its_child(tmp_path: Path) -> None:
    cache, out = tmp_path / "cache", tmp_path / "run"
    proc = subprocess.Popen(
        [*RUN, "--out", str(out), *SHORT],
        env=_env(cache),
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stderr is not None
    text = ""
    deadline = time.monotonic() + 120  # a hang guard, not a measurement
    while "compiling the numba kernels" not in text:
        assert proc.poll() is None and time.monotonic() < deadline, text
        text += proc.stderr.readline()
    # the child is compiling now (its listener has reported); the parent waits for it
    assert _children_using(cache), "no child process compiles"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, text + err
    assert "interrupted before the run started; nothing written" in err
    assert "Traceback" not in text + err
    assert not out.exists()
    assert _children_using(cache) == []


def test_compiled_on_disk_is_false_with_an_empty_cache(tmp_path: Path) -> None:
    code = (
        "from ergocover.control import _kernels;"
        "print(_kernels.compiled_on_disk('first_order'), _kernels.compiled_on_disk('second_order'))"
    )
    got = subprocess.run(
        [sys.executable, "-c", code], env=_env(tmp_path), capture_output=True, text=True
    )
    assert got.stdout.split() == ["False", "False"], got.stderr


@pytest.mark.long
def test_the_child_compiles_what_the_run_needs(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = subprocess.run(
        [*RUN, "--out", str(tmp_path / "a"), *SHORT], env=_env(cache), capture_output=True,
        text=True,
    )  # fmt: skip
    assert first.returncode == 0, first.stderr
    assert "compiled the numba kernels for this machine" in first.stderr
    assert "done" in first.stderr
    # the second run finds everything in the cache: no child, no compile notice
    second = subprocess.run(
        [*RUN, "--out", str(tmp_path / "b"), *SHORT], env=_env(cache), capture_output=True,
        text=True,
    )  # fmt: skip
    assert second.returncode == 0, second.stderr
    assert "compil" not in second.stderr, second.stderr
