"""What one compiled step of figure 3 costs, part by part (the floor of the compiled engine).

``OPENBLAS_NUM_THREADS=1 python tools/compiled_floor.py`` builds ``paper-fig3`` on the numba
kernel, walks 300 steps of its run, and times each compiled part of a step at that state inside
a compiled loop of 20,000 calls (so that no Python call is counted): the cosine tables, the
harmonic sums and ``B_j`` (eq. 5 and 16), ``phi`` (eq. 2), the guard's margin test, the two
pair tests, and the rest of the law (eq. 18, 29, 24, the walls and the static filter) at that
state and with the agents far from everything. A whole compiled step is timed for scale.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
from numba import njit  # noqa: TID253 - this tool times the compiled kernels

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ergocover.api import prepare
from ergocover.control._kernels import first_order as K
from ergocover.control.first_order import FirstOrderController
from ergocover.core.metric import phi_value


@njit
def _tables(n: int, x: Any, omega1: Any, cos_t: Any, sin_t: Any) -> None:
    for _ in range(n):
        K.tables(x, omega1, cos_t, sin_t)


@njit
def _sums(
    n: int,
    cos_t: Any,
    sin_t: Any,
    a: Any,
    fd: Any,
    lam: Any,
    mu: Any,
    traj: Any,
    agent_time: float,
    dt: float,
    tmp: Any,
    g: Any,
    b: Any,
    work: Any,
) -> None:
    for _ in range(n):
        K.spectral2(cos_t, sin_t, a, fd, lam, mu, traj, agent_time, dt, tmp, g, b, work)


@njit
def _phi(n: int, traj: Any, agent_time: float, mu: Any, lam_flat: Any, buf: Any) -> float:
    total = 0.0
    for _ in range(n):
        total += phi_value(traj, agent_time, mu, lam_flat, buf)
    return total


@njit
def _margin(n: int, x: Any, centers: Any, radii: Any, keepout: Any, upper: Any, out: Any) -> int:
    total = 0
    for _ in range(n):
        total += K.margin_exits(x, centers, radii, keepout, upper, out)
    return total


@njit
def _pairs(n: int, x: Any, u: Any, dt: float, keep: float) -> int:
    total = 0
    for _ in range(n):
        total += K._apart(x, keep * keep) + K.pairs_are_apart(x, u, dt, keep)
    return total


@njit
def _law(n: int, x: Any, b: Any, centers: Any, law: Any, u: Any, counts: Any) -> None:
    for _ in range(n):
        K._avoid(x, b, centers, law, law.safety, u, counts)  # type: ignore[no-untyped-call]


def best_us(f: Callable[..., object], *args: Any, number: int = 20000) -> float:
    """Best of five runs of ``f(number, *args)``, in microseconds per call."""
    f(10, *args)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        f(number, *args)
        best = min(best, time.perf_counter() - t0)
    return float(best / number * 1e6)


def main() -> None:
    problem = prepare("paper-fig3")
    assert isinstance(problem.controller, FirstOrderController)
    ctrl = dataclasses.replace(problem.controller, kernel="numba")
    x = problem.initial_positions.copy()
    for _ in range(300):
        x = x + ctrl.step(positions=x) * ctrl.dt
    st: Any = ctrl._compiled
    obs = ctrl.obstacles
    assert st is not None and obs is not None
    m = st.modes
    centers = np.ascontiguousarray(obs.centers)
    traj = ctrl.metric.trajectory_sum.reshape(m, -1).copy()
    mu = np.ascontiguousarray(ctrl.metric.mu).reshape(m, -1)
    agent_time = ctrl.metric.agent_time
    lam_flat = np.ascontiguousarray(ctrl.basis.lambdas).reshape(-1)
    u = np.zeros_like(x)
    counts = np.zeros(3, dtype=np.int64)
    far = np.array([[0.05, 0.05], [0.95, 0.05], [0.05, 0.5], [0.95, 0.95]])
    law = (centers, st.law, u, counts)
    sp = st.spec
    sums = (sp.cos_t, sp.sin_t, sp.a, sp.fd, sp.lam, mu, traj, agent_time, st.law.dt, sp.tmp, sp.g)
    print(f"paper-fig3 ({x.shape[0]} agents, {m} x {m} modes), compiled, us per call (best of 5)")
    rows: dict[str, tuple[Any, ...]] = {
        "cosine tables": (_tables, x, sp.omega1, sp.cos_t, sp.sin_t),
        "harmonic sums and B_j": (_sums, *sums, sp.b, sp.work),
        "phi": (_phi, traj, agent_time, mu, lam_flat, np.empty_like(traj)),
        "guard (margin test)": (
            _margin,
            x,
            centers,
            np.ascontiguousarray(obs.radii),
            st.law.keepout,
            st.law.upper,
            np.zeros_like(x),
        ),
        "pair tests": (_pairs, x, u + 1.0, st.law.dt, 0.02),
        "the rest of the law": (_law, x, sp.b.copy(), *law),
        "  with nothing near": (_law, far, sp.b.copy(), *law),
    }
    for name, (f, *args) in rows.items():
        print(f"  {name:24s} {best_us(cast(Callable[..., object], f), *args):7.2f}")


if __name__ == "__main__":
    main()
