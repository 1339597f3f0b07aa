"""Tests of Panagou's vector fields (eq. 22-23, 26) and their Jacobians."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ergocover.geometry.fields import (
    head_on_tangent,
    panagou_field,
    panagou_jacobian,
    unit_field,
    unit_field_jacobian,
)

SETTINGS = settings(max_examples=50, deadline=None, database=None, derandomize=True)

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


def _vec(n: int) -> st.SearchStrategy[np.ndarray]:
    return st.lists(coord, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=float))


def _unit(n: int) -> st.SearchStrategy[np.ndarray]:
    return _vec(n).filter(lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: v / np.linalg.norm(v))


def _r(n: int) -> st.SearchStrategy[np.ndarray]:
    return _vec(n).filter(lambda v: np.linalg.norm(v) > 1e-2)


def _field1(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    return panagou_field(r[None, :], p)[0]


def _unit1(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    return unit_field(r[None, :], p)[0]


# ---------------------------------------------------------------- eq. 26
@pytest.mark.parametrize("n", [2, 3])
def test_descent_property(n: int) -> None:
    @SETTINGS
    @given(r=_r(n), p=_unit(n))
    def check(r: np.ndarray, p: np.ndarray) -> None:
        f = _field1(r, p)
        assert float(p @ f) <= 1e-15
        u = _unit1(r, p)
        assert float(p @ u) <= 1e-12

    check()


def test_descent_property_batched() -> None:
    # (N, M, n) layout as used by the blend: one p per agent, broadcast over obstacles.
    rng = np.random.default_rng(0)
    r = rng.normal(size=(20, 4, 3))
    p = rng.normal(size=(20, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    f = panagou_field(r, p)
    u = unit_field(r, p)
    assert f.shape == u.shape == (20, 4, 3)
    assert np.einsum("ni,nmi->nm", p, f).max() <= 1e-14
    assert np.einsum("ni,nmi->nm", p, u).max() <= 1e-12
    for j in range(20):
        for m in range(4):
            np.testing.assert_allclose(f[j, m], _field1(r[j, m], p[j]), rtol=1e-14, atol=1e-15)


# ---------------------------------------------------------------- lambda switch (eq. 23)
@pytest.mark.parametrize("n", [2, 3])
def test_lambda_switch(n: int) -> None:
    @SETTINGS
    @given(r=_r(n), p=_unit(n))
    def check(r: np.ndarray, p: np.ndarray) -> None:
        f = _field1(r, p)
        rr = float(r @ r)
        if float(p @ r) < 0:
            np.testing.assert_allclose(f, -p * rr, rtol=1e-13, atol=1e-15)
        else:
            # tangent: orthogonal to r, and -|r|^2 times the tangential part of p
            assert abs(float(f @ r)) <= 1e-13 * rr * np.sqrt(rr)
            tangential = p - (p @ r) / rr * r
            np.testing.assert_allclose(f, -rr * tangential, rtol=1e-12, atol=1e-13 * rr)

    check()


def test_lambda_switch_explicit_values() -> None:
    r = np.array([0.3, 0.4])
    # p . r > 0: F = (p.r) r - p |r|^2
    p = np.array([1.0, 0.0])
    np.testing.assert_allclose(_field1(r, p), 0.3 * r - p * 0.25, atol=1e-16)
    # p . r < 0: F = -p |r|^2
    p = np.array([-1.0, 0.0])
    np.testing.assert_allclose(_field1(r, p), -p * 0.25, atol=1e-16)
    # p . r = 0 belongs to lambda = 1 (and both branches agree there)
    p = np.array([-0.8, 0.6])
    np.testing.assert_allclose(_field1(r, p), -p * 0.25, atol=1e-16)


# ---------------------------------------------------------------- head-on
@pytest.mark.parametrize(
    "r",
    [
        np.array([0.3, 0.4]),
        np.array([-0.05, 0.0]),
        np.array([0.1, -0.2, 0.3]),
        np.array([0.0, 0.0, 0.07]),
    ],
)
def test_head_on_tangent(r: np.ndarray) -> None:
    p = r / np.linalg.norm(r)
    assert np.linalg.norm(_field1(r, p)) <= 1e-15
    u = _unit1(r, p)
    assert np.linalg.norm(u) == pytest.approx(1.0, abs=1e-14)
    assert abs(float(u @ r)) <= 1e-14
    # deterministic, and the documented tangent up to its orientation
    np.testing.assert_array_equal(u, _unit1(r.copy(), p.copy()))
    t = head_on_tangent(r)
    assert abs(float(u @ t)) == pytest.approx(1.0, abs=1e-14)
    if r.size == 2:
        # r rotated by +90 degrees
        np.testing.assert_allclose(t, np.array([-p[1], p[0]]), atol=1e-15)


def test_head_on_tangent_3d_axis_choice() -> None:
    # least-aligned axis of (0.1, -0.2, 0.3) is x: t = e_x - (e_x . r_hat) r_hat, normalised
    r = np.array([0.1, -0.2, 0.3])
    rh = r / np.linalg.norm(r)
    t = np.array([1.0, 0.0, 0.0]) - rh[0] * rh
    np.testing.assert_allclose(head_on_tangent(r), t / np.linalg.norm(t), atol=1e-15)


@pytest.mark.parametrize(
    ("r", "p"),
    [
        # p is 5e-10 rad off head-on: |F| = 1.25e-10 < HEAD_ON_TOL |r|^2, so the substitute
        # tangent is used; it must be oriented so that p . t <= 0 (eq. 26).
        (np.array([0.0, 0.5]), np.array([-5e-10, 1.0])),
        (np.array([0.0, 0.5]), np.array([5e-10, 1.0])),
        (np.array([0.0, 0.0, 0.5]), np.array([-5e-10, 0.0, 1.0])),
        (np.array([0.0, 0.0, 0.5]), np.array([5e-10, 0.0, 1.0])),
        (np.array([1e-9, 0.5]), np.array([1e-9, 1.0])),
        # ~1.08e-9 rad off head-on, just outside the band: F = (p.r) r - p |r|^2 loses its
        # radial part to cancellation (error ~ eps |r|^2 against |F| ~ 1e-9 |r|^2), and the
        # normalised field comes out 3e-7 off the tangent, towards p.
        (
            np.array([0.0888226982654034, 0.2631337904764197]),
            np.array([0.31982727490953083, 0.9474758647184335]),
        ),
        (
            np.array([0.1574501687949241, 0.12111284231529906, 0.10020974480865182]),
            np.array([0.70767966750936, 0.5443569658592972, 0.45040535289259376]),
        ),
    ],
)
def test_near_head_on_keeps_descent(r: np.ndarray, p: np.ndarray) -> None:
    assert np.linalg.norm(p) == pytest.approx(1.0, abs=1e-15)
    u = _unit1(r, p)
    assert np.linalg.norm(u) == pytest.approx(1.0, abs=1e-14)
    assert abs(float(u @ r)) <= 1e-12
    assert float(p @ u) <= 1e-12


def test_anti_head_on_is_not_tangent() -> None:
    # p anti-parallel to r: lambda = 0, F = -p |r|^2, a unit push straight outward
    r = np.array([0.3, 0.4])
    p = -r / 0.5
    np.testing.assert_allclose(_unit1(r, p), r / 0.5, atol=1e-15)


@pytest.mark.parametrize("n", [2, 3])
def test_unit_field_is_unit(n: int) -> None:
    @SETTINGS
    @given(r=_r(n), p=_unit(n))
    def check(r: np.ndarray, p: np.ndarray) -> None:
        u = _unit1(r, p)
        assert np.linalg.norm(u) == pytest.approx(1.0, abs=1e-12)
        f = _field1(r, p)
        fn = np.linalg.norm(f)
        if fn > 1e-6 * float(r @ r):
            np.testing.assert_allclose(u, f / fn, rtol=1e-12, atol=1e-14)

    check()


# ---------------------------------------------------------------- Jacobians
def _fd_jac(
    fun: Callable[[np.ndarray], np.ndarray], r: np.ndarray, eps: float = 1e-6
) -> np.ndarray:
    n = r.size
    out = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        out[:, j] = (fun(r + e) - fun(r - e)) / (2 * eps)
    return out


@pytest.mark.parametrize("n", [2, 3])
def test_panagou_jacobian_matches_fd(n: int) -> None:
    @SETTINGS
    @given(r=_r(n).filter(lambda v: np.linalg.norm(v) > 0.05), p=_unit(n))
    def check(r: np.ndarray, p: np.ndarray) -> None:
        assume(abs(float(p @ r)) > 1e-3)  # away from the lambda switch
        jac = panagou_jacobian(r, p)
        fd = _fd_jac(lambda x: _field1(x, p), r)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)

    check()


@pytest.mark.parametrize("n", [2, 3])
def test_unit_field_jacobian_matches_fd(n: int) -> None:
    @SETTINGS
    @given(r=_r(n).filter(lambda v: np.linalg.norm(v) > 0.05), p=_unit(n))
    def check(r: np.ndarray, p: np.ndarray) -> None:
        assume(abs(float(p @ r)) > 1e-2)  # away from the lambda switch
        rr = float(r @ r)
        assume(np.linalg.norm(_field1(r, p)) > 0.05 * rr)  # away from head-on
        jac = unit_field_jacobian(r, p)
        fd = _fd_jac(lambda x: _unit1(x, p), r, eps=1e-7)
        scale = max(1.0, float(np.abs(fd).max()))
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-5 * scale)

    check()


def test_jacobians_batched_and_explicit() -> None:
    rng = np.random.default_rng(1)
    r = rng.normal(size=(6, 3)) * 0.3
    p = rng.normal(size=(6, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    jac = panagou_jacobian(r, p)
    assert jac.shape == (6, 3, 3)
    for j in range(6):
        lam = 1.0 if p[j] @ r[j] >= 0 else 0.0
        expected = lam * (np.outer(r[j], p[j]) + (p[j] @ r[j]) * np.eye(3)) - 2 * np.outer(
            p[j], r[j]
        )
        np.testing.assert_allclose(jac[j], expected, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(
            unit_field_jacobian(r, p)[j], unit_field_jacobian(r[j], p[j]), atol=1e-14
        )


def test_unit_field_jacobian_zero_head_on() -> None:
    r = np.array([0.3, 0.4])
    assert np.all(unit_field_jacobian(r, r / 0.5) == 0.0)
