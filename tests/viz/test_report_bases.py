"""The study report compares the bases a sweep varied, instead of pooling them."""

from __future__ import annotations

from ergocover.viz.report import _by_basis, _methods, _peer_note


def test_rows_of_two_bases_are_two_methods_each() -> None:
    rows = [
        {"method": m, "basis_kind": k, "run_id": f"{m}{k}"}
        for m in ("hedac", "ergodic", "lawnmower")
        for k in ("cosine", "free-space")
    ]
    named = _by_basis(rows)
    assert _methods(named) == [
        "ergodic (cosine)",
        "ergodic (free-space)",
        "hedac (cosine)",
        "hedac (free-space)",
        "lawnmower (cosine)",
        "lawnmower (free-space)",
    ]
    note = _peer_note(_methods(named))
    assert "hedac (cosine)" in note and "ergodic" not in note.split("layer</b>")[1].split(":")[0]
    one = [
        {"method": "ergodic", "basis_kind": "cosine"},
        {"method": "hedac", "basis_kind": "cosine"},
    ]
    assert _by_basis(one) == one  # one basis: the names stay the methods'
    assert _methods(one) == ["ergodic", "hedac"]
