"""phi(T) and the safety figures of built-ins as medians and ranges over perturbed starts.

A run of the ergodic law is chaotic: a difference in the last bit of a position (a fused
multiply-add on one CPU, another BLAS kernel on another) grows until two machines follow
different trajectories, with phi(T) a factor of 2-3 apart. The README therefore reports such
numbers as the median and range over starts perturbed by ``--scale`` (1e-9 of the domain by
default, the size of a rounding difference), measured by this script. On one machine, one
start gives the same numbers bit for bit, run after run.

Usage::

    python tools/seed_spread.py paper-fig3 map-office --seeds 10
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

import numpy as np

import ergocover
from ergocover.api import prepare


def perturbed(name: str, seed: int, scale: float) -> list[str]:
    """Overrides that move every start of ``name`` by about ``scale`` of the domain."""
    problem = prepare(name)
    x0 = problem.initial_positions + (problem.origin if problem.origin is not None else 0.0)
    lengths = np.asarray(problem.domain.upper)
    rng = np.random.default_rng(seed)
    moved = x0 + rng.normal(scale=scale, size=x0.shape) * lengths
    return [f"agents.positions={json.dumps(moved.tolist())}"]


def spread(name: str, seeds: int, scale: float) -> dict[str, object]:
    """Median and range of phi(T), min clearance and closest agents over ``seeds`` starts."""
    rows = []
    for seed in range(seeds):
        s = ergocover.run(name, overrides=perturbed(name, seed, scale)).summary
        rows.append((s["phi_final"], s["min_clearance"], s["min_agent_distance"]))
    out: dict[str, object] = {"scenario": name, "starts": seeds, "scale": scale}
    for i, key in enumerate(("phi_T", "min_clearance", "min_agent_distance")):
        values = [float(r[i]) for r in rows if r[i] is not None]
        if values:
            out[key] = {
                "median": statistics.median(values),
                "min": min(values),
                "max": max(values),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    """Print one JSON line per scenario."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scale", type=float, default=1e-9)
    args = ap.parse_args(argv)
    for name in args.scenarios:
        print(json.dumps(spread(name, args.seeds, args.scale)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
