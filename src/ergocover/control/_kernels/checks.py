"""Compiled tests that the safety layer has nothing to do, and the cell grid they scan with.

Per step, the guard (:func:`~ergocover.control.safety.guard.check_state`) and the pair filter
(:mod:`~ergocover.control.safety.team`) cost more in numpy call overhead than the compiled step
itself, although in normal operation they find nothing to do. These tests decide that case in
one pass; when they cannot, the controller runs the full numpy check. The engine's safety
bookkeeping between blocks (clearances, agent distances, the closest pair) is here too. The
cell grid (:func:`_grid`, :func:`_pair_scan`) finds the close pairs of agents in linear time;
the step's blend (:mod:`ergocover.control._kernels.first_order`) compiles it as well.
"""

# mypy: disable-error-code="misc,no-untyped-def,no-untyped-call"

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from ergocover.control.safety import static

njit = numba.njit


#: Up to this many agents the pair scan compares every pair (no grid).
_DENSE = 16


@register_jitable
def _grid(x, radius):
    """A cell grid over the points' bounding box: cells at least ``radius`` wide, at most about
    ``4 N`` of them. Returns ``(ncell, lin, starts, order)``: agent ``j`` is in cell ``lin[j]``,
    and the agents of cell ``c`` are ``order[starts[c]:starts[c + 1]]``, in increasing index (a
    counting sort: linear time and memory)."""
    n_agents, n = x.shape
    lo = np.empty(n)
    ext = np.empty(n)
    for i in range(n):
        a = x[0, i]
        b = x[0, i]
        for j in range(1, n_agents):
            a = min(a, x[j, i])
            b = max(b, x[j, i])
        lo[i] = a
        ext[i] = max(b - a, radius)
    vol = 1.0
    for i in range(n):
        vol *= ext[i]
    cell = max(radius, (vol / (4.0 * n_agents)) ** (1.0 / n))
    ncell = np.empty(n, dtype=np.int64)
    total = 1
    for i in range(n):
        ncell[i] = max(int(ext[i] / cell), 1)
        total *= ncell[i]
    lin = np.empty(n_agents, dtype=np.int64)
    for j in range(n_agents):
        idx = 0
        for i in range(n):
            c = min(max(int((x[j, i] - lo[i]) / cell), 0), ncell[i] - 1)
            idx = idx * ncell[i] + c
        lin[j] = idx
    starts = np.zeros(total + 1, dtype=np.int64)
    for j in range(n_agents):
        starts[lin[j] + 1] += 1
    for c in range(total):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(n_agents, dtype=np.int64)
    for j in range(n_agents):
        order[fill[lin[j]]] = j
        fill[lin[j]] += 1
    return ncell, lin, starts, order


@register_jitable
def _half_stencil(n):
    """The cell offsets ``(K, n)`` in ``{-1, 0, 1}^n`` that are lexicographically positive:
    with a cell's own agents, each pair of neighbouring cells is met once."""
    count = (3**n - 1) // 2
    off = np.empty((count, n), dtype=np.int64)
    k = 0
    for code in range(3**n):
        rest = code
        first = 0
        row = np.empty(n, dtype=np.int64)
        for i in range(n - 1, -1, -1):
            row[i] = rest % 3 - 1
            rest //= 3
        for i in range(n):
            if row[i] != 0:
                first = row[i]
                break
        if first > 0:
            off[k] = row
            k += 1
    return off


@register_jitable
def _pair_scan(x, radius_sq, pa, pb, first_only):
    """Count the pairs ``a < b`` closer than ``sqrt(radius_sq)``, listing the first
    ``pa.size`` of them in ``pa``, ``pb``; with ``first_only`` the scan stops at the first.

    Up to :data:`_DENSE` agents every pair is compared. Above, each occupied cell of the grid
    (:func:`_grid`) meets itself and the lexicographically positive half of its ``3^n``
    neighbours, on the positions gathered in cell order: each candidate pair is compared once,
    on contiguous memory. The order is fixed by the positions alone.
    """
    n_agents, n = x.shape
    cap = pa.size
    count = 0
    if n_agents <= _DENSE:
        # a handful of agents: every pair, in index order (the grid costs more than it saves)
        for a in range(n_agents):
            for b in range(a + 1, n_agents):
                q = 0.0
                for i in range(n):
                    e = x[a, i] - x[b, i]
                    q += e * e
                if q < radius_sq:
                    if count < cap:
                        pa[count] = a
                        pb[count] = b
                    count += 1
                    if first_only:
                        return count
        return count
    ncell, _, starts, order = _grid(x, math.sqrt(radius_sq))
    xs = np.empty((n_agents, n))
    for t in range(n_agents):
        for i in range(n):
            xs[t, i] = x[order[t], i]
    stencil = _half_stencil(n)
    coord = np.empty(n, dtype=np.int64)
    for cell in range(starts.size - 1):
        t0 = starts[cell]
        t1 = starts[cell + 1]
        if t0 == t1:
            continue
        rest = cell
        for i in range(n - 1, -1, -1):
            coord[i] = rest % ncell[i]
            rest //= ncell[i]
        for s in range(-1, stencil.shape[0]):
            if s < 0:
                other = cell
            else:
                other = 0
                valid = True
                for i in range(n):
                    c = coord[i] + stencil[s, i]
                    if c < 0 or c >= ncell[i]:
                        valid = False
                    other = other * ncell[i] + c
                if not valid:
                    continue
            u0 = starts[other]
            u1 = starts[other + 1]
            for ta in range(t0, t1):
                first = ta + 1 if s < 0 else u0
                for tb in range(first, u1):
                    q = 0.0
                    for i in range(n):
                        e = xs[ta, i] - xs[tb, i]
                        q += e * e
                    if q < radius_sq:
                        if count < cap:
                            a = order[ta]
                            b = order[tb]
                            pa[count] = min(a, b)
                            pb[count] = max(a, b)
                        count += 1
                        if first_only:
                            return count
    return count


@register_jitable
def _close_pairs(x, radius_sq):
    """Pairs ``(a, b)``, ``a < b``, with ``|x_a - x_b|^2 < radius_sq`` (:func:`_pair_scan`:
    one pass into room for ``8 N`` pairs, a second one only if there are more). Linear in the
    agents plus the pairs."""
    none = np.empty(0, dtype=np.int64)
    if x.shape[0] < 2 or not radius_sq > 0.0:
        return none, none
    room = 8 * x.shape[0]
    pa = np.empty(room, dtype=np.int64)
    pb = np.empty(room, dtype=np.int64)
    count = _pair_scan(x, radius_sq, pa, pb, False)
    if count > room:
        pa = np.empty(count, dtype=np.int64)
        pb = np.empty(count, dtype=np.int64)
        _pair_scan(x, radius_sq, pa, pb, False)
    return pa[:count], pb[:count]


# ------------------------------------------------ the "nothing to do" tests of the safety layer
# Per step, the guard (safety.guard.check_state) and the pair filter (safety.team) cost more in
# numpy call overhead than the compiled step itself, although in normal operation they find
# nothing to do. These compiled tests decide that case in one pass; when they cannot, the
# controller runs the full numpy check. Both are conservative (a relative slack of 1e-12 on
# every squared distance), so "clear" here implies "nothing to do" there.


@njit(cache=True)
def state_is_clear(x, centers, keepout, upper):
    """Whether :func:`~ergocover.control.safety.guard.check_state` has nothing to do.

    Parameters
    ----------
    x
        ``(N, n)`` finite agent positions.
    centers, keepout
        ``(M, n)`` obstacle centres and ``(M,)`` keep-out radii.
    upper
        Upper corner of the domain.

    Returns
    -------
    bool
        ``True`` when every centre is finite and every agent is in the domain and outside
        every keep-out ball (then ``check_state`` returns ``None``).
    """
    n_agents, ndim = x.shape
    n_obs = centers.shape[0]
    for m in range(n_obs):
        for i in range(ndim):
            if not math.isfinite(centers[m, i]):
                return False
    for j in range(n_agents):
        for i in range(ndim):
            if x[j, i] < 0.0 or x[j, i] > upper[i]:
                return False
        for m in range(n_obs):
            d2 = 0.0
            for i in range(ndim):
                d = x[j, i] - centers[m, i]
                d2 += d * d
            if d2 < keepout[m] * keepout[m] * (1.0 + 1e-12):
                return False
    return True


@register_jitable
def _any_nonzero(row):
    """Whether a row has a non-zero entry."""
    for v in row:
        if v != 0.0:
            return True
    return False


@njit(cache=True)
def margin_exits(x, centers, radii, keepout, upper, directions):
    """:func:`~ergocover.control.safety.guard.check_state` for a state with no unsafe agent.

    Parameters
    ----------
    x
        ``(N, n)`` finite agent positions.
    centers, radii, keepout
        ``(M, n)`` obstacle centres, ``(M,)`` radii and keep-out radii.
    upper
        Upper corner of the domain.
    directions
        ``(N, n)``: receives the guard's outward unit directions, zero rows for the agents it
        leaves alone.

    Returns
    -------
    int
        The agents inside a keep-out margin (steered out, their rows of ``directions`` set),
        or ``-1`` where ``check_state`` would do more: a non-finite centre, an agent inside an
        obstacle or outside the domain. The same distances (products and sums in the same
        order, not fused: no fastmath), normals and order of sums as ``check_state``, so the
        same decisions and directions, bit for bit.
    """
    n_agents, ndim = x.shape
    n_obs = centers.shape[0]
    for m in range(n_obs):
        for i in range(ndim):
            if not math.isfinite(centers[m, i]):
                return -1
    steered = 0
    for j in range(n_agents):
        for i in range(ndim):
            if x[j, i] < 0.0 or x[j, i] > upper[i]:
                return -1
            directions[j, i] = 0.0
        in_keep = False
        for m in range(n_obs):
            d2 = (x[j, 0] - centers[m, 0]) * (x[j, 0] - centers[m, 0])
            for i in range(1, ndim):
                e = x[j, i] - centers[m, i]
                d2 += e * e
            dist = math.sqrt(d2)
            if dist < radii[m]:
                return -1
            # the sum over the obstacles, in order, of the normals of the balls the agent is in
            # (zero rows for the others): numpy's reduction over that axis
            if dist < keepout[m]:
                in_keep = True
                if dist > 0.0:
                    for i in range(ndim):
                        directions[j, i] += (x[j, i] - centers[m, i]) / dist
        if not in_keep:
            continue
        steered += 1
        norm = directions[j, 0] * directions[j, 0]
        for i in range(1, ndim):
            norm += directions[j, i] * directions[j, i]
        norm = math.sqrt(norm)
        if norm > 0.0:
            for i in range(ndim):
                directions[j, i] = directions[j, i] / norm
        else:
            # an agent exactly at a centre (or at a symmetric point) leaves along the first axis
            for i in range(ndim):
                directions[j, i] = 0.0
            directions[j, 0] = 1.0
    return steered


@njit(cache=True)
def moving_is_clear(x, u, dt, upper, centers_next, keepout, v):
    """Whether :func:`~ergocover.control.safety.moving.filter_step_moving` keeps every step.

    Parameters
    ----------
    x, u
        ``(N, n)`` positions and bounded controls.
    dt
        Step length.
    upper
        Upper corner of the domain.
    centers_next, keepout
        ``(M, n)`` obstacle centres one step later and ``(M,)`` keep-out radii.
    v
        ``(N, n)``: receives the controls reflected at the walls (the filter's first step,
        the same primitive, so the same bits).

    Returns
    -------
    bool
        ``True`` when every reflected step ends in the box and clear of every keep-out ball
        at ``t + dt`` by more than ``1e-12`` (relative), so the filter returns ``v`` as it
        is; ``False``: run the filter.
    """
    v[:] = static.reflect(x, u, dt, upper)
    n_agents, ndim = x.shape
    n_obs = centers_next.shape[0]
    if n_obs == 0:
        return True
    for j in range(n_agents):
        for i in range(ndim):
            e = x[j, i] + v[j, i] * dt
            if not (e >= 0.0 and e <= upper[i]):
                return False
        for m in range(n_obs):
            d2 = 0.0
            for i in range(ndim):
                e = x[j, i] + v[j, i] * dt - centers_next[m, i]
                d2 += e * e
            if not math.sqrt(d2) - keepout[m] > 1e-12 * keepout[m]:
                return False
    return True


@njit(cache=True)
def pairs_are_apart(x, u, dt, keep):
    """Whether the pair filter of :mod:`~ergocover.control.safety.team` has nothing to do.

    Parameters
    ----------
    x, u
        ``(N, n)`` positions and velocities for a step of ``dt``.
    dt
        Step length.
    keep
        The filter's (inflated) keep-out distance.

    Returns
    -------
    bool
        ``True`` when every pair is at least ``keep + 2 max_j |u_j| dt`` apart, so that no
        pair is a candidate of the filter. A cell grid finds the pairs in linear time,
        stopping at the first pair that is closer.
    """
    n_agents, ndim = x.shape
    top = 0.0
    for j in range(n_agents):
        s = 0.0
        for i in range(ndim):
            s += u[j, i] * u[j, i]
        top = max(top, s)
    bound = keep + 2.0 * math.sqrt(top) * dt
    return _apart(x, bound * bound * (1.0 + 1e-12))


@njit(cache=True)
def closest_pair(points, n_team, keep, r0, span, slack):
    """:func:`~ergocover.sim.engine.closest_pair`, compiled: the same search (the radius
    doubles from ``r0`` until a pair is closer than it, or it exceeds ``span``) on the
    kernel's cell grid, the same distances (``sqrt`` of the sum of squares in order), so the
    same result bit for bit.

    Parameters
    ----------
    points
        ``(P, n)``: the ``n_team`` agents of the team first, then parked agents.
    n_team
        Agents of the team; two parked agents are not a pair.
    keep
        Keep-out distance (``0``: none).
    r0, span
        The first search radius and the diameter of the points' bounding box.
    slack
        The numpy search's relative slack on ``r^2`` (``PREFILTER_SLACK``).

    Returns
    -------
    tuple
        The smallest distance (``inf`` without a pair) and how many points have a partner
        closer than ``keep``.
    """
    total, n = points.shape
    r = r0
    while True:
        pa, pb = _close_pairs(points, r * r * slack)
        # the distance of every listed pair with a team member (inf for two parked agents)
        dist = np.full(pa.size, np.inf)
        for k in range(pa.size):
            a = pa[k]
            b = pb[k]
            if a >= n_team and b >= n_team:
                continue
            q = (points[a, 0] - points[b, 0]) * (points[a, 0] - points[b, 0])
            for i in range(1, n):
                e = points[a, i] - points[b, i]
                q += e * e
            dist[k] = math.sqrt(q)
        best = dist.min() if dist.size else np.inf
        if best < r or r > span:
            break
        r *= 2.0
    below = 0
    if keep > 0.0 and best < keep:
        hit = np.zeros(total, dtype=np.bool_)
        for k in range(pa.size):
            if dist[k] < keep:
                hit[pa[k]] = True
                hit[pb[k]] = True
        for j in range(total):
            if hit[j]:
                below += 1
    return best, below


@njit(cache=True)
def block_clearance(x, centers, radii):
    """The engine's obstacle bookkeeping of a block of steps, compiled.

    Parameters
    ----------
    x
        ``(T, N, n)`` positions of ``T`` steps.
    centers
        ``(T, M, n)`` or ``(1, M, n)`` obstacle centres.
    radii
        ``(M,)`` obstacle radii.

    Returns
    -------
    tuple
        Per step the smallest ``|x_j - c_m| - r_m`` ``(T,)``, and the samples (agent-steps)
        with ``|x_j - c_m|^2 < r_m^2`` for some obstacle.
    """
    n_steps, n_agents, ndim = x.shape
    n_obs = radii.shape[0]
    per = np.full(n_steps, np.inf)
    near2 = np.empty(n_obs)
    inside = 0
    for t in range(n_steps):
        c = centers[t] if centers.shape[0] > 1 else centers[0]
        near2[:] = np.inf
        for j in range(n_agents):
            hit = False
            for m in range(n_obs):
                d2 = (x[t, j, 0] - c[m, 0]) * (x[t, j, 0] - c[m, 0])
                for i in range(1, ndim):
                    e = x[t, j, i] - c[m, i]
                    d2 += e * e
                near2[m] = min(near2[m], d2)
                if d2 < radii[m] * radii[m]:
                    hit = True
            if hit:
                inside += 1
        for m in range(n_obs):
            per[t] = min(per[t], math.sqrt(near2[m]) - radii[m])
    return per, inside


@njit(cache=True)
def block_agent_distances(x, n_team, keep):
    """The engine's pair bookkeeping of a block of steps for a small team, compiled.

    Parameters
    ----------
    x
        ``(T, P, n)``: the ``n_team`` agents of the team first, then parked agents.
    n_team
        Agents of the team; two parked agents are not a pair.
    keep
        Keep-out distance (``0``: none).

    Returns
    -------
    tuple
        Per step the smallest distance between two points ``(T,)``, and the point-steps whose
        nearest partner is closer than ``keep``.
    """
    n_steps, total, ndim = x.shape
    per = np.full(n_steps, np.inf)
    below = 0
    for t in range(n_steps):
        for a in range(total):
            best = np.inf
            for b in range(total):
                if b == a or (a >= n_team and b >= n_team):
                    continue
                d2 = (x[t, a, 0] - x[t, b, 0]) * (x[t, a, 0] - x[t, b, 0])
                for i in range(1, ndim):
                    e = x[t, a, i] - x[t, b, i]
                    d2 += e * e
                best = min(best, d2)
            d = math.sqrt(best)
            per[t] = min(per[t], d)
            if keep > 0.0 and d < keep:
                below += 1
    return per, below


@njit(cache=True)
def _apart(x, bound_sq):
    """Whether every pair of rows of ``x`` is at least ``sqrt(bound_sq)`` apart (cell grid)."""
    if x.shape[0] < 2:
        return True
    none = np.empty(0, dtype=np.int64)
    return _pair_scan(x, bound_sq, none, none, True) == 0
