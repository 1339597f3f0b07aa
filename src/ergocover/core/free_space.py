"""The spectral basis of the free space: Neumann eigenfunctions of the Laplacian on a grid.

The cosine basis of :mod:`ergocover.core.basis` lives on the bounding box. In a floor plan its
functions run through walls, so ``B_j`` (eq. 16) can point through a wall towards an
under-covered room. :class:`FreeSpaceBasis` replaces it by the basis the paper's metric asks
for on a domain with holes: the eigenfunctions of ``-Laplacian`` on the free space ``F`` with
no-flux (Neumann) conditions on its whole boundary (the walls, the obstacles, the box),

    ``-Laplacian f_k = lambda_k f_k`` in ``F``,  ``df_k/dn = 0`` on ``dF``,
    ``int_F f_k f_l dx = delta_kl``,

which is what the cosines are for an empty box (``lambda_k = |omega_k|^2``). With them ``c_k``,
``mu_k``, phi (eq. 2) and ``B_j`` (eq. 16) are the paper's on ``F``; the weights are
``Lambda_k = (1 + lambda_k L^2 / pi^2)^(-(n+1)/2)`` with ``L`` the geometric mean of the box's
sides, equal to the cosine basis's eq. 3 on a square box (there ``lambda_k L^2 / pi^2 =
|k|^2``). ``docs/method.md`` derives what carries over.

Discretisation: ``F`` is a set of grid cells (a mask; a scenario's are the cells outside every
keep-out, :func:`ergocover.io.free_space.free_cells`); the Laplacian is the 5-point (7-point
in 3-D) finite difference on the free cells, where a missing neighbour (a wall, an obstacle,
the box) contributes no flux, which is the Neumann condition. Its smallest eigenpairs come from
``scipy.sparse.linalg.eigsh`` in shift-invert mode. Values between cell centres are bilinear
(trilinear) interpolations, with every blocked cell holding the value of its nearest free cell
(a reflection, so the normal derivative at a wall is about zero); the gradient is that of the
interpolant.

Only the cells connected to ``seeds`` (the agents' starts) are kept: a room nobody can reach
would add a constant eigenfunction of its own and take weight from the target.
"""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.ndimage
import scipy.sparse
import scipy.sparse.linalg
from numpy.typing import ArrayLike, NDArray

from ergocover.core.domain import Domain

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

#: Version of the discretisation; part of the cache key (:meth:`FreeSpaceBasis.key`).
VERSION = 1


def grid_shape(domain: Domain, cell: float) -> tuple[int, ...]:
    """Cells per axis of a grid of about ``cell`` on the box (at least 2 per axis).

    Parameters
    ----------
    domain
        The box.
    cell
        The wanted cell size (the cells are ``L_i / round(L_i / cell)`` wide).

    Returns
    -------
    tuple of int
        Cells per axis.
    """
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"the free-space basis's cell must be finite and > 0, got {cell}")
    return tuple(max(2, round(float(length) / cell)) for length in domain.upper)


def cell_centres(domain: Domain, shape: tuple[int, ...]) -> FloatArray:
    """The centres of the grid's cells, ``(prod(shape), n)`` in C order.

    Parameters
    ----------
    domain
        The box.
    shape
        Cells per axis.

    Returns
    -------
    numpy.ndarray
        Cell centres.
    """
    h = domain.upper / np.asarray(shape)
    axes = [(np.arange(s) + 0.5) * h[i] for i, s in enumerate(shape)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in mesh], axis=1)


def reachable(free: BoolArray, domain: Domain, seeds: ArrayLike | None) -> BoolArray:
    """The free cells connected (through faces) to a seed, or the largest component.

    Parameters
    ----------
    free
        The free cells.
    domain
        The box of the grid.
    seeds
        Points ``(P, n)`` (the agents' starts) or ``None``.

    Returns
    -------
    numpy.ndarray
        The cells kept, the shape of ``free``.
    """
    labels, count = scipy.ndimage.label(free)
    if count <= 1:
        return free.copy()
    keep: set[int] = set()
    near: IntArray | None = None
    if seeds is not None:
        pts = np.atleast_2d(np.asarray(seeds, dtype=float))
        h = domain.upper / np.asarray(free.shape)
        idx = np.clip(np.floor(pts / h).astype(np.intp), 0, np.asarray(free.shape) - 1)
        for row in idx:
            lab = int(labels[tuple(row)])
            if lab:
                keep.add(lab)
            else:  # a start in a blocked cell: the component of its nearest free cell
                near = _nearest_free(free) if near is None else near
                keep.add(int(labels[tuple(near[(slice(None), *row)])]))
    if not keep:
        sizes = np.bincount(labels.ravel())[1:]
        keep.add(int(np.argmax(sizes)) + 1)
    return np.isin(labels, sorted(keep))


def _nearest_free(free: BoolArray) -> IntArray:
    """For every cell the index ``(n,) + shape`` of its nearest free cell."""
    _, idx = scipy.ndimage.distance_transform_edt(~free, return_indices=True)
    return np.asarray(idx, dtype=np.intp)


def neumann_laplacian(free: BoolArray, h: FloatArray) -> scipy.sparse.csr_matrix:
    """``-Laplacian`` with no-flux walls on the free cells, as a sparse symmetric matrix.

    Parameters
    ----------
    free
        The free cells (a mask of the grid).
    h
        Cell widths per axis.

    Returns
    -------
    scipy.sparse.csr_matrix
        ``(F, F)`` over the free cells in C order: ``(L v)_c = sum_i sum_{c' ~_i c}
        (v_c - v_c') / h_i^2``, the sum over the free face neighbours of ``c`` along axis
        ``i`` (a missing neighbour carries no flux: the Neumann condition).
    """
    index = np.full(free.shape, -1, dtype=np.intp)
    index[free] = np.arange(int(free.sum()))
    rows: list[IntArray] = []
    cols: list[IntArray] = []
    vals: list[FloatArray] = []
    diag = np.zeros(int(free.sum()))
    for axis in range(free.ndim):
        lo = [slice(None)] * free.ndim
        hi = [slice(None)] * free.ndim
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        both = free[tuple(lo)] & free[tuple(hi)]
        a = index[tuple(lo)][both]
        b = index[tuple(hi)][both]
        w = 1.0 / float(h[axis]) ** 2
        rows += [a, b]
        cols += [b, a]
        vals += [np.full(a.size, -w), np.full(a.size, -w)]
        np.add.at(diag, a, w)
        np.add.at(diag, b, w)
    n = diag.size
    rows.append(np.arange(n))
    cols.append(np.arange(n))
    vals.append(diag)
    mat = scipy.sparse.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    return mat.tocsr()


def eigenpairs(free: BoolArray, h: FloatArray, modes: int) -> tuple[FloatArray, FloatArray]:
    """The ``modes`` smallest eigenpairs of :func:`neumann_laplacian`, orthonormal.

    Parameters
    ----------
    free
        The free cells (one connected component, or one constant mode per component).
    h
        Cell widths per axis.
    modes
        ``K``; fewer than the free cells.

    Returns
    -------
    tuple
        Eigenvalues ``(K,)``, ascending, and eigenvectors ``(F, K)`` orthonormal in the
        Euclidean product, each with the sign that makes its largest entry positive (the
        sign of a numerical eigenvector is arbitrary; this one is reproducible).
    """
    n_free = int(free.sum())
    if modes >= n_free:
        raise ValueError(
            f"a free-space basis of {modes} modes needs more than {modes} free cells, got "
            f"{n_free}; use a smaller basis.cell or fewer basis.modes"
        )
    lap = neumann_laplacian(free, h)
    # shift-invert about a point just below 0 (L is singular: its constants are in the kernel)
    sigma = -0.01 * float(np.min(1.0 / h**2)) / max(free.shape) ** 2
    start = np.ones(n_free) / np.sqrt(n_free)  # a fixed start vector: reproducible runs
    vals, vecs = scipy.sparse.linalg.eigsh(lap, k=modes, sigma=sigma, which="LM", v0=start)
    order = np.argsort(vals, kind="stable")
    vals = np.maximum(vals[order], 0.0)
    vecs = vecs[:, order]
    # a second pass of Gram-Schmidt within (near-)degenerate clusters is not needed: eigsh
    # returns an orthonormal set; fix the signs
    top = np.argmax(np.abs(vecs), axis=0)
    signs = np.sign(vecs[top, np.arange(modes)])
    signs[signs == 0] = 1.0
    return vals, vecs * signs


@dataclass(frozen=True, eq=False)
class PointTables:
    """Interpolation stencils of points on the basis's grid (what :class:`FreeSpaceBasis`
    evaluates from, the analogue of the cosine basis's per-axis tables).

    Parameters
    ----------
    index
        ``(N, 2^n)`` flat grid indices of each point's corner cells (a blocked corner already
        replaced by a free one of the stencil, see ``FreeSpaceBasis._reflect``).
    weight
        ``(N, 2^n)`` their interpolation weights.
    dweight
        ``(N, 2^n, n)`` the weights' derivatives along each axis.
    """

    index: IntArray
    weight: FloatArray
    dweight: FloatArray


@dataclass(frozen=True, eq=False)
class FreeSpaceBasis:
    """The Neumann eigenfunctions of the free space as a spectral basis (see the module).

    Build one with :meth:`build` (or from cached eigenpairs, with the constructor). The basis
    shapes the law only: it keeps no agent out of a wall. Give the controller the same walls and
    obstacles (``obstacles=``, ``shapes=``, or a scenario's ``map``), as for the cosine basis.

    Parameters
    ----------
    domain
        The bounding box.
    free
        The free cells kept (a boolean grid over the box).
    eigenvalues
        ``lambda_k`` ``(K,)`` of ``-Laplacian``, ascending.
    vectors
        Orthonormal eigenvectors ``(F, K)`` over the free cells in C order.

    Examples
    --------
    >>> import numpy as np
    >>> from ergocover.core.domain import Domain
    >>> basis = FreeSpaceBasis.build(Domain((1.0, 1.0)), np.ones((20, 20), bool), modes=6)
    >>> basis.shape, round(float(basis.eigenvalues[0]), 9)
    ((6,), 0.0)
    >>> round(float(basis.evaluate([[0.3, 0.7]])[0, 0]), 6)  # f_0 = 1 / sqrt(area)
    1.0
    """

    domain: Domain
    free: BoolArray
    eigenvalues: FloatArray
    vectors: FloatArray
    lambdas: FloatArray = field(init=False, repr=False)
    h: FloatArray = field(init=False, repr=False)
    values: FloatArray = field(init=False, repr=False)
    _strides: IntArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.domain.ndim
        if self.free.ndim != n:
            raise ValueError(f"free cells of rank {self.free.ndim} for a {n}-D domain")
        k = self.eigenvalues.size
        if self.vectors.shape != (int(self.free.sum()), k):
            raise ValueError(
                f"eigenvectors of shape {self.vectors.shape} for {int(self.free.sum())} free "
                f"cells and {k} modes"
            )
        h = self.domain.upper / np.asarray(self.free.shape, dtype=float)
        side = float(np.prod(self.domain.upper) ** (1.0 / n))
        lambdas = (1.0 + self.eigenvalues * side**2 / np.pi**2) ** (-(n + 1) / 2.0)
        # f_k at every cell: free cells from the eigenvectors (orthonormal on F with the cell
        # volume as quadrature weight), blocked cells copy their nearest free cell
        full = np.zeros((int(np.prod(self.free.shape)), k))
        full[self.free.ravel()] = self.vectors / np.sqrt(float(np.prod(h)))
        near = _nearest_free(self.free)
        flat = np.ravel_multi_index(tuple(near.reshape(n, -1)), self.free.shape)
        values = np.ascontiguousarray(full[flat])
        strides = np.array(
            [int(np.prod(self.free.shape[i + 1 :])) for i in range(n)], dtype=np.intp
        )
        for name, value in (("lambdas", lambdas), ("h", h), ("values", values)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_strides", strides)

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        domain: Domain,
        free: ArrayLike,
        modes: int,
        seeds: ArrayLike | None = None,
    ) -> FreeSpaceBasis:
        """The basis of the free cells ``free`` connected to ``seeds``.

        Parameters
        ----------
        domain
            The box the grid covers.
        free
            Boolean grid of free cells.
        modes
            ``K``, the number of eigenfunctions.
        seeds
            Points whose components are kept (the agents' starts); ``None``: the largest.

        Returns
        -------
        FreeSpaceBasis
            The basis.
        """
        grid = np.asarray(free, dtype=bool)
        if grid.ndim != domain.ndim:
            raise ValueError(f"free cells of rank {grid.ndim} for a {domain.ndim}-D domain")
        if int(modes) != modes or modes < 2:
            raise ValueError(f"a free-space basis needs an integer modes >= 2, got {modes}")
        mask = reachable(grid, domain, seeds)
        h = domain.upper / np.asarray(mask.shape, dtype=float)
        vals, vecs = eigenpairs(mask, h, int(modes))
        return cls(domain, mask, vals, vecs)

    @staticmethod
    def key(domain: Domain, free: ArrayLike, modes: int, seeds: ArrayLike | None) -> str:
        """A hash of what :meth:`build` computes from (the cache's key).

        Parameters
        ----------
        domain, free, modes, seeds
            As for :meth:`build`.

        Returns
        -------
        str
            A hex digest.
        """
        mask = reachable(np.asarray(free, dtype=bool), domain, seeds)
        digest = hashlib.sha256()
        digest.update(f"v{VERSION}:{mask.shape}:{modes}:".encode())
        digest.update(np.asarray(domain.upper, dtype=np.float64).tobytes())
        digest.update(np.packbits(mask).tobytes())
        return digest.hexdigest()[:24]

    # ------------------------------------------------------------------ the basis interface
    @property
    def ndim(self) -> int:
        """Spatial dimension ``n``."""
        return self.domain.ndim

    @property
    def modes(self) -> int:
        """``K``, the number of eigenfunctions."""
        return int(self.eigenvalues.size)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape ``(K,)`` of every coefficient array."""
        return (self.modes,)

    @property
    def size(self) -> int:
        """``K``."""
        return self.modes

    @property
    def free_area(self) -> float:
        """Measure of the free space kept."""
        return float(self.free.sum() * np.prod(self.h))

    def cell_centres(self) -> FloatArray:
        """The centres of the free cells kept.

        Returns
        -------
        numpy.ndarray
            ``(F, n)``, in C order of the grid.
        """
        return cell_centres(self.domain, self.free.shape)[self.free.ravel()]

    def tables(self, points: ArrayLike) -> PointTables:
        """The interpolation stencils of ``points``.

        Parameters
        ----------
        points
            Positions ``(N, n)``.

        Returns
        -------
        PointTables
            The corner cells, weights and weight derivatives of each point.
        """
        x = np.atleast_2d(np.asarray(points, dtype=float))
        n = self.ndim
        shape = np.asarray(self.free.shape)
        s = x / self.h - 0.5  # coordinates in cell-centre units
        i0 = np.clip(np.floor(s).astype(np.intp), 0, shape - 2)
        t = s - i0
        inside = (t >= 0.0) & (t <= 1.0)  # beyond the outer centres the value is flat
        t = np.clip(t, 0.0, 1.0)
        corners = np.array(np.meshgrid(*([[0, 1]] * n), indexing="ij")).reshape(n, -1).T
        index = self._reflect(((i0[:, None, :] + corners[None]) * self._strides).sum(axis=2))
        w_axis = np.where(corners[None] == 1, t[:, None, :], 1.0 - t[:, None, :])  # (N,C,n)
        weight = np.prod(w_axis, axis=2)
        dweight = np.empty((*weight.shape, n))
        for i in range(n):
            d = np.where(corners[:, i] == 1, 1.0, -1.0)[None, :] / self.h[i]
            others = np.prod(np.delete(w_axis, i, axis=2), axis=2)
            dweight[:, :, i] = np.where(inside[:, None, i], d * others, 0.0)
        return PointTables(index, weight, dweight)

    def _reflect(self, index: IntArray) -> IntArray:
        """Blocked corners of each stencil take the value of a free corner of the same
        stencil: the one across one face first (so the interpolant is flat across a wall's
        face: no flux), then across an edge, ...; a stencil with no free corner keeps the
        nearest free cells' values (``values`` holds them)."""
        free = self.free.ravel()[index]  # (N, C)
        if free.all():
            return index
        n = self.ndim
        corners = np.arange(index.shape[1])
        out = index.copy()
        done = free.copy()
        for distance in range(1, n + 1):
            for flips in itertools.combinations(range(n), distance):
                mask = sum(1 << (n - 1 - axis) for axis in flips)
                partner = corners ^ mask
                take = ~done & free[:, partner]
                out[take] = index[:, partner][take]
                done |= take
            if done.all():
                break
        return out

    def sum_f(self, tables: PointTables) -> FloatArray:
        """``sum_j f_k(x_j)`` for all ``k`` (the integrand of eq. 4).

        Parameters
        ----------
        tables
            The points' stencils (:meth:`tables`).

        Returns
        -------
        numpy.ndarray
            ``(K,)``.
        """
        rows = self.values[tables.index.ravel()]
        return np.asarray(tables.weight.ravel() @ rows)

    def contract_gradient(self, coeffs: ArrayLike, tables: PointTables) -> FloatArray:
        """``sum_k G_k grad f_k(x_j)`` for every point (``B_j`` of eq. 16 for ``G = Lambda S``).

        Parameters
        ----------
        coeffs
            ``G_k``, ``(K,)``.
        tables
            The points' stencils (:meth:`tables`).

        Returns
        -------
        numpy.ndarray
            ``(N, n)``.
        """
        g = np.asarray(coeffs, dtype=float).reshape(-1)
        q = self.values[tables.index] @ g  # (N, C): sum_k G_k f_k at the corner cells
        return np.einsum("jc,jci->ji", q, tables.dweight)

    def evaluate(self, points: ArrayLike) -> FloatArray:
        """``f_k(x_j)``, ``(N, K)``.

        Parameters
        ----------
        points
            Positions ``(N, n)`` (or ``(n,)``).

        Returns
        -------
        numpy.ndarray
            The interpolated eigenfunctions.
        """
        t = self.tables(points)
        return np.einsum("jc,jck->jk", t.weight, self.values[t.index])

    def gradient(self, points: ArrayLike) -> FloatArray:
        """``grad f_k(x_j)``, ``(N, K, n)`` (of the interpolant).

        Parameters
        ----------
        points
            Positions ``(N, n)`` (or ``(n,)``).

        Returns
        -------
        numpy.ndarray
            The gradients.
        """
        t = self.tables(points)
        return np.einsum("jci,jck->jki", t.dweight, self.values[t.index])

    def coefficients(self, density: Callable[[FloatArray], Any]) -> FloatArray:
        """``mu_k = int_F p f_k`` of the density ``p`` normalised on the free space.

        Parameters
        ----------
        density
            ``density(points) -> values`` (unnormalised, >= 0) at the free cells' centres.

        Returns
        -------
        numpy.ndarray
            ``(K,)``; ``mu_0 = 1 / sqrt(|F|)`` for every density.

        Raises
        ------
        ValueError
            If the sampled values are negative, not finite or all zero.
        """
        p = np.asarray(density(self.cell_centres()), dtype=float).ravel()
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError("the density must be finite and >= 0 on the free space")
        total = float(p.sum())
        if total <= 0.0:
            raise ValueError("the density is zero everywhere on the free space")
        vol = float(np.prod(self.h))
        # p_c / (total vol) is the normalised density; f_k(c) = v_kc / sqrt(vol)
        return np.asarray((p / total) @ self.vectors / np.sqrt(vol))

    def workspace(self, n_agents: int) -> FreeSpaceWorkspace:
        """The step's buffers, as :class:`~ergocover.core.basis.StepWorkspace` for the cosines.

        Parameters
        ----------
        n_agents
            ``N``.

        Returns
        -------
        FreeSpaceWorkspace
            New buffers.
        """
        return FreeSpaceWorkspace(self, n_agents)


class FreeSpaceWorkspace:
    """The step interface of :class:`~ergocover.core.basis.StepWorkspace` for a
    :class:`FreeSpaceBasis`: ``tables(x)``, then ``sum_f(scale)`` and ``gradient(s_k)``.

    Parameters
    ----------
    basis
        The basis.
    n_agents
        ``N``.
    """

    def __init__(self, basis: FreeSpaceBasis, n_agents: int) -> None:
        self.basis = basis
        self.n_agents = n_agents
        self._tables: PointTables | None = None
        self._rows: FloatArray = np.empty((0, basis.modes))

    def tables(self, x: FloatArray) -> None:
        """Interpolation stencils at the agents' positions.

        Parameters
        ----------
        x
            Positions ``(N, n)``.
        """
        t = self._tables = self.basis.tables(x)
        self._rows = self.basis.values[t.index]  # (N, C, K)

    def sum_f(self, scale: float = 1.0) -> FloatArray:
        """``scale * sum_j f_k(x_j)`` at the points of the last :meth:`tables`.

        Parameters
        ----------
        scale
            Factor applied to the sums (the controllers pass ``dt``).

        Returns
        -------
        numpy.ndarray
            ``(K,)``.
        """
        assert self._tables is not None
        return np.asarray(scale * np.einsum("jc,jck->k", self._tables.weight, self._rows))

    def gradient(self, s_k: FloatArray) -> FloatArray:
        """``B_j = sum_k Lambda_k S_k grad f_k(x_j)`` (eq. 16) at the last :meth:`tables`.

        Parameters
        ----------
        s_k
            ``S_k`` (eq. 8), ``(K,)``; ``Lambda_k`` is folded in here.

        Returns
        -------
        numpy.ndarray
            ``(N, n)``.
        """
        assert self._tables is not None
        q = self._rows @ (self.basis.lambdas * s_k.reshape(-1))  # (N, C)
        return np.einsum("jc,jci->ji", q, self._tables.dweight)
