"""The free-space basis of a scenario: its grid of free cells, built once and cached on disk.

:class:`~ergocover.core.free_space.FreeSpaceBasis` needs the free cells of the world and an
eigen-solve that takes seconds on a floor plan. :func:`free_space_basis` builds the mask
(:func:`free_cells`: the cells outside every keep-out, where the agents' centres can go, so
that no deficit builds up in a margin nobody may enter) and keeps the eigenpairs in a cache
keyed by the hash of the mask, the box and the number of modes, so a second run of the same
plan loads them in well under a second. The cache lives in ``$ERGOCOVER_CACHE_DIR``, else
``$XDG_CACHE_HOME/ergocover``, else ``~/.cache/ergocover``; files are written atomically, and a
damaged or foreign one is rebuilt, never trusted.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.core.domain import Domain
from ergocover.core.free_space import VERSION, FreeSpaceBasis, cell_centres, grid_shape
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]

#: Called with one line before an eigen-solve that the cache does not hold (the command line
#: prints it: the solve takes seconds to minutes); ``None``: silent (the API, sweep workers).
on_build: Callable[[str], None] | None = None

#: Largest free-space grid (cells): beyond it the eigen-solve takes minutes and gigabytes.
MAX_CELLS = 500_000
#: Largest ``cells x modes`` (the interpolation table is 8 bytes per entry: 200 MB).
MAX_TABLE = 25_000_000


def cache_dir() -> Path:
    """Where the eigenpairs are cached (see the module).

    Returns
    -------
    pathlib.Path
        The folder (not created).
    """
    own = os.environ.get("ERGOCOVER_CACHE_DIR")
    if own:
        return Path(own) / "free-space"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "ergocover" / "free-space"


def free_cells(
    domain: Domain, cell: float, obstacles: ObstacleSet, shapes: ShapeSet | None
) -> NDArray[np.bool_]:
    """The cells of a grid of about ``cell`` whose centre an agent may reach: outside every
    obstacle's keep-out (its margin included), the space the agents' centres can cover.

    Parameters
    ----------
    domain
        The box.
    cell
        The cell size.
    obstacles
        The static circles (spheres); a cell is blocked if its centre is inside one's
        keep-out ball (radius plus margin).
    shapes
        The static shapes and map walls, or ``None``; a cell is blocked within a shape's
        margin.

    Returns
    -------
    numpy.ndarray
        Boolean grid, ``True`` where free.
    """
    shape = grid_shape(domain, cell)
    if int(np.prod(shape)) > MAX_CELLS:
        raise ValueError(
            f"a free-space grid of {shape} cells (cell {cell:g}) is above the cap of "
            f"{MAX_CELLS} cells; use a larger basis.cell"
        )
    pts = cell_centres(domain, shape)
    free = np.ones(pts.shape[0], dtype=bool)
    for c, r in zip(obstacles.centers, obstacles.keepout):
        free &= np.einsum("pi,pi->p", pts - c, pts - c) >= r * r
    if shapes is not None and len(shapes):
        for i in range(0, pts.shape[0], 65536):  # bounded temporaries
            d, _ = shapes.distance_normal(pts[i : i + 65536])
            free[i : i + 65536] &= np.all(d >= shapes.margins[None], axis=1)
    return free.reshape(shape)


def free_space_basis(
    domain: Domain,
    free: NDArray[np.bool_],
    modes: int,
    seeds: ArrayLike | None,
    cache: Path | None = None,
) -> FreeSpaceBasis:
    """:meth:`FreeSpaceBasis.build`, through the disk cache.

    Parameters
    ----------
    domain, free, modes, seeds
        As for :meth:`~ergocover.core.free_space.FreeSpaceBasis.build`.
    cache
        The cache folder (default :func:`cache_dir`); an unwritable one only costs the
        cache.

    Returns
    -------
    FreeSpaceBasis
        The basis, loaded or built.
    """
    cells = int(np.prod(free.shape))
    if cells * modes > MAX_TABLE:
        raise ValueError(
            f"a free-space basis of {modes} modes on {cells} cells needs about "
            f"{cells * modes * 8 / 1e6:.0f} MB (cap {MAX_TABLE * 8 / 1e6:.0f} MB); use a "
            "larger basis.cell or fewer basis.modes"
        )
    folder = cache_dir() if cache is None else cache
    key = FreeSpaceBasis.key(domain, free, modes, seeds)
    path = folder / f"{key}.npz"
    loaded = _load(path, domain, modes)
    if loaded is not None:
        return loaded
    if on_build is not None:
        on_build(
            f"note: computing the free-space basis, {modes} eigenfunctions of {int(free.sum())} "
            f"free cells (once; cached in {folder})"
        )
    basis = FreeSpaceBasis.build(domain, free, modes, seeds)
    _save(path, basis)
    return basis


def _load(path: Path, domain: Domain, modes: int) -> FreeSpaceBasis | None:
    """The cached basis at ``path``, or ``None`` if absent, damaged or not this one's."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if int(data["version"]) != VERSION:
                return None
            free = np.asarray(data["free"], dtype=bool)
            vals = np.asarray(data["eigenvalues"], dtype=np.float64)
            vecs = np.asarray(data["vectors"], dtype=np.float64)
        if vals.size != modes or free.ndim != domain.ndim:
            return None
        return FreeSpaceBasis(domain, free, vals, vecs)
    except (OSError, ValueError, KeyError, EOFError):  # damaged: rebuild it
        return None


def _save(path: Path, basis: FreeSpaceBasis) -> None:
    """Write the eigenpairs atomically (a temporary file, then a rename); best effort."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    except OSError:  # a read-only home: the basis is rebuilt next time
        return
    try:
        with os.fdopen(fd, "wb") as out:
            np.savez(
                out,
                version=np.asarray(VERSION),
                free=basis.free,
                eigenvalues=basis.eigenvalues,
                vectors=basis.vectors,
            )
        os.replace(tmp, path)
    except OSError:  # a full disk: no cache, and no half-written file left behind
        Path(tmp).unlink(missing_ok=True)
