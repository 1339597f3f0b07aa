"""A real subprocess, a real signal: the run stops cleanly and can be resumed bit for bit."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ergocover

ARGS = [
    "--set",
    "simulation.duration=20",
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
    assert 0 < done < 20000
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
