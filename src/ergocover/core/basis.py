"""The Fourier cosine basis of the box and its separable evaluation (eq. 3-5, 16).

The basis functions are

.. math:: f_k(x) = \\frac{1}{h_k} \\prod_{i=1}^n \\cos\\left(\\frac{k_i \\pi x_i}{L_i}\\right),
   \\qquad k \\in \\{0, \\dots, m-1\\}^n,

with :math:`h_k^2 = \\prod_i L_i \\prod_{i: k_i \\neq 0} 1/2`, so that they are orthonormal on
the box and satisfy Neumann conditions on its walls. Because both :math:`f_k` and
:math:`1/h_k` factor over the axes, everything the controller needs is computed from per-axis
tables of shape ``(N, m)``:

* ``C_i[j, k] = a_i[k] cos(omega_i[k] x_ji)`` with ``a_i[k] = sqrt((2 - [k = 0]) / L_i)``;
* ``D_i[j, k] = d/dx_i C_i[j, k] = -a_i[k] omega_i[k] sin(omega_i[k] x_ji)``.

Then ``sum_j f_k(x_j)`` is ``C_1^T C_2`` (2-D) and every ``B_j`` of eq. 16 is a pair of small
matrix products. No ``N x K x n`` tensor is ever built in the step loop.

:class:`StepWorkspace` is the allocation-free version the controllers use in their step loop.
It keeps the raw tables ``cos(omega_i[k] x_ji)`` and ``sin(omega_i[k] x_ji)`` and folds the
per-axis factors ``a_i`` and ``-a_i omega_i`` (and ``Lambda_k``) into small ``(m,) * n``
constant arrays, so that the ``(N, m)`` tables are never rescaled. For large tables the sines and
cosines come from the angle-addition formula: with ``k = h L + l``,
``cos(k t) = cos(h L t) cos(l t) - sin(h L t) sin(l t)`` (and the same for ``sin``), where the
``L + H`` factors come from complex powers of ``exp(i t)``. That replaces ``2 m`` trigonometric
calls per agent and axis by two, which is what dominates for hundreds of agents.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.core.domain import Domain

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AxisTables:
    """Per-axis cosine tables ``C`` and derivative tables ``D`` at ``N`` points.

    Parameters
    ----------
    cos
        One ``(N, m)`` array per axis, ``a_i[k] cos(omega_i[k] x_ji)``.
    dcos
        One ``(N, m)`` array per axis, the ``x_i``-derivative of ``cos``.
    """

    cos: tuple[FloatArray, ...]
    dcos: tuple[FloatArray, ...]


@dataclass(frozen=True)
class FourierBasis:
    """The cosine basis ``f_k`` of a box with ``m`` modes per axis (eq. 3-5).

    Parameters
    ----------
    domain
        The box.
    modes
        ``m``, the number of wave numbers per axis (``k_i = 0..m-1``); the paper uses 50.

    Raises
    ------
    ValueError
        If ``modes`` is not an integer ``>= 2``.

    Examples
    --------
    >>> from ergocover.core.domain import Domain
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=3)
    >>> basis.shape, basis.size
    ((3, 3), 9)
    >>> basis.wavenumbers()[:4].tolist()
    [[0, 0], [0, 1], [0, 2], [1, 0]]
    >>> basis.evaluate([[0.0, 0.0]]).round(3)[0, 0].tolist()  # f_k(0) = 1 / h_k
    [1.0, 1.414, 1.414]
    >>> basis.lambdas.round(3)[0].tolist()  # Lambda_k of eq. 3 for k = (0, k_2)
    [1.0, 0.354, 0.089]
    """

    domain: Domain
    modes: int
    omega: FloatArray = field(init=False, repr=False)
    axis_norm: FloatArray = field(init=False, repr=False)
    lambdas: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if int(self.modes) != self.modes or self.modes < 2:
            raise ValueError(f"modes per axis must be an integer >= 2, got {self.modes}")
        m = int(self.modes)
        object.__setattr__(self, "modes", m)  # 5.0 behaves exactly like 5
        n = self.domain.ndim
        k = np.arange(m, dtype=float)
        lengths = self.domain.upper
        omega = k[None, :] * np.pi / lengths[:, None]  # (n, m)
        axis_norm = np.sqrt(np.where(k[None, :] == 0, 1.0, 2.0) / lengths[:, None])  # (n, m)
        ksq = np.zeros((m,) * n)
        for i in range(n):
            shape = [1] * n
            shape[i] = m
            ksq = ksq + (k**2).reshape(shape)
        lambdas = (1.0 + ksq) ** (-(n + 1) / 2.0)  # eq. 3
        for name, value in (("omega", omega), ("axis_norm", axis_norm), ("lambdas", lambdas)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def ndim(self) -> int:
        """Spatial dimension ``n``."""
        return self.domain.ndim

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape ``(m,) * n`` of every coefficient array."""
        return (self.modes,) * self.ndim

    @property
    def size(self) -> int:
        """Number of basis functions ``K = m**n``."""
        return int(self.modes**self.ndim)

    def wavenumbers(self) -> NDArray[np.int_]:
        """All wave-number vectors ``k`` in C order of the coefficient arrays.

        Returns
        -------
        numpy.ndarray
            Integer array of shape ``(K, n)``; row ``r`` is the ``k`` of the ``r``-th entry of
            a raveled coefficient array.
        """
        grids = np.meshgrid(*([np.arange(self.modes)] * self.ndim), indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)

    def h(self) -> FloatArray:
        """The normalising factors ``h_k`` of ``f_k`` (eq. 5).

        Returns
        -------
        numpy.ndarray
            Shape ``(m,) * n``; ``h_k^2 = prod_i L_i prod_{i: k_i != 0} 1/2``.
        """
        return 1.0 / _outer([self.axis_norm[i] for i in range(self.ndim)])

    def workspace(self, n_agents: int) -> StepWorkspace:
        """A :class:`StepWorkspace` for ``n_agents`` agents (the step's buffers).

        Parameters
        ----------
        n_agents
            ``N``.

        Returns
        -------
        StepWorkspace
            New buffers.
        """
        return StepWorkspace(self, n_agents)

    # ------------------------------------------------------------------ separable evaluation
    def tables(self, points: ArrayLike) -> AxisTables:
        """Per-axis tables ``C_i`` and ``D_i`` at ``points``.

        Parameters
        ----------
        points
            Positions ``x_j``, shape ``(N, n)``.

        Returns
        -------
        AxisTables
            One ``(N, m)`` cosine table and one derivative table per axis.
        """
        x = np.asarray(points, dtype=float)
        cos_list = []
        dcos_list = []
        for i in range(self.ndim):
            angle = np.multiply.outer(x[:, i], self.omega[i])
            cos_list.append(np.cos(angle) * self.axis_norm[i])
            dcos_list.append(np.sin(angle) * (-self.axis_norm[i] * self.omega[i]))
        return AxisTables(tuple(cos_list), tuple(dcos_list))

    def sum_f(self, tables: AxisTables) -> FloatArray:
        """``sum_j f_k(x_j)`` for all ``k``, the integrand of eq. 4 and of ``W_k`` (eq. 10).

        Parameters
        ----------
        tables
            Tables at the points ``x_j``, from :meth:`tables`.

        Returns
        -------
        numpy.ndarray
            Shape ``(m,) * n``.
        """
        c = tables.cos
        if self.ndim == 2:
            return c[0].T @ c[1]
        m = self.modes
        ab = (c[0][:, :, None] * c[1][:, None, :]).reshape(-1, m * m)  # (N, m*m)
        return (ab.T @ c[2]).reshape(m, m, m)

    def contract_gradient(self, coeffs: ArrayLike, tables: AxisTables) -> FloatArray:
        """``sum_k G_k grad f_k(x_j)`` for every point ``j``.

        With ``G_k = Lambda_k S_k`` this is ``B_j`` of eq. 16.

        Parameters
        ----------
        coeffs
            ``G_k``, shape ``(m,) * n``.
        tables
            Tables at the points ``x_j``, from :meth:`tables`.

        Returns
        -------
        numpy.ndarray
            Shape ``(N, n)``, one vector per point.
        """
        g = np.asarray(coeffs, dtype=float)
        c, d = tables.cos, tables.dcos
        npts = c[0].shape[0]
        out = np.empty((npts, self.ndim))
        if self.ndim == 2:
            out[:, 0] = np.einsum("ja,ja->j", d[0] @ g, c[1])
            out[:, 1] = np.einsum("ja,ja->j", c[0] @ g, d[1])
            return out
        m = self.modes
        g2 = g.reshape(m, m * m)
        for axis in range(3):
            t0 = (d[0] if axis == 0 else c[0]) @ g2  # (N, m*m) over (b, c)
            t0 = t0.reshape(npts, m, m)
            t1 = np.einsum("jbc,jb->jc", t0, d[1] if axis == 1 else c[1])
            out[:, axis] = np.einsum("jc,jc->j", t1, d[2] if axis == 2 else c[2])
        return out

    # ------------------------------------------------------------------ direct evaluation
    def evaluate(self, points: ArrayLike) -> FloatArray:
        """``f_k(x_j)`` for all points and modes (builds the full tensor: not for hot loops).

        Parameters
        ----------
        points
            Positions, shape ``(N, n)`` (or ``(n,)`` for one point).

        Returns
        -------
        numpy.ndarray
            Shape ``(N,) + (m,) * n``.
        """
        t = self.tables(np.atleast_2d(np.asarray(points, dtype=float)))
        return _batched_outer(list(t.cos))

    def gradient(self, points: ArrayLike) -> FloatArray:
        """``grad f_k(x_j)`` for all points and modes (full tensor: not for hot loops).

        Parameters
        ----------
        points
            Positions, shape ``(N, n)`` (or ``(n,)`` for one point).

        Returns
        -------
        numpy.ndarray
            Shape ``(N,) + (m,) * n + (n,)``; the last axis is the derivative's direction.
        """
        t = self.tables(np.atleast_2d(np.asarray(points, dtype=float)))
        parts = []
        for axis in range(self.ndim):
            factors = [t.dcos[i] if i == axis else t.cos[i] for i in range(self.ndim)]
            parts.append(_batched_outer(factors))
        return np.stack(parts, axis=-1)


# Tables with at least this many entries (N * n * m) use the angle-addition split.
_SPLIT_MIN_ENTRIES = 1500


def _split_modes(m: int) -> tuple[int, int] | None:
    """``(H, L)`` with ``H * L == m``, ``L`` the divisor nearest ``sqrt(m)`` (None: m prime)."""
    best = None
    for low in range(2, m):
        if m % low == 0:
            high = m // low
            if best is None or abs(low - high) < abs(best[1] - best[0]):
                best = (high, low)
    return best


class StepWorkspace:
    """Buffers and folded constants for ``sum_j f_k(x_j)`` and ``B_j`` of ``n_agents`` agents.

    Methods fill preallocated arrays; the arrays they return are overwritten by the next call.
    Tables are stored mode-major, ``(n, m, N)``, so that every elementwise operation runs along
    the agents (long inner loops for many agents) and the contractions are plain matrix
    products.

    Parameters
    ----------
    basis
        The basis.
    n_agents
        ``N``.
    method
        ``"direct"`` (one ``cos`` and one ``sin`` per table entry), ``"split"`` (the
        angle-addition split) or ``"auto"`` (split for large tables when ``m`` factors).
        ``"split"`` falls back to ``"direct"`` when ``m`` is prime.

    Raises
    ------
    ValueError
        For an unknown ``method``.
    """

    def __init__(self, basis: FourierBasis, n_agents: int, method: str = "auto") -> None:
        n, m = basis.ndim, basis.modes
        big = n_agents
        self.basis = basis
        self.n_agents = n_agents
        self.ndim = n
        self.modes = m
        split = _split_modes(m)
        if method == "auto":
            method = "split" if split and n_agents * n * m >= _SPLIT_MIN_ENTRIES else "direct"
        if method == "split" and split is None:
            method = "direct"
        if method not in ("direct", "split"):
            raise ValueError(f"unknown table method {method!r}")
        self.method = method
        a = [np.asarray(basis.axis_norm[i]) for i in range(n)]
        fd = [-basis.axis_norm[i] * basis.omega[i] for i in range(n)]  # d/dx factor, as tables()
        lam = basis.lambdas
        self._omega = np.ascontiguousarray(basis.omega)[:, :, None]
        self._omega1 = np.ascontiguousarray(basis.omega[:, 1])[:, None]
        self._ang = np.empty((n, m, big))
        if n == 2:
            # slots [s0, c0, c1, s1]: the cosines are slots 1:3, the sines slots 0 and 3
            self._tt = np.empty((4, m, big))
            self._cos = self._tt[1:3]
            self._sin = self._tt[::3]
            self._sf = np.empty((m, m))
            self._aa = np.multiply.outer(a[0], a[1])
            self._lw = np.stack(
                [lam * np.multiply.outer(fd[0], a[1]), lam * np.multiply.outer(a[0], fd[1])]
            )
            self._gg = np.empty((2, m, m))
            self._ggt = self._gg.transpose(0, 2, 1)
            self._r = np.empty((2, m, big))
            self._b = np.empty((2, big))
        else:
            self._cos = np.empty((3, m, big))
            self._sin = np.empty((3, m, big))
            # first factors [s0, c0, c0]; pair products [c1 c2, s1 c2, c1 s2]
            self._t0 = np.empty((3, m, big))
            self._t1 = np.empty((3, m, big))
            self._t2 = np.empty((3, m, big))
            self._pp = np.empty((3, m, m, big))
            self._sf = np.empty((m, m * m))
            self._aa = _outer(a).reshape(m, m * m)
            lw3 = [
                lam * _outer([fd[0], a[1], a[2]]),
                lam * _outer([a[0], fd[1], a[2]]),
                lam * _outer([a[0], a[1], fd[2]]),
            ]
            self._lw = np.stack([w.reshape(m, m * m) for w in lw3])
            self._gg = np.empty((3, m, m * m))
            self._ggt = self._gg.transpose(0, 2, 1)
            self._h = np.empty((3, m * m, big))
            self._b = np.empty((3, big))
        self._aa_scale = 1.0
        self._aa_scaled = self._aa
        if method == "split":
            assert split is not None
            high, low = split
            self._hl = (high, low)
            self._zlo = np.empty((n, low, big), dtype=complex)
            self._zhi = np.empty((n, high, big), dtype=complex)
            self._zlo[:, 0] = 1.0
            self._zhi[:, 0] = 1.0
            self._clo = np.empty((n, 1, low, big))
            self._slo = np.empty((n, 1, low, big))
            self._chi = np.empty((n, high, 1, big))
            self._shi = np.empty((n, high, 1, big))
            self._tmp4 = np.empty((n, high, low, big))
            self._cos4 = self._cos.reshape(n, high, low, big)
            self._sin4 = self._sin.reshape(n, high, low, big)
            if not (
                np.shares_memory(self._cos4, self._cos) and np.shares_memory(self._sin4, self._sin)
            ):  # pragma: no cover - reshape of a split axis is always a view
                raise AssertionError("table views must share memory")
            self._theta = np.empty((n, big))

    # ------------------------------------------------------------------ tables
    def tables(self, x: FloatArray) -> None:
        """Fill the raw tables ``cos(omega_i[k] x_ji)`` and ``sin(omega_i[k] x_ji)``.

        Parameters
        ----------
        x
            Agent positions, shape ``(N, n)`` with ``N = n_agents``.
        """
        if self.method == "direct":
            ang = self._ang
            np.multiply(self._omega, x.T[:, None, :], out=ang)
            np.cos(ang, out=self._cos)
            np.sin(ang, out=self._sin)
        else:
            self._split_tables(x)
        if self.ndim == 3:
            c, s = self._cos, self._sin
            t0, t1, t2 = self._t0, self._t1, self._t2
            t0[0] = s[0]
            t0[1] = c[0]
            t0[2] = c[0]
            t1[0] = c[1]
            t1[1] = s[1]
            t1[2] = c[1]
            t2[0] = c[2]
            t2[1] = c[2]
            t2[2] = s[2]
            np.multiply(t1[:, :, None, :], t2[:, None, :, :], out=self._pp)

    def _split_tables(self, x: FloatArray) -> None:
        low = self._hl[1]
        theta = np.multiply(self._omega1, x.T, out=self._theta)
        zlo, zhi = self._zlo, self._zhi
        zlo.real[:, 1] = np.cos(theta)
        zlo.imag[:, 1] = np.sin(theta)
        _powers(zlo)  # exp(i l t), l < L
        np.multiply(zlo[:, low - 1], zlo[:, 1], out=zhi[:, 1])  # exp(i L t)
        _powers(zhi)  # exp(i h L t), h < H
        clo, slo, chi, shi, tmp = self._clo, self._slo, self._chi, self._shi, self._tmp4
        clo[:, 0] = zlo.real
        slo[:, 0] = zlo.imag
        chi[:, :, 0] = zhi.real
        shi[:, :, 0] = zhi.imag
        c4, s4 = self._cos4, self._sin4
        np.multiply(chi, clo, out=c4)
        np.multiply(shi, slo, out=tmp)
        np.subtract(c4, tmp, out=c4)
        np.multiply(shi, clo, out=s4)
        np.multiply(chi, slo, out=tmp)
        np.add(s4, tmp, out=s4)

    # ------------------------------------------------------------------ contractions
    def sum_f(self, scale: float = 1.0) -> FloatArray:
        """``scale * sum_j f_k(x_j)`` at the points of the last :meth:`tables`, ``(m,) * n``.

        The scale (the controllers pass ``dt``) is folded into the per-axis factors.

        Parameters
        ----------
        scale
            Factor applied to the sums.

        Returns
        -------
        numpy.ndarray
            Shape ``(m,) * n``; a view of a buffer that the next call overwrites.
        """
        sf = self._sf
        if scale != self._aa_scale:
            self._aa_scaled = self._aa * scale
            self._aa_scale = scale
        if self.ndim == 2:
            np.matmul(self._cos[0], self._cos[1].T, out=sf)
        else:
            m = self.modes
            np.matmul(self._cos[0], self._pp[0].reshape(m * m, self.n_agents).T, out=sf)
        np.multiply(sf, self._aa_scaled, out=sf)
        return sf.reshape(self.basis.shape)

    def gradient(self, s_k: FloatArray) -> FloatArray:
        """``B_j = sum_k Lambda_k S_k grad f_k(x_j)`` (eq. 16) at the last :meth:`tables`.

        Parameters
        ----------
        s_k
            ``S_k`` (eq. 8), shape ``(m,) * n``; ``Lambda_k`` is already folded in.

        Returns
        -------
        numpy.ndarray
            Shape ``(N, n)``; a view of a buffer that the next call overwrites.
        """
        ggt = self._ggt
        if self.ndim == 2:
            np.multiply(self._lw, s_k, out=self._gg)
            np.matmul(ggt, self._tt[0:2], out=self._r)
            np.einsum("saj,saj->sj", self._r, self._tt[2:4], out=self._b)
        else:
            m = self.modes
            np.multiply(self._lw, s_k.reshape(1, m, m * m), out=self._gg)
            np.matmul(ggt, self._t0, out=self._h)
            np.einsum(
                "skj,skj->sj",
                self._h,
                self._pp.reshape(3, m * m, self.n_agents),
                out=self._b,
            )
        return self._b.T


def _powers(z: NDArray[np.complex128]) -> None:
    """Fill ``z[:, k] = z[:, 1]**k`` along axis 1 by doubling (``z[:, 0] = 1`` on entry).

    Each pass multiplies the block already filled by the highest power of it, so ``L`` powers
    take ``log2(L)`` vectorised products over all agents.
    """
    size = z.shape[1]
    filled = 2
    while filled < size:
        step = min(filled, size - filled)
        np.multiply(
            z[:, :step], z[:, filled - 1 : filled] * z[:, 1:2], out=z[:, filled : filled + step]
        )
        filled += step


def _outer(vectors: list[FloatArray]) -> FloatArray:
    out = vectors[0]
    for v in vectors[1:]:
        out = np.multiply.outer(out, v)
    return out


def _batched_outer(tables: list[FloatArray]) -> FloatArray:
    out = tables[0]
    for t in tables[1:]:
        out = out[..., None] * t.reshape((t.shape[0],) + (1,) * (out.ndim - 1) + (t.shape[1],))
    return out


if TYPE_CHECKING:
    from ergocover.core.free_space import FreeSpaceBasis, FreeSpaceWorkspace

#: Either spectral basis: the box's cosines or the free space's eigenfunctions. Both offer
#: ``domain``, ``ndim``, ``shape``, ``size``, ``lambdas``, ``tables``/``sum_f``/
#: ``contract_gradient``, ``evaluate``, ``gradient`` and ``workspace``.
SpectralBasis = Union[FourierBasis, "FreeSpaceBasis"]
#: The step buffers of either basis (``basis.workspace(n_agents)``).
SpectralWorkspace = Union[StepWorkspace, "FreeSpaceWorkspace"]
