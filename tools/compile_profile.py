"""What the first run of a scenario compiles: each numba function, its specialisations, seconds.

Runs one block of the scenario in this process with an empty numba cache of its own (a
temporary ``NUMBA_CACHE_DIR``, so the numbers are those of a machine that never compiled), and
prints the compiled functions sorted by their inclusive seconds (a function's time includes
the functions it calls that compile with it), the number of specialisations (signatures) of
each, and the time spent in LLVM.

Usage::

    python tools/compile_profile.py paper-fig3
    NUMBA_OPT=1 python tools/compile_profile.py paper-fig3   # another LLVM level
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time


def main(argv: list[str] | None = None) -> int:
    """Profile the compile of one scenario's first block."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-fig3")
    ap.add_argument("--top", type=int, default=20)
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="ergocover-compile-")
    os.environ["NUMBA_CACHE_DIR"] = tmp  # before numba is imported
    from numba.core import event

    from ergocover.api import prepare
    from ergocover.control import _kernels
    from ergocover.sim.engine import Simulation, StopFlag

    seconds: dict[str, float] = collections.defaultdict(float)
    count: collections.Counter[str] = collections.Counter()

    def ended(name: str, s: float) -> None:
        seconds[name] += s
        count[name] += 1

    _kernels.watch_compiles(lambda _n: None, ended)
    llvm = [0.0]

    class _Llvm(event.Listener):
        def on_start(self, _ev: object) -> None:
            self.t0 = time.perf_counter()

        def on_end(self, _ev: object) -> None:
            llvm[0] += time.perf_counter() - self.t0

    event.register("numba:llvm_lock", _Llvm())  # type: ignore[no-untyped-call]
    t0 = time.perf_counter()
    sim = Simulation(prepare(args.scenario), None)
    flag = StopFlag()

    def stop(*_: object) -> None:
        flag.stop = True

    sim.run(progress=stop, stop=flag, progress_every=1)
    total = time.perf_counter() - t0
    print(f"{args.scenario}: {total:.1f} s to the end of the first block, {llvm[0]:.1f} s in LLVM")
    print(f"{len(count)} functions, {sum(count.values())} specialisations")
    for name, s in sorted(seconds.items(), key=lambda kv: -kv[1])[: args.top]:
        print(f"{s:8.1f} s  x{count[name]}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
