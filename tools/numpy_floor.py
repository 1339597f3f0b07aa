"""What one numpy step of figure 3 costs, part by part (the floor of the numpy engine).

``OPENBLAS_NUM_THREADS=1 python tools/numpy_floor.py [MODES]`` builds ``paper-fig3`` with
``MODES`` modes per axis (default 50) on the numpy kernel, walks 300 steps of its run, and
times with ``timeit`` (best of 5) each part of the law at that state: the cosine tables, the
harmonic sums, the gradient ``B_j`` (eq. 16), the direction (eq. 18), the speed bound (eq. 24)
and ``phi`` (eq. 2). Their sum is what the law alone costs as separate numpy calls, before any
safety check and the engine's records; a whole step and one tiny numpy call are timed for
scale. Each part is a handful of numpy calls on arrays of a few hundred numbers, where a call
costs its fixed overhead (0.3-1 us), not its arithmetic.
"""

from __future__ import annotations

import dataclasses
import sys
import timeit
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ergocover.api import prepare
from ergocover.control.avoidance import ergodic_direction
from ergocover.control.first_order import FirstOrderController
from ergocover.control.safety.static import clip_to_bound


def best_us(f: Callable[[], object], number: int = 20000) -> float:
    """Best of five ``timeit`` runs, in microseconds per call."""
    f()
    return min(timeit.repeat(f, number=number, repeat=5)) / number * 1e6


def main() -> None:
    m = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    problem = prepare("paper-fig3", [f"basis.modes={m}", f"target.resolution={max(100, m)}"])
    assert isinstance(problem.controller, FirstOrderController)
    ctrl = dataclasses.replace(problem.controller, kernel="numpy")
    assert ctrl.obstacles is not None
    x = problem.initial_positions.copy()
    for _ in range(300):  # away from the start, where the team is still bunched
        x = x + ctrl.step(positions=x) * ctrl.dt
    buf = ctrl._buffers(ctrl._geometry(ctrl.obstacles), x.shape[0])
    spec, s_k = buf.spectral, buf.s_k
    b = spec.gradient(s_k).copy()
    v = -ergodic_direction(b)[0]
    parts = {
        "cosine tables": lambda: spec.tables(x),
        "harmonic sums": lambda: spec.sum_f(ctrl.dt),
        "gradient B_j (eq. 16)": lambda: spec.gradient(s_k),
        "direction (eq. 18)": lambda: ergodic_direction(b),
        "speed bound (eq. 24)": lambda: clip_to_bound(ctrl.u_max * v, ctrl.u_max),
        "phi (eq. 2)": lambda: ctrl.phi,
    }
    print(f"paper-fig3, {m} x {m} modes, numpy kernel, us per call (best of 5)")
    total = 0.0
    for name, f in parts.items():
        t = best_us(f)
        total += t
        print(f"  {name:26s} {t:7.2f}")
    print(f"  {'the law alone':26s} {total:7.2f}")
    print(f"  {'a whole controller step':26s} {best_us(lambda: ctrl.step(positions=x), 5000):7.2f}")
    small = np.ones((4, 2))
    print(f"  {'np.add of 8 numbers':26s} {best_us(lambda: np.add(small, small)):7.2f}")


if __name__ == "__main__":
    main()
