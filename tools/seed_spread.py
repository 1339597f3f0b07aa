"""phi and the safety figures of built-ins as medians and ranges over perturbed starts.

A run of the ergodic law is chaotic: a difference in the last bit of a position (a fused
multiply-add on one CPU, another BLAS kernel on another) grows until two machines follow
different trajectories, with phi(T) a factor of 2-3 apart. The README therefore reports such
numbers as the median and range over starts perturbed by ``--scale`` (1e-9 of the domain by
default, the size of a rounding difference), measured by this script. What holds on every
machine and every start is the safety figures: 0 samples inside obstacles, outside the domain
or below the keep-out. On one machine, one start gives the same numbers bit for bit, run after
run (tests/sim/test_reference_positions.py).

Usage::

    python tools/seed_spread.py paper-fig3 map-office --seeds 10 --json docs/seed_spread.json
    python tools/seed_spread.py --markdown docs/seed_spread.json   # the table
    python tools/seed_spread.py --readme README.md docs/seed_spread.json   # into the README

The README's table sits between the markers ``<!-- seed-spread:begin -->`` and
``<!-- seed-spread:end -->``; tests/test_readme.py checks that it is this file's table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import ergocover
from ergocover.api import prepare
from ergocover.control.blocks import kernel_of

#: Figures taken from each run's summary.
FIGURES = ("phi_T10", "phi_T2", "phi_T", "min_clearance", "min_agent_distance", "wall_s")
#: Counts that must be 0 in every run of a method with avoidance on.
COUNTS = ("samples_inside_obstacles", "samples_outside_domain", "samples_below_agent_keepout")


def perturbed(name: str, seed: int, scale: float) -> list[str]:
    """Overrides that move every start of ``name`` by about ``scale`` of the domain."""
    problem = prepare(name)
    x0 = problem.initial_positions + (problem.origin if problem.origin is not None else 0.0)
    lengths = np.asarray(problem.domain.upper)
    rng = np.random.default_rng(seed)
    moved = x0 + rng.normal(scale=scale, size=x0.shape) * lengths
    return [f"agents.positions={json.dumps(moved.tolist())}"]


def _figures(s: dict[str, Any], duration: float) -> dict[str, float | None]:
    at = s.get("phi_at", {})

    def phi_near(frac: float) -> float | None:
        key = f"{frac * duration:g}"
        return float(at[key]) if key in at else None

    return {
        "phi_T10": phi_near(0.1),
        "phi_T2": phi_near(0.5),
        "phi_T": float(s["phi_final"]),
        "min_clearance": s.get("min_clearance"),
        "min_agent_distance": s.get("min_agent_distance"),
        "wall_s": float(s["wall_time_s"]),
    }


def spread(name: str, seeds: int, scale: float) -> dict[str, Any]:
    """Median and range of each figure over ``seeds`` perturbed starts, and the counts' sums."""
    runs = []
    problem = prepare(name)
    duration = float(problem.scenario.simulation.duration)
    for seed in range(seeds):
        s = ergocover.run(name, overrides=perturbed(name, seed, scale)).summary.to_dict()
        runs.append((_figures(s, duration), {k: int(s.get(k) or 0) for k in COUNTS}, s))
    out: dict[str, Any] = {
        "scenario": name,
        "duration": duration,
        "starts": seeds,
        "scale": scale,
        "engine": kernel_of(problem.controller),
        "counts": {k: sum(r[1][k] for r in runs) for k in COUNTS},
    }
    for key in FIGURES:
        values = [float(v) for r in runs if (v := r[0][key]) is not None]
        if values:
            out[key] = {
                "median": statistics.median(values),
                "min": min(values),
                "max": max(values),
            }
    return out


def _cell(entry: dict[str, Any], key: str, fmt: str) -> str:
    if key not in entry:
        return ""
    med, lo, hi = (format(entry[key][k], fmt) for k in ("median", "min", "max"))
    return med if lo == hi else f"{med} [{lo}, {hi}]"


def markdown(rows: list[dict[str, Any]]) -> str:
    """The README's table: medians with [min, max] over the starts."""
    head = (
        "| scenario | phi(T/10) | phi(T/2) | phi(T) | min clearance | closest agents | "
        "inside / outside / below keep-out (all runs) | run time (median) |\n" + "|---" * 8 + "|"
    )
    lines = [head]
    for e in rows:
        counts = " / ".join(str(e["counts"][k]) for k in COUNTS)
        lines.append(
            f"| {e['scenario']} (T = {e['duration']:g}) | {_cell(e, 'phi_T10', '.1e')} | "
            f"{_cell(e, 'phi_T2', '.1e')} | {_cell(e, 'phi_T', '.1e')} | "
            f"{_cell(e, 'min_clearance', '.4f')} | {_cell(e, 'min_agent_distance', '.4f')} | "
            f"{counts} | {e['wall_s']['median']:.1f} s |"
        )
    return "\n".join(lines)


BEGIN, END = "<!-- seed-spread:begin -->", "<!-- seed-spread:end -->"


def with_table(readme: str, rows: list[dict[str, Any]]) -> str:
    """``readme`` with the text between :data:`BEGIN` and :data:`END` replaced by the table."""
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{markdown(rows)}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    """Measure (``--json OUT``) or print the table of a stored file (``--markdown FILE``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scale", type=float, default=1e-9)
    ap.add_argument("--json", type=Path, help="add the measured rows to this file")
    ap.add_argument("--markdown", type=Path, help="print the table of this file")
    ap.add_argument("--readme", nargs=2, type=Path, metavar=("README", "FILE"))
    args = ap.parse_args(argv)
    if args.markdown is not None:
        print(markdown(json.loads(args.markdown.read_text())["rows"]))
        return 0
    if args.readme is not None:
        readme, stored_file = args.readme
        rows = json.loads(stored_file.read_text())["rows"]
        readme.write_text(with_table(readme.read_text(), rows))
        return 0
    stored: dict[str, Any] = {"rows": []}
    if args.json is not None and args.json.exists():
        stored = json.loads(args.json.read_text())
    for name in args.scenarios:
        row = spread(name, args.seeds, args.scale)
        print(json.dumps(row), flush=True)
        stored["rows"] = [r for r in stored["rows"] if r["scenario"] != name] + [row]
        stored["machine"] = {
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "ergocover": ergocover.__version__,
            "date": time.strftime("%Y-%m-%d"),
        }
        if args.json is not None:
            tmp = args.json.with_suffix(".tmp")
            tmp.write_text(json.dumps(stored, indent=1) + "\n")
            tmp.replace(args.json)  # whole or not at all
    return 0


if __name__ == "__main__":
    sys.exit(main())
