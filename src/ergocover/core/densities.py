"""Target probability densities and their Fourier coefficients ``mu_k`` (eq. 5, 33).

A density is any object with ``evaluate(points) -> values`` returning non-negative, unnormalised
values at points of shape ``(P, n)``. :func:`mu_coefficients` samples it on a cell-centred grid,
normalises it to a probability density and takes a DCT-II, which is exactly the midpoint rule for
the integral of eq. 5.

Densities compose: ``a * b`` is a :class:`Product`, ``a + b`` a :class:`Sum`.
This module is pure (numpy and scipy only): density files (``.npy`` arrays, images) are read by
:func:`ergocover.io.density_files.read_density_file` and passed in as arrays to
:class:`GridDensity`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike, NDArray

from ergocover.core.basis import FourierBasis, SpectralBasis
from ergocover.core.domain import Domain
from ergocover.core.errors import DensityError

FloatArray = NDArray[np.float64]


class Density:
    """Base class of target densities (unnormalised, non-negative)."""

    def evaluate(self, points: FloatArray) -> FloatArray:
        """Unnormalised, non-negative density values.

        Parameters
        ----------
        points
            Points of the domain, shape ``(P, n)``.

        Returns
        -------
        FloatArray
            The values, shape ``(P,)``.
        """
        raise NotImplementedError

    def __mul__(self, other: Density) -> Density:
        return Product((self, other))

    def __add__(self, other: Density) -> Density:
        return Sum((self, other))


@dataclass(frozen=True)
class Uniform(Density):
    """The constant density (normalised to ``1 / vol``)."""

    def evaluate(self, points: FloatArray) -> FloatArray:
        return np.ones(np.asarray(points).shape[0])


@dataclass(frozen=True)
class Boxes(Density):
    """Axis-aligned boxes with a relative weight (the grey region of figure 9).

    The value is ``weight`` inside any of the boxes and ``1`` elsewhere; ``weight = 0`` makes the
    boxes regions the agents may cross but should not dwell in.

    Parameters
    ----------
    lower, upper
        Lower and upper corners, one tuple of ``n`` coordinates per box.
    weight
        Value inside the boxes, relative to ``1`` outside (finite, ``>= 0``).

    Examples
    --------
    >>> import numpy as np
    >>> b = Boxes(lower=((0.0, 0.0),), upper=((0.5, 1.0),), weight=0.0)
    >>> b.evaluate(np.array([[0.25, 0.5], [0.75, 0.5]])).tolist()
    [0.0, 1.0]
    """

    lower: tuple[tuple[float, ...], ...]
    upper: tuple[tuple[float, ...], ...]
    weight: float = 0.0

    def __post_init__(self) -> None:
        if len(self.lower) != len(self.upper):
            raise DensityError("boxes: 'lower' and 'upper' must list the same number of corners")
        if not np.isfinite(self.weight) or self.weight < 0:
            raise DensityError(f"boxes: weight must be finite and >= 0, got {self.weight}")
        for lo, hi in zip(self.lower, self.upper):
            if len(lo) != len(hi) or any(a >= b for a, b in zip(lo, hi)):
                raise DensityError(f"boxes: need lower < upper on every axis, got {lo} and {hi}")

    def evaluate(self, points: FloatArray) -> FloatArray:
        x = np.asarray(points, dtype=float)
        inside = np.zeros(x.shape[0], dtype=bool)
        for lo, hi in zip(self.lower, self.upper):
            inside |= np.all((x >= np.asarray(lo)) & (x <= np.asarray(hi)), axis=1)
        return np.where(inside, self.weight, 1.0)


@dataclass(frozen=True)
class GaussianMixture(Density):
    """A weighted sum of Gaussians ``sum_i w_i N(x; m_i, Sigma_i)``.

    Parameters
    ----------
    means
        Centres ``m_i``, shape ``(k, n)`` (a single ``(n,)`` mean is one component).
    covariances
        Symmetric positive definite ``Sigma_i``, shape ``(k, n, n)`` (or ``(n, n)`` for one).
    weights
        Component weights ``w_i >= 0``, shape ``(k,)``, not all zero.
    """

    means: FloatArray
    covariances: FloatArray
    weights: FloatArray

    def __post_init__(self) -> None:
        means = np.atleast_2d(np.asarray(self.means, dtype=float))
        covs = np.asarray(self.covariances, dtype=float)
        if covs.ndim == 2:
            covs = covs[None]
        weights = np.asarray(self.weights, dtype=float).ravel()
        k, n = means.shape
        if covs.shape != (k, n, n) or weights.shape != (k,):
            raise DensityError(
                f"gaussian mixture: {k} means of dimension {n} need covariances of shape "
                f"({k}, {n}, {n}) and {k} weights; got {covs.shape} and {weights.shape}"
            )
        if np.any(weights < 0) or not np.any(weights > 0):
            raise DensityError("gaussian mixture: weights must be >= 0 and not all zero")
        for i, c in enumerate(covs):
            if not np.allclose(c, c.T):
                raise DensityError(f"gaussian mixture: covariance {i} is not symmetric")
            if np.linalg.eigvalsh(c).min() <= 0:
                raise DensityError(
                    f"gaussian mixture: covariance {i} is not positive definite "
                    f"(eigenvalues {np.linalg.eigvalsh(c).round(6).tolist()})"
                )
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "covariances", covs)
        object.__setattr__(self, "weights", weights)

    def evaluate(self, points: FloatArray) -> FloatArray:
        x = np.asarray(points, dtype=float)
        out = np.zeros(x.shape[0])
        n = x.shape[1]
        if self.means.shape[1] != n:
            raise DensityError(
                f"gaussian mixture: the means are {self.means.shape[1]}-D but the points are "
                f"{n}-D; give means and covariances of the domain's dimension"
            )
        for m, c, w in zip(self.means, self.covariances, self.weights):
            inv = np.linalg.inv(c)
            d = x - m
            q = np.einsum("pi,ij,pj->p", d, inv, d)
            out += w * np.exp(-0.5 * q) / np.sqrt((2 * np.pi) ** n * np.linalg.det(c))
        return out


@dataclass(frozen=True)
class GridDensity(Density):
    """Values on a regular grid of cells stretched over the domain (arrays, images).

    ``values[i0, i1, ...]`` is the density on the cell whose index along axis ``a`` is ``i_a``
    (axis 0 is ``x``). Evaluation is piecewise constant per cell.

    Parameters
    ----------
    values
        Non-negative finite values, one axis per dimension of ``domain``.
    domain
        The box the grid is stretched over.
    """

    values: FloatArray
    domain: Domain

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=float)
        if v.ndim != self.domain.ndim:
            raise DensityError(
                f"grid density: array has {v.ndim} dimensions, the domain has {self.domain.ndim}"
            )
        if not np.all(np.isfinite(v)):
            raise DensityError("grid density: the array contains NaN or inf")
        if np.any(v < 0):
            raise DensityError(f"grid density: values must be >= 0, found a minimum of {v.min():g}")
        object.__setattr__(self, "values", v)

    def evaluate(self, points: FloatArray) -> FloatArray:
        x = np.asarray(points, dtype=float)
        shape = np.asarray(self.values.shape)
        idx = np.floor(x / self.domain.upper * shape).astype(int)
        idx = np.clip(idx, 0, shape - 1)
        return np.asarray(self.values[tuple(idx.T)])


@dataclass(frozen=True)
class Product(Density):
    """Pointwise product of densities.

    Parameters
    ----------
    factors
        The densities to multiply.
    """

    factors: tuple[Density, ...]

    def evaluate(self, points: FloatArray) -> FloatArray:
        out = np.ones(np.asarray(points).shape[0])
        for f in self.factors:
            out = out * f.evaluate(points)
        return out


@dataclass(frozen=True)
class Sum(Density):
    """Weighted pointwise sum of densities.

    Parameters
    ----------
    terms
        The densities to add.
    weights
        One finite weight ``>= 0`` per term; empty (the default) means all 1.
    """

    terms: tuple[Density, ...]
    weights: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.weights and len(self.weights) != len(self.terms):
            raise DensityError(
                f"sum density: {len(self.weights)} weights for {len(self.terms)} terms"
            )
        if any(not np.isfinite(w) or w < 0 for w in self.weights):
            raise DensityError(f"sum density: weights must be finite and >= 0, got {self.weights}")

    def evaluate(self, points: FloatArray) -> FloatArray:
        weights = self.weights or (1.0,) * len(self.terms)
        out = np.zeros(np.asarray(points).shape[0])
        for w, term in zip(weights, self.terms):
            out = out + w * term.evaluate(points)
        return out


@dataclass(frozen=True)
class ObstacleMask(Density):
    """``inner`` set to zero inside balls (eq. 33 when ``inner`` is uniform).

    Parameters
    ----------
    inner
        The density outside the balls.
    centers
        Ball centres, shape ``(M, n)``.
    radii
        Ball radii, shape ``(M,)``.
    """

    inner: Density
    centers: FloatArray
    radii: FloatArray

    def evaluate(self, points: FloatArray) -> FloatArray:
        x = np.asarray(points, dtype=float)
        c = np.atleast_2d(np.asarray(self.centers, dtype=float))
        r = np.asarray(self.radii, dtype=float).ravel()
        vals = self.inner.evaluate(x)
        if r.size == 0:
            return vals
        d2 = ((x[:, None, :] - c[None, :, :]) ** 2).sum(axis=-1)
        inside = np.any(d2 < r[None, :] ** 2, axis=1)
        return np.where(inside, 0.0, vals)


def sample_grid(density: Density, domain: Domain, resolution: Sequence[int]) -> FloatArray:
    """The density at the cell centres of a regular grid.

    Parameters
    ----------
    density
        The density to sample.
    domain
        The box the grid covers.
    resolution
        Cells per axis.

    Returns
    -------
    FloatArray
        The values, shape ``tuple(resolution)`` (axis 0 is ``x``).
    """
    axes = domain.cell_centres(tuple(resolution))
    mesh = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([g.ravel() for g in mesh], axis=1)
    vals = np.asarray(density.evaluate(pts), dtype=float).reshape(tuple(resolution))
    return vals


def mu_from_grid(values: ArrayLike, basis: FourierBasis) -> FloatArray:
    """``mu_k`` (eq. 5) of cell-centred grid values through a DCT-II (midpoint rule).

    The values are normalised to a probability density on the domain first.

    Parameters
    ----------
    values
        Non-negative values at the cell centres of a regular grid over ``basis.domain``, at least
        ``basis.modes`` cells per axis.
    basis
        The Fourier basis whose coefficients are wanted.

    Returns
    -------
    FloatArray
        ``mu_k``, shape ``basis.shape``.

    Raises
    ------
    DensityError
        If any value is negative or not finite, or all values are zero.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != basis.ndim:
        raise DensityError(f"density grid has {v.ndim} axes, the domain has {basis.ndim}")
    if any(g < basis.modes for g in v.shape):
        raise DensityError(
            f"density grid {v.shape} is coarser than the {basis.modes} modes per axis; "
            "use a resolution of at least the number of modes"
        )
    if not np.all(np.isfinite(v)):
        raise DensityError("the density has NaN or inf values")
    if np.any(v < 0):
        raise DensityError(f"the density has negative values (minimum {v.min():g})")
    cell = basis.domain.volume / v.size
    mass = v.sum() * cell
    if not mass > 0:
        raise DensityError(
            "the density is zero everywhere on the free space; give it positive weight somewhere "
            "outside the obstacles"
        )
    p = v / mass
    coeffs = scipy.fft.dctn(p, type=2)[tuple(slice(0, basis.modes) for _ in range(basis.ndim))]
    norm = basis.axis_norm[0]
    for i in range(1, basis.ndim):
        norm = np.multiply.outer(norm, basis.axis_norm[i])
    return np.asarray(coeffs * norm * (cell / 2.0**basis.ndim))


def mu_coefficients(
    density: Density, basis: SpectralBasis, resolution: int | Sequence[int] = 200
) -> FloatArray:
    """``mu_k`` (eq. 5) of a density, sampled on a cell-centred grid.

    Parameters
    ----------
    density
        The target density (unnormalised).
    basis
        The Fourier basis whose coefficients are wanted.
    resolution
        Cells per axis (one number for all axes); at least ``basis.modes``.

    Returns
    -------
    FloatArray
        ``mu_k``, shape ``basis.shape``; ``mu_0 = 1 / h_0`` for every density.

    Raises
    ------
    DensityError
        If the sampled values are negative, not finite or all zero.

    Examples
    --------
    >>> import numpy as np
    >>> from ergocover.core.basis import FourierBasis
    >>> from ergocover.core.domain import Domain
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=4)
    >>> mu = mu_coefficients(Uniform(), basis, resolution=16)
    >>> mu.shape, float(mu[0, 0]), float(np.abs(mu).sum() - 1.0)
    ((4, 4), 1.0, 0.0)
    >>> gm = GaussianMixture(np.array([[0.25, 0.5]]), 0.01 * np.eye(2), np.ones(1))
    >>> round(float(mu_coefficients(gm, basis, resolution=64)[1, 0]), 4)
    0.9491
    """
    from ergocover.core.free_space import FreeSpaceBasis

    if isinstance(basis, FreeSpaceBasis):  # sampled at its own free cells
        try:
            return basis.coefficients(density.evaluate)
        except ValueError as err:
            raise DensityError(str(err)) from None
    res = (resolution,) * basis.ndim if isinstance(resolution, int) else tuple(resolution)
    return mu_from_grid(sample_grid(density, basis.domain, res), basis)
