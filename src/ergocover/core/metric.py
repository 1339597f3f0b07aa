"""The spectral ergodic metric of Mathew & Mezić (2011), eq. 2-4 and 8.

Definition used throughout ergocover
------------------------------------
The time-averaged statistics are normalised by the total *agent-time*
``A(t) = int_0^t N(tau) dtau``:

.. math:: c_k(t) = \\frac{1}{A(t)} \\sum_j \\int_0^t
   f_k(\\gamma_j(\\tau))\\, [j \\text{ active}]\\, d\\tau,

which is eq. 4 (``A = N t``) when the number of agents is constant and stays a probability
average when agents fail or join. Integrals are left Riemann sums at the step ``dt``, in the
authors' order: the sum is updated with the positions at ``t_i`` and the metric is then reported
at ``t_{i+1} = t_i + dt``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ergocover.core.basis import SpectralBasis

FloatArray = NDArray[np.float64]


class ErgodicMetric:
    """Running sums of the ergodic metric (eq. 2, 4, 8).

    Parameters
    ----------
    basis
        The Fourier basis.
    mu
        Target coefficients ``mu_k`` (eq. 5), shape ``basis.shape``.

    Raises
    ------
    ValueError
        If ``mu`` does not have the shape ``basis.shape``.

    Examples
    --------
    Two agents at ``(0.25, 0.5)`` and ``(0.75, 0.5)`` for one step of ``dt = 0.1``, against
    the uniform target (``mu_k = 1`` for ``k = 0``, else 0):

    >>> import numpy as np
    >>> from ergocover.core.basis import FourierBasis
    >>> from ergocover.core.domain import Domain
    >>> basis = FourierBasis(Domain((1.0, 1.0)), modes=3)
    >>> mu = np.zeros(basis.shape)
    >>> mu[0, 0] = 1.0
    >>> metric = ErgodicMetric(basis, mu)
    >>> x = np.array([[0.25, 0.5], [0.75, 0.5]])
    >>> metric.accumulate(basis.sum_f(basis.tables(x)), n_agents=2, dt=0.1)
    >>> metric.time, metric.agent_time
    (0.1, 0.2)
    >>> round(float(metric.coefficients()[0, 2]), 4)  # both agents sit where cos(2 pi y) = -1
    -1.4142
    >>> round(metric.phi(), 4)  # Lambda_(0,2) * 2
    0.1789
    """

    def __init__(self, basis: SpectralBasis, mu: ArrayLike) -> None:
        mu_arr = np.array(mu, dtype=float)
        if mu_arr.shape != basis.shape:
            raise ValueError(f"mu has shape {mu_arr.shape}, expected {basis.shape}")
        self.basis = basis
        self.mu = mu_arr
        self.mu.setflags(write=False)
        self.trajectory_sum = np.zeros(basis.shape)
        self.agent_time = 0.0
        self.time = 0.0
        self._phi_buf: FloatArray | None = None
        self._lam_flat = basis.lambdas.reshape(-1)

    def set_target(self, mu: ArrayLike) -> None:
        """Replace ``mu_k`` (e.g. re-masked around moving obstacles); the sums are kept.

        Parameters
        ----------
        mu
            New target coefficients, shape ``basis.shape``.

        Raises
        ------
        ValueError
            If ``mu`` does not have the shape ``basis.shape``.
        """
        mu_arr = np.array(mu, dtype=float)
        if mu_arr.shape != self.basis.shape:
            raise ValueError(f"mu has shape {mu_arr.shape}, expected {self.basis.shape}")
        mu_arr.setflags(write=False)
        self.mu = mu_arr

    def reset(self) -> None:
        """Forget the trajectory: ``S_k = 0``, ``t = 0``."""
        self.trajectory_sum[...] = 0.0
        self.agent_time = 0.0
        self.time = 0.0

    def accumulate(self, sum_f: FloatArray, n_agents: int, dt: float) -> None:
        """Add ``dt * sum_j f_k(x_j)`` for the ``n_agents`` active agents (one Euler step).

        Parameters
        ----------
        sum_f
            ``sum_j f_k(x_j)`` over the active agents, shape ``basis.shape``.
        n_agents
            Number of active agents; adds ``n_agents * dt`` to the agent-time ``A``.
        dt
            Step length.
        """
        self.trajectory_sum += sum_f * dt
        self.tick(n_agents, dt)

    def tick(self, n_agents: int, dt: float) -> None:
        """Advance the metric's clock by one step: ``t += dt`` and ``A += n_agents dt``.

        The one place where the clock moves; every step kernel that adds to
        :attr:`trajectory_sum` by itself (in place, or in compiled code) calls it.

        Parameters
        ----------
        n_agents
            Number of active agents during the step.
        dt
            Step length.
        """
        self.agent_time, self.time = advance_clock(self.agent_time, self.time, n_agents * dt, dt)

    def S(self) -> FloatArray:
        """``S_k = A(t) (c_k - mu_k)`` (eq. 8 with ``A = N t``).

        Returns
        -------
        numpy.ndarray
            A new array of shape ``basis.shape``.
        """
        return self.trajectory_sum - self.agent_time * self.mu

    def weighted_S(self) -> FloatArray:
        """``Lambda_k S_k``, the coefficients contracted with ``grad f_k`` in ``B_j`` (eq. 16).

        Returns
        -------
        numpy.ndarray
            A new array of shape ``basis.shape``.
        """
        return self.basis.lambdas * self.S()

    def coefficients(self) -> FloatArray:
        """``c_k(t)`` (eq. 4), normalised by the agent-time ``A(t)``.

        Returns
        -------
        numpy.ndarray
            Shape ``basis.shape``; all NaN while ``A(t) = 0``.
        """
        if self.agent_time <= 0.0:
            return np.full(self.basis.shape, np.nan)
        return self.trajectory_sum / self.agent_time

    def phi(self) -> float:
        """``phi(t) = sum_k Lambda_k (c_k - mu_k)^2`` (eq. 2).

        Returns
        -------
        float
            The metric; NaN while ``A(t) = 0``.
        """
        if self.agent_time <= 0.0:
            return float("nan")
        buf = self._phi_buf
        if buf is None or buf.shape != self.trajectory_sum.shape:
            buf = self._phi_buf = np.empty_like(self.trajectory_sum)
        return float(phi_value(self.trajectory_sum, self.agent_time, self.mu, self._lam_flat, buf))

    def state(self) -> dict[str, object]:
        """A copy of the internal state (for checkpoints).

        Returns
        -------
        dict
            ``trajectory_sum``, ``agent_time``, ``time`` and ``mu``.
        """
        return {
            "trajectory_sum": self.trajectory_sum.copy(),
            "agent_time": self.agent_time,
            "time": self.time,
            "mu": np.array(self.mu),
        }

    def load_state(self, state: dict[str, object]) -> None:
        """Restore a state produced by :meth:`state`.

        Parameters
        ----------
        state
            The mapping from :meth:`state`; without ``mu`` the current target is kept.
        """
        self.trajectory_sum[...] = np.asarray(state["trajectory_sum"], dtype=float)
        self.agent_time = float(state["agent_time"])  # type: ignore[arg-type]
        self.time = float(state["time"])  # type: ignore[arg-type]
        if "mu" in state:
            self.set_target(np.asarray(state["mu"]))


def advance_clock(
    agent_time: float, time: float, agent_step: float, dt: float
) -> tuple[float, float]:
    """The metric's clock after one step: ``(A + N dt, t + dt)``.

    A primitive of both backends: :meth:`ErgodicMetric.tick` calls it, and the compiled block
    loops (:mod:`ergocover.control._kernels`) compile this same function, so the clock moves
    in one place.

    Parameters
    ----------
    agent_time, time
        The agent-time ``A`` and the time ``t`` before the step.
    agent_step
        ``N dt``: the agent-time one step of the active team adds.
    dt
        The step.

    Returns
    -------
    tuple
        ``(A, t)`` after the step.
    """
    return agent_time + agent_step, time + dt


def phi_value(
    trajectory_sum: FloatArray,
    agent_time: float,
    mu: FloatArray,
    lambdas_flat: FloatArray,
    buf: FloatArray,
) -> float:
    """``sum_k Lambda_k (S_k / A - mu_k)^2`` (eq. 2) for ``agent_time`` ``A > 0``.

    A primitive of both backends: the compiled one (:mod:`ergocover.control._kernels`) compiles
    this same function.

    Parameters
    ----------
    trajectory_sum
        ``sum_j int f_k(x_j) dt``, any shape.
    agent_time
        ``A > 0``.
    mu
        ``mu_k``, the shape of ``trajectory_sum``.
    lambdas_flat
        ``Lambda_k`` (eq. 3), raveled.
    buf
        Scratch array the shape of ``trajectory_sum``; overwritten.

    Returns
    -------
    float
        ``phi``.
    """
    np.divide(trajectory_sum, agent_time, buf)
    np.subtract(buf, mu, buf)
    np.multiply(buf, buf, buf)
    return np.dot(lambdas_flat, buf.reshape(-1))


def phi_from_trajectory(
    basis: SpectralBasis,
    mu: ArrayLike,
    positions: ArrayLike,
    dt: float,
    active: ArrayLike | None = None,
) -> FloatArray:
    """Recompute ``phi(t_1..t_S)`` directly from recorded positions (slow reference).

    Parameters
    ----------
    basis
        The Fourier basis.
    mu
        Target coefficients ``mu_k``, shape ``basis.shape``.
    positions
        Shape ``(S+1, N, n)``; the last sample does not contribute to any integral.
    dt
        Step between samples.
    active
        Optional ``(S+1, N)`` boolean mask of active agents (default: all active); inactive
        agents add neither to the sums nor to the agent-time.

    Returns
    -------
    numpy.ndarray
        ``phi`` after each step, shape ``(S,)``.
    """
    x = np.asarray(positions, dtype=float)
    mu_arr = np.asarray(mu, dtype=float)
    steps = x.shape[0] - 1
    mask = np.ones(x.shape[:2], dtype=bool) if active is None else np.asarray(active, dtype=bool)
    x = np.where(mask[..., None], x, 0.0)  # inactive samples may be NaN
    f = basis.evaluate(x[:-1].reshape(-1, basis.ndim)).reshape((steps, x.shape[1], -1))
    per_step = np.einsum("snk,sn->sk", f, mask[:-1].astype(float)) * dt
    sums = np.cumsum(per_step, axis=0)
    agent_time = np.cumsum(mask[:-1].sum(axis=1) * dt)
    c = sums / agent_time[:, None]
    s = c - mu_arr.ravel()[None, :]
    return np.asarray((s * s) @ basis.lambdas.ravel())
