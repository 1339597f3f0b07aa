"""The structured state the compiled kernels take, one named tuple per concept.

A block of compiled steps reads and writes some fifty arrays and numbers: the separable tables
of the harmonic sums, the metric's sums and clock, the record window, the obstacles' centres
over the block. Passing them as positional arguments gave the block kernels 67 and 70
parameters, written out three times each (the signature, the call, the caller). Here each group
is one :class:`~typing.NamedTuple`, which numba passes to compiled code as a tuple of its
fields (no copy) and whose fields compiled code reads by name; the builders below fill them
from the objects the Python side holds, once per step or block.

Numba types a named tuple by its fields' types, so a builder must give every field the same
type on every call (a float is always a float, an array always the same rank and layout), or
numba compiles another specialisation. The builders do.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ergocover.control.blocks import BlockRecord

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Spectral(NamedTuple):
    """The separable tables and buffers of the harmonic sums (eq. 5 and 16) of one team.

    ``omega1`` ``(n,)`` is ``omega_1`` per axis (the angle-addition step of the tables),
    ``cos_t`` and ``sin_t`` ``(n, N, m)`` the per-axis tables, ``a`` and ``fd`` ``(n, m)`` the
    per-axis normalisations ``a_i`` and derivative factors ``-a_i omega_i``, ``lam`` the
    ``Lambda_k`` (eq. 3) as ``(m, m^(n-1))``, ``tmp`` and ``g`` buffers of that shape, ``b``
    ``(N, n)`` receives every ``B_j`` (eq. 16) and ``work`` ``(4, N, m)`` holds the rows of the
    matrix products.
    """

    omega1: FloatArray
    cos_t: FloatArray
    sin_t: FloatArray
    a: FloatArray
    fd: FloatArray
    lam: FloatArray
    tmp: FloatArray
    g: FloatArray
    b: FloatArray
    work: FloatArray


def spectral_buffers(basis: Any, n_agents: int) -> Spectral:
    """The :class:`Spectral` tables and buffers of ``basis`` for ``n_agents`` agents.

    Parameters
    ----------
    basis
        The :class:`~ergocover.core.basis.FourierBasis`.
    n_agents
        The team's size.

    Returns
    -------
    Spectral
        New buffers (the tables are filled by each step).
    """
    n, m = basis.ndim, basis.modes
    lam = np.ascontiguousarray(basis.lambdas, dtype=np.float64).reshape(m, -1)
    return Spectral(
        omega1=np.ascontiguousarray(basis.omega[:, 1], dtype=np.float64),
        cos_t=np.empty((n, n_agents, m)),
        sin_t=np.empty((n, n_agents, m)),
        a=np.ascontiguousarray(basis.axis_norm, dtype=np.float64),
        fd=np.ascontiguousarray(-basis.axis_norm * basis.omega, dtype=np.float64),
        lam=lam,
        tmp=np.empty(lam.shape),
        g=np.empty(lam.shape),
        b=np.empty((n_agents, n)),
        work=np.empty((4, n_agents, m)),
    )


class MetricState(NamedTuple):
    """The ergodic metric as a block advances it (eq. 2, 5).

    ``mu`` and ``traj`` are the target coefficients and the trajectory sums as ``(m, m^(n-1))``
    views (``traj`` is the metric's own buffer, updated in place), ``mu_full`` and
    ``traj_full`` the same arrays in the basis's shape (for phi), ``lam_flat`` ``Lambda_k``
    flattened and ``phi_buf`` phi's buffer, ``clock`` ``(2,)`` the agent-time and the time
    (updated at the end of the block) and ``n_dt`` the agent-time of one step, ``N dt``.
    """

    mu: FloatArray
    traj: FloatArray
    mu_full: FloatArray
    traj_full: FloatArray
    lam_flat: FloatArray
    phi_buf: FloatArray
    clock: FloatArray
    n_dt: float


def metric_state(metric: Any, phi: Any, n_dt: float) -> MetricState:
    """The :class:`MetricState` of a controller's metric and compiled phi.

    Parameters
    ----------
    metric
        The :class:`~ergocover.core.metric.ErgodicMetric` (its sums are shared, not copied).
    phi
        The controller's :class:`~ergocover.control._kernels.first_order.CompiledPhi`.
    n_dt
        ``N dt``.

    Returns
    -------
    MetricState
        Write ``clock`` back to the metric after the block (:func:`store_clock`).
    """
    m = phi.buf.shape[0]
    if not metric.trajectory_sum.flags.c_contiguous:  # pragma: no cover - the metric's own
        raise ValueError("trajectory_sum must be C-contiguous (it is updated in place)")
    return MetricState(
        mu=np.ascontiguousarray(metric.mu, dtype=np.float64).reshape(m, -1),
        traj=metric.trajectory_sum.reshape(m, -1),  # a view: the sums advance in place
        mu_full=metric.mu,
        traj_full=metric.trajectory_sum,
        lam_flat=phi.lambdas_flat,
        phi_buf=phi.buf,
        clock=np.array([metric.agent_time, metric.time], dtype=np.float64),
        n_dt=float(n_dt),
    )


def store_clock(metric: Any, state: MetricState) -> None:
    """Write the block's clock back to the metric.

    Parameters
    ----------
    metric
        The :class:`~ergocover.core.metric.ErgodicMetric` the state was made from.
    state
        The state after the block.
    """
    metric.agent_time = float(state.clock[0])
    metric.time = float(state.clock[1])


class Records(NamedTuple):
    """Where a block's steps go (:class:`~ergocover.control.blocks.BlockRecord`, typed).

    ``every``, ``n_steps`` and ``cap`` as in the record; ``done`` steps before the block,
    ``k`` the next record's index, ``base`` the window's first index and ``j0`` the first
    free row of the block buffers; then the record window ``r_*``, the block buffers ``b*``
    and ``brec`` (see :class:`~ergocover.control.blocks.BlockRecord`).
    """

    every: int
    n_steps: int
    cap: int
    done: int
    k: int
    base: int
    j0: int
    u_sum: FloatArray
    r_t: FloatArray
    r_pos: FloatArray
    r_vel: FloatArray
    r_ctl: FloatArray
    r_phi: FloatArray
    r_cen: FloatArray
    bx: FloatArray
    bu: FloatArray
    bv: FloatArray
    bc: FloatArray
    brec: IntArray


def records(rec: BlockRecord) -> Records:
    """The :class:`Records` of the engine's :class:`~ergocover.control.blocks.BlockRecord`.

    Parameters
    ----------
    rec
        The engine's record buffers and counters (shared, not copied).

    Returns
    -------
    Records
        The same arrays, and the counters as integers.
    """
    return Records(
        every=int(rec.every),
        n_steps=int(rec.n_steps),
        cap=int(rec.cap),
        done=int(rec.done),
        k=int(rec.k),
        base=int(rec.base),
        j0=int(rec.j0),
        u_sum=rec.u_sum,
        r_t=rec.r_t,
        r_pos=rec.r_pos,
        r_vel=rec.r_vel,
        r_ctl=rec.r_ctl,
        r_phi=rec.r_phi,
        r_cen=rec.r_cen,
        bx=rec.bx,
        bu=rec.bu,
        bv=rec.bv,
        bc=rec.bc,
        brec=rec.brec,
    )


class Motion(NamedTuple):
    """The obstacles' motion over a block.

    ``moving`` says whether they move; then ``now`` ``(steps, M, n)`` are their centres at
    each step, ``next`` one period later (what the records keep), ``vel`` their velocities
    and ``speeds`` ``(steps, M)`` their speeds. Among static obstacles the arrays are one
    row of zeros, never read.
    """

    moving: bool
    now: FloatArray
    next: FloatArray
    vel: FloatArray
    speeds: FloatArray


def motion(rec: BlockRecord, n_obstacles: int, ndim: int, moving: bool = True) -> Motion:
    """The :class:`Motion` of a block.

    Parameters
    ----------
    rec
        The engine's record: among moving obstacles it holds their centres over the block
        (``c_now``, ``c_next``; the second order's ``c_vel`` and ``c_speeds`` too).
    n_obstacles, ndim
        ``M`` and ``n``.
    moving
        ``False``: static, whatever the record holds.

    Returns
    -------
    Motion
        The record's arrays, or rows of zeros among static obstacles (the same types).
    """
    zeros = np.zeros((1, n_obstacles, ndim))
    if not (moving and rec.c_now is not None):
        return Motion(False, zeros, zeros, zeros, np.zeros((1, n_obstacles)))
    assert rec.c_next is not None
    vel = rec.c_vel if rec.c_vel is not None else zeros
    speeds = rec.c_speeds if rec.c_speeds is not None else np.zeros((1, n_obstacles))
    return Motion(True, rec.c_now, rec.c_next, vel, speeds)


class Law(NamedTuple):
    """A first-order team's step constants: the bound (eq. 24), the blend (eq. 18, 29), the
    walls and the static safety filter.

    ``u_max`` and ``dt`` the speed bound and the period, ``upper`` ``(n,)`` the domain's upper
    corner; ``use_avoid`` whether the law avoids obstacles, ``inter`` whether agents avoid
    each other, ``code`` the bump's code and ``safety`` 2 (walls and filter) or 1 (walls
    only); per obstacle ``keepout`` ``(M,)``, the squared candidate radii of the blend
    ``outer_sq`` and of the filter ``reach_sq``; ``table`` ``(5, M + 1)`` the bump constants
    (the obstacles, then one column for all agents) and ``agent_outer_sq`` the squared
    candidate radius of an agent as an obstacle.
    """

    u_max: float
    dt: float
    upper: FloatArray
    use_avoid: bool
    inter: bool
    code: int
    safety: int
    keepout: FloatArray
    outer_sq: FloatArray
    reach_sq: FloatArray
    table: FloatArray
    agent_outer_sq: float


class Guard(NamedTuple):
    """The guard of a first-order block: ``on`` whether it runs, the obstacles' ``radii``
    ``(M,)``, ``steer`` ``(N, n)`` the directions of the agents steered out of a margin and
    ``exits`` ``(1,)`` the agent-steps steered out (added to)."""

    on: bool
    radii: FloatArray
    steer: FloatArray
    exits: IntArray


class PairFilter(NamedTuple):
    """The first-order pair filter of a block: ``keep`` the keep-out (``<= 0``: none),
    ``inflate`` its inflation, ``rounds`` the reciprocal rounds before holding, ``scale``
    ``(N,)`` the factors of a step and ``stats`` ``(3,)`` its counts (acted, held,
    conflicts; added to)."""

    keep: float
    inflate: float
    rounds: int
    scale: FloatArray
    stats: IntArray


class Dynamics(NamedTuple):
    """A second-order team's constants: the period ``dt``, the force bound ``f_max``, the
    damping ``c`` of eq. 21, the tracking gain and speed cap of the velocity-field tracking
    (Conner et al.), its ``epsilon`` and the domain's upper corner ``upper`` ``(n,)``."""

    dt: float
    f_max: float
    damping: float
    gain: float
    v_cap: float
    epsilon: float
    upper: FloatArray


class Circles(NamedTuple):
    """The circles a second-order step avoids: ``centers`` ``(M, n)``, ``keepout`` and
    ``influence`` ``(M,)`` radii, ``s_star`` ``(M,)`` the tracking fields' radii, ``vel``
    ``(M, n)`` and ``speeds`` ``(M,)`` their velocities and speeds (zeros when static),
    ``moving`` whether they move and ``use_avoid`` whether the law avoids them."""

    centers: FloatArray
    keepout: FloatArray
    influence: FloatArray
    s_star: FloatArray
    vel: FloatArray
    speeds: FloatArray
    moving: bool
    use_avoid: bool


def dynamics(params: tuple[Any, ...], upper: FloatArray) -> Dynamics:
    """The :class:`Dynamics` of the controller's ``(dt, f_max, damping, gain, v_cap,
    epsilon)``.

    Parameters
    ----------
    params
        The controller's constants, in that order.
    upper
        The domain's upper corner.

    Returns
    -------
    Dynamics
        The constants as floats.
    """
    dt, f_max, damping, gain, v_cap, epsilon = (float(p) for p in params)
    upper = np.ascontiguousarray(upper, dtype=np.float64)
    return Dynamics(dt, f_max, damping, gain, v_cap, epsilon, upper)


def circles(geometry: tuple[Any, ...]) -> Circles:
    """The :class:`Circles` of the controller's ``(centers, keepout, influence, s_star,
    velocities, speeds, moving, use_avoid)``.

    Parameters
    ----------
    geometry
        The controller's circles, in that order.

    Returns
    -------
    Circles
        The same arrays (C-contiguous floats) and flags.
    """
    centers, keepout, influence, s_star, vel, speeds, moving, use_avoid = geometry

    def f(a: Any) -> FloatArray:
        return np.ascontiguousarray(a, dtype=np.float64)

    return Circles(
        f(centers),
        f(keepout),
        f(influence),
        f(s_star),
        f(vel),
        f(speeds),
        bool(moving),
        bool(use_avoid),
    )
