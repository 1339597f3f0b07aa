"""The README's performance table is generated from benchmarks/results.json (no timing here)."""

from __future__ import annotations

from pathlib import Path

import pytest
from benchmarks.readme import END, START, render, update_readme

RESULTS = {
    "meta": {"date": "D", "cpus": 2, "load_average": [0.5], "load_average_start": [1.5]},
    "cases": [
        {"case": "1", "name": "engine", "unit": "us/step", "median": 19.46, "target": 8.0}
        | {"reference_median": 912.0, "speedup": 46.87},
        {"case": "7", "name": "peak RSS", "unit": "MB", "median": 182.4, "target": 300.0}
        | {"note": "shortened"},
        {"case": "6", "name": "later", "skipped": "scenario does not exist yet"},
    ],
}


def test_render_gives_one_row_per_case_with_target_and_reference() -> None:
    lines = render(RESULTS).splitlines()
    assert lines[2] == (
        "| 1. engine | 19.5 us per step | 8 us per step | **no** | 912 us per step | 46.9x |"
    )
    assert lines[3] == "| 7. peak RSS; shortened | 182 MB | 300 MB | yes |  |  |"
    assert lines[4].startswith("| 6. later | not run: scenario does not exist yet")
    assert "load average 1.5 at the start, 0.5 at the end" in lines[-1]


def test_update_replaces_only_the_marked_table(tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{START}\nold table\n{END}\nafter\n")
    assert update_readme(readme, RESULTS)
    text = readme.read_text()
    assert "old table" not in text and text.startswith("# x\n\nbefore\n")
    assert text.endswith(f"{END}\nafter\n") and render(RESULTS) in text
    assert not update_readme(readme, RESULTS)  # already up to date
    readme.write_text("no markers\n")
    with pytest.raises(ValueError, match="markers"):
        update_readme(readme, RESULTS)


def test_the_readme_table_is_never_made_from_a_partial_run(tmp_path: Path) -> None:
    """`--case 1` or `--quick` write results-partial.json, and `--readme` refuses a partial
    results file: the table would lose every case that was not run."""
    import json

    from benchmarks.__main__ import main

    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"meta": {"quick": True, "cases_run": ["1"]}, "cases": []}))
    readme = Path(__file__).resolve().parents[1] / "README.md"
    before = readme.read_text()
    assert main(["--readme", "--out", str(partial)]) == 2
    assert readme.read_text() == before
