"""The README's Python example runs as written, and its quickstart names the Makefile targets."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_python_example_runs(tmp_path: Path) -> None:
    blocks = re.findall(r"```python\n(.*?)```", README, re.S)
    assert blocks, "the README has a Python example"
    script = tmp_path / "example.py"
    script.write_text(blocks[0])
    env = {**os.environ, "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "out" / "my-run" / "result.npz").exists()
    # the online loop printed a finite phi and the counters
    assert "FirstOrderStats(steps=1000" in out.stdout


def test_quickstart_is_two_make_commands() -> None:
    quick = README.split("## Quickstart", 1)[1].split("##", 1)[0]
    commands = re.findall(r"^make (\w+)", quick, re.M)
    assert commands == ["demo", "test"]
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^demo:", makefile, re.M) and re.search(r"^test:", makefile, re.M)


def _seed_spread() -> ModuleType:
    spec = importlib.util.spec_from_file_location("seed_spread", ROOT / "tools" / "seed_spread.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_chaotic_numbers_are_the_stored_medians_and_ranges() -> None:
    # the README's table of phi and clearances is tools/seed_spread.py's rendering of its file
    tool = _seed_spread()
    rows = json.loads((ROOT / "docs" / "seed_spread.json").read_text())["rows"]
    assert tool.with_table(README, rows) == README
    names = {r["scenario"] for r in rows}
    assert {"paper-fig3", "map-office"} <= names
    for r in rows:
        assert r["starts"] >= 5 and r["phi_T"]["min"] <= r["phi_T"]["median"] <= r["phi_T"]["max"]
        if r["scenario"] != "paper-fig4":  # the paper's baseline without avoidance
            assert set(r["counts"].values()) == {0}, r["scenario"]
