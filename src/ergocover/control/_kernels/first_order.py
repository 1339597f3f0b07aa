"""The compiled backend of the first-order step (numba).

It compiles the *same* primitive functions the numpy step calls, not copies of them: the
bumps (:func:`~ergocover.geometry.bumps.bump_alpha`), the unit field and the head-on tangent
(:mod:`ergocover.geometry.fields`), the ergodic direction, the normalisation with its fallback
(:mod:`ergocover.control.avoidance`), the bound of eq. 24, the walls and the safety filter
(:mod:`ergocover.control.safety.static`), and the pair filter's contact fractions. Numpy runs
them on whole batches; here they run on the whole team (directions, bound, walls), on one
agent at a time (the filter near a ball) or on chunks of (agent, obstacle) and (agent, agent)
pairs (the blend), which removes the per-call overhead of numpy on small arrays.

The code of its own:

* the loops (:func:`_avoid`, :func:`_blend`: the pairs within an influence radius, other
  agents found by a counting-sort cell grid in linear time, :func:`_grid`, :func:`_pair_scan`);
* the raw cosine tables (:func:`tables`, by the angle-addition recurrence) and the harmonic
  sums (eq. 5, 16) as BLAS products (:func:`spectral2`), or in one pass for one agent;
* the compiled engine loop (``_block``) with the guard's margin exits (:func:`margin_exits`,
  ``check_state``'s decisions bit for bit), the first-order pair filter's rounds (the numpy
  filter's, bit for bit) and the engine's closest pair (:func:`closest_pair`);
* compiled implementations of the few array helpers of :mod:`ergocover.core._linalg` that
  numba lacks or compiles slowly.

The two backends agree per step to rounding (about 1e-13 on the figure-3 scenario). The same
source serves 2-D and 3-D (numba compiles it once per dimension).

This is the only module that imports numba. :mod:`ergocover.control.first_order` imports it
only when the kernel is requested, so ``import ergocover`` works without numba (asking for the
kernel then raises a :class:`~ergocover.core.errors.ConfigurationError`). Compiled code is
cached on disk.

The kernel changes no controller state: :meth:`NumbaStep.step` updates the caller's trajectory
sums in place (the buffer the caller passes) and returns the controls and the event counts.
"""

# mypy: disable-error-code="misc,no-untyped-def,no-untyped-call"

from __future__ import annotations

import hashlib
import inspect
import math
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba.core import types
from numba.extending import overload, register_jitable
from numpy.typing import NDArray

from ergocover.control import avoidance
from ergocover.control._kernels import checks, state

# the cell grid and the nothing-to-do tests live in checks; named here too, as before (the
# controllers, the engine and the second-order kernels reach them through this module)
from ergocover.control._kernels.checks import _DENSE as _DENSE
from ergocover.control._kernels.checks import _any_nonzero as _any_nonzero
from ergocover.control._kernels.checks import _apart as _apart
from ergocover.control._kernels.checks import _close_pairs as _close_pairs
from ergocover.control._kernels.checks import _grid as _grid
from ergocover.control._kernels.checks import _half_stencil as _half_stencil
from ergocover.control._kernels.checks import _pair_scan as _pair_scan
from ergocover.control._kernels.checks import block_agent_distances as block_agent_distances
from ergocover.control._kernels.checks import block_clearance as block_clearance
from ergocover.control._kernels.checks import closest_pair as closest_pair
from ergocover.control._kernels.checks import margin_exits as margin_exits
from ergocover.control._kernels.checks import moving_is_clear as moving_is_clear
from ergocover.control._kernels.checks import pairs_are_apart as pairs_are_apart
from ergocover.control._kernels.checks import state_is_clear as state_is_clear
from ergocover.control.avoidance import AvoidanceOptions
from ergocover.control.blocks import BlockRecord, write_record
from ergocover.control.safety import static, team
from ergocover.core import _linalg, _tolerances
from ergocover.core.basis import FourierBasis
from ergocover.core.metric import advance_clock, phi_value
from ergocover.geometry import bumps, fields

FloatArray = NDArray[np.float64]

njit = numba.njit
_FAST = {"contract", "reassoc", "nsz"}


# ---------------------------------------------------------------- the helpers numba lacks
# Compiled implementations of the helpers of ergocover.core._linalg. On a single point (a
# vector (n,)) a per-point quantity is a scalar: the helpers then work on scalars.


def _is_scalar(t) -> bool:
    return isinstance(t, (types.Number, types.Boolean))


@overload(_linalg.dot_last, strict=False)
def _dot_last(a, b):
    if a.ndim == 1:

        def dot_vec(a, b):
            acc = a[0] * b[0]
            for i in range(1, a.shape[0]):
                acc += a[i] * b[i]
            return acc

        return dot_vec
    return _linalg.dot_last  # the numpy code compiles as it is for arrays of points


@overload(_linalg.expand_last)
def _expand_last(s):
    if _is_scalar(s):
        return lambda s: s
    return lambda s: np.expand_dims(s, -1)


def _reduce_last(scalar_impl, row_impl):
    """An overload for a reduction over the last axis of 1-D (scalar result) or 2-D arrays."""

    def typer(a):
        if a.ndim == 1:
            return scalar_impl
        if a.ndim == 2:
            return row_impl
        return None

    return typer


def _any_rows(a):
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for j in range(a.shape[0]):
        out[j] = a[j].any()
    return out


def _all_rows(a):
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for j in range(a.shape[0]):
        out[j] = a[j].all()
    return out


def _min_rows(a):
    out = np.empty(a.shape[0])
    for j in range(a.shape[0]):
        out[j] = a[j].min()
    return out


overload(_linalg.any_last)(_reduce_last(lambda a: a.any(), _any_rows))
overload(_linalg.all_last)(_reduce_last(lambda a: a.all(), _all_rows))
overload(_linalg.min_last)(_reduce_last(lambda a: a.min(), _min_rows))


@overload(_linalg.any_true)
def _any_true(mask):
    if _is_scalar(mask):
        return lambda mask: mask
    return lambda mask: mask.any()


@overload(_linalg.all_true)
def _all_true(mask):
    if _is_scalar(mask):
        return lambda mask: mask
    return lambda mask: mask.all()


@overload(_linalg.count_true)
def _count_true(mask):
    if _is_scalar(mask):
        return lambda mask: 1 if mask else 0
    return lambda mask: np.count_nonzero(mask)


@overload(_linalg.select)
def _select(cond, a, b):
    # np.where compiles slowly; on a scalar condition it is a branch, on arrays a loop
    if _is_scalar(cond):
        if _is_scalar(a) == _is_scalar(b):
            return lambda cond, a, b: a if cond else b
        if _is_scalar(a):
            return lambda cond, a, b: np.full_like(b, a) if cond else b.copy()
        return lambda cond, a, b: a.copy() if cond else np.full_like(a, b)

    wide = max(getattr(a, "ndim", 0), getattr(b, "ndim", 0))
    if cond.ndim == 1 and wide == 2:
        # a per-point condition (P,) on component-first arrays (n, P), as np.where broadcasts
        if not _is_scalar(a) and not _is_scalar(b):

            def select_both(cond, a, b):
                out = np.empty(a.shape)
                for i in range(a.shape[0]):
                    for k in range(cond.shape[0]):
                        out[i, k] = a[i, k] if cond[k] else b[i, k]
                return out

            return select_both
        if _is_scalar(a):

            def select_b(cond, a, b):
                out = np.empty(b.shape)
                for i in range(b.shape[0]):
                    for k in range(cond.shape[0]):
                        out[i, k] = a if cond[k] else b[i, k]
                return out

            return select_b

        def select_a(cond, a, b):
            out = np.empty(a.shape)
            for i in range(a.shape[0]):
                for k in range(cond.shape[0]):
                    out[i, k] = a[i, k] if cond[k] else b
            return out

        return select_a

    if cond.ndim == 1:

        def select_flat(cond, a, b):
            out = np.empty(cond.shape[0])
            for k in range(cond.shape[0]):
                out[k] = _entry(a, k) if cond[k] else _entry(b, k)
            return out

        return select_flat

    if cond.ndim == 2:
        # rows of points (N, n), broadcast as np.where does: (N, 1) conditions, (n,) rows
        def select_rows(cond, a, b):
            rows = max(cond.shape[0], _rows(a), _rows(b))
            cols = max(cond.shape[1], _cols(a), _cols(b))
            out = np.empty((rows, cols))
            for r in range(rows):
                for c in range(cols):
                    out[r, c] = _at(a, r, c) if _at(cond, r, c) else _at(b, r, c)
            return out

        return select_rows

    def select_arrays(cond, a, b):
        out = np.empty(cond.shape)
        for idx in np.ndindex(cond.shape):
            out[idx] = _entry(a, idx) if cond[idx] else _entry(b, idx)
        return out

    return select_arrays


def _rows(a):  # pragma: no cover - only compiled
    """Rows of ``a`` as a 2-D operand of :func:`select` sees them (1 for scalars and rows)."""
    raise NotImplementedError


def _cols(a):  # pragma: no cover - only compiled
    """Columns of ``a`` as a 2-D operand of :func:`select` sees them (1 for scalars)."""
    raise NotImplementedError


def _at(a, r, c):  # pragma: no cover - only compiled
    """``a[r, c]`` of ``a`` broadcast to 2-D (scalars, rows ``(n,)`` and ``(N, 1)`` columns)."""
    raise NotImplementedError


@overload(_rows)
def _rows_impl(a):
    if _is_scalar(a) or a.ndim == 1:
        return lambda a: 1
    return lambda a: a.shape[0]


@overload(_cols)
def _cols_impl(a):
    if _is_scalar(a):
        return lambda a: 1
    return lambda a: a.shape[-1]


@overload(_at)
def _at_impl(a, r, c):
    if _is_scalar(a):
        return lambda a, r, c: a
    if a.ndim == 1:
        return lambda a, r, c: a[c if a.shape[0] > 1 else 0]
    return lambda a, r, c: a[r if a.shape[0] > 1 else 0, c if a.shape[1] > 1 else 0]


def _entry(a, idx):  # pragma: no cover - only compiled
    """``a[idx]`` for an array of the shape of the condition, ``a`` for a scalar."""
    raise NotImplementedError


@overload(_entry)
def _entry_impl(a, idx):
    if _is_scalar(a):
        return lambda a, idx: a
    return lambda a, idx: a[idx]


@overload(_linalg.pick)
def _pick(a, index):
    if isinstance(index, types.Integer):
        return lambda a, index: a[index]

    def pick_rows(a, index):
        out = np.empty((index.shape[0], a.shape[-1]))
        for j in range(index.shape[0]):
            out[j] = a[j, index[j]]
        return out

    return pick_rows


# ---------------------------------------------------------------- the primitives, compiled
# The same function objects as the numpy step calls (register_jitable leaves them unchanged for
# Python and compiles them where compiled code calls them).
PRIMITIVES = (
    _linalg.dot_first,
    team.contact_fraction,
    _linalg.unit_clip,
    bumps.exp_step,
    bumps.bump_alpha,
    fields.panagou_field_components,
    fields.head_on_tangent_components,
    fields.unit_field_components,
    avoidance.ergodic_direction,
    avoidance.fallback_direction,
    avoidance.unit_direction,
    static.outside_walls,
    static.in_box,
    static.reflect,
    static.clip_to_bound,
    static.first_contact,
    static.filter_near,
    advance_clock,
    phi_value,
    write_record,
)
for _fn in PRIMITIVES:
    register_jitable(_fn)


# numba's on-disk cache is keyed by this file and by the bytecode and closure variables of the
# cached function, not by the functions it calls from other modules. The entry points close
# over a hash of every source they compile, so an edit there recompiles instead of loading
# stale machine code.
def _sources_hash() -> int:
    files = {inspect.getsourcefile(fn) for fn in PRIMITIVES}
    files |= {inspect.getsourcefile(m) for m in (_linalg, _tolerances, checks, state)}
    digest = hashlib.sha256()
    for name in sorted(f for f in files if f is not None):
        digest.update(Path(name).read_bytes())
    return int(digest.hexdigest()[:15], 16)


# ---------------------------------------------------------------- the compiled loop


@njit(cache=True, fastmath=_FAST)
def tables(x, omega1, cos_t, sin_t):
    n_agents, n = x.shape
    m = cos_t.shape[2]
    for i in range(n):
        for j in range(n_agents):
            t = omega1[i] * x[j, i]
            c1 = math.cos(t)
            s1 = math.sin(t)
            c = 1.0
            s = 0.0
            cos_t[i, j, 0] = 1.0
            sin_t[i, j, 0] = 0.0
            for k in range(1, m):
                c, s = c * c1 - s * s1, s * c1 + c * s1
                cos_t[i, j, k] = c
                sin_t[i, j, k] = s


@njit(cache=True, fastmath=_FAST)
def _spectral2_one(cos_t, sin_t, a, fd, lam, mu, traj, agent_time, dt, b, work):
    """:func:`spectral2` for one agent: ``S``, ``G`` and both contractions in one pass over the
    modes (``G`` is not stored). The same sums in another order (agrees to rounding)."""
    m = cos_t.shape[2]
    u1 = work[0, 0]
    u2 = work[1, 0]
    for i in range(m):
        u1[i] = a[1, i] * cos_t[1, 0, i]
        u2[i] = fd[1, i] * sin_t[1, 0, i]
    bx = 0.0
    by = 0.0
    for ia in range(m):
        ca = cos_t[0, 0, ia] * a[0, ia] * dt
        s1 = 0.0
        s2 = 0.0
        for ib in range(m):
            s = traj[ia, ib] + ca * u1[ib]
            traj[ia, ib] = s
            gv = lam[ia, ib] * (s - agent_time * mu[ia, ib])
            s1 += u1[ib] * gv
            s2 += u2[ib] * gv
        bx += fd[0, ia] * sin_t[0, 0, ia] * s1
        by += a[0, ia] * cos_t[0, 0, ia] * s2
    b[0, 0] = bx
    b[0, 1] = by


@njit(cache=True, fastmath=_FAST)
def spectral2(cos_t, sin_t, a, fd, lam, mu, traj, agent_time, dt, tmp, g, b, work):
    """Eq. 5 and 16 in 2-D: add this step to ``S_k`` and return every ``B_j`` in ``b``.

    Separable: with per-axis rows ``C^a_j = a_0 cos_0(x_j)`` and ``C^b_j = cos_1(x_j)``, the
    step adds ``dt (C^a)^T C^b`` (times ``a_1``) to ``S``; with ``G = Lambda (S - A mu)``,
    ``B_j = (fd_0 sin_0 . (G U1_j), a_0 cos_0 . (G U2_j))``, ``U1 = a_1 cos_1``,
    ``U2 = fd_1 sin_1``. The three products are BLAS matrix products (``work`` holds the
    ``(4, N, m)`` rows), faster than loops from 4 agents up; one agent takes
    :func:`_spectral2_one` (no BLAS call to pay for).
    """
    n_agents = cos_t.shape[1]
    m = cos_t.shape[2]
    if n_agents == 1:
        _spectral2_one(cos_t, sin_t, a, fd, lam, mu, traj, agent_time, dt, b, work)
        return
    w1 = work[0]
    w2 = work[1]
    t1 = work[2]
    t2 = work[3]
    for j in range(n_agents):
        for i in range(m):
            w1[j, i] = cos_t[0, j, i] * a[0, i]
            w2[j, i] = cos_t[1, j, i]
    np.dot(w1.T, w2, tmp)
    for ia in range(m):
        for ib in range(m):
            traj[ia, ib] += tmp[ia, ib] * a[1, ib] * dt
            g[ia, ib] = lam[ia, ib] * (traj[ia, ib] - agent_time * mu[ia, ib])
    for j in range(n_agents):
        for i in range(m):
            w1[j, i] = a[1, i] * cos_t[1, j, i]
            w2[j, i] = fd[1, i] * sin_t[1, j, i]
    gt = g.T
    np.dot(w1, gt, t1)
    np.dot(w2, gt, t2)
    for j in range(n_agents):
        bx = 0.0
        by = 0.0
        for ia in range(m):
            bx += fd[0, ia] * sin_t[0, j, ia] * t1[j, ia]
            by += a[0, ia] * cos_t[0, j, ia] * t2[j, ia]
        b[j, 0] = bx
        b[j, 1] = by


@njit(cache=True, fastmath=_FAST)
def spectral3(cos_t, sin_t, a, fd, lam, mu, traj, agent_time, dt, tmp, g, b, work):
    """:func:`spectral2` in 3-D; the coefficient arrays are ``(m, m * m)`` views, ``[a, b m + c]``.

    The same arguments and ranks as :func:`spectral2` (``work`` unused), so that one step
    function serves both.
    """
    n_agents = cos_t.shape[1]
    m = cos_t.shape[2]
    tmp[:, :] = 0.0
    for j in range(n_agents):
        for ia in range(m):
            ca = cos_t[0, j, ia] * a[0, ia]
            for ib in range(m):
                cab = ca * cos_t[1, j, ib] * a[1, ib]
                for ic in range(m):
                    tmp[ia, ib * m + ic] += cab * cos_t[2, j, ic]
    for ia in range(m):
        for ib in range(m):
            for ic in range(m):
                k = ib * m + ic
                traj[ia, k] += tmp[ia, k] * a[2, ic] * dt
                g[ia, k] = lam[ia, k] * (traj[ia, k] - agent_time * mu[ia, k])
    u2c = np.empty(m)
    u2s = np.empty(m)
    for j in range(n_agents):
        for ic in range(m):
            u2c[ic] = a[2, ic] * cos_t[2, j, ic]
            u2s[ic] = fd[2, ic] * sin_t[2, j, ic]
        bx = 0.0
        by = 0.0
        bz = 0.0
        for ia in range(m):
            p_cc = 0.0
            p_sc = 0.0
            p_cs = 0.0
            for ib in range(m):
                t_c = 0.0
                t_s = 0.0
                for ic in range(m):
                    t_c += g[ia, ib * m + ic] * u2c[ic]
                    t_s += g[ia, ib * m + ic] * u2s[ic]
                u1c = a[1, ib] * cos_t[1, j, ib]
                p_cc += u1c * t_c
                p_sc += fd[1, ib] * sin_t[1, j, ib] * t_c
                p_cs += u1c * t_s
            bx += fd[0, ia] * sin_t[0, j, ia] * p_cc
            by += a[0, ia] * cos_t[0, j, ia] * p_sc
            bz += a[0, ia] * cos_t[0, j, ia] * p_cs
        b[j, 0] = bx
        b[j, 1] = by
        b[j, 2] = bz


#: Pairs the blend evaluates at a time: the chunk's arrays stay in the cache.
_CHUNK = 2048


@register_jitable
def harmonics(x, spec, mu, traj, agent_time, dt):
    """Eq. 5 and 16 for the team at ``x``: the tables, this step added to the sums ``traj``,
    every ``B_j`` in ``spec.b`` (``spec`` a
    :class:`~ergocover.control._kernels.state.Spectral`); both orders' step."""
    tables(x, spec.omega1, spec.cos_t, spec.sin_t)
    c, sn, a, fd, lam = spec.cos_t, spec.sin_t, spec.a, spec.fd, spec.lam
    if c.shape[0] == 2:
        spectral2(c, sn, a, fd, lam, mu, traj, agent_time, dt, spec.tmp, spec.g, spec.b, spec.work)
    else:
        spectral3(c, sn, a, fd, lam, mu, traj, agent_time, dt, spec.tmp, spec.g, spec.b, spec.work)


@register_jitable
def _blend_chunk(rel, ori, dist, who, consts, k, code, alpha_prod, acc):
    """Add the first ``k`` listed pairs to eq. 29: bumps (eq. 25) and fields (eq. 23) at once."""
    alpha = bumps.bump_alpha(code, dist, consts)
    field = fields.unit_field_components(rel, ori, True)  # as the kernel always normalised
    n = rel.shape[0]
    for c in range(k):
        j = who[c]
        alpha_prod[j] *= alpha[c]
        w = 1.0 - alpha[c]
        for i in range(n):
            acc[j, i] += w * field[i, c]


@register_jitable
def _blend(x, p, centers, outer_sq, table, agent_outer_sq, inter, code):
    """``V^*`` of eq. 29 for every agent: the pairs within an influence radius, ``(N, n)``.

    The pairs (agent and obstacle, then agent and agent from the cell grid) are listed in
    chunks of :data:`_CHUNK`, and the bumps and unit fields are evaluated once per chunk,
    component-first: per-pair calls would allocate their small arrays pair by pair, which
    cost more than the arithmetic with a thousand agents, and one list of every pair would
    not stay in the cache. Each agent's product of ``alpha`` and sum of ``(1 - alpha) F`` run
    in list order (obstacles, then agents).
    """
    n_agents, n = x.shape
    mo = centers.shape[0]
    r = np.empty(n)
    if inter and n_agents > 1:
        pa, pb = _close_pairs(x, agent_outer_sq)
    else:
        pa, pb = np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    # no more pairs than every (agent, obstacle) pair and both sides of each close pair: a
    # small team allocates small chunks (the chunk's five rows of bump constants are 80 kB)
    chunk = min(_CHUNK, max(n_agents * mo + 2 * pa.size, 1))
    rel = np.empty((n, chunk))
    ori = np.empty((n, chunk))
    dist = np.empty(chunk)
    who = np.empty(chunk, dtype=np.intp)
    consts = np.empty((table.shape[0], chunk))
    alpha_prod = np.ones(n_agents)
    acc = np.zeros((n_agents, n))
    c = 0
    for j in range(n_agents):
        for o in range(mo):
            q = 0.0
            for i in range(n):
                r[i] = x[j, i] - centers[o, i]
                q += r[i] * r[i]
            if q < outer_sq[o]:
                for i in range(n):
                    rel[i, c] = r[i]
                    ori[i, c] = p[j, i]
                dist[c] = np.sqrt(q)
                who[c] = j
                consts[:, c] = table[:, o]
                c += 1
                if c == chunk:
                    _blend_chunk(rel, ori, dist, who, consts, c, code, alpha_prod, acc)
                    c = 0
    column = table[:, mo]
    for k in range(pa.size):
        j1 = pa[k]
        j2 = pb[k]
        q = 0.0
        for i in range(n):
            r[i] = x[j1, i] - x[j2, i]
            q += r[i] * r[i]
        d = np.sqrt(q)
        for side in range(2):
            j = j1 if side == 0 else j2
            sign = 1.0 if side == 0 else -1.0
            for i in range(n):
                rel[i, c] = sign * r[i]
                ori[i, c] = p[j, i]
            dist[c] = d
            who[c] = j
            consts[:, c] = column
            c += 1
            if c == chunk:
                _blend_chunk(rel, ori, dist, who, consts, c, code, alpha_prod, acc)
                c = 0
    if c:
        # the last, partial chunk: its own contiguous arrays of c entries
        _blend_chunk(
            np.ascontiguousarray(rel[:, :c]),
            np.ascontiguousarray(ori[:, :c]),
            dist[:c].copy(),
            who,
            np.ascontiguousarray(consts[:, :c]),
            c,
            code,
            alpha_prod,
            acc,
        )
    direction = np.empty((n_agents, n))
    for j in range(n_agents):
        for i in range(n):
            direction[j, i] = alpha_prod[j] * -p[j, i] + acc[j, i]
    return direction


@register_jitable
def _avoid(x, b, centers, law, safety, u, counts):
    """The controls from ``B_j``: eq. 18, 29, 24, the walls and the safety filter.

    The direction, the bound and the walls run on the whole team at once (the primitives'
    batch form: a few arrays per step, not a few per agent); the filter runs per agent, on the
    agents near a ball. ``law`` is the team's :class:`~ergocover.control._kernels.state.Law`;
    ``safety`` overrides its ``safety`` (0: the bounded control, unfiltered).
    """
    u_max = law.u_max
    dt = law.dt
    upper = law.upper
    keepout = law.keepout
    use_avoid = law.use_avoid
    n_agents, n = x.shape
    mo = centers.shape[0]
    p, zero = avoidance.ergodic_direction(b)
    if use_avoid:
        direction = _blend(
            x, p, centers, law.outer_sq, law.table, law.agent_outer_sq, law.inter, law.code
        )
    else:
        direction = -p
    # normalised even without avoidance (|p| = 1 to rounding), as the kernel always did
    dirs, vanish = avoidance.unit_direction(direction, x, p, centers, keepout)
    for j in range(n_agents):
        if zero[j]:
            counts[2] += 1
        if vanish[j]:
            counts[2] += 1
    bounded = static.clip_to_bound(u_max * dirs, u_max)
    if safety == 0:
        # among moving obstacles the controller filters the bounded control itself
        u[:] = bounded
        return
    v = static.reflect(x, bounded, dt, upper)
    if not (use_avoid and safety == 2):
        u[:] = v
        return
    for j in range(n_agents):
        near = False
        for o in range(mo):
            q = 0.0
            for i in range(n):
                e = x[j, i] - centers[o, i]
                q += e * e
            if q < law.reach_sq[o]:
                near = True
        if near:
            vj, acted, held = static.filter_near(x[j], v[j], dt, upper, centers, keepout)
            if acted:
                counts[0] += 1
            if held:
                counts[1] += 1
            u[j] = vj
            continue
        inside = True
        for i in range(n):
            e = x[j, i] + v[j, i] * dt
            if not (e >= 0.0 and e <= upper[i]):
                inside = False
        if inside:
            u[j] = v[j]
        else:
            counts[1] += 1
            u[j] = 0.0


def _entry_points(token: int):
    """The cached entry points; ``token`` keys the cache by the sources they compile."""

    def step(x, spec, mu, traj, agent_time, centers, law, safety, u, counts):
        """One first-order step, all of it compiled, 2-D and 3-D alike: ``spec`` the team's
        :class:`~ergocover.control._kernels.state.Spectral` buffers, ``law`` its
        :class:`~ergocover.control._kernels.state.Law`, ``safety`` as :func:`_avoid` takes it.
        """
        counts[:] = 0
        if token < 0:  # never; see _sources_hash
            return
        harmonics(x, spec, mu, traj, agent_time, law.dt)
        _avoid(x, spec.b, centers, law, safety, u, counts)

    def phi(trajectory_sum, agent_time, mu, lambdas_flat, buf):
        """:func:`~ergocover.core.metric.phi_value`, compiled (the same function, so the same
        bits as the numpy engine's phi of the same sums: its dot product is BLAS's in both)."""
        if token < 0:  # never; see _sources_hash
            return np.nan
        return phi_value(trajectory_sum, agent_time, mu, lambdas_flat, buf)

    jit = numba.njit(cache=True)
    return jit(step), jit(phi)


_step, _phi = _entry_points(_sources_hash())


class CompiledPhi:
    """:func:`~ergocover.core.metric.phi_value`, compiled, with its buffers.

    Parameters
    ----------
    lambdas
        ``Lambda_k`` (eq. 3) of the basis.
    """

    def __init__(self, lambdas: FloatArray) -> None:
        self.lambdas_flat = np.ascontiguousarray(lambdas, dtype=np.float64).reshape(-1)
        self.buf = np.empty(lambdas.shape)

    def __call__(self, trajectory_sum: FloatArray, agent_time: float, mu: FloatArray) -> float:
        """``phi`` (eq. 2) of the sums ``trajectory_sum`` at agent-time ``agent_time > 0``."""
        return float(_phi(trajectory_sum, agent_time, mu, self.lambdas_flat, self.buf))


class NumbaStep:
    """The compiled step of one first-order controller for a fixed number of agents.

    Parameters
    ----------
    basis
        The Fourier basis.
    n_agents
        The number of agents of every :meth:`step`.
    dt, u_max
        Control period and speed bound.
    avoidance
        The avoidance options, or ``None`` for the plain law.
    keepout, outer_sq, reach_sq
        ``(M,)`` keep-out radii, squared candidate radii of the blend and of the filter
        (with :data:`~ergocover.core._tolerances.PREFILTER_SLACK`).
    table
        ``(5, M + 1)`` bump constants: the obstacles, then one column for all agents.
    agent_outer
        Influence radius of the agents as obstacles.
    """

    def __init__(
        self,
        basis: FourierBasis,
        n_agents: int,
        *,
        dt: float,
        u_max: float,
        avoidance: AvoidanceOptions | None,
        keepout: FloatArray,
        outer_sq: FloatArray,
        reach_sq: FloatArray,
        table: FloatArray,
        agent_outer: float,
    ) -> None:
        self.n_agents = n_agents
        self.ndim = basis.ndim
        self.modes = basis.modes
        self.spec = state.spectral_buffers(basis, n_agents)
        self.law = state.Law(
            u_max=float(u_max),
            dt=float(dt),
            upper=np.ascontiguousarray(basis.domain.upper, dtype=np.float64),
            use_avoid=avoidance is not None,
            inter=bool(avoidance is not None and avoidance.inter_agent),
            code=int(bumps.BUMP_CODES[avoidance.bump]) if avoidance is not None else 0,
            # 2: the walls and the static filter; 1: the walls only (no filter, or no
            # avoidance); 0 (a step's choice): neither, the bounded control for the
            # moving-obstacle filter
            safety=2 if avoidance is not None and avoidance.safety_filter else 1,
            keepout=np.ascontiguousarray(keepout, dtype=np.float64),
            outer_sq=np.ascontiguousarray(outer_sq, dtype=np.float64),
            reach_sq=np.ascontiguousarray(reach_sq, dtype=np.float64),
            table=np.ascontiguousarray(table, dtype=np.float64),
            agent_outer_sq=float(agent_outer**2 * _tolerances.PREFILTER_SLACK),
        )
        self.counts = np.zeros(3, dtype=np.int64)
        self._centers: FloatArray = np.zeros((0, basis.ndim))
        self._centers_src: object = None

    def step(
        self,
        x: FloatArray,
        centers: FloatArray,
        trajectory_sum: FloatArray,
        mu: FloatArray,
        agent_time: float,
        filtered: bool = True,
    ) -> tuple[FloatArray, NDArray[np.int64]]:
        """One step from validated positions ``x`` and the current obstacle centres.

        Parameters
        ----------
        x
            Positions ``(N, n)``.
        centers
            Obstacle centres ``(M, n)``.
        trajectory_sum
            The caller's ``sum_j int f_k(x_j) dt``; ``dt sum_j f_k(x_j)`` is added in place.
        mu
            Target coefficients.
        agent_time
            Agent-time after this step.
        filtered
            ``False``: return the bounded control of eq. 24 before the walls and the static
            filter (the caller filters it, as among moving obstacles).

        Returns
        -------
        tuple
            The controls ``(N, n)`` and the counts ``[filter acted, filter held, fallback]``
            of this step (a buffer, overwritten by the next step).
        """
        u = np.empty((self.n_agents, self.ndim))
        m = self.modes
        if not trajectory_sum.flags.c_contiguous:  # pragma: no cover - the metric's own buffer
            raise ValueError("trajectory_sum must be C-contiguous (it is updated in place)")
        _step(
            x if x.flags.c_contiguous else np.ascontiguousarray(x),
            self.spec,
            np.ascontiguousarray(mu).reshape(m, -1),
            trajectory_sum.reshape(m, -1),  # a view: the sums are updated in place
            agent_time,
            self._contiguous(centers),
            self.law,
            self.law.safety if filtered else 0,
            u,
            self.counts,
        )
        return u, self.counts

    def _contiguous(self, centers: FloatArray) -> FloatArray:
        """``centers`` as a C-contiguous float array, converted once per array given."""
        if centers is not self._centers_src:
            self._centers = np.ascontiguousarray(centers, dtype=np.float64)
            self._centers_src = centers
        return self._centers

    def run_block(
        self,
        x: FloatArray,
        steps: int,
        centers: FloatArray,
        metric: Any,
        phi: CompiledPhi,
        guard: bool,
        radii: FloatArray,
        exits: NDArray[np.int64],
        pair_keep: float,
        total: NDArray[np.int64],
        pair_stats: NDArray[np.int64],
        rec: BlockRecord,
    ) -> tuple[int, int]:
        """Up to ``steps`` steps in compiled code, with their records (see ``_block``).

        Parameters
        ----------
        x
            Positions ``(N, n)``, C-contiguous; advanced in place.
        steps
            Most steps to take.
        centers
            Obstacle centres ``(M, n)``.
        metric
            The controller's :class:`~ergocover.core.metric.ErgodicMetric`; its sums, agent-time
            and time advance in place.
        phi
            The controller's compiled ``phi`` (its buffers).
        guard
            Run the guard: steer agents in a keep-out margin out (as
            :func:`~ergocover.control.safety.guard.check_state` decides), and stop before a
            step with an agent inside an obstacle or outside the walls.
        radii
            Obstacle radii ``(M,)``.
        exits
            ``(1,)`` agent-steps steered out of a margin, added to.
        pair_keep
            The agents' keep-out distance for the pair filter (``<= 0``: no pair filter): a
            step whose pairs come within the filter's reach runs the compiled filter; a measured
            pair already closer than it stops the block.
        total
            ``(3,)`` counts, added to.
        pair_stats
            ``(3,)`` pair filter counts (acted, held, conflicts), added to.
        rec
            The engine's buffers and counters: ``every, done, n_steps, k, base, cap, u_sum,
            r_t, r_pos, r_ctl, r_phi, bx, bu, brec, j0``; among moving obstacles also the
            step's centres ``c_now`` and the next ones ``c_next`` ``(steps, M, n)``, and the
            buffers of the records' and the bookkeeping's centres ``r_cen`` and ``bc``.

        Returns
        -------
        tuple of int
            Steps taken and the next record index.
        """
        met = state.metric_state(metric, phi, self.n_agents * self.law.dt)
        mot = state.motion(rec, centers.shape[0], self.ndim)
        traj_save = np.empty(met.traj.shape) if mot.moving else self.spec.tmp
        done, k = _block(
            x,
            steps,
            self.spec,
            met,
            self._contiguous(centers),
            self.law,
            (np.empty((self.n_agents, self.ndim)), self.counts, total),
            state.Guard(
                bool(guard),
                np.ascontiguousarray(radii, dtype=np.float64),
                np.zeros((self.n_agents, self.ndim)),
                exits,
            ),
            state.PairFilter(
                float(pair_keep),
                float(_tolerances.PAIR_INFLATE),
                int(team._ROUNDS),
                np.ones(self.n_agents),
                pair_stats,
            ),
            state.records(rec),
            mot,
            (np.empty((self.n_agents, self.ndim)), traj_save),
        )
        state.store_clock(metric, met)
        return int(done), int(k)


# ---------------------------------------------------------------- the compiled engine loop


@register_jitable
def _finite(x):
    """Whether every entry of ``x`` is finite."""
    for j in range(x.shape[0]):
        for i in range(x.shape[1]):
            if not math.isfinite(x[j, i]):
                return False
    return True


@register_jitable
def _euler(x, u, dt):
    """The Euler step ``x += u dt``, in place."""
    for j in range(x.shape[0]):
        for i in range(x.shape[1]):
            x[j, i] = x[j, i] + u[j, i] * dt


@register_jitable
def _steer_out(x, u, steer, u_max, dt, upper):
    """FirstOrderController._steer_out on the agents steered out of a margin (their rows of
    ``steer`` are unit vectors): the outward normal at the bound, without the components that
    would leave the box."""
    speed = u_max * (1.0 - 1e-12)
    for j in range(x.shape[0]):
        if _any_nonzero(steer[j]):
            for i in range(x.shape[1]):
                e = speed * steer[j, i]
                end = x[j, i] + e * dt
                u[j, i] = 0.0 if (end < 0.0 or end > upper[i]) else e


@register_jitable
def _filter_pairs(x, u, dt, pairs):
    """The first-order pair filter on the step's controls ``u`` (scaled in place), as the
    per-step path runs it (the same compiled rounds); ``pairs`` a
    :class:`~ergocover.control._kernels.state.PairFilter`, whose counts it adds to."""
    scale = pairs.scale
    stats = pairs.stats
    stats[2] += _team_filter(x, u, dt, pairs.keep, pairs.inflate, pairs.rounds, scale)
    acted = 0
    for j in range(x.shape[0]):
        if scale[j] < 1.0:
            acted += 1
            if scale[j] == 0.0:
                stats[1] += 1
    if acted:
        stats[0] += acted
        for j in range(x.shape[0]):
            for i in range(x.shape[1]):
                u[j, i] = u[j, i] * scale[j]


@register_jitable
def keep_step(recs, met, mot, s, k, x, u, v, second, agent_time, dt):
    """Keep step ``s`` of a block (either order): its state in the block's rows and, when it is
    due, its record (:func:`~ergocover.control.blocks.write_record`, phi, the velocities of the
    second order, the obstacles' centres when they move). Returns ``(recorded, next k)``.

    ``recs``, ``met`` and ``mot`` are the block's
    :class:`~ergocover.control._kernels.state.Records`,
    :class:`~ergocover.control._kernels.state.MetricState` and
    :class:`~ergocover.control._kernels.state.Motion`; ``v`` the velocities (``second``) or
    unused.
    """
    done = recs.done + s + 1
    recorded = done == min(k * recs.every, recs.n_steps)
    jj = recs.j0 + s
    recs.bx[jj] = x
    recs.bu[jj] = u
    if second:
        recs.bv[jj] = v
    if mot.moving:
        recs.bc[jj] = mot.next[s]
    recs.brec[jj] = k if recorded else -1
    if recs.every != 1:
        recs.u_sum[:, :] += u
    if recorded:
        r = k - recs.base
        every, n_steps = recs.every, recs.n_steps
        write_record(
            recs.r_t, recs.r_pos, recs.r_ctl, r, done, dt, x, u, recs.u_sum, every, k, n_steps
        )
        if second:
            recs.r_vel[r] = v
        if mot.moving:
            recs.r_cen[r] = mot.next[s]
        recs.r_phi[r] = _phi(met.traj_full, agent_time, met.mu_full, met.lam_flat, met.phi_buf)
        k += 1
    return recorded, k


def _block_entry(token: int):
    """The compiled block of steps; ``token`` keys the cache as in :func:`_entry_points`."""

    def block(x, steps, spec, met, centers, law, bufs, guard, pairs, recs, mot, saves):
        """Up to ``steps`` first-order steps with their records; returns ``(steps done, k)``.

        Each step is the per-step path's when its "nothing to do" tests pass (no agent is
        inside an obstacle or outside the walls, and no measured pair is closer than the
        keep-out): the same kernel, the same guard steering agents out of a margin, the same
        pair filter where pairs come within its reach (the compiled rounds), the same Euler
        step, the same record. The loop stops *before* a step where a test fails (the caller
        takes that step on the full path) and *after* the record that fills the record window.

        The state comes in the named tuples of :mod:`~ergocover.control._kernels.state`:
        ``spec`` (:class:`Spectral`), ``met`` (:class:`MetricState`), ``law`` (:class:`Law`),
        ``guard`` (:class:`Guard`), ``pairs`` (:class:`PairFilter`), ``recs``
        (:class:`Records`) and ``mot`` (:class:`Motion`); ``bufs`` is ``(u, counts, total)``
        (the step's controls and counts, and the block's counts, added to) and ``saves``
        ``(v_buf, traj_save)``.

        Among moving obstacles (``mot.moving``; the step's centres ``mot.now[s]`` and the next
        ones ``mot.next[s]``) each step is the law's bounded control, then the compiled test
        that the moving-obstacle filter has nothing to do (:func:`moving_is_clear`); a step
        that fails it, or whose pairs come within the pair filter's reach, is undone (the sums
        restored from ``traj_save``) and left to the full path.
        """
        if token < 0:  # never; see _sources_hash
            return 0, recs.k
        u, counts, total = bufs
        v_buf, traj_save = saves
        moving = mot.moving
        dt = law.dt
        upper = law.upper
        agent_time = met.clock[0]
        time = met.clock[1]
        # the measured-pair check of the per-step path (FirstOrderController._check_pairs)
        floor = pairs.keep * (1.0 - 1e-9)
        floor_sq = floor * floor * (1.0 + 1e-12)
        k = recs.k
        s = 0
        while s < steps:
            if not _finite(x):
                break
            if moving:
                centers = mot.now[s]
            steered = 0
            if guard.on:
                # agents in a keep-out margin are steered out, as check_state decides; any
                # other unsafe state is the full path's
                steered = margin_exits(x, centers, guard.radii, law.keepout, upper, guard.steer)
                if steered < 0:
                    break
            # measured pairs closer than the keep-out: the per-step path pushes them apart
            if pairs.keep > 0.0 and not _apart(x, floor_sq):
                break
            if moving:
                traj_save[:, :] = met.traj
            step_time, step_clock = advance_clock(agent_time, time, met.n_dt, dt)
            safety = 0 if moving else law.safety
            _step(x, spec, met.mu, met.traj, step_time, centers, law, safety, u, counts)
            if moving:
                # the moving-obstacle filter's nothing-to-do test (its wall reflection kept)
                if not moving_is_clear(x, u, dt, upper, mot.next[s], law.keepout, v_buf):
                    met.traj[:, :] = traj_save
                    break
                u[:, :] = v_buf
            if steered:
                _steer_out(x, u, guard.steer, law.u_max, dt, upper)
            if pairs.keep > 0.0 and not pairs_are_apart(x, u, dt, pairs.keep * pairs.inflate):
                if moving:
                    met.traj[:, :] = traj_save  # the pair filter among moving obstacles is numpy
                    break
                _filter_pairs(x, u, dt, pairs)
            # the step is taken: its time and counts
            agent_time, time = step_time, step_clock
            for c in range(total.shape[0]):
                total[c] += counts[c]
            guard.exits[0] += steered
            _euler(x, u, dt)
            recorded, k = keep_step(recs, met, mot, s, k, x, u, x, False, agent_time, dt)
            s += 1
            if recorded and k - recs.base == recs.cap:
                break
        met.clock[0] = agent_time
        met.clock[1] = time
        return s, k

    return numba.njit(cache=True)(block)


_block = _block_entry(_sources_hash())


# ---------------------------------------------------------------- the compiled pair filter


def _team_entry(token: int):
    """The compiled first-order pair filter; ``token`` keys the cache (:func:`_entry_points`)."""

    def team_filter(x, u, dt, keepout, inflate, rounds, scale):
        """:func:`~ergocover.control.safety.team.first_order_team_filter` without parked or
        locked agents, compiled: the same candidate pairs (the kernel's cell grid, then the
        filter's exact test), the same contact fractions (the shared primitive) and rounds, so
        the same bits. ``scale`` (``(N,)``) receives the factors; returns the conflicts."""
        n_agents, n = x.shape
        scale[:] = 1.0
        if token < 0 or keepout <= 0.0 or n_agents < 2:
            return 0
        keep = keepout * inflate
        steps = u * dt
        reach = np.empty(n_agents)
        top = 0.0
        for j in range(n_agents):
            q = 0.0
            for i in range(n):
                q += steps[j, i] * steps[j, i]
            reach[j] = math.sqrt(q)
            top = max(top, reach[j])
        radius = keep + 2.0 * top
        pa, pb = _close_pairs(x, radius * radius * (1.0 + 1e-12))
        # the filter's own test on each pair, as team._candidate_pairs makes it
        keep_pair = np.zeros(pa.size, dtype=np.bool_)
        kept = 0
        for k in range(pa.size):
            a = pa[k]
            b = pb[k]
            q = 0.0
            for i in range(n):
                e = x[a, i] - x[b, i]
                q += e * e
            bound = keep + reach[a] + reach[b]
            if q < bound * bound:
                keep_pair[k] = True
                kept += 1
        if kept == 0:
            return 0
        a_idx = np.empty(kept, dtype=np.int64)
        b_idx = np.empty(kept, dtype=np.int64)
        c = 0
        for k in range(pa.size):
            if keep_pair[k]:
                a_idx[c] = pa[k]
                b_idx[c] = pb[k]
                c += 1
        r = np.empty((kept, n))
        w = np.empty((kept, n))
        for k in range(kept):
            for i in range(n):
                r[k, i] = x[a_idx[k], i] - x[b_idx[k], i]
        factor = np.empty(n_agents)
        conflicts = 0
        for round_ in range(rounds + n_agents + 1):
            for k in range(kept):
                a = a_idx[k]
                b = b_idx[k]
                for i in range(n):
                    w[k, i] = scale[a] * steps[a, i] - scale[b] * steps[b, i]
            gamma = team.contact_fraction(r, w, keep)
            conflicts = 0
            for k in range(kept):
                if gamma[k] < 1.0:
                    conflicts += 1
            if conflicts == 0:
                break
            if round_ < rounds:
                # reciprocal: both members of a violated pair scale by its contact fraction
                factor[:] = 1.0
                for k in range(kept):
                    g = gamma[k]
                    if g < 1.0:
                        factor[a_idx[k]] = min(factor[a_idx[k]], g)
                        factor[b_idx[k]] = min(factor[b_idx[k]], g)
                for j in range(n_agents):
                    scale[j] *= factor[j]
            else:
                # slow convergence (chains of agents): hold whoever is still in a violated pair
                for k in range(kept):
                    if gamma[k] < 1.0:
                        scale[a_idx[k]] = 0.0
                        scale[b_idx[k]] = 0.0
        return conflicts

    return numba.njit(cache=True)(team_filter)


_team_filter = _team_entry(_sources_hash())


def first_order_team_filter(x: FloatArray, u: FloatArray, dt: float, keepout: float) -> Any:
    """:func:`~ergocover.control.safety.team.first_order_team_filter` for a team without parked
    or locked agents, compiled (the same result, bit for bit).

    Parameters
    ----------
    x, u
        Positions and obstacle-safe velocities ``(N, n)``.
    dt
        Step length.
    keepout
        Keep-out distance ``D``.

    Returns
    -------
    TeamFilterResult
        As the numpy filter returns it.
    """
    scale = np.ones(x.shape[0])
    conflicts = int(
        _team_filter(
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(u, dtype=np.float64),
            float(dt),
            float(keepout),
            float(_tolerances.PAIR_INFLATE),
            int(team._ROUNDS),
            scale,
        )
    )
    none = np.zeros(x.shape[0], dtype=bool)
    acted = scale < 1.0
    if not acted.any():
        return team.TeamFilterResult(u, none, none, conflicts)
    return team.TeamFilterResult(u * scale[:, None], acted, scale == 0.0, conflicts)
