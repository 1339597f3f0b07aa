"""The free-space basis: Neumann eigenfunctions of the free cells, checked against theory.

On an empty box the 5-point Neumann Laplacian of a cell-centred grid has the sampled cosines as
its exact eigenvectors, with eigenvalues ``sum_i (4 / h_i^2) sin^2(pi k_i / (2 n_i))``; with
walls the eigenfunctions must stay orthonormal on the free cells, carry no flux through a wall
and give the uniform density ``mu_k = delta_k0 / sqrt(|F|)``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from ergocover.core.basis import FourierBasis
from ergocover.core.densities import GaussianMixture, Uniform, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.free_space import (
    FreeSpaceBasis,
    cell_centres,
    neumann_laplacian,
    reachable,
)


def _two_rooms(nx: int = 40, ny: int = 20, door: tuple[int, int] = (8, 12)) -> np.ndarray:
    """A box split by a wall two cells thick at x = half, with a door."""
    free = np.ones((nx, ny), dtype=bool)
    free[nx // 2 - 1 : nx // 2 + 1, :] = False
    free[nx // 2 - 1 : nx // 2 + 1, door[0] : door[1]] = True
    return free


def test_empty_rectangle_gives_the_cosine_basis() -> None:
    domain = Domain((2.0, 1.0))
    nx, ny = 24, 12
    basis = FreeSpaceBasis.build(domain, np.ones((nx, ny), dtype=bool), modes=15)
    h = domain.upper / np.array([nx, ny])
    # the discrete eigenvalues, exactly
    exact = sorted(
        4 / h[0] ** 2 * np.sin(np.pi * kx / (2 * nx)) ** 2
        + 4 / h[1] ** 2 * np.sin(np.pi * ky / (2 * ny)) ** 2
        for kx in range(nx)
        for ky in range(ny)
    )[:15]
    np.testing.assert_allclose(basis.eigenvalues, exact, rtol=1e-9, atol=1e-9)
    # and the continuous ones to O(h^2)
    cont = sorted(np.pi**2 * (kx**2 / 4 + ky**2) for kx in range(10) for ky in range(10))[:15]
    np.testing.assert_allclose(basis.eigenvalues, cont, rtol=0.05, atol=1e-9)  # (pi k h)^2 / 12
    # every sampled cosine of those wave numbers lies in the eigenspace of its eigenvalue
    cos = FourierBasis(domain, 12)
    centres = cell_centres(domain, (nx, ny))
    vol = float(np.prod(h))
    sampled = cos.evaluate(centres).reshape(centres.shape[0], -1) * np.sqrt(vol)
    omega2 = (cos.wavenumbers() * np.pi / domain.upper) ** 2
    for r, (kx, ky) in enumerate(cos.wavenumbers()):
        lam = (
            4 / h[0] ** 2 * np.sin(np.pi * kx / (2 * nx)) ** 2
            + 4 / h[1] ** 2 * np.sin(np.pi * ky / (2 * ny)) ** 2
        )
        same = np.abs(basis.eigenvalues - lam) < 1e-8 * max(1.0, lam)
        if lam > basis.eigenvalues[-1] + 1e-9 or not same.any():
            continue
        if np.isclose(lam, basis.eigenvalues[-1]) and same.sum() < 2 and omega2[r].sum() > 0:
            # a degenerate pair cut by K: the cosine may be the member that was not kept
            continue
        proj = basis.vectors[:, same].T @ sampled[:, r]
        assert np.linalg.norm(proj) == pytest.approx(1.0, abs=1e-8)
    # the weights equal eq. 3 where the box is a square
    sq = FreeSpaceBasis.build(Domain((1.0, 1.0)), np.ones((30, 30), dtype=bool), modes=6)
    ksq = (sq.eigenvalues / np.pi**2).round()
    np.testing.assert_allclose(sq.lambdas, (1.0 + sq.eigenvalues / np.pi**2) ** -1.5, rtol=1e-12)
    np.testing.assert_allclose(sq.lambdas, (1.0 + ksq) ** -1.5, rtol=0.02)


def test_orthonormal_on_the_free_cells_and_the_uniform_density_is_delta_k0() -> None:
    domain = Domain((4.0, 2.0))
    free = _two_rooms()
    basis = FreeSpaceBasis.build(domain, free, modes=25)
    vol = float(np.prod(basis.h))
    f = basis.values[free.ravel()]  # f_k at the free cells
    gram = f.T @ f * vol
    np.testing.assert_allclose(gram, np.eye(25), atol=1e-8)
    mu = mu_coefficients(Uniform(), basis)
    assert mu[0] == pytest.approx(1.0 / np.sqrt(basis.free_area), rel=1e-12)
    np.testing.assert_allclose(mu[1:], 0.0, atol=1e-12)
    # one zero eigenvalue: the plan is one component
    assert basis.eigenvalues[0] == pytest.approx(0.0, abs=1e-9) and basis.eigenvalues[1] > 1e-6
    # mu of a density reproduces its integrals against the eigenfunctions
    gm = GaussianMixture(np.array([[1.0, 1.0]]), 0.1 * np.eye(2), np.ones(1))
    p = gm.evaluate(basis.cell_centres())
    p = p / (p.sum() * vol)
    np.testing.assert_allclose(mu_coefficients(gm, basis), f.T @ p * vol, rtol=1e-10, atol=1e-12)


def test_laplacian_is_the_neumann_one() -> None:
    free = _two_rooms(10, 6, (2, 4))
    lap = neumann_laplacian(free, np.array([0.1, 0.2])).toarray()
    assert np.allclose(lap, lap.T)
    np.testing.assert_allclose(lap @ np.ones(lap.shape[0]), 0.0, atol=1e-9)  # no flux
    assert np.all(np.linalg.eigvalsh(lap) > -1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.02, 3.98), st.floats(0.02, 1.98), st.integers(0, 24))
def test_gradient_is_the_interpolants_derivative(x: float, y: float, k: int) -> None:
    basis = _BASIS
    p = np.array([[x, y]])
    g = basis.gradient(p)[0, k]
    h = 1e-7
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        lo, hi = basis.evaluate(p - e)[0, k], basis.evaluate(p + e)[0, k]
        # the interpolant is linear along each axis inside a cell: a central difference of it
        # is exact unless the step crosses a cell line (then it is one of the two one-sided
        # slopes)
        one = (basis.evaluate(p + e)[0, k] - basis.evaluate(p)[0, k]) / h
        two = (basis.evaluate(p)[0, k] - basis.evaluate(p - e)[0, k]) / h
        central = (hi - lo) / (2 * h)
        assert min(abs(g[i] - central), abs(g[i] - one), abs(g[i] - two)) < 1e-5 * (1 + abs(g[i]))


_BASIS = FreeSpaceBasis.build(Domain((4.0, 2.0)), _two_rooms(), modes=25)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.99), st.sampled_from([-1, 1]), st.floats(0.0, 2.0))
def test_no_flux_through_the_wall(frac: float, side: int, y: float) -> None:
    # between the last free cell centre and the wall's face, B_j has no component into the
    # wall, whatever the coefficients: the gradient never points through a wall
    basis = _BASIS
    h = basis.h
    face = 19 * h[0] if side < 0 else 21 * h[0]  # the wall occupies cells 19 and 20
    x = face + side * frac * 0.5 * h[0]  # the half cell between the last centre and the face
    if 0.8 - 0.5 * h[1] <= y <= 1.2 + 0.5 * h[1]:  # the stencil reaches the door (0.8-1.2)
        return
    g = basis.gradient(np.array([[x, y]]))[0]  # (K, n)
    np.testing.assert_allclose(g[:, 0], 0.0, atol=1e-9)
    rng = np.random.default_rng(0)
    b = basis.contract_gradient(rng.normal(size=25), basis.tables([[x, y]]))
    assert abs(b[0, 0]) < 1e-9


def test_only_the_rooms_the_agents_can_reach_are_kept() -> None:
    free = np.ones((20, 10), dtype=bool)
    free[9:11, :] = False  # a closed wall: two components
    domain = Domain((2.0, 1.0))
    left = reachable(free, domain, [[0.3, 0.5]])
    assert left[:9].all() and not left[11:].any()
    both = reachable(free, domain, [[0.3, 0.5], [1.7, 0.5]])
    assert both.sum() == free.sum()
    # a start inside the wall counts for the component of its nearest free cell (one side)
    inside = reachable(free, domain, [[0.93, 0.5]])
    assert inside[:9].all() and not inside[11:].any()
    basis = FreeSpaceBasis.build(domain, free, modes=5, seeds=[[0.3, 0.5]])
    assert basis.free_area == pytest.approx(0.9 * 1.0)
    assert basis.eigenvalues[1] > 1e-6  # one component, one constant mode


def test_workspace_is_the_basis_step() -> None:
    basis = _BASIS
    rng = np.random.default_rng(3)
    x = rng.uniform((0.1, 0.1), (3.9, 1.9), (6, 2))
    ws = basis.workspace(6)
    ws.tables(x)
    np.testing.assert_allclose(ws.sum_f(0.5), 0.5 * basis.evaluate(x).sum(axis=0), rtol=1e-12)
    s_k = rng.normal(size=25)
    want = np.einsum("k,jki->ji", basis.lambdas * s_k, basis.gradient(x))
    np.testing.assert_allclose(ws.gradient(s_k), want, rtol=1e-10, atol=1e-12)
    tables = basis.tables(x)
    np.testing.assert_allclose(basis.sum_f(tables), basis.evaluate(x).sum(axis=0), rtol=1e-12)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="more than 500 free cells"):
        FreeSpaceBasis.build(Domain((1.0, 1.0)), np.ones((10, 10), dtype=bool), modes=500)
    with pytest.raises(ValueError, match="rank 3 for a 2-D domain"):
        FreeSpaceBasis.build(Domain((1.0, 1.0)), np.ones((4, 4, 4), dtype=bool), modes=3)
    with pytest.raises(ValueError, match="modes >= 2"):
        FreeSpaceBasis.build(Domain((1.0, 1.0)), np.ones((10, 10), dtype=bool), modes=1)
    basis = _BASIS
    with pytest.raises(ValueError, match="eigenvectors of shape"):
        FreeSpaceBasis(basis.domain, basis.free, basis.eigenvalues, basis.vectors[:, :3])
    with pytest.raises(ValueError, match="zero everywhere"):
        basis.coefficients(lambda p: np.zeros(len(p)))


def test_helmholtz_in_the_basis_is_the_sparse_solve() -> None:
    # HEDAC's free-space potential: u_k = s_k / (alpha + beta lambda_k) solves
    # (alpha - beta Laplacian) u = s exactly for a source in the span of the modes
    from ergocover.control.peers.hedac import _FreeGrid

    basis = _BASIS
    grid = _FreeGrid(basis)
    rng = np.random.default_rng(5)
    s = grid.to_grid(rng.normal(size=25))
    alpha, beta = 0.7, 0.05
    u = grid.to_grid(grid.to_coefficients(s) / (alpha + beta * grid.wsq))
    lap = neumann_laplacian(basis.free, basis.h)
    direct = scipy.sparse.linalg.spsolve(
        (alpha * scipy.sparse.identity(lap.shape[0]) + beta * lap).tocsc(), s
    )
    np.testing.assert_allclose(u, direct, rtol=1e-8, atol=1e-10)


def test_three_dimensions() -> None:
    free = np.ones((8, 8, 6), dtype=bool)
    free[3:5, 3:5, :] = False  # a pillar
    basis = FreeSpaceBasis.build(Domain((1.0, 1.0, 0.75)), free, modes=8)
    f = basis.values[free.ravel()]
    np.testing.assert_allclose(f.T @ f * np.prod(basis.h), np.eye(8), atol=1e-8)
    pts = np.array(list(itertools.product([0.2, 0.8], [0.2, 0.8], [0.3])))
    assert basis.gradient(pts).shape == (4, 8, 3)
