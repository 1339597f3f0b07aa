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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.domain import Domain

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AxisTables:
    """Per-axis cosine tables ``C`` and derivative tables ``D`` at ``N`` points.

    Attributes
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
        """All wave-number vectors ``k``, shape ``(K, n)``, in C order of the coefficient arrays."""
        grids = np.meshgrid(*([np.arange(self.modes)] * self.ndim), indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)

    def h(self) -> FloatArray:
        """The normalising factors ``h_k`` (eq. 5), shape ``(m,) * n``."""
        return 1.0 / _outer([self.axis_norm[i] for i in range(self.ndim)])

    # ------------------------------------------------------------------ separable evaluation
    def tables(self, points: ArrayLike) -> AxisTables:
        """Per-axis tables at ``points`` (shape ``(N, n)``)."""
        x = np.asarray(points, dtype=float)
        cos_list = []
        dcos_list = []
        for i in range(self.ndim):
            angle = np.multiply.outer(x[:, i], self.omega[i])
            cos_list.append(np.cos(angle) * self.axis_norm[i])
            dcos_list.append(np.sin(angle) * (-self.axis_norm[i] * self.omega[i]))
        return AxisTables(tuple(cos_list), tuple(dcos_list))

    def sum_f(self, tables: AxisTables) -> FloatArray:
        """``sum_j f_k(x_j)`` for all ``k``, shape ``(m,) * n``, from the tables."""
        c = tables.cos
        if self.ndim == 2:
            return c[0].T @ c[1]
        m = self.modes
        ab = (c[0][:, :, None] * c[1][:, None, :]).reshape(-1, m * m)  # (N, m*m)
        return (ab.T @ c[2]).reshape(m, m, m)

    def contract_gradient(self, coeffs: ArrayLike, tables: AxisTables) -> FloatArray:
        """``sum_k G_k grad f_k(x_j)`` for every point ``j``, shape ``(N, n)``.

        With ``G_k = Lambda_k S_k`` this is ``B_j`` of eq. 16.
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
        """``f_k(x_j)`` for all points and modes, shape ``(N,) + (m,) * n`` (not for hot loops)."""
        t = self.tables(np.atleast_2d(np.asarray(points, dtype=float)))
        return _batched_outer(list(t.cos))

    def gradient(self, points: ArrayLike) -> FloatArray:
        """``grad f_k(x_j)``, shape ``(N,) + (m,) * n + (n,)`` (not for hot loops)."""
        t = self.tables(np.atleast_2d(np.asarray(points, dtype=float)))
        parts = []
        for axis in range(self.ndim):
            factors = [t.dcos[i] if i == axis else t.cos[i] for i in range(self.ndim)]
            parts.append(_batched_outer(factors))
        return np.stack(parts, axis=-1)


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
