"""The first steps of every built-in, on both engines, against the arrays stored before the
refactors of the source-of-truth issue (``tools/reference_positions.py``).

On the machine that stored them the agreement is bit for bit (``--check``); here the bound is
1e-9, which holds on any CPU over these few steps (fused multiply-adds and BLAS kernels change
the last bits, and chaos has no time to grow them).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from ergocover.io.loading import builtin_names

ROOT = Path(__file__).resolve().parents[2]
STORE = ROOT / "tests" / "data" / "reference_positions.npz"


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "reference_positions", ROOT / "tools" / "reference_positions.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


REFERENCE = np.load(STORE)


def test_every_builtin_has_stored_positions() -> None:
    assert {k.split("/")[0] for k in REFERENCE.files} == set(builtin_names())


@pytest.mark.parametrize("key", sorted(REFERENCE.files))
def test_builtin_positions_match_the_stored_arrays(key: str) -> None:
    name, engine = key.split("/")
    got = _tool().positions(name, engine)
    want = REFERENCE[key]
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, equal_nan=True)
