"""The box's cosines against the free space's eigenfunctions on a floor plan, for each method.

Runs a built-in (default ``map-office``) once per (method, basis) and prints one row each:
the share of the free floor seen at a few times (the scenario's sensor footprint), ``t50`` and
``t90``, stuck events and escape steps, samples inside walls, the closest approach to a wall's
margin and the time per step. Single runs of a chaotic system: read the table as one sample, the
medians over seeds come from a sweep.

Usage::

    python tools/basis_compare.py                          # map-office, ergodic and hedac
    python tools/basis_compare.py --methods ergodic --duration 120 --modes 400
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario
from ergocover.sim.coverage import coverage_of_result, shape_blocker
from ergocover.sim.engine import simulate


def _row(method: str, kind: str, args: argparse.Namespace) -> dict[str, object]:
    sets = [f"method={method}", f"basis.kind={kind}", f"simulation.duration={args.duration}"]
    sets.append(f"basis.modes={args.modes if kind == 'free-space' else args.cosine_modes}")
    if kind == "free-space" and args.cell:
        sets.append(f"basis.cell={args.cell}")
    t0 = time.perf_counter()
    s = load_scenario(args.scenario, sets)
    problem = build_problem(s)
    setup = time.perf_counter() - t0
    res = simulate(problem)
    blocked = shape_blocker(problem.shapes, res.shape_offsets)
    t, share, _ = coverage_of_result(res, float(s.sensor.radius), blocked)

    def at(when: float) -> float:
        return float(share[min(int(np.searchsorted(t, when)), share.size - 1)])

    def reach(level: float) -> float:
        hit = np.flatnonzero(share >= level)
        return float(t[hit[0]]) if hit.size else float("nan")

    summ = res.summary
    return {
        "method": method,
        "basis": kind,
        "cov@30": at(30.0),
        "cov@60": at(60.0),
        "cov@T": float(share[-1]),
        "t50": reach(0.5),
        "t90": reach(0.9),
        "stuck": summ.stuck_events,
        "escape": summ.escape_steps,
        "inside": summ.samples_inside_obstacles,
        "min_clear": summ.min_clearance,
        "us/step": summ.time_per_step_us,
        "setup_s": setup,
    }


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="map-office")
    ap.add_argument("--methods", default="ergodic,hedac")
    ap.add_argument("--duration", type=float, default=240.0)
    ap.add_argument("--modes", type=int, default=200, help="free-space eigenfunctions")
    ap.add_argument("--cosine-modes", type=int, default=50, help="cosine modes per axis")
    ap.add_argument("--cell", type=float, default=0.0, help="free-space cell (0: default)")
    args = ap.parse_args(argv)
    rows = [_row(m, k, args) for m in args.methods.split(",") for k in ("cosine", "free-space")]
    keys = list(rows[0])
    print(" | ".join(keys))
    for r in rows:
        print(" | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
