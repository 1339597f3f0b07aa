"""Tests of the Fourier cosine basis (eq. 3-5, 16)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ergocover.core.basis import FourierBasis
from ergocover.core.domain import Domain

LENGTHS = [(1.0, 1.0), (2.0, 1.5), (1.0, 2.0, 0.5), (2.0, 1.5, 0.5)]


def _basis(lengths: tuple[float, ...], modes: int) -> FourierBasis:
    return FourierBasis(Domain(lengths), modes)


def _midpoint_grid(lengths: tuple[float, ...], cells: int) -> tuple[np.ndarray, float]:
    axes = [(np.arange(cells) + 0.5) * (length / cells) for length in lengths]
    mesh = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([g.ravel() for g in mesh], axis=1)
    return pts, float(np.prod(lengths)) / cells ** len(lengths)


def _gauss_legendre_grid(lengths: tuple[float, ...], nodes: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(nodes)
    axes = [(x + 1.0) * length / 2.0 for length in lengths]
    weights = [w * length / 2.0 for length in lengths]
    mesh = np.meshgrid(*axes, indexing="ij")
    wmesh = np.meshgrid(*weights, indexing="ij")
    pts = np.stack([g.ravel() for g in mesh], axis=1)
    wts = np.prod(np.stack([g.ravel() for g in wmesh], axis=1), axis=1)
    return pts, wts


def _analytic_h(k: np.ndarray, lengths: tuple[float, ...]) -> float:
    return float(np.sqrt(np.prod(lengths) * np.prod([0.5 if ki != 0 else 1.0 for ki in k])))


def _direct_f(points: np.ndarray, lengths: tuple[float, ...], modes: int) -> np.ndarray:
    """``f_k(x)`` by the textbook formula, shape ``(N, K)`` in C order of the wave numbers."""
    n = len(lengths)
    out = np.empty((points.shape[0], modes**n))
    for idx, k in enumerate(itertools.product(range(modes), repeat=n)):
        val = np.ones(points.shape[0])
        for i in range(n):
            val = val * np.cos(k[i] * np.pi * points[:, i] / lengths[i])
        out[:, idx] = val / _analytic_h(np.array(k), lengths)
    return out


def _random_points(rng: np.random.Generator, lengths: tuple[float, ...], count: int) -> np.ndarray:
    return rng.uniform(0.0, 1.0, size=(count, len(lengths))) * np.asarray(lengths)


@pytest.mark.parametrize("lengths", LENGTHS)
def test_gram_matrix_midpoint_is_identity(lengths: tuple[float, ...]) -> None:
    # The midpoint rule on N >= m cells integrates cos(a pi x/L) cos(b pi x/L) exactly for
    # a + b < 2N (discrete DCT-II orthogonality), so the Gram matrix is I to rounding.
    modes = 5 if len(lengths) == 3 else 6
    basis = _basis(lengths, modes)
    pts, cell = _midpoint_grid(lengths, 12)
    f = basis.evaluate(pts).reshape(pts.shape[0], -1)
    gram = f.T @ f * cell
    np.testing.assert_allclose(gram, np.eye(basis.size), rtol=0, atol=1e-12)


@pytest.mark.parametrize("lengths", LENGTHS)
def test_gram_matrix_gauss_legendre_is_identity(lengths: tuple[float, ...]) -> None:
    modes = 5
    basis = _basis(lengths, modes)
    pts, wts = _gauss_legendre_grid(lengths, 24)
    f = basis.evaluate(pts).reshape(pts.shape[0], -1)
    gram = f.T @ (f * wts[:, None])
    np.testing.assert_allclose(gram, np.eye(basis.size), rtol=0, atol=1e-10)


def test_gram_matrix_is_not_identity_with_wrong_norm() -> None:
    # Sanity check of the quadrature itself: unnormalised cosines are not orthonormal.
    lengths = (2.0, 1.5)
    pts, cell = _midpoint_grid(lengths, 12)
    raw = np.cos(np.pi * pts[:, 0] / lengths[0])
    assert abs(np.sum(raw * raw) * cell - 1.0) > 0.1


@pytest.mark.parametrize("lengths", LENGTHS)
def test_h_matches_analytic(lengths: tuple[float, ...]) -> None:
    basis = _basis(lengths, 4)
    h = basis.h()
    assert h.shape == basis.shape
    ks = basis.wavenumbers()
    expected = np.array([_analytic_h(k, lengths) for k in ks])
    np.testing.assert_allclose(h.ravel(), expected, rtol=1e-14, atol=0)
    # h_0 = sqrt(volume), and an all-nonzero k has h = sqrt(volume / 2**n).
    vol = float(np.prod(lengths))
    assert h.flat[0] == pytest.approx(np.sqrt(vol), rel=1e-14)
    assert h[(1,) * len(lengths)] == pytest.approx(np.sqrt(vol / 2 ** len(lengths)), rel=1e-14)


@pytest.mark.parametrize("lengths", LENGTHS)
def test_lambdas_match_direct_loop(lengths: tuple[float, ...]) -> None:
    basis = _basis(lengths, 5)
    n = len(lengths)
    ks = basis.wavenumbers()
    assert ks.shape == (basis.size, n)
    expected = np.array([(1.0 + float(np.dot(k, k))) ** (-(n + 1) / 2.0) for k in ks])
    np.testing.assert_allclose(basis.lambdas.ravel(), expected, rtol=1e-14, atol=0)
    if n == 2:
        # the paper's value Lambda_k = (1 + |k|^2)^-1.5 at k = (1, 2)
        assert basis.lambdas[1, 2] == pytest.approx(6.0**-1.5, rel=1e-14)
    else:
        assert basis.lambdas[1, 2, 3] == pytest.approx(15.0**-2.0, rel=1e-14)


def test_wavenumbers_c_order() -> None:
    basis = _basis((2.0, 1.5, 0.5), 3)
    ks = basis.wavenumbers()
    expected = np.array(list(itertools.product(range(3), repeat=3)))
    np.testing.assert_array_equal(ks, expected)


@pytest.mark.parametrize("lengths", LENGTHS)
def test_evaluate_matches_direct_formula(lengths: tuple[float, ...]) -> None:
    modes = 4
    basis = _basis(lengths, modes)
    rng = np.random.default_rng(1)
    pts = _random_points(rng, lengths, 7)
    got = basis.evaluate(pts)
    assert got.shape == (7,) + (modes,) * len(lengths)
    np.testing.assert_allclose(
        got.reshape(7, -1), _direct_f(pts, lengths, modes), rtol=1e-12, atol=1e-13
    )


def test_evaluate_single_point_value() -> None:
    # f_(1,2) at (0.5, 0.25) on (2, 1.5): cos(pi/4) cos(pi/3) / sqrt(3 / 4)
    basis = _basis((2.0, 1.5), 3)
    val = basis.evaluate([0.5, 0.25])[0, 1, 2]
    assert val == pytest.approx(np.cos(np.pi / 4) * np.cos(np.pi / 3) / np.sqrt(0.75), rel=1e-14)


@pytest.mark.parametrize("lengths", LENGTHS)
def test_gradient_matches_central_differences(lengths: tuple[float, ...]) -> None:
    modes = 4
    n = len(lengths)
    basis = _basis(lengths, modes)
    rng = np.random.default_rng(2)
    pts = _random_points(rng, lengths, 5) * 0.9 + 0.05 * np.asarray(lengths)
    grad = basis.gradient(pts)
    assert grad.shape == (5,) + (modes,) * n + (n,)
    eps = 1e-6
    for axis in range(n):
        e = np.zeros(n)
        e[axis] = eps
        fd = (basis.evaluate(pts + e) - basis.evaluate(pts - e)) / (2 * eps)
        np.testing.assert_allclose(grad[..., axis], fd, rtol=0, atol=1e-7)
    # and the gradient is not trivially zero
    assert np.abs(grad).max() > 1.0


@pytest.mark.parametrize("lengths", LENGTHS)
def test_sum_f_equals_sum_of_evaluate(lengths: tuple[float, ...]) -> None:
    basis = _basis(lengths, 5)
    rng = np.random.default_rng(3)
    pts = _random_points(rng, lengths, 6)
    got = basis.sum_f(basis.tables(pts))
    assert got.shape == basis.shape
    np.testing.assert_allclose(got, basis.evaluate(pts).sum(axis=0), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("lengths", LENGTHS)
def test_contract_gradient_matches_naive_einsum(lengths: tuple[float, ...]) -> None:
    modes = 5
    n = len(lengths)
    basis = _basis(lengths, modes)
    rng = np.random.default_rng(4)
    pts = _random_points(rng, lengths, 6)
    g = rng.normal(size=basis.shape)
    got = basis.contract_gradient(g, basis.tables(pts))
    grad = basis.gradient(pts).reshape(6, -1, n)
    naive = np.einsum("k,jki->ji", g.ravel(), grad)
    assert got.shape == (6, n)
    np.testing.assert_allclose(got, naive, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5)])
def test_contract_gradient_single_mode(lengths: tuple[float, ...]) -> None:
    # With G = e_k the contraction picks out grad f_k, checked against the direct formula.
    n = len(lengths)
    basis = _basis(lengths, 3)
    k = (1, 2) if n == 2 else (1, 2, 1)
    g = np.zeros(basis.shape)
    g[k] = 1.0
    x = np.array([[0.3, 0.7] if n == 2 else [0.3, 0.7, 0.2]])
    got = basis.contract_gradient(g, basis.tables(x))[0]
    h = _analytic_h(np.array(k), lengths)
    w = [k[i] * np.pi / lengths[i] for i in range(n)]
    expected = np.empty(n)
    for axis in range(n):
        val = 1.0
        for i in range(n):
            if i == axis:
                val *= -w[i] * np.sin(w[i] * x[0, i])
            else:
                val *= np.cos(w[i] * x[0, i])
        expected[axis] = val / h
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("lengths", [(1.0, 1.0), (2.0, 1.5, 0.5)])
def test_neumann_condition_on_walls(lengths: tuple[float, ...]) -> None:
    # The normal derivative of every f_k vanishes on the walls.
    basis = _basis(lengths, 5)
    n = len(lengths)
    rng = np.random.default_rng(5)
    for axis in range(n):
        for wall in (0.0, lengths[axis]):
            pts = _random_points(rng, lengths, 4)
            pts[:, axis] = wall
            grad = basis.gradient(pts)[..., axis]
            assert np.abs(grad).max() < 1e-12


@pytest.mark.parametrize("modes", [0, 1, -3, 2.5])
def test_modes_below_two_raise(modes: float) -> None:
    with pytest.raises(ValueError, match="modes"):
        FourierBasis(Domain((1.0, 1.0)), modes)  # type: ignore[arg-type]


def test_shape_and_size() -> None:
    b2 = _basis((2.0, 1.5), 7)
    b3 = _basis((1.0, 2.0, 0.5), 4)
    assert (b2.shape, b2.size, b2.ndim) == ((7, 7), 49, 2)
    assert (b3.shape, b3.size, b3.ndim) == ((4, 4, 4), 64, 3)


def test_integral_float_modes_are_usable_or_rejected() -> None:
    # modes = 5.0 passes the integer check; the basis must then behave exactly like modes = 5
    # (integer shape, integer wave numbers) or be rejected up front.
    try:
        basis = FourierBasis(Domain((1.0, 1.0)), 5.0)  # type: ignore[arg-type]
    except ValueError:
        return
    assert basis.shape == (5, 5)
    assert all(isinstance(s, int) for s in basis.shape)
    assert basis.wavenumbers().dtype.kind == "i"
    assert np.zeros(basis.shape).shape == (5, 5)
