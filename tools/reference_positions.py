"""Store, or check, the first steps of every built-in scenario on both engines.

The arrays guard refactors: a move of code that is meant to change no physics must give the
same positions, bit for bit, on the machine that stored them (``--check``); the test suite
compares them to a tolerance that holds on any CPU (``tests/sim/test_reference_positions.py``).

Usage::

    python tools/reference_positions.py --write   # store tests/data/reference_positions.npz
    python tools/reference_positions.py --check   # bit for bit against the stored arrays
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import ergocover
from ergocover.core.errors import ConfigurationError
from ergocover.io.loading import builtin_names, load_scenario

STORE = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference_positions.npz"
STEPS = 120  # short enough that rounding differences between CPUs stay far below the tolerance
ENGINES = ("numpy", "numba")


def positions(name: str, engine: str, steps: int = STEPS) -> np.ndarray:
    """Every step's positions of the first ``steps`` steps of a built-in on one engine.

    Agent events are moved into those steps, in their order (at a third, a half, ...), so that
    the short run still fails and joins agents.
    """
    s = load_scenario(name)
    dt = s.simulation.dt
    overrides = [
        f"simulation.duration={steps * dt!r}",
        "simulation.record_every=1",
        f"simulation.engine={engine}",
    ]
    if s.events:
        times = sorted({e.time for e in s.events})
        at = {t: (i + 1) * steps * dt / (len(times) + 1) for i, t in enumerate(times)}
        moved = [e.model_dump(exclude_none=True) | {"time": at[e.time]} for e in s.events]
        overrides.append(f"events={json.dumps(moved)}")
    return np.asarray(ergocover.run(name, overrides=overrides).positions)


def main(argv: list[str] | None = None) -> int:
    """Write or check the stored arrays; return the process exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true")
    mode.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    got: dict[str, Any] = {}
    for n in builtin_names():
        for e in ENGINES:
            try:
                got[f"{n}/{e}"] = positions(n, e)
            except ConfigurationError as err:  # the compiled step has no shapes or maps yet
                print(f"{n}/{e}: not run ({err})")
    if args.write:
        np.savez_compressed(STORE, **got)
        print(f"stored {len(got)} arrays in {STORE}")
        return 0
    ref = np.load(STORE)
    bad = [
        k for k in got if k not in ref.files or not np.array_equal(ref[k], got[k], equal_nan=True)
    ]
    for k in bad:
        print(f"{k}: differs from the stored arrays")
    print("bit for bit:", "OK" if not bad else f"{len(bad)} of {len(got)} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
