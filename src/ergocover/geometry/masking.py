"""Target densities masked by obstacles (eq. 33), written once for building and re-masking.

The paper zeroes the target inside every obstacle (eq. 33) so that the agents are not asked to
spend time where they cannot go. :func:`masked_density` does that for any density and any set of
balls; :func:`masked_mu` returns the coefficients ``mu_k`` of the result, which is all an online
controller needs::

    mu = masked_mu(Uniform(), basis, obstacles)
    ctrl = FirstOrderController(basis, mu, u_max=5.0, dt=1e-3, obstacles=obstacles)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.core.basis import SpectralBasis
from ergocover.core.densities import Density, ObstacleMask, mu_coefficients
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]


def masked_density(density: Density, centers: ArrayLike, radii: ArrayLike) -> Density:
    """``density`` set to zero inside the balls ``|x - c_i| < r_i`` (eq. 33).

    Parameters
    ----------
    density
        The unmasked target density.
    centers
        Ball centres ``(M, n)``.
    radii
        Ball radii ``(M,)``.

    Returns
    -------
    Density
        ``density`` itself when there is no ball, else an :class:`ObstacleMask`.
    """
    r = np.asarray(radii, dtype=float)
    if r.size == 0:
        return density
    return ObstacleMask(density, np.asarray(centers, dtype=float), r)


@dataclass(frozen=True, eq=False)
class ShapeMask(Density):
    """``inner`` set to zero inside shaped obstacles and in a map's blocked cells (eq. 33).

    Sampled on the ``mu_k`` grid this rasterises the shapes: a cell is removed from the target
    when its centre lies inside a shape (for a map: inside a blocked cell).

    Parameters
    ----------
    inner
        The unmasked density.
    shapes
        The shaped obstacles (and maps).
    offsets
        ``(S, n)`` translations of the shapes, or ``None`` for their reference placement.
    """

    inner: Density
    shapes: ShapeSet
    offsets: FloatArray | None = None

    def evaluate(self, points: FloatArray) -> FloatArray:
        x = np.asarray(points, dtype=float)
        vals = self.inner.evaluate(x)
        return np.where(self.shapes.contains(x, self.offsets), 0.0, vals)


def masked_by_shapes(
    density: Density, shapes: ShapeSet, offsets: ArrayLike | None = None
) -> Density:
    """``density`` zeroed inside ``shapes`` (translated by ``offsets``), eq. 33.

    Parameters
    ----------
    density
        The unmasked target density.
    shapes
        The shaped obstacles (and maps).
    offsets
        ``(S, n)`` translations, or ``None``.

    Returns
    -------
    Density
        ``density`` itself without shapes, else a :class:`ShapeMask`.
    """
    if not len(shapes):
        return density
    off = None if offsets is None else np.asarray(offsets, dtype=float)
    return ShapeMask(density, shapes, off)


def masked_mu(
    density: Density,
    basis: SpectralBasis,
    obstacles: ObstacleSet | None = None,
    resolution: int = 200,
) -> FloatArray:
    """``mu_k`` (eq. 5) of ``density`` zeroed inside ``obstacles`` (eq. 33).

    Parameters
    ----------
    density
        The target density, e.g. :class:`~ergocover.core.densities.Uniform`.
    basis
        The Fourier basis of the domain.
    obstacles
        Obstacles whose interiors are removed from the target (``None`` for none).
    resolution
        Cells per axis of the sampling grid of the DCT.

    Returns
    -------
    numpy.ndarray
        The coefficients, shape ``basis.shape``.

    Examples
    --------
    >>> from ergocover.core.basis import FourierBasis
    >>> from ergocover.core.densities import Uniform
    >>> from ergocover.core.domain import Domain
    >>> from ergocover.geometry.obstacles import CircularObstacle, ObstacleSet
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=10)
    >>> obs = ObstacleSet.from_obstacles([CircularObstacle((0.5, 0.5), 0.1)], ndim=2)
    >>> mu = masked_mu(Uniform(), basis, obs, resolution=100)
    >>> mu.shape, round(float(mu[0, 0]), 6)
    ((10, 10), 1.0)
    """
    if obstacles is not None and len(obstacles):
        density = masked_density(density, obstacles.centers, obstacles.radii)
    return mu_coefficients(density, basis, resolution)
