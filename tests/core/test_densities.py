"""Tests of the target densities and their coefficients ``mu_k`` (eq. 5, 33)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ergocover.core.basis import FourierBasis
from ergocover.core.densities import (
    Boxes,
    Density,
    GaussianMixture,
    GridDensity,
    ObstacleMask,
    Product,
    Sum,
    Uniform,
    mu_coefficients,
    mu_from_grid,
    sample_grid,
)
from ergocover.core.domain import Domain
from ergocover.core.errors import DensityError


def _basis(lengths: tuple[float, ...], modes: int) -> FourierBasis:
    return FourierBasis(Domain(lengths), modes)


def _cell_centres(lengths: tuple[float, ...], res: tuple[int, ...]) -> tuple[np.ndarray, float]:
    axes = [(np.arange(g) + 0.5) * (length / g) for g, length in zip(res, lengths)]
    mesh = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([g.ravel() for g in mesh], axis=1)
    return pts, float(np.prod(lengths)) / int(np.prod(res))


def _direct_mu(density: Density, basis: FourierBasis, res: tuple[int, ...]) -> np.ndarray:
    """Midpoint-rule ``int p f_k dV`` on the same cell-centred grid, by direct summation."""
    pts, cell = _cell_centres(basis.domain.lengths, res)
    vals = density.evaluate(pts)
    p = vals / (vals.sum() * cell)
    f = basis.evaluate(pts).reshape(pts.shape[0], -1)
    return ((p * cell) @ f).reshape(basis.shape)


# ---------------------------------------------------------------- uniform
def test_uniform_unit_square_is_delta() -> None:
    mu = mu_coefficients(Uniform(), _basis((1.0, 1.0), 8), resolution=40)
    assert mu[0, 0] == pytest.approx(1.0, abs=1e-14)
    rest = mu.copy()
    rest[0, 0] = 0.0
    assert np.abs(rest).max() < 1e-12


@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5), (2.0, 1.5, 0.5)])
def test_uniform_general_box_is_delta_over_sqrt_volume(lengths: tuple[float, ...]) -> None:
    basis = _basis(lengths, 5)
    mu = mu_coefficients(Uniform(), basis, resolution=16)
    expected = np.zeros(basis.shape)
    expected[(0,) * len(lengths)] = 1.0 / np.sqrt(np.prod(lengths))
    np.testing.assert_allclose(mu, expected, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- DCT == direct quadrature
def _mixture_2d() -> GaussianMixture:
    return GaussianMixture(
        means=np.array([[0.6, 0.5], [1.4, 1.0]]),
        covariances=np.array([[[0.05, 0.01], [0.01, 0.03]], [[0.02, 0.0], [0.0, 0.08]]]),
        weights=np.array([0.3, 0.7]),
    )


@pytest.mark.parametrize("res", [(40, 30), (32, 32)])
def test_dct_matches_direct_quadrature_gaussian_mixture(res: tuple[int, int]) -> None:
    basis = _basis((2.0, 1.5), 8)
    dens = _mixture_2d()
    np.testing.assert_allclose(
        mu_coefficients(dens, basis, resolution=res),
        _direct_mu(dens, basis, res),
        rtol=0,
        atol=1e-12,
    )


def test_dct_matches_direct_quadrature_boxes() -> None:
    basis = _basis((2.0, 1.5), 8)
    dens = Boxes(lower=((0.2, 0.3), (1.1, 0.2)), upper=((0.9, 0.8), (1.8, 1.2)), weight=3.0)
    res = (30, 24)
    np.testing.assert_allclose(
        mu_coefficients(dens, basis, resolution=res),
        _direct_mu(dens, basis, res),
        rtol=0,
        atol=1e-12,
    )


def test_dct_matches_direct_quadrature_obstacle_mask() -> None:
    basis = _basis((2.0, 1.5), 8)
    dens = ObstacleMask(
        inner=Uniform(), centers=np.array([[0.5, 0.5], [1.5, 1.0]]), radii=np.array([0.3, 0.2])
    )
    res = (40, 30)
    mu = mu_coefficients(dens, basis, resolution=res)
    np.testing.assert_allclose(mu, _direct_mu(dens, basis, res), rtol=0, atol=1e-12)
    # the mask really changes the coefficients compared with the uniform density
    assert np.abs(mu - mu_coefficients(Uniform(), basis, resolution=res)).max() > 1e-2


def test_dct_matches_direct_quadrature_3d() -> None:
    basis = _basis((1.0, 2.0, 0.5), 4)
    dens = GaussianMixture(
        means=np.array([[0.4, 1.2, 0.2]]),
        covariances=np.diag([0.05, 0.2, 0.02]),
        weights=np.array([1.0]),
    ) * ObstacleMask(Uniform(), np.array([[0.5, 0.5, 0.25]]), np.array([0.2]))
    res = (8, 12, 6)
    np.testing.assert_allclose(
        mu_coefficients(dens, basis, resolution=res),
        _direct_mu(dens, basis, res),
        rtol=0,
        atol=1e-12,
    )


def _gauss_legendre_mu(density: Density, basis: FourierBasis, nodes: int) -> np.ndarray:
    x, w = np.polynomial.legendre.leggauss(nodes)
    lengths = basis.domain.lengths
    axes = [(x + 1.0) * length / 2.0 for length in lengths]
    weights = [w * length / 2.0 for length in lengths]
    mesh = np.meshgrid(*axes, indexing="ij")
    wmesh = np.meshgrid(*weights, indexing="ij")
    pts = np.stack([g.ravel() for g in mesh], axis=1)
    wts = np.prod(np.stack([g.ravel() for g in wmesh], axis=1), axis=1)
    vals = density.evaluate(pts)
    p = vals / np.dot(vals, wts)
    f = basis.evaluate(pts).reshape(pts.shape[0], -1)
    return ((p * wts) @ f).reshape(basis.shape)


def test_dct_converges_to_high_accuracy_quadrature() -> None:
    basis = _basis((2.0, 1.5), 6)
    dens = GaussianMixture(
        means=np.array([[0.8, 0.7]]),
        covariances=np.array([[0.08, 0.02], [0.02, 0.05]]),
        weights=np.array([1.0]),
    )
    ref = _gauss_legendre_mu(dens, basis, 120)
    # the reference itself is converged
    np.testing.assert_allclose(ref, _gauss_legendre_mu(dens, basis, 160), rtol=0, atol=1e-13)
    errors = [
        np.abs(mu_coefficients(dens, basis, resolution=r) - ref).max() for r in (25, 50, 100, 200)
    ]
    # midpoint rule: second order, the error falls about 4x per doubling
    for coarse, fine in itertools.pairwise(errors):
        assert fine < coarse / 3.5
    assert errors[-1] < 1e-4


# ---------------------------------------------------------------- errors
def test_zero_density_on_free_space_raises() -> None:
    basis = _basis((1.0, 1.0), 5)
    dens = ObstacleMask(Uniform(), np.array([[0.5, 0.5]]), np.array([2.0]))
    with pytest.raises(DensityError, match="zero everywhere"):
        mu_coefficients(dens, basis, resolution=20)
    boxes = Boxes(lower=((0.0, 0.0),), upper=((1.0, 1.0),), weight=0.0)
    with pytest.raises(DensityError):
        mu_coefficients(boxes, basis, resolution=20)


def test_negative_grid_values_raise() -> None:
    basis = _basis((1.0, 1.0), 5)
    values = np.ones((10, 10))
    values[3, 4] = -1e-3
    with pytest.raises(DensityError, match="negative"):
        mu_from_grid(values, basis)
    with pytest.raises(DensityError):
        GridDensity(values, Domain((1.0, 1.0)))


def test_non_finite_grid_values_raise() -> None:
    basis = _basis((1.0, 1.0), 5)
    values = np.ones((10, 10))
    values[0, 0] = np.nan
    with pytest.raises(DensityError):
        mu_from_grid(values, basis)


@pytest.mark.parametrize(
    "cov",
    [
        np.array([[1.0, 0.0], [0.0, 0.0]]),
        np.array([[1.0, 2.0], [2.0, 1.0]]),
        np.array([[-0.1, 0.0], [0.0, 0.2]]),
    ],
)
def test_non_positive_definite_covariance_raises(cov: np.ndarray) -> None:
    with pytest.raises(DensityError, match="positive definite"):
        GaussianMixture(means=np.array([[0.5, 0.5]]), covariances=cov, weights=np.array([1.0]))


def test_non_symmetric_covariance_raises() -> None:
    with pytest.raises(DensityError, match="symmetric"):
        GaussianMixture(
            means=np.array([[0.5, 0.5]]),
            covariances=np.array([[1.0, 0.5], [0.0, 1.0]]),
            weights=np.array([1.0]),
        )


def test_resolution_below_modes_raises() -> None:
    basis = _basis((2.0, 1.5), 10)
    with pytest.raises(DensityError, match="coarser"):
        mu_coefficients(Uniform(), basis, resolution=9)
    with pytest.raises(DensityError):
        mu_coefficients(Uniform(), basis, resolution=(20, 9))
    # exactly the number of modes is allowed
    mu = mu_coefficients(Uniform(), basis, resolution=10)
    assert mu[0, 0] == pytest.approx(1.0 / np.sqrt(3.0), rel=1e-13)


def test_grid_dimension_mismatch_raises() -> None:
    with pytest.raises(DensityError):
        mu_from_grid(np.ones((10, 10, 10)), _basis((1.0, 1.0), 5))
    with pytest.raises(DensityError):
        GridDensity(np.ones((4, 4)), Domain((1.0, 1.0, 1.0)))


# ---------------------------------------------------------------- values
def test_gaussian_mixture_values() -> None:
    cov = np.array([[0.05, 0.01], [0.01, 0.03]])
    dens = GaussianMixture(means=np.array([[0.6, 0.5]]), covariances=cov, weights=np.array([2.0]))
    x = np.array([[0.6, 0.5], [0.8, 0.3]])
    d = x - np.array([0.6, 0.5])
    q = np.array([di @ np.linalg.solve(cov, di) for di in d])
    expected = 2.0 * np.exp(-0.5 * q) / (2 * np.pi * np.sqrt(np.linalg.det(cov)))
    np.testing.assert_allclose(dens.evaluate(x), expected, rtol=1e-13)


def test_product_and_sum_compose_pointwise() -> None:
    a = _mixture_2d()
    b = Boxes(lower=((0.2, 0.3),), upper=((0.9, 0.8),), weight=0.25)
    c = ObstacleMask(Uniform(), np.array([[1.0, 1.0]]), np.array([0.3]))
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(200, 2)) * np.array([2.0, 1.5])
    va, vb, vc = a.evaluate(pts), b.evaluate(pts), c.evaluate(pts)
    prod = a * b
    assert isinstance(prod, Product)
    np.testing.assert_allclose(prod.evaluate(pts), va * vb, rtol=1e-15)
    total = a + b
    assert isinstance(total, Sum)
    np.testing.assert_allclose(total.evaluate(pts), va + vb, rtol=1e-15)
    nested = (a + b) * c
    np.testing.assert_allclose(nested.evaluate(pts), (va + vb) * vc, rtol=1e-15)
    weighted = Sum((a, b, c), weights=(0.5, 2.0, 3.0))
    np.testing.assert_allclose(weighted.evaluate(pts), 0.5 * va + 2.0 * vb + 3.0 * vc, rtol=1e-14)
    # the mask does zero some points and the boxes do change some values
    assert np.any(vc == 0.0) and np.any(vc == 1.0)
    assert np.any(vb == 0.25) and np.any(vb == 1.0)


def test_sum_weights_length_mismatch_raises() -> None:
    # Sum((a, b), weights=(2.0,)) must not silently drop the term b.
    a, b = Uniform(), _mixture_2d()
    pts = np.array([[0.6, 0.5], [1.4, 1.0]])
    try:
        dens = Sum((a, b), weights=(2.0,))
        values = dens.evaluate(pts)
    except (DensityError, ValueError):
        return
    pytest.fail(
        f"Sum with 2 terms and 1 weight evaluated to {values} (b was dropped; "
        f"2a + b would be {2.0 + b.evaluate(pts)})"
    )


@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5)])
def test_grid_density_maps_cells(lengths: tuple[float, ...]) -> None:
    n = len(lengths)
    shape = (4, 3) if n == 2 else (3, 4, 2)
    values = np.arange(np.prod(shape), dtype=float).reshape(shape) + 1.0
    dens = GridDensity(values, Domain(lengths))
    rng = np.random.default_rng(0)
    cell = np.asarray(lengths) / np.asarray(shape)
    for idx in np.ndindex(*shape):
        # random interior points of cell idx
        frac = rng.uniform(0.05, 0.95, size=(5, n))
        pts = (np.asarray(idx) + frac) * cell
        np.testing.assert_array_equal(dens.evaluate(pts), np.full(5, values[idx]))
    # the upper corner belongs to the last cell
    assert dens.evaluate(np.asarray(lengths)[None, :])[0] == values[(-1,) * n]
    assert dens.evaluate(np.zeros((1, n)))[0] == values[(0,) * n]


def test_grid_density_mu_equals_mu_from_grid() -> None:
    # Sampling a GridDensity at the cell centres of its own grid reproduces the array.
    basis = _basis((2.0, 1.5), 6)
    rng = np.random.default_rng(1)
    values = rng.uniform(size=(12, 9))
    dens = GridDensity(values, basis.domain)
    np.testing.assert_array_equal(sample_grid(dens, basis.domain, (12, 9)), values)
    np.testing.assert_allclose(
        mu_coefficients(dens, basis, resolution=(12, 9)), mu_from_grid(values, basis), atol=1e-15
    )


def test_boxes_weight_semantics() -> None:
    dens = Boxes(lower=((0.2, 0.3), (0.5, 0.5)), upper=((0.4, 0.6), (0.9, 0.9)), weight=0.1)
    pts = np.array(
        [
            [0.3, 0.4],  # inside box 1
            [0.2, 0.3],  # on the corner of box 1 (closed)
            [0.7, 0.7],  # inside box 2
            [0.45, 0.45],  # outside both
            [0.95, 0.2],  # outside both
        ]
    )
    np.testing.assert_array_equal(dens.evaluate(pts), [0.1, 0.1, 0.1, 1.0, 1.0])
    zero = Boxes(lower=((0.2, 0.3),), upper=((0.4, 0.6),))
    np.testing.assert_array_equal(zero.evaluate(pts[:1]), [0.0])
    # A zero-weight box with cell-aligned edges: mu_(1,0) has the closed form
    # -(sqrt(2) / A) int_box cos(pi x) dA, with A = 1 - box area the mass outside the box
    # (int over the whole square of cos(pi x) is 0). Box [0.2, 0.4] x [0.3, 0.6].
    basis = _basis((1.0, 1.0), 4)
    mu = mu_coefficients(zero, basis, resolution=200)
    area = 0.2 * 0.3
    box_int = 0.3 * (np.sin(0.4 * np.pi) - np.sin(0.2 * np.pi)) / np.pi
    assert mu[0, 0] == pytest.approx(1.0, abs=1e-12)
    assert mu[1, 0] == pytest.approx(-np.sqrt(2.0) * box_int / (1.0 - area), abs=2e-5)
    np.testing.assert_allclose(mu, _direct_mu(zero, basis, (200, 200)), atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lower": ((0.2, 0.3),), "upper": ((0.1, 0.6),)},
        {"lower": ((0.2, 0.3),), "upper": ((0.4, 0.3),)},
        {"lower": ((0.2, 0.3),), "upper": ((0.4, 0.6),), "weight": -1.0},
        {"lower": ((0.2, 0.3),), "upper": ((0.4, 0.6), (0.5, 0.5))},
    ],
)
def test_boxes_invalid_raise(kwargs: dict[str, object]) -> None:
    with pytest.raises(DensityError):
        Boxes(**kwargs)  # type: ignore[arg-type]


def test_obstacle_mask_zero_inside_only() -> None:
    dens = ObstacleMask(Uniform(), np.array([[0.5, 0.5], [0.2, 0.3]]), np.array([0.1, 0.05]))
    pts = np.array([[0.5, 0.5], [0.55, 0.55], [0.5, 0.61], [0.2, 0.34], [0.2, 0.36], [0.9, 0.9]])
    np.testing.assert_array_equal(dens.evaluate(pts), [0.0, 0.0, 1.0, 0.0, 1.0, 1.0])


def test_mu_scale_invariant() -> None:
    # mu is of the normalised density: scaling the density does not change it.
    basis = _basis((2.0, 1.5), 6)
    a = mu_coefficients(_mixture_2d(), basis, resolution=30)
    b = mu_coefficients(Sum((_mixture_2d(),), weights=(7.5,)), basis, resolution=30)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_gaussian_mixture_of_another_dimension_raises() -> None:
    gm = GaussianMixture(
        means=np.array([[0.5, 0.5, 0.5]]), covariances=np.eye(3), weights=np.ones(1)
    )
    with pytest.raises(DensityError, match="means are 3-D but the points are 2-D"):
        gm.evaluate(np.full((4, 2), 0.5))
