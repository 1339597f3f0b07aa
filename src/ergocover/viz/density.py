"""The target density as the figures, the animation and ``view.html`` draw it: the obstacles'
holes filled, relative to its mean, in one colour map with its colour bar's label.

matplotlib is imported inside the functions, so importing this module stays cheap.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.sim.results import Result
from ergocover.viz import shapes
from ergocover.viz.style import frame_lower

FloatArray = NDArray[np.float64]

#: The label of the target density's colour bar.
DENSITY_LABEL = "target density (1 = its mean)"


def background_density(result: Result) -> FloatArray | None:
    """The target density without the holes of the obstacles' starting positions.

    ``density_grid`` is sampled at ``t = 0``, with the target masked (eq. 33) inside the
    obstacles where they *started*. Drawn as it is, a moving obstacle leaves a phantom hole
    where it began. The cells inside any obstacle at ``t = 0`` (circles, and the zero cells
    inside shapes and a map's blocked cells) take the value of the nearest cell outside, which
    gives the target as if no obstacle were there; the figures draw the obstacles where they
    are on top of it.

    Parameters
    ----------
    result
        A 2-D result with a ``density_grid`` and a domain.

    Returns
    -------
    numpy.ndarray or None
        The filled grid, or ``None`` without a 2-D grid or domain.
    """
    grid = result.density_grid
    domain = result.domain
    if grid is None or grid.ndim != 2 or domain is None or domain.ndim != 2:
        return None
    grid = np.asarray(grid, dtype=np.float64)
    axes = domain.cell_centres(grid.shape)
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)  # (G0, G1, 2)
    half_cell = 0.5 * float(np.hypot(*(np.asarray(domain.lengths) / grid.shape)))
    hole = np.zeros(grid.shape, dtype=bool)
    radii = result.obstacle_radii
    if radii.size:
        c0 = result.obstacle_centers[0, :, :2] - np.asarray(frame_lower(result))
        d2 = ((mesh[:, :, None, :] - c0[None, None, :, :]) ** 2).sum(axis=-1)
        hole |= np.any(d2 < (radii + half_cell) ** 2, axis=-1)
    shaped = shapes.world(result)
    if shaped is not None:
        pts = mesh.reshape(-1, 2) + np.asarray(frame_lower(result))
        d, _ = shaped.shapes.distance_normal(pts, shaped.offsets(result, 0))
        hole |= np.any(d < half_cell, axis=1).reshape(grid.shape) & (grid <= 0)
    if not hole.any() or hole.all():
        return grid
    from scipy.ndimage import distance_transform_edt

    idx = distance_transform_edt(hole, return_distances=False, return_indices=True)
    return np.asarray(grid[tuple(idx)], dtype=np.float64)


def relative_density(grid: FloatArray) -> FloatArray | None:
    """The density divided by its mean; ``None`` if it is uniform.

    A uniform target is not drawn: an image of one colour says nothing, and its colour bar
    would have no range.

    Parameters
    ----------
    grid
        Density values (from :func:`background_density`: the obstacles' holes filled, so the
        zeros left are the target's own, such as the zero-density box of figure 9).

    Returns
    -------
    numpy.ndarray or None
        ``grid / mean(grid)``; ``None`` if the mean is not positive or every cell is equal
        (to rounding).
    """
    mean = float(grid.mean()) if grid.size else 0.0
    if not mean > 0 or float(np.ptp(grid)) <= 1e-9 * mean:
        return None
    return np.asarray(grid / mean, dtype=np.float64)


def density_cmap() -> Any:
    """The colour map of the target density: the light half of ``Greens``, opaque, so that the
    image and its colour bar show the same colours and trails and obstacles stay readable.

    Returns
    -------
    matplotlib.colors.ListedColormap
    """
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    return ListedColormap(colormaps["Greens"](np.linspace(0.0, 0.5, 256)), name="ergocover-density")


def add_density(ax: Any, result: Result, *, zorder: float = 0.0, alpha: float = 1.0) -> Any:
    """Draw the target density (:func:`relative_density` of :func:`background_density`).

    Parameters
    ----------
    ax
        A 2-D matplotlib ``Axes``.
    result
        A 2-D result.
    zorder, alpha
        Of the image.

    Returns
    -------
    matplotlib.image.AxesImage or None
        The image (for a colour bar), or ``None`` when nothing is drawn (no grid, 3-D, or a
        uniform target).
    """
    grid = background_density(result)
    rel = None if grid is None else relative_density(grid)
    if rel is None:
        return None
    lo, lengths = frame_lower(result), result.require_domain().lengths
    return ax.imshow(
        rel.T,
        origin="lower",
        extent=(lo[0], lo[0] + lengths[0], lo[1], lo[1] + lengths[1]),
        cmap=density_cmap(),
        vmin=0.0,
        vmax=float(rel.max()),
        alpha=alpha,
        interpolation="nearest",
        zorder=zorder,
    )
