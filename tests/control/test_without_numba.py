"""ergocover without numba (the ``fast`` extra not installed): the numpy path works, and asking
for the compiled kernel is one clear error.

CI installs ``[fast]``, so these run in subprocesses whose import system refuses ``numba`` the
way a missing package does (``ModuleNotFoundError`` naming it), before anything is imported.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# Makes ``numba`` (and its submodules) unimportable, as if it were not installed.
NO_NUMBA = """
import sys

class _NoNumba:
    def find_spec(self, name, path=None, target=None):
        if name == "numba" or name.startswith("numba."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, _NoNumba())
"""

# ``python -c`` prelude that then runs the CLI with the remaining arguments
CLI = (
    NO_NUMBA
    + """
import runpy
sys.argv = ["ergocover", *sys.argv[1:]]
runpy.run_module("ergocover", run_name="__main__", alter_sys=True)
"""
)


def _python(code: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_the_prelude_really_hides_numba(tmp_path: Path) -> None:
    pytest.importorskip("numba")  # otherwise there is nothing to hide
    r = _python(NO_NUMBA + "import numba\n", cwd=tmp_path)
    assert r.returncode == 1 and "ModuleNotFoundError: No module named 'numba'" in r.stderr


def test_control_layer_works_without_numba(tmp_path: Path) -> None:
    code = (
        NO_NUMBA
        + """
import numpy as np
import ergocover.control
from ergocover import ConfigurationError, Domain, FirstOrderController, FourierBasis
from ergocover.control.contract import check_controller

basis = FourierBasis(Domain((1.0, 1.0)), modes=6)
mu = np.zeros(basis.shape)
mu[0, 0] = 1.0
ctrl = FirstOrderController(basis, mu, u_max=1.0, dt=0.01)
check_controller(ctrl, steps=5)
u = ctrl.step(positions=np.array([[0.2, 0.3], [0.7, 0.6]]))
print("norms", *np.linalg.norm(u, axis=1).round(12))
try:
    FirstOrderController(basis, mu, u_max=1.0, dt=0.01, kernel="numba")
except ConfigurationError as err:
    print("refused:", err)
print("numba loaded:", any(m.split(".")[0] == "numba" for m in sys.modules))
"""
    )
    r = _python(code, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "norms 1.0 1.0"  # the baseline law runs at full speed
    assert lines[1].startswith("refused: the 'numba' step kernel needs numba")
    assert "pip install numba" in lines[1] and "'numpy' kernel" in lines[1]
    assert lines[2] == "numba loaded: False"


def test_every_module_but_the_kernel_imports_without_numba(tmp_path: Path) -> None:
    # what the doctest and docstring tests import: only the compiled backends need numba
    code = (
        NO_NUMBA
        + """
import importlib, pkgutil
import ergocover
failed = []
for info in pkgutil.walk_packages(ergocover.__path__, prefix="ergocover."):
    if info.name.endswith("__main__"):
        continue
    try:
        importlib.import_module(info.name)
    except ImportError as err:
        failed.append(f"{info.name}: {err}")
print(*failed, sep="\\n")
"""
    )
    r = _python(code, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [
        "ergocover.control._kernels.checks: No module named 'numba'",
        "ergocover.control._kernels.first_order: No module named 'numba'",
        "ergocover.control._kernels.second_order: No module named 'numba'",
    ]


def test_cli_runs_on_numpy_and_refuses_numba_engine(tmp_path: Path) -> None:
    short = ["--set", "simulation.duration=0.05", "-q", "--no-plots", "--force"]
    r = _python(CLI, "run", "paper-fig3", *short, "--out", "without", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    # the same run with numba importable, on the numpy engine (engine: auto would take the
    # compiled one there), gives the same arrays: the numpy path does not depend on whether
    # numba is installed
    numpy_engine = ["--set", "simulation.engine=numpy", "--out", "with"]
    r = subprocess.run(
        [sys.executable, "-m", "ergocover", "run", "paper-fig3", *short, *numpy_engine],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    a, b = np.load(tmp_path / "without/result.npz"), np.load(tmp_path / "with/result.npz")
    assert a.files == b.files and a["positions"].shape == (51, 4, 2)
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)

    r = _python(CLI, "run", "paper-fig3", *short, "--set", "simulation.engine=numba", cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.startswith("error: ") and "Traceback" not in r.stderr
    assert "numba" in r.stderr and "pip install numba" in r.stderr
    assert not (tmp_path / "out").exists()  # refused before anything was written
