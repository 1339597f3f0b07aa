"""cProfile of the many-agent benchmark world (case 8 of ``python -m benchmarks``).

``python tools/profile_many.py N STEPS`` builds the world of case 8 for ``N`` first-order agents
(1000 agents per unit area, the ten obstacles of case 2 scaled with the domain, 50 x 50 modes),
runs ``STEPS`` steps under cProfile and prints the wall time per step and the 25 functions that
take the most time of their own. The decisions of the performance work come from this profile.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.cases import many_agents_world

from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.engine import Simulation


def main() -> None:
    n, steps = int(sys.argv[1]), int(sys.argv[2])
    data = many_agents_world(n, steps)
    sim = Simulation(build_problem(scenario_from_dict(data)))
    profile = cProfile.Profile()
    start = time.perf_counter()
    profile.enable()
    sim.run()
    profile.disable()
    print(f"{(time.perf_counter() - start) / sim.steps:.4g} s per step under the profiler")
    pstats.Stats(profile).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
