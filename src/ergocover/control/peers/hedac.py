"""``hedac``: Heat Equation Driven Area Coverage (Ivić, Crnković & Mezić, IEEE T-Cybernetics 2017).

HEDAC drives the agents up the gradient of a potential ``u`` that is "heated" where coverage is
missing. Our reading of the method (the stationary, Helmholtz form of the paper's heat equation):

* coverage density: every agent leaves a Gaussian footprint ``phi_sigma`` along its path,
  ``c(x, t) = sum_j int_0^t phi_sigma(x - z_j(tau)) dtau``, normalised to a probability density
  ``c~ = c / int c``. In the cosine basis of the box (Neumann walls, so the footprint is
  reflected at them) its coefficients are ``c~_k = g_k S_k / A(t)`` with the trajectory sums
  ``S_k = sum_j int f_k(z_j) dtau`` that the ergodic metric already keeps, the agent-time
  ``A(t)`` and ``g_k = exp(-sigma^2 |omega_k|^2 / 2)``;
* coverage deficit ``e = m - c~`` for the target density ``m`` (normalised, zero in the
  obstacles) and the source ``s = max(e, 0)^2``, normalised to unit mass (as in the paper and
  in the ergodic-control tutorial implementations);
* the potential solves the Helmholtz equation ``(alpha - beta Laplacian) u = s`` on the box with
  Neumann conditions, spectrally: ``u_k = s_k / (alpha + beta |omega_k|^2)`` in the same cosine
  basis, and ``grad u`` is evaluated exactly at the agents from these coefficients;
* every agent moves at full speed along ``grad u / |grad u|`` (the paper's kinematic agents).

Obstacles: the paper solves on the free space with Neumann conditions on the obstacle
boundaries (finite elements). With a free-space basis (``basis: {kind: free-space}``,
:class:`~ergocover.core.free_space.FreeSpaceBasis`) this is what happens: the grid is the
basis's free cells, the basis's functions have no flux through any wall or obstacle, and the
solve is ``u_k = s_k / (alpha + beta lambda_k)`` in it. On the box's cosine basis we
approximate it by masking the source in the keep-out balls and putting a small *sink* there
(``-sink`` times the mean source of the free cells), which bends ``grad u`` away from the
obstacles. In both, the common safety filter of
:class:`~ergocover.control.peers._base.PeerController` guarantees that no step enters one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.fft
from numpy.typing import NDArray

from ergocover.control.peers._base import FloatArray, PeerController, StepContext
from ergocover.core.basis import FourierBasis
from ergocover.core.errors import ConfigurationError
from ergocover.core.free_space import FreeSpaceBasis

# |grad u| below this (relative to its largest value in the step) has no direction.
_FLAT = 1e-14


def _axis_products(vectors: list[FloatArray]) -> FloatArray:
    out = vectors[0]
    for v in vectors[1:]:
        out = np.multiply.outer(out, v)
    return np.asarray(out)


def wavenumber_squares(basis: FourierBasis) -> FloatArray:
    """``|omega_k|^2 = sum_i (k_i pi / L_i)^2`` on the coefficient grid.

    Parameters
    ----------
    basis
        The Fourier basis.

    Returns
    -------
    numpy.ndarray
        Shape ``basis.shape``.
    """
    out = np.zeros(basis.shape)
    for i in range(basis.ndim):
        shape = [1] * basis.ndim
        shape[i] = basis.modes
        out = out + (basis.omega[i] ** 2).reshape(shape)
    return out


def grid_to_coefficients(values: FloatArray, basis: FourierBasis) -> FloatArray:
    """``int v f_k dx`` for cell-centred grid values (midpoint rule via a DCT-II), ``basis.shape``.

    Parameters
    ----------
    values
        Values at the cell centres of a regular grid with at least ``modes`` cells per axis.
    basis
        The basis (its domain gives the cell size).

    Returns
    -------
    numpy.ndarray
        The first ``modes`` coefficients per axis in the orthonormal basis ``f_k`` (eq. 3-5).
    """
    v = np.asarray(values, dtype=float)
    cell = basis.domain.volume / v.size
    coeffs = scipy.fft.dctn(v, type=2)[tuple(slice(0, basis.modes) for _ in range(basis.ndim))]
    norm = _axis_products([basis.axis_norm[i] for i in range(basis.ndim)])
    return np.asarray(coeffs * norm * (cell / 2.0**basis.ndim))


def coefficients_to_grid(
    coeffs: FloatArray, basis: FourierBasis, resolution: tuple[int, ...]
) -> FloatArray:
    """``sum_k a_k f_k(x)`` at the cell centres of a ``resolution`` grid (DCT-III), exact.

    Parameters
    ----------
    coeffs
        Coefficients ``a_k``, ``basis.shape``.
    basis
        The Fourier basis.
    resolution
        Cells per axis, each at least ``basis.modes``.

    Returns
    -------
    numpy.ndarray
        Values of shape ``resolution``.

    Raises
    ------
    ConfigurationError
        If the grid has fewer cells than modes on some axis.
    """
    if any(r < basis.modes for r in resolution):
        raise ConfigurationError(
            f"grid {resolution} is coarser than the {basis.modes} modes per axis"
        )
    half = [np.where(np.arange(basis.modes) == 0, 1.0, 0.5) for _ in range(basis.ndim)]
    scale = _axis_products([basis.axis_norm[i] * half[i] for i in range(basis.ndim)])
    padded = np.zeros(resolution)
    padded[tuple(slice(0, basis.modes) for _ in range(basis.ndim))] = coeffs * scale
    return np.asarray(scipy.fft.dctn(padded, type=3))


def axis_matrices(
    basis: FourierBasis, resolution: tuple[int, ...]
) -> tuple[list[FloatArray], list[FloatArray]]:
    """Per-axis matrices of :func:`coefficients_to_grid` and :func:`grid_to_coefficients`.

    Returns ``(synthesis, analysis)``: ``synthesis[i]`` is ``(R_i, m)`` with entries
    ``a_i[k] cos(omega_i[k] x_p)`` at the cell centres, and ``analysis[i]`` its transpose times
    the cell width (the midpoint rule). Applied along every axis they give the same numbers as
    the DCTs, faster when only ``m`` of ``R`` modes are wanted.

    Parameters
    ----------
    basis
        The Fourier basis.
    resolution
        Cells per axis ``R_i``.

    Returns
    -------
    tuple
        ``(synthesis, analysis)``, one ``(R_i, m)`` and one ``(m, R_i)`` array per axis.
    """
    synth, anal = [], []
    for i, (g, x) in enumerate(zip(resolution, basis.domain.cell_centres(resolution))):
        table = np.cos(np.multiply.outer(x, basis.omega[i])) * basis.axis_norm[i]
        synth.append(np.ascontiguousarray(table))
        anal.append(np.ascontiguousarray(table.T * (basis.domain.lengths[i] / g)))
    return synth, anal


def apply_axes(values: FloatArray, matrices: list[FloatArray]) -> FloatArray:
    """Contract axis ``i`` of ``values`` with ``matrices[i]`` for every axis.

    Parameters
    ----------
    values
        Array with one axis per matrix; axis ``i`` has length ``in_i``.
    matrices
        One ``(out_i, in_i)`` matrix per axis (e.g. from :func:`axis_matrices`).

    Returns
    -------
    numpy.ndarray
        Shape ``(out_0, out_1, ...)``.
    """
    if len(matrices) == 2:
        return np.asarray(matrices[0] @ values @ matrices[1].T)
    out = values
    for i, m in enumerate(matrices):
        out = np.moveaxis(np.tensordot(m, out, axes=([1], [i])), 0, i)
    return np.asarray(out)


def helmholtz_coefficients(
    source: FloatArray, basis: FourierBasis, alpha: float, beta: float
) -> FloatArray:
    """Coefficients of ``u`` solving ``(alpha - beta Laplacian) u = s``, Neumann walls.

    Each ``f_k`` satisfies the Neumann condition and ``-Laplacian f_k = |omega_k|^2 f_k``, so
    the solve is diagonal: ``u_k = s_k / (alpha + beta |omega_k|^2)``.

    Parameters
    ----------
    source
        Coefficients ``s_k`` of the source, ``basis.shape``.
    basis
        The Fourier basis.
    alpha, beta
        Reaction (``> 0``) and diffusion (``>= 0``) constants.

    Returns
    -------
    numpy.ndarray
        ``u_k``, ``basis.shape``.
    """
    return np.asarray(source / (alpha + beta * wavenumber_squares(basis)))


def solve_helmholtz_grid(
    source: FloatArray, lengths: tuple[float, ...], alpha: float, beta: float
) -> FloatArray:
    """``(alpha - beta Laplacian) u = s`` with Neumann walls, on a cell-centred grid (DCT).

    The full-resolution version of :func:`helmholtz_coefficients`: the source's cosine series
    up to the grid's Nyquist mode is inverted exactly, mode by mode.

    Parameters
    ----------
    source
        Source values at the cell centres of a regular grid.
    lengths
        Side lengths ``L_i`` of the box.
    alpha, beta
        Reaction and diffusion constants.

    Returns
    -------
    numpy.ndarray
        ``u`` at the cell centres, the shape of ``source``.
    """
    s = np.asarray(source, dtype=float)
    denom = np.full(s.shape, float(alpha))
    for i, (g, length) in enumerate(zip(s.shape, lengths)):
        shape = [1] * s.ndim
        shape[i] = g
        denom = denom + beta * ((np.arange(g) * np.pi / length) ** 2).reshape(shape)
    return np.asarray(scipy.fft.idctn(scipy.fft.dctn(s, type=2) / denom, type=2))


@dataclass
class HedacController(PeerController):
    """HEDAC agents behind the common safety layer (see the module docstring).

    Parameters
    ----------
    target_grid
        The target density at the cell centres of a regular grid (e.g. the problem's sampled,
        obstacle-masked density); by default it is rebuilt from ``mu`` on a ``resolution`` grid.
    resolution
        Cells per axis of the default grid (at least ``modes``; default 100 in 2-D, 32 in 3-D).
    alpha, beta
        Constants of ``(alpha - beta Laplacian) u = s``; ``sqrt(beta/alpha)`` is the length over
        which a deficit is felt. Default ``beta = 0.01 * L_max^2`` (a tenth of the domain).
    sigma
        Standard deviation of the agents' Gaussian footprint (default ``0.02 * L_max``).
    sink
        Strength of the sink in the keep-out balls, in units of the mean free-space source.
    solve_every
        Re-solve the potential every this many steps (1: every step, as in the paper).
    """

    method: ClassVar[str] = "hedac"

    target_grid: FloatArray | None = None
    resolution: int | None = None
    alpha: float = 1.0
    beta: float | None = None
    sigma: float | None = None
    sink: float = 1.0
    solve_every: int = 1
    _u_hat: FloatArray | None = field(default=None, init=False, repr=False)
    _heading: FloatArray | None = field(default=None, init=False, repr=False)
    _solves: int = field(default=0, init=False, repr=False)
    _shape: tuple[int, ...] = field(default=(), init=False, repr=False)
    _cell: float = field(default=0.0, init=False, repr=False)
    _m: FloatArray = field(init=False, repr=False)
    _points: FloatArray = field(init=False, repr=False)
    _footprint: FloatArray = field(init=False, repr=False)
    _inverse: FloatArray = field(init=False, repr=False)
    _blocked_for: FloatArray | None = field(default=None, init=False, repr=False)
    _blocked: NDArray[np.bool_] = field(init=False, repr=False)
    _synth: list[FloatArray] = field(init=False, repr=False)
    _anal: list[FloatArray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        lmax = float(self.basis.domain.upper.max())
        if self.beta is None:
            self.beta = 0.01 * lmax * lmax
        if self.sigma is None:
            self.sigma = 0.02 * lmax
        for name in ("alpha", "sigma"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigurationError(f"hedac: {name} must be finite and > 0, got {v}")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            raise ConfigurationError(f"hedac: beta must be finite and >= 0, got {self.beta}")
        if not (np.isfinite(self.sink) and self.sink >= 0):
            raise ConfigurationError(f"hedac: sink must be finite and >= 0, got {self.sink}")
        if int(self.solve_every) != self.solve_every or self.solve_every < 1:
            raise ConfigurationError(
                f"hedac: solve_every must be an integer >= 1, got {self.solve_every}"
            )
        basis = self.basis
        if isinstance(basis, FreeSpaceBasis):
            self._grid: _BoxGrid | _FreeGrid = _FreeGrid(basis)
            if self.target_grid is None:
                grid = np.maximum(self._grid.to_grid(self.mu), 0.0)
            else:
                grid = np.asarray(self.target_grid, dtype=float).reshape(-1)
                if grid.size != self._grid.points.shape[0]:
                    raise ConfigurationError(
                        f"hedac: with a free-space basis the target is given at its "
                        f"{self._grid.points.shape[0]} free cells, got {grid.size} values"
                    )
                if not np.all(np.isfinite(grid)) or np.any(grid < 0):
                    raise ConfigurationError("hedac: the target grid must be finite and >= 0")
        elif self.target_grid is None:
            cells = self.resolution or (100 if basis.ndim == 2 else 32)
            res = (max(int(cells), basis.modes),) * basis.ndim
            self._grid = _BoxGrid(basis, res)
            grid = np.maximum(self._grid.to_grid(self.mu), 0.0)
        else:
            grid = np.asarray(self.target_grid, dtype=float)
            if grid.ndim != basis.ndim or any(g < basis.modes for g in grid.shape):
                raise ConfigurationError(
                    f"hedac: target grid of shape {grid.shape} needs {basis.ndim} axes of at "
                    f"least {basis.modes} cells (the modes per axis)"
                )
            if not np.all(np.isfinite(grid)) or np.any(grid < 0):
                raise ConfigurationError("hedac: the target grid must be finite and >= 0")
            self._grid = _BoxGrid(basis, grid.shape)
        self._shape = grid.shape
        self._cell = self._grid.cell
        mass = grid.sum() * self._cell
        if not mass > 0:
            raise ConfigurationError("hedac: the target density is zero everywhere")
        self._m = grid / mass
        self._points = self._grid.points
        wsq = self._grid.wsq
        self._footprint = np.exp(-0.5 * self.sigma**2 * wsq)
        self._inverse = 1.0 / ((self.alpha + self.beta * wsq) * basis.lambdas)
        self._blocked_for = None
        self._blocked = np.zeros(self._shape, dtype=bool)

    # ------------------------------------------------------------------ the law
    def coverage_grid(self) -> FloatArray:
        """The normalised coverage density ``c~`` on the grid (uniform before any step).

        Returns
        -------
        numpy.ndarray
            Values at the cell centres of the target grid.
        """
        m = self.metric
        if m.agent_time <= 0:
            return np.full(self._shape, 1.0 / (self._cell * self._m.size))
        c_k = self._footprint * m.trajectory_sum / m.agent_time
        return self._grid.to_grid(c_k)

    def source_grid(self, centers: FloatArray) -> FloatArray:
        """The normalised source ``s`` on the grid, with the sink in the keep-out balls.

        Parameters
        ----------
        centers
            Current obstacle centres ``(M, n)`` (the keep-out radii are the controller's).

        Returns
        -------
        numpy.ndarray
            Values at the cell centres of the target grid; unit mass over the free cells.
        """
        m = self.metric
        if m.agent_time > 0:
            e = self._m - self.coverage_grid()
        else:
            e = self._m.copy()  # nothing covered yet: the deficit is the target itself
        blocked = self._blocked_mask(centers)
        s = np.where(blocked, 0.0, np.maximum(e, 0.0)) ** 2
        total = s.sum() * self._cell
        if total > 0:
            s /= total
            free = max(int((~blocked).sum()), 1)
            s[blocked] = -self.sink * s.sum() / free
        return s

    def potential_coefficients(self, centers: FloatArray) -> FloatArray:
        """Coefficients ``u_k`` of the potential for the current coverage.

        Parameters
        ----------
        centers
            Current obstacle centres ``(M, n)``.

        Returns
        -------
        numpy.ndarray
            ``u_k``, ``basis.shape``.
        """
        s_k = self._grid.to_coefficients(self.source_grid(centers))
        return np.asarray(s_k / (self.alpha + float(self.beta or 0.0) * self._grid.wsq))

    def propose(self, ctx: StepContext) -> FloatArray:
        """Full speed along ``grad u``; the previous heading where ``u`` is flat.

        The potential is solved again every ``solve_every`` steps.

        Parameters
        ----------
        ctx
            Positions, obstacle centres and basis tables of this step.

        Returns
        -------
        numpy.ndarray
            Velocities ``(N, n)`` of norm ``u_max``.
        """
        x, centers, spec = ctx.positions, ctx.centers, ctx.tables
        if self._u_hat is None or (self.stats.steps - 1) % self.solve_every == 0:
            s_k = self._grid.to_coefficients(self.source_grid(centers))
            # spec.gradient contracts Lambda_k * a_k: pass u_k / Lambda_k
            self._u_hat = s_k * self._inverse
            self._solves += 1
        g = np.array(spec.gradient(self._u_hat))
        norm = np.sqrt(np.einsum("ji,ji->j", g, g))
        flat = norm <= _FLAT * max(float(norm.max(initial=0.0)), 1e-300)
        if flat.any():
            self.stats.fallback += int(flat.sum())
            heading = self._current_heading(x.shape[0], x.shape[1])
            g = np.where(flat[:, None], heading, g)
            norm = np.where(flat, np.sqrt(np.einsum("ji,ji->j", g, g)), norm)
        return np.asarray(self.u_max * g / norm[:, None])

    def after_step(self, x: FloatArray, u: FloatArray) -> None:
        speed = np.sqrt(np.einsum("ji,ji->j", u, u))
        heading = self._current_heading(x.shape[0], x.shape[1])
        moving = speed > 0
        heading[moving] = u[moving] / speed[moving, None]
        self._heading = heading

    # ------------------------------------------------------------------ state
    def own_state(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {"solves": np.asarray(self._solves)}
        if self._u_hat is not None:
            out["u_hat"] = self._u_hat
        if self._heading is not None:
            out["heading"] = self._heading
        return out

    def load_own_state(self, state: dict[str, NDArray[Any]]) -> None:
        self._u_hat = state.get("u_hat")
        self._heading = state.get("heading")
        self._solves = int(state.get("solves", np.asarray(0)))

    def agents_added(self, count: int) -> None:
        if self._heading is not None:
            extra = np.tile(self._default_heading(self._heading.shape[1]), (count, 1))
            self._heading = np.concatenate([self._heading, extra])

    def agents_removed(self, indices: NDArray[np.int_]) -> None:
        if self._heading is not None:
            self._heading = np.delete(self._heading, indices, axis=0)

    def summary_figures(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "hedac_alpha": float(self.alpha),
            "hedac_beta": float(self.beta or 0.0),
            "hedac_sigma": float(self.sigma or 0.0),
            "hedac_solves": int(self._solves),
        }

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _default_heading(n: int) -> FloatArray:
        return np.asarray(-np.ones(n) / np.sqrt(n))

    def _current_heading(self, n_agents: int, n: int) -> FloatArray:
        h = self._heading
        if h is None or h.shape != (n_agents, n):
            return np.tile(self._default_heading(n), (n_agents, 1))
        return h.copy()

    def _blocked_mask(self, centers: FloatArray) -> NDArray[np.bool_]:
        obs = self.obstacles
        assert obs is not None
        if not len(obs):
            return self._blocked
        if self._blocked_for is not None and np.array_equal(self._blocked_for, centers):
            return self._blocked
        d = self._points[:, None, :] - centers[None, :, :]
        d2 = np.einsum("pmi,pmi->pm", d, d)
        blocked = np.any(d2 < obs.keepout[None, :] ** 2, axis=1).reshape(self._shape)
        self._blocked = blocked
        self._blocked_for = np.array(centers, copy=True)
        return blocked


class _BoxGrid:
    """HEDAC's grid on the box: cell centres of a regular grid, the cosine series by per-axis
    matrices (:func:`axis_matrices`) and ``|omega_k|^2``."""

    def __init__(self, basis: FourierBasis, shape: tuple[int, ...]) -> None:
        self.cell = basis.domain.volume / float(np.prod(shape))
        axes = basis.domain.cell_centres(shape)
        mesh = np.meshgrid(*axes, indexing="ij")
        self.points = np.stack([g.ravel() for g in mesh], axis=1)
        self.wsq = wavenumber_squares(basis)
        self._synth, self._anal = axis_matrices(basis, shape)

    def to_grid(self, coeffs: FloatArray) -> FloatArray:
        """The series of ``coeffs`` at the cell centres."""
        return apply_axes(coeffs, self._synth)

    def to_coefficients(self, values: FloatArray) -> FloatArray:
        """The coefficients of grid values (the midpoint rule)."""
        return apply_axes(values, self._anal)


class _FreeGrid:
    """HEDAC's grid on the free space, as its authors solve it: the free-space basis's own
    cells, where the Helmholtz equation with Neumann walls and obstacles is diagonal in the
    basis (``-Laplacian f_k = lambda_k f_k``, no flux through any wall), so the solve is
    ``u_k = s_k / (alpha + beta lambda_k)`` and the footprint's smoothing
    ``exp(-sigma^2 lambda_k / 2)`` is the heat kernel of the free space."""

    def __init__(self, basis: FreeSpaceBasis) -> None:
        self.cell = float(np.prod(basis.h))
        self.points = basis.cell_centres()
        self.wsq = np.asarray(basis.eigenvalues)
        self._vectors = basis.vectors  # f_k at the free cells is vectors / sqrt(cell): no copy
        self._root = float(np.sqrt(self.cell))

    def to_grid(self, coeffs: FloatArray) -> FloatArray:
        """``sum_k c_k f_k`` at the free cells ``(F,)``."""
        return np.asarray(self._vectors @ coeffs.reshape(-1) / self._root)

    def to_coefficients(self, values: FloatArray) -> FloatArray:
        """``int_F v f_k``, ``(K,)``, from values at the free cells (the midpoint rule)."""
        return np.asarray(values.reshape(-1) @ self._vectors * self._root)
