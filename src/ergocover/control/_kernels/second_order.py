"""The compiled step of the second-order (bounded-force) controller (numba).

One call computes, for a measured state that needs none of the guard's interventions, what
:meth:`~ergocover.control.second_order.SecondOrderController.step` computes before its pair
filter:

* the harmonic sums (eq. 5, 16) with the first-order kernel's tables and products
  (:func:`~ergocover.control._kernels.first_order.tables`,
  :func:`~ergocover.control._kernels.first_order.spectral2`);
* the force of eq. 21 with its deterministic fallback;
* the band test, the frozen orientations ``p_j`` and the tracking law of eq. 30 with the speed
  scaling of eq. 31 (the unit field is the primitive both backends compile,
  :func:`~ergocover.geometry.fields.unit_field_components`; its Jacobian and ``s``, ``s'`` are
  loops over the same formulas as :func:`~ergocover.geometry.fields.unit_field_jacobian` and
  :class:`~ergocover.control.speed_scaling.SpeedScaling`);
* the cut to ``F_max`` (:func:`~ergocover.control.safety.static.clip_to_bound`, the primitive)
  and the braking filter's proposal, half-way blend and braking
  (:func:`~ergocover.control.safety.braking.braking_filter`; the segment test is
  :func:`~ergocover.control.safety.braking.segment_safe` for one agent, on the shared
  :func:`~ergocover.control.safety.braking.braking_length`).

It hands back to numpy, so that every rare branch has one implementation:

* *before* it changes anything (status 1) when the state is not plainly clear (an agent in a
  keep-out margin, inside, outside the box, faster than the cap, or whose braking from the
  measured state enters a static keep-out ball or leaves the box): the guard's cases;
* *after* the law (status 2) when, among moving obstacles, neither the proposal, the blend nor
  braking is clear for some agent: the controller then runs the numpy braking filter, with its
  escape fan, on the law's controls.

:func:`team_is_apart` is the "nothing to do" test of the second-order pair filter. The numpy
step and this one agree per step to rounding (``tests/control/test_kernels.py``).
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
from numba.extending import register_jitable
from numpy.typing import NDArray

from ergocover.control import avoidance
from ergocover.control._kernels import checks, state
from ergocover.control._kernels import first_order as _numba
from ergocover.control.blocks import BlockRecord
from ergocover.control.safety import braking, static
from ergocover.core import _tolerances
from ergocover.core.metric import advance_clock
from ergocover.geometry import fields

register_jitable(braking.braking_length)

FloatArray = NDArray[np.float64]

_BRAKE_TOL = _tolerances.BRAKE_TOL
_MEASURED_SLACK = _tolerances.MEASURED_BRAKE_SLACK
_PAIR_INFLATE = _tolerances.PAIR_INFLATE
_HEAD_ON_TOL = _tolerances.HEAD_ON_TOL


def _sources_hash() -> int:
    """A hash of the sources this module compiles from other modules (see ``_numba``)."""
    files = {inspect.getsourcefile(fn) for fn in _numba.PRIMITIVES}
    files |= {inspect.getsourcefile(m) for m in (braking, _numba, checks, state, _tolerances)}
    digest = hashlib.sha256()
    for name in sorted(f for f in files if f is not None):
        digest.update(Path(name).read_bytes())
    return int(digest.hexdigest()[:15], 16)


@register_jitable
def _segment_clear(start, vel, f_max, dt, upper, centers, keepout, speeds, moving, tol, measured):
    """:func:`~ergocover.control.safety.braking.segment_safe` for one agent ``(n,)``, with the
    allowance ``tol``; ``measured``: the guard's test of a measured state, which leaves out the
    obstacles that move (as :func:`~ergocover.control.safety.braking.braking_path_clear`)."""
    n = start.shape[0]
    s2 = 0.0
    for i in range(n):
        s2 += vel[i] * vel[i]
    speed = math.sqrt(s2)
    dist = braking.braking_length(speed, f_max, dt)
    div = speed if speed > 0 else 1.0
    for i in range(n):
        vh = vel[i] / div
        end = start[i] + dist * vh
        low_ok = (vh >= 0 and start[i] >= 0) or end >= tol
        high_ok = (vh <= 0 and start[i] <= upper[i]) or end <= upper[i] - tol
        if not (low_ok and high_ok):
            return False
    horizon = dt * (math.floor(speed / (f_max * dt)) + 1.0) + dt
    for m in range(centers.shape[0]):
        if measured and moving and speeds[m] > 0:
            continue
        along = 0.0
        for i in range(n):
            along += (start[i] - centers[m, i]) * (vel[i] / div)
        s = min(max(-along, 0.0), dist)
        d2 = 0.0
        for i in range(n):
            c = (start[i] - centers[m, i]) + s * (vel[i] / div)
            d2 += c * c
        need = keepout[m] + (tol if along < 0 else 0.0)
        if moving and not measured:
            need = need + speeds[m] * horizon
        if not math.sqrt(d2) >= need:
            return False
    return True


@register_jitable
def _track(r, p, vel, rel, s_star, epsilon, v_cap, gain, fh, jac, out):
    """Eq. 30-31 for one agent: ``K (s F_hat - v) + D(s F_hat) (v - c')`` into ``out``.

    The formulas of :func:`~ergocover.control.speed_scaling.scaled_field` and
    :func:`~ergocover.geometry.fields.unit_field_jacobian`, in their order of operations.
    """
    n = r.shape[0]
    rr = 0.0
    pr = 0.0
    for i in range(n):
        rr += r[i] * r[i]
        pr += r[i] * p[i]
    dist = math.sqrt(rr)
    # one point as a (n, 1) column: the layout the blend compiles the primitive for
    col_r = np.empty((n, 1))
    col_p = np.empty((n, 1))
    for i in range(n):
        col_r[i, 0] = r[i]
        col_p[i, 0] = p[i]
    unit = fields.unit_field_components(col_r, col_p)
    for i in range(n):
        fh[i] = unit[i, 0]
    # the Jacobian (I - F_hat F_hat^T) D F / |F| of the raw field F (zero head-on)
    lam = 1.0 if pr >= 0 else 0.0
    f = np.empty(n)
    fn2 = 0.0
    for i in range(n):
        f[i] = max(pr, 0.0) * r[i] - p[i] * rr
        fn2 += f[i] * f[i]
    fn = math.sqrt(fn2)
    ok = fn > _HEAD_ON_TOL * rr
    safe = fn if ok else 1.0
    g = np.empty(n)
    for i in range(n):
        g[i] = f[i] / safe
    df = np.empty((n, n))
    for i in range(n):
        for k in range(n):
            eye = pr if i == k else 0.0
            df[i, k] = lam * (r[i] * p[k] + eye) - 2.0 * (p[i] * r[k])
    for i in range(n):
        for k in range(n):
            if not ok:
                jac[i, k] = 0.0
                continue
            acc = 0.0
            for q in range(n):
                proj = (1.0 if i == q else 0.0) - g[i] * g[q]
                acc += proj * df[q, k]
            jac[i, k] = acc / safe
    den = 1.0 + epsilon * dist
    raw = s_star * dist / den
    if raw >= v_cap:
        s = v_cap
        slope = 0.0
    else:
        s = raw
        slope = s_star / (den * den)
    rdiv = dist if dist > 0 else 1.0
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += ((slope * fh[i]) * (r[k] / rdiv) + s * jac[i, k]) * rel[k]
        out[i] = gain * (s * fh[i] - vel[i]) + acc


@register_jitable
def _declines(x, v, dyn, world, n_obs):
    """Whether the compiled step declines the state (the numpy path takes it): the guard has
    something to do (conservative, as ``_numba.state_is_clear``), or the speed cap, or braking
    from the measured state runs into a static keep-out ball or a wall (a stricter test than
    the numpy guard's, which raises for the obstacles themselves)."""
    centers = world.centers[:n_obs]
    if not _numba.state_is_clear(x, centers, world.keepout[:n_obs], dyn.upper):
        return True
    cap_sq = (dyn.v_cap * (1.0 + 1e-9)) ** 2
    for j in range(x.shape[0]):
        s2 = 0.0
        for i in range(x.shape[1]):
            s2 += v[j, i] * v[j, i]
        if s2 > cap_sq:
            return True
    slack = 0.5 * _MEASURED_SLACK * np.max(dyn.upper)
    for j in range(x.shape[0]):
        if not _segment_clear(
            x[j],
            v[j],
            dyn.f_max,
            dyn.dt,
            dyn.upper,
            centers,
            world.keepout,
            world.speeds,
            world.moving,
            -slack,
            True,
        ):
            return True
    return False


@register_jitable
def _towards_centre(x, v, b, dyn, u, counts):
    """Eq. 21, ``u_j = -F_max (c v_j + B_j) / |c v_j + B_j|``; where it vanishes, towards the
    domain's centre (counted as a fallback)."""
    n_agents, n = x.shape
    upper = dyn.upper
    w = np.empty(n)
    for j in range(n_agents):
        w2 = 0.0
        for i in range(n):
            w[i] = dyn.damping * v[j, i] + b[j, i]
            w2 += w[i] * w[i]
        norm = math.sqrt(w2)
        if norm > 0:
            for i in range(n):
                u[j, i] = -dyn.f_max * w[i] / norm
        else:
            counts[0] += 1
            d2 = 0.0
            for i in range(n):
                d2 += (0.5 * upper[i] - x[j, i]) ** 2
            dn = math.sqrt(d2)
            for i in range(n):
                inward = (0.5 * upper[i] - x[j, i]) / dn if dn > 0 else 1.0 / math.sqrt(n)
                u[j, i] = dyn.f_max * inward


@register_jitable
def _track_nearest(x, v, b, dyn, world, n_obs, p_state, tracked, u, counts):
    """The velocity-field tracking (Conner et al.) of the nearest circle within its influence,
    on the agents near one: its orientation frozen when tracking starts (``p_state``,
    ``tracked`` updated in place), the tracking control in ``u``."""
    n_agents, n = x.shape
    centers = world.centers
    keepout = world.keepout
    p_now, _ = avoidance.ergodic_direction(b)
    r = np.empty(n)
    rel = np.empty(n)
    fh = np.empty(n)
    jac = np.empty((n, n))
    row = np.empty(n)
    for j in range(n_agents):
        best = np.inf
        which = -1
        for m in range(n_obs):
            d2 = 0.0
            for i in range(n):
                e = x[j, i] - centers[m, i]
                d2 += e * e
            d = math.sqrt(d2)
            if d < world.influence[m] and d - keepout[m] < best:
                best = d - keepout[m]
                which = m
        if which < 0:
            tracked[j] = -1
            continue
        if tracked[j] < 0:
            for i in range(n):
                p_state[j, i] = p_now[j, i]
        tracked[j] = which
        counts[1] += 1
        for i in range(n):
            r[i] = x[j, i] - centers[which, i]
            rel[i] = v[j, i] - world.vel[which, i] if world.moving else v[j, i]
        s_star = world.s_star[which]
        _track(r, p_state[j], v[j], rel, s_star, dyn.epsilon, dyn.v_cap, dyn.gain, fh, jac, row)
        for i in range(n):
            u[j, i] = row[i]


@register_jitable
def _cut_to_bound(u, f_max, counts, request):
    """Count the requests above ``F_max``, keep the largest in ``request[0]`` and cut ``u`` to
    the bound (eq. 24)."""
    top = request[0]
    for j in range(u.shape[0]):
        s2 = 0.0
        for i in range(u.shape[1]):
            s2 += u[j, i] * u[j, i]
        norm = math.sqrt(s2)
        top = max(top, norm)
        if norm > f_max * (1.0 + 1e-12):
            counts[2] += 1
    request[0] = top
    u[:, :] = static.clip_to_bound(u, f_max)


@register_jitable
def _clear(start, vel, dyn, world, n_obs):
    """Whether braking from ``start`` at ``vel`` keeps clear (``_segment_clear``, the step's
    tolerance)."""
    return _segment_clear(
        start,
        vel,
        dyn.f_max,
        dyn.dt,
        dyn.upper,
        world.centers[:n_obs],
        world.keepout,
        world.speeds,
        world.moving,
        _BRAKE_TOL,
        False,
    )


@register_jitable
def _braking_filter(x, v, u, dyn, world, n_obs, out, counts):
    """The braking filter on the law's ``u``: per agent the proposal (speed-capped), else the
    half-way blend, else braking, into ``out``; returns 2 when only the numpy escape fan can
    keep an agent clear of a moving circle, else 0."""
    n_agents, n = x.shape
    dt = dyn.dt
    start = np.empty(n)
    v_next = np.empty(n)
    v_brake = np.empty(n)
    v_mid = np.empty(n)
    status = 0
    cut = dyn.f_max * dt
    for j in range(n_agents):
        s2 = 0.0
        for i in range(n):
            start[i] = x[j, i] + v[j, i] * dt
            v_next[i] = v[j, i] + u[j, i] * dt
            s2 += v_next[i] * v_next[i]
        speed = math.sqrt(s2)
        if speed > dyn.v_cap:
            counts[4] += 1
            scale = dyn.v_cap / speed
            for i in range(n):
                v_next[i] = v_next[i] * scale
        if _clear(start, v_next, dyn, world, n_obs):
            for i in range(n):
                out[j, i] = (v_next[i] - v[j, i]) / dt
            continue
        counts[3] += 1
        s2 = 0.0
        for i in range(n):
            s2 += v[j, i] * v[j, i]
        vs = math.sqrt(s2)
        brake_speed = min(cut, vs)
        factor = brake_speed / (vs if vs > 0 else 1.0)
        for i in range(n):
            v_brake[i] = 0.0 if vs <= cut else v[j, i] - factor * v[j, i]
            v_mid[i] = 0.5 * (v_next[i] + v_brake[i])
        if _clear(start, v_mid, dyn, world, n_obs):
            for i in range(n):
                out[j, i] = (v_mid[i] - v[j, i]) / dt
            continue
        if world.moving and not _clear(start, v_brake, dyn, world, n_obs):
            for m in range(n_obs):
                if world.speeds[m] > 0:
                    status = 2  # the numpy filter's escape fan
        for i in range(n):
            out[j, i] = (v_brake[i] - v[j, i]) / dt
    if status == 0:
        out[:, :] = static.clip_to_bound(out, dyn.f_max)
    return status


def _entry_points(token: int):
    """The cached entry points; ``token`` keys the cache by the sources they compile."""

    def step(x, v, spec, mu, traj, agent_time, dyn, world, p_state, tracked, u, out, counts, req):
        """One second-order step up to the pair filter; returns the status (module doc).

        ``spec``, ``dyn`` and ``world`` are the team's
        :class:`~ergocover.control._kernels.state.Spectral`,
        :class:`~ergocover.control._kernels.state.Dynamics` and
        :class:`~ergocover.control._kernels.state.Circles`. ``u`` receives the law's
        controls cut to ``F_max``, ``out`` the braking filter's; ``counts`` = [fallback,
        tracking, force cuts, filter acted, speed caps] and ``req[0]`` the largest request
        so far.
        """
        counts[:] = 0
        if token < 0:  # never; see _sources_hash
            return -1
        n_obs = world.centers.shape[0] if world.use_avoid else 0
        if _declines(x, v, dyn, world, n_obs):
            return 1
        _numba.harmonics(x, spec, mu, traj, agent_time, dyn.dt)
        _towards_centre(x, v, spec.b, dyn, u, counts)
        if n_obs:
            _track_nearest(x, v, spec.b, dyn, world, n_obs, p_state, tracked, u, counts)
        _cut_to_bound(u, dyn.f_max, counts, req)
        return _braking_filter(x, v, u, dyn, world, n_obs, out, counts)

    return numba.njit(cache=True)(step)


_step = _entry_points(_sources_hash())


@numba.njit(cache=True)
def team_is_apart(x, v, f_max, dt, keep):
    """Whether :func:`~ergocover.control.safety.team.second_order_team_filter` has nothing to do.

    Parameters
    ----------
    x, v
        ``(N, n)`` positions and velocities.
    f_max, dt
        Force bound and step.
    keep
        The filter's (inflated) keep-out distance.

    Returns
    -------
    bool
        ``True`` when every pair is at least ``keep + 2 max_j reach_j`` apart (by a relative
        ``1e-12`` on the squares), with the filter's reach ``|v| dt + D(|v| + F_max dt)``: no
        pair is then a candidate of the filter. A cell grid, stopping at the first closer pair.
    """
    n_agents, n = x.shape
    top = 0.0
    for j in range(n_agents):
        s2 = 0.0
        for i in range(n):
            s2 += v[j, i] * v[j, i]
        speed = math.sqrt(s2)
        top = max(top, speed * dt + braking.braking_length(speed + f_max * dt, f_max, dt))
    bound = keep + 2.0 * top
    return _numba._apart(x, bound * bound * (1.0 + 1e-12))


@numba.njit(cache=True)
def pairs_are_safe(x, v, u, f_max, dt, keep):
    """Whether the second-order pair filter returns ``u`` unchanged (no parked agents).

    The filter's first round, compiled: the candidate pairs (``|r| < keep + reach_a +
    reach_b``, with a relative slack of ``1e-12`` that only adds candidates), each agent's
    path (this step, then full braking from ``v + u dt``, :func:`~ergocover.control.safety.
    team.braking_path`) and the closest approach of each candidate pair over the segments of
    its relative path (:func:`~ergocover.control.safety.team.segment_distance`). ``True``
    when every candidate pair stays at least ``min(keep, |r|) (1 + 1e-12)`` apart (a pair
    measured closer than ``keep`` may not come closer): then no pair is bad in the filter's
    first round and it returns the controls as they are. ``False``: run the filter.

    Parameters
    ----------
    x, v
        ``(N, n)`` positions and velocities (a state that satisfies the pairwise invariant).
    u
        ``(N, n)`` obstacle-safe proposals, ``|u| <= f_max``.
    f_max, dt
        Force bound and step.
    keep
        The filter's (inflated) keep-out distance.
    """
    n_agents, n = x.shape
    if n_agents < 2:
        return True
    reach = np.empty(n_agents)
    top = 0.0
    fastest = 0.0
    for j in range(n_agents):
        s2 = 0.0
        for i in range(n):
            s2 += v[j, i] * v[j, i]
        speed = math.sqrt(s2)
        reach[j] = speed * dt + braking.braking_length(speed + f_max * dt, f_max, dt)
        top = max(top, reach[j])
        fastest = max(fastest, speed + f_max * dt)
    radius = keep + 2.0 * top
    pa, pb = _numba._close_pairs(x, radius * radius * (1.0 + 1e-12))
    if pa.size == 0:
        return True
    # every agent's path: x, x + v dt, then braking from v + u dt until at rest
    steps = int(math.floor(fastest / (f_max * dt))) + 2
    path = np.empty((steps + 2, n_agents, n))
    cut = f_max * dt
    vel = np.empty(n)
    for j in range(n_agents):
        for i in range(n):
            path[0, j, i] = x[j, i]
            path[1, j, i] = x[j, i] + v[j, i] * dt
            vel[i] = v[j, i] + u[j, i] * dt
        for k in range(steps):
            for i in range(n):
                path[k + 2, j, i] = path[k + 1, j, i] + vel[i] * dt
            s2 = 0.0
            for i in range(n):
                s2 += vel[i] * vel[i]
            vs = math.sqrt(s2)
            factor = min(cut, vs) / (vs if vs > 0 else 1.0)
            for i in range(n):
                vel[i] = 0.0 if vs <= cut else vel[i] - factor * vel[i]
    r = np.empty(n)
    w = np.empty(n)
    for c in range(pa.size):
        ja = pa[c]
        jb = pb[c]
        q = 0.0
        for i in range(n):
            e = x[ja, i] - x[jb, i]
            q += e * e
        bound = keep + reach[ja] + reach[jb]
        if not q < bound * bound * (1.0 + 1e-12):
            continue
        # the filter's limit: the keep-out, or for a pair already closer, its distance now
        floor = min(keep, math.sqrt(q)) * (1.0 + 1e-12)
        for k in range(steps + 1):
            ww = 0.0
            rw = 0.0
            for i in range(n):
                r[i] = path[k, ja, i] - path[k, jb, i]
                w[i] = (path[k + 1, ja, i] - path[k + 1, jb, i]) - r[i]
                ww += w[i] * w[i]
                rw += r[i] * w[i]
            tau = -rw / ww if ww > 0.0 else 0.0
            tau = min(max(tau, 0.0), 1.0)
            d2 = 0.0
            for i in range(n):
                e = r[i] + tau * w[i]
                d2 += e * e
            if not math.sqrt(d2) >= floor:
                return False
    return True


class SecondOrderBuffers:
    """The work buffers of the compiled second-order step for a fixed number of agents.

    Parameters
    ----------
    basis
        The Fourier basis.
    n_agents
        The number of agents of every step.
    """

    def __init__(self, basis: Any, n_agents: int) -> None:
        self.n_agents = n_agents
        n = basis.ndim
        self.modes = basis.modes
        self.spec = state.spectral_buffers(basis, n_agents)
        self.upper = np.ascontiguousarray(basis.domain.upper, dtype=np.float64)
        self.counts = np.zeros(5, dtype=np.int64)
        self.request = np.zeros(1)
        self.no_p = np.zeros((n_agents, n))
        self.no_tracked = np.full(n_agents, -1, dtype=np.int64)


def step(
    buf: SecondOrderBuffers,
    x: FloatArray,
    v: FloatArray,
    trajectory_sum: FloatArray,
    mu: FloatArray,
    agent_time: float,
    params: tuple[Any, ...],
    geometry: tuple[Any, ...],
    p_state: FloatArray,
    tracked: NDArray[np.int64],
    max_request: float,
) -> tuple[int, FloatArray, FloatArray]:
    """One compiled step (see the module docstring) on the caller's arrays.

    Parameters
    ----------
    buf
        The buffers for this team size.
    x, v
        Validated, finite positions and velocities ``(N, n)``.
    trajectory_sum
        The metric's sums (C-contiguous); this step's ``dt sum_j f_k(x_j)`` is added in place
        unless the status is 1.
    mu
        Target coefficients.
    agent_time
        Agent-time after this step.
    params
        ``(dt, f_max, damping, gain, v_cap, epsilon)``.
    geometry
        ``(centers, keepout, influence, s_star, obstacle_velocities, speeds, moving,
        use_avoid)``: the circles, their velocities and speeds (zeros when static),
        whether they move, and whether the law avoids them.
    p_state, tracked
        The frozen orientations ``(N, n)`` and tracked obstacles ``(N,)``, updated in place.
    max_request
        The largest request so far.

    Returns
    -------
    tuple
        ``(status, u_law, u)``: the law's controls cut to ``F_max`` and the filtered ones
        (new arrays); ``buf.counts`` and ``buf.request`` hold this step's counts.
    """
    n_agents, n = x.shape
    m = buf.modes
    u = np.empty((n_agents, n))
    out = np.empty((n_agents, n))
    buf.request[0] = max_request
    status = _step(
        x if x.flags.c_contiguous else np.ascontiguousarray(x),
        v if v.flags.c_contiguous else np.ascontiguousarray(v),
        buf.spec,
        np.ascontiguousarray(mu).reshape(m, -1),
        trajectory_sum.reshape(m, -1),  # a view: the sums are updated in place
        agent_time,
        state.dynamics(params, buf.upper),
        state.circles(geometry),
        p_state,
        tracked,
        u,
        out,
        buf.counts,
        buf.request,
    )
    return int(status), u, out


def _block_entry(token: int):
    """The compiled block of second-order steps; ``token`` keys the cache (``_entry_points``)."""

    def block(
        x, v, steps, spec, met, dyn, world, mot, p_state, tracked, bufs, pair_keep, recs, saves
    ):
        """Up to ``steps`` second-order steps among circles with their records.

        Each step is the per-step path's when the compiled step takes it whole (status 0)
        and the pair filter has nothing to do (:func:`team_is_apart` on the measured state,
        else :func:`pairs_are_safe` on the step's controls; a step that fails it is undone):
        the same kernel, the same Euler step (``x + v dt``, then ``v + u dt``), the
        same record. The loop stops *before* any other step (the caller takes it on the full
        path) and *after* the record that fills the record window. Returns
        ``(steps done, k)``.

        The state comes in the named tuples of :mod:`~ergocover.control._kernels.state`
        (``spec``, ``met``, ``dyn``, ``world``, ``mot``, ``recs``); ``bufs`` is ``(u, out,
        counts, request, total)`` and ``saves`` ``(traj_save, p_save, tracked_save)``, what a
        step undone restores. Among moving obstacles (``mot.moving``) step ``s`` takes the
        centres ``mot.now[s]``, their velocities ``mot.vel[s]`` and speeds
        ``mot.speeds[s]``, and records ``mot.next[s]``; a step the compiled step hands to the
        numpy escape fan (status 2) is undone.
        """
        if token < 0:  # never; see _sources_hash
            return 0, recs.k
        u, out, counts, request, total = bufs
        traj_save, p_save, tracked_save = saves
        traj = met.traj
        dt = dyn.dt
        n_agents = x.shape[0]
        moving = mot.moving
        agent_time = met.clock[0]
        time = met.clock[1]
        # SecondOrderController._check_pairs' floor (keep-out (1 - 1e-9)), from the inflated
        # keep-out, a little above it: the block never keeps a step the per-step path warns on
        floor = pair_keep / _PAIR_INFLATE * (1.0 - 1e-9) * (1.0 + 1e-12)
        floor_sq = floor * floor * (1.0 + 1e-12)
        k = recs.k
        s = 0
        while s < steps:
            if not (_numba._finite(x) and _numba._finite(v)):
                break
            here = world
            if moving:
                here = state.Circles(
                    mot.now[s],
                    world.keepout,
                    world.influence,
                    world.s_star,
                    mot.vel[s],
                    mot.speeds[s],
                    world.moving,
                    world.use_avoid,
                )
            # a measured pair closer than the keep-out: the per-step path warns about it
            if pair_keep > 0.0 and n_agents > 1 and not _numba._apart(x, floor_sq):
                break
            near = (
                pair_keep > 0.0
                and n_agents > 1
                and not team_is_apart(x, v, dyn.f_max, dt, pair_keep)
            )
            request_was = request[0]
            if near or moving:  # the step may yet need numpy: keep what it changes
                traj_save[:, :] = traj
                p_save[:, :] = p_state
                tracked_save[:] = tracked
            step_time = agent_time + met.n_dt
            status = _step(
                x,
                v,
                spec,
                met.mu,
                traj,
                step_time,
                dyn,
                here,
                p_state,
                tracked,
                u,
                out,
                counts,
                request,
            )
            if status == 1:  # declined before changing anything
                break
            if status == 2 or (near and not pairs_are_safe(x, v, out, dyn.f_max, dt, pair_keep)):
                # the escape fan or the pair filter acts: undo the step's law, the caller takes
                # the full path
                traj[:, :] = traj_save
                p_state[:, :] = p_save
                tracked[:] = tracked_save
                request[0] = request_was
                break
            agent_time, time = advance_clock(agent_time, time, met.n_dt, dt)
            for c in range(total.shape[0]):
                total[c] += counts[c]
            for j in range(n_agents):
                for i in range(x.shape[1]):
                    x[j, i] = x[j, i] + v[j, i] * dt
                    v[j, i] = v[j, i] + out[j, i] * dt
            recorded, k = _numba.keep_step(recs, met, mot, s, k, x, out, v, True, agent_time, dt)
            s += 1
            if recorded and k - recs.base == recs.cap:
                break
        met.clock[0] = agent_time
        met.clock[1] = time
        return s, k

    return numba.njit(cache=True)(block)


_block = _block_entry(_sources_hash())


def run_block(
    buf: SecondOrderBuffers,
    x: FloatArray,
    v: FloatArray,
    steps: int,
    metric: Any,
    phi: Any,
    params: tuple[Any, ...],
    geometry: tuple[Any, ...],
    p_state: FloatArray,
    tracked: NDArray[np.int64],
    max_request: float,
    pair_keep: float,
    total: NDArray[np.int64],
    rec: BlockRecord,
) -> tuple[int, int]:
    """Up to ``steps`` steps in compiled code, with their records (see ``_block``).

    Parameters
    ----------
    buf
        The buffers for this team size.
    x, v
        Positions and velocities ``(N, n)``, C-contiguous; advanced in place.
    steps
        Most steps to take.
    metric
        The controller's :class:`~ergocover.core.metric.ErgodicMetric`; its sums, agent-time
        and time advance in place.
    phi
        The controller's :class:`~ergocover.control._kernels.first_order.CompiledPhi` (its buffers).
    params, geometry
        As for :func:`step` (static circles: the velocities and speeds are zeros).
    p_state, tracked
        The frozen orientations and tracked obstacles, updated in place.
    max_request
        The largest request so far (``buf.request[0]`` holds the new one).
    pair_keep
        The pair filter's inflated keep-out (``<= 0``: no pair filter).
    total
        ``(5,)`` counts of :func:`step`, added to.
    rec
        The engine's buffers and counters: ``every, done, n_steps, k, base, cap, u_sum, r_t,
        r_pos, r_vel, r_ctl, r_phi, bx, bu, bv, brec, j0``; among moving obstacles (``moving``
        in ``geometry``) also ``c_now``, ``c_vel``, ``c_speeds`` and ``c_next`` over the
        block's steps and the centres' buffers ``r_cen`` and ``bc``.

    Returns
    -------
    tuple of int
        Steps taken and the next record index.
    """
    world = state.circles(geometry)
    dyn = state.dynamics(params, buf.upper)
    n_agents, n = x.shape
    met = state.metric_state(metric, phi, n_agents * dyn.dt)
    mot = state.motion(rec, world.centers.shape[0], n, world.moving)
    # the step's moving flag is the block's: the obstacles' motion over it is given
    world = world._replace(moving=mot.moving)
    buf.request[0] = max_request
    done, k = _block(
        x,
        v,
        steps,
        buf.spec,
        met,
        dyn,
        world,
        mot,
        p_state,
        tracked,
        (np.empty((n_agents, n)), np.empty((n_agents, n)), buf.counts, buf.request, total),
        float(pair_keep),
        state.records(rec),
        (np.empty_like(buf.spec.tmp), np.empty((n_agents, n)), np.empty(n_agents, dtype=np.int64)),
    )
    state.store_clock(metric, met)
    return int(done), int(k)


state_is_clear = _numba.state_is_clear


def measured_apart(x: FloatArray, floor: float) -> bool:
    """Whether every pair of ``x`` is at least ``floor`` apart (by a relative ``1e-12`` on the
    squares; a cell grid): no measured pair is closer than the keep-out."""
    if x.shape[0] < 2:
        return True
    return bool(_numba._apart(np.ascontiguousarray(x), floor * floor * (1.0 + 1e-12)))
