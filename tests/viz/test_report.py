"""report.html never misleads (issue 27, section 5), checked on constructed sweep tables: the
engine of each row is named, few runs are drawn as points, shares never round to 0 or 1, and
the page says that the peers run behind our safety layer."""

from __future__ import annotations

import re
from collections.abc import Mapping
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from ergocover.io.study import CURVES_FILE, RUNS_FILE, _write_parquet
from ergocover.viz._svg import POINTS_BELOW, Axes, fmt_share
from ergocover.viz.report import UNKNOWN_ENGINE, build_report, method_summary

pytest.importorskip("pyarrow", reason="the [sweep] extra (pyarrow) is not installed")

# coverage shares just below 1: a 3-significant-digit format showed each of them as "1"
SHARES = (0.9996, 0.9997, 0.99996)


def sweep_rows(
    engines: Mapping[str, str | None], runs: int = 3
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows and curves of a sweep: ``runs`` ok runs per method, on the given engines (``None``:
    a row without the column, as in tables of older versions)."""
    rows: list[dict[str, Any]] = []
    curves: list[dict[str, Any]] = []
    for method, engine in engines.items():
        for k in range(runs):
            i = len(rows)
            row: dict[str, Any] = {
                "run_id": f"run{i}",
                "index": i,
                "method": method,
                "status": "ok",
                "error": "",
                "phi_final": 1e-3 * (k + 1),
                "coverage_final": SHARES[k % len(SHARES)],
                "t_cov50": 0.2 + 0.1 * k,
                "t_cov90": 0.3 + 0.1 * k,
                "time_per_step_us": (10.0 if engine == "numba" else 300.0) + k,
                "collision": False,
                "samples_inside_obstacles": 0,
                "agent_collisions": 0,
                "min_obstacle_clearance": 0.01,
                "min_agent_distance": 0.05,
            }
            if engine is not None:
                row["engine"] = engine
            rows.append(row)
            curves.append(
                {
                    "run_id": row["run_id"],
                    "t": [0.0, 0.5, 1.0],
                    "phi": [None, 0.1, row["phi_final"]],
                    "coverage": [0.0, 0.5, row["coverage_final"]],
                }
            )
    return rows, curves


def sweep_folder(path: Path, engines: Mapping[str, str | None], runs: int = 3) -> Path:
    """A sweep folder holding :func:`sweep_rows`' table."""
    rows, curves = sweep_rows(engines, runs)
    path.mkdir(parents=True, exist_ok=True)
    _write_parquet(path / RUNS_FILE, rows)
    _write_parquet(path / CURVES_FILE, curves)
    return path


MIXED = {"ergodic": "numba", "hedac": "numpy", "lawnmower": "numpy"}


class _Table(HTMLParser):
    """The header and the cells of ``#summary-table``, as text."""

    def __init__(self) -> None:
        super().__init__()
        self.inside = False
        self.head: list[str] = []
        self.rows: list[list[str]] = []
        self.cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table" and ("id", "summary-table") in attrs:
            self.inside = True
        elif self.inside and tag == "tr":
            self.rows.append([])
        elif self.inside and tag in ("td", "th"):
            self.cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "table":
            self.inside = False
        elif self.inside and tag in ("td", "th") and self.cell is not None:
            self.rows[-1].append("".join(self.cell).strip())
            self.cell = None

    def handle_data(self, data: str) -> None:
        if self.cell is not None:
            self.cell.append(data)


def table(html: str) -> list[dict[str, str]]:
    """The summary table's rows as ``{header: cell}``."""
    parser = _Table()
    parser.feed(html)
    head, *body = parser.rows
    assert all(len(r) == len(head) for r in body)
    return [dict(zip(head, r)) for r in body]


def test_the_table_names_each_rows_engine(tmp_path: Path) -> None:
    html = build_report(sweep_folder(tmp_path / "s", MIXED))
    rows = table(html)
    assert [(r["method"], r["engine"]) for r in rows] == list(MIXED.items())
    # the time per step figure says under each method which engine ran
    notes = re.findall(r'class="tick category-note" data-index="\d+">([^<]*)<', html)
    assert notes == list(MIXED.values())
    assert "The times per step mix engines" in html
    assert "ergodic: numba; hedac: numpy; lawnmower: numpy" in html


def test_one_engine_for_all_says_so(tmp_path: Path) -> None:
    same = dict.fromkeys(MIXED, "numpy")
    html = build_report(sweep_folder(tmp_path / "s", same))
    assert "mix engines" not in html
    assert "Every run stepped on the same engine (numpy)" in html
    assert [r["engine"] for r in table(html)] == ["numpy"] * 3


def test_a_table_without_engines_says_unknown(tmp_path: Path) -> None:
    """Tables written before the column existed: the report does not guess."""
    html = build_report(sweep_folder(tmp_path / "s", dict.fromkeys(MIXED)))
    assert [r["engine"] for r in table(html)] == [UNKNOWN_ENGINE] * 3
    rows, _ = sweep_rows({"ergodic": "numba", "hedac": None})
    assert [s["engines"] for s in method_summary(rows)] == [["numba"], [UNKNOWN_ENGINE]]


def test_shares_never_show_one_unless_exactly_one(tmp_path: Path) -> None:
    html = build_report(sweep_folder(tmp_path / "s", MIXED))
    for row in table(html):
        median, low, high = re.findall(r"[\d.]+", row["coverage at T"])
        assert float(median) < 1 and float(low) < 1 and float(high) < 1, row
        assert row["reached 90 %"] == "100 %"  # every run reached it: exactly 1
        assert row["collision rate"] == "0 %"
    # the tooltips of the coverage figure: no "1" either
    figure = re.search(r'<svg id="fig-coverage-final".*?</svg>', html)
    assert figure is not None
    shown = re.findall(r"<title>[^:<]*: ([\d.e+-]+)</title>", figure.group(0))
    assert len(shown) == 9 and all(float(v) < 1 for v in shown), shown


@pytest.mark.parametrize(
    ("value", "scale", "text"),
    [
        (0.9996, 1.0, "0.9996"),
        (0.99996, 1.0, "0.9999"),
        (1 - 1e-12, 1.0, "0.9999"),
        (1.0, 1.0, "1"),
        (0.0, 1.0, "0"),
        (2 / 3, 1.0, "0.6667"),
        (1e-7, 1.0, "1e-07"),
        (0.99996, 100.0, "99.99"),
        (999 / 1000, 100.0, "99.9"),
        (1.0, 100.0, "100"),
        (float("nan"), 1.0, "n/a"),
    ],
)
def test_fmt_share(value: float, scale: float, text: str) -> None:
    assert fmt_share(value, scale) == text


@pytest.mark.parametrize("runs", [1, 3, POINTS_BELOW - 1])
def test_few_runs_are_drawn_as_points(tmp_path: Path, runs: int) -> None:
    """A violin of 3 runs drew a smooth shape the data do not have; below POINTS_BELOW runs
    every run is a point and there is no violin."""
    html = build_report(sweep_folder(tmp_path / "s", MIXED, runs))
    figure = re.search(r'<svg id="fig-phi-final".*?</svg>', html)
    assert figure is not None
    svg = figure.group(0)
    assert 'class="violin"' not in svg
    for method in MIXED:
        values = re.findall(rf'class="point" data-name="{method}" data-value="([^"]+)"', svg)
        assert sorted(float(v) for v in values) == pytest.approx(
            [1e-3 * (k + 1) for k in range(runs)]
        )


def test_many_runs_are_drawn_as_a_violin() -> None:
    ax = Axes(xlim=(0.0, 1.0), ylim=(0.0, 1.0))
    ax.violin(0.5, [0.1 * k for k in range(POINTS_BELOW)], "C0", "ergodic")
    svg = "".join(ax.parts)
    assert svg.count('class="violin"') == 1 and 'class="point"' not in svg


def test_the_page_says_the_peers_run_behind_our_safety_layer(tmp_path: Path) -> None:
    html = build_report(sweep_folder(tmp_path / "s", MIXED))
    note = re.search(r"<p class='meta' id='peer-note'>(.*?)</p>", html)
    assert note is not None
    text = re.sub(r"<[^>]+>", "", note.group(1))
    assert text.startswith(
        "The peer methods run behind ergocover's safety layer (hedac, lawnmower)"
    )
    # a sweep of ours alone has no peers to speak of
    alone = build_report(sweep_folder(tmp_path / "alone", {"ergodic": "numba"}))
    assert "peer-note" not in alone
