"""The import contracts of pyproject.toml fail when broken: a wrong import planted in a copy.

``make layers`` runs import-linter on the package; these tests copy the package, plant one
wrong import each, and expect the matching contract to be reported broken.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter not installed")


def _lint(tmp: Path, module: str, line: str) -> subprocess.CompletedProcess[str]:
    shutil.copytree(ROOT / "src" / "ergocover", tmp / "src" / "ergocover")
    shutil.copy(ROOT / "pyproject.toml", tmp / "pyproject.toml")
    if module:
        target = tmp / "src" / "ergocover" / module
        target.write_text(target.read_text() + f"\n{line}\n")
    env = {**os.environ, "PYTHONPATH": str(tmp / "src")}
    return subprocess.run(
        [str(LINT), "--config", str(tmp / "pyproject.toml"), "--no-cache"],
        cwd=tmp,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_contracts_hold_on_the_package(tmp_path: Path) -> None:
    r = _lint(tmp_path, "", "")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("core/domain.py", "import numba", "Only the kernels package imports numba"),
        ("sim/engine.py", "import numba", "Only the kernels package imports numba"),
        ("core/metric.py", "import ergocover.sim.engine", "Layers"),
        ("geometry/shapes.py", "import ergocover.io.schema", "Layers"),
        ("control/contract.py", "import yaml", "Math layers never import"),
        ("core/basis.py", "import ergocover.core.metric", "No import cycles"),
    ],
)
def test_a_planted_wrong_import_breaks_its_contract(
    tmp_path: Path, module: str, line: str, contract: str
) -> None:
    r = _lint(tmp_path, module, line)
    assert r.returncode != 0, r.stdout
    broken = [s for s in r.stdout.splitlines() if " BROKEN" in s]
    assert any(s.startswith(contract) for s in broken), r.stdout
