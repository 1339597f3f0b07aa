"""Discrete-time safety *between agents*: the pair filters of both orders.

Agents are balls: no two agents' centres may come closer than the keep-out distance
``D = agent_radius + agent_margin``, at any step, recorded or not, and neither may an active agent
and a parked (failed) one. The obstacle filters (:mod:`~ergocover.control.safety.static`,
:mod:`~ergocover.control.safety.moving`, :mod:`~ergocover.control.safety.braking`) act first,
agent by agent; the filters here then act on pairs. Pairs are found by the cell grid of
:func:`~ergocover.control.avoidance.agent_pairs`, in time and memory linear in the team.

**First order** (:func:`first_order_team_filter`). Each agent's obstacle-safe step ``s_j = u_j
dt`` is only ever *shortened along its own segment*, ``s_j -> alpha_j s_j`` with ``0 <= alpha_j
<= 1``: a prefix of an obstacle-safe segment is obstacle-safe, and holding (``alpha = 0``) is
always obstacle-safe among static obstacles. For a pair ``(i, j)`` the relative position moves
along the segment ``r + tau w``, ``w = alpha_i s_i - alpha_j s_j``, ``tau in [0, 1]``; the rule is
reciprocal: when that segment would enter the keep-out ball ``|r| < D``, *both* steps are scaled
by the fraction ``gamma`` at which it first touches the ball (scaling both by ``gamma`` scales
``w`` by ``gamma``, so the scaled pair is exactly at contact at worst). Scales only decrease, so
repeating until no pair is violated terminates; after a bounded number of rounds the agents of
still-violated pairs are held, which is safe for every pair whose distance is at least ``D`` now
(induction: it holds at the start, and every step keeps it).

**Second order** (:func:`second_order_team_filter`). The analogue of the obstacle braking
invariant: from the next state, the two agents' *full-braking* trajectories (Euler steps of
:func:`~ergocover.control.safety.braking.brake_velocity` until at rest) keep the distance ``D`` at
every braking step and along the segments between. If a proposal breaks this for a pair, both
agents of the pair brake instead; braking continues a trajectory already checked one step
earlier, so the invariant holds by induction. Switching to braking is absorbing, so repeating
until no pair is violated terminates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from ergocover.control.avoidance import agent_pairs
from ergocover.control.safety.braking import brake_velocity, braking_distance
from ergocover.control.safety.static import clip_to_bound
from ergocover.core._linalg import dot_last, select
from ergocover.core._tolerances import PAIR_INFLATE

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]
#: ``ok(agents, next_velocities)``: whether those agents may take those velocities (the
#: obstacle braking invariant and the speed cap), see :func:`second_order_team_filter`.
SlideCheck = Callable[[IntArray, FloatArray], BoolArray]

_INFLATE = PAIR_INFLATE
# Rounds of pairwise scaling before the agents of remaining violations are held.
_ROUNDS = 12
# Up to this many agents (and parked ones) every pair is tested; above, a cell grid.
_DENSE = 48


@dataclass(frozen=True)
class TeamFilterResult:
    """What a pair filter did in one step.

    Parameters
    ----------
    controls
        The filtered controls ``(N, n)`` (never larger than the proposals).
    acted
        Agents whose control the filter changed.
    held
        Agents held in place (first order) or braking (second order) because of a pair.
    conflicts
        Pairs left closer than ``D`` (zero unless some agents were locked).
    """

    controls: FloatArray
    acted: BoolArray
    held: BoolArray
    conflicts: int = 0


def contact_fraction(r: FloatArray, w: FloatArray, keep: float) -> FloatArray:
    """Largest ``gamma in [0, 1]`` with ``|r + tau w| >= keep`` for every ``tau in [0, gamma]``.

    Parameters
    ----------
    r
        Relative positions ``(P, n)``, each with ``|r| >= keep`` or receding.
    w
        Relative displacements over the step ``(P, n)``.
    keep
        The keep-out distance.

    Returns
    -------
    numpy.ndarray
        ``(P,)``: 1 where the relative segment never enters the ball, the fraction of first
        contact where it does, and 0 where the pair is already at contact and approaching.
    """
    rw = dot_last(r, w)
    ww = dot_last(w, w)
    rr = dot_last(r, r)
    c = rr - keep * keep
    disc = rw * rw - ww * c
    approaching = rw < 0.0
    # first root of |w|^2 tau^2 + 2 (r.w) tau + c = 0, when the segment approaches the ball:
    # (-rw - root)/ww in the stable form c/(-rw + root); an approaching pair has -rw + root > 0
    root = np.sqrt(np.maximum(disc, 0.0))
    den = -rw + root
    some = (ww > 0.0) & (den > 0.0)
    tau = select(some, c / select(some, den, 1.0), np.inf)
    hits = approaching & (disc > 0.0) & (tau < 1.0)
    gamma = select(hits, np.minimum(np.maximum(tau, 0.0), 1.0), 1.0)
    return np.asarray(select(approaching & (c <= 0.0), 0.0, gamma))


def segment_distance(r: FloatArray, w: FloatArray) -> FloatArray:
    """``min over tau in [0, 1] of |r + tau w|`` for each row, ``(P,)``.

    Parameters
    ----------
    r
        Start of each relative segment ``(P, n)``.
    w
        Its displacement ``(P, n)``.

    Returns
    -------
    numpy.ndarray
        The distance of the closest point of each segment to the origin.
    """
    ww = dot_last(w, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(ww > 0.0, -dot_last(r, w) / ww, 0.0)
    tau = np.clip(tau, 0.0, 1.0)
    closest = r + tau[:, None] * w
    return np.asarray(np.sqrt(dot_last(closest, closest)))


@lru_cache(maxsize=64)
def _all_pairs(n_points: int) -> tuple[IntArray, IntArray]:
    """Every unordered pair of ``n_points`` points (small teams compare all pairs)."""
    a, b = np.triu_indices(n_points, k=1)
    return a.astype(np.intp), b.astype(np.intp)


def pairs_are_apart(positions: FloatArray, controls: FloatArray, dt: float, keep: float) -> bool:
    """Whether the pair filter has nothing to do: every pair at least ``keep + 2 max |u| dt``.

    The numpy twin of the compiled test
    (:func:`ergocover.control._kernels.first_order.pairs_are_apart`)
    for small teams (up to :data:`_DENSE` agents: every pair at once). Such a pair cannot be a
    candidate of :func:`first_order_team_filter`, so skipping the filter changes nothing.

    Parameters
    ----------
    positions, controls
        ``(N, n)`` positions and velocities for a step of ``dt``.
    dt
        Step length.
    keep
        The filter's (inflated) keep-out distance.

    Returns
    -------
    bool
        ``True`` when every pair is that far apart; ``False`` when some pair is not, and for
        larger teams (the caller runs the filter, whose cell grid finds the candidates).
    """
    n_points = positions.shape[0]
    if n_points < 2:
        return True
    if n_points > _DENSE:
        return False
    a, b = _all_pairs(n_points)
    r = positions[a] - positions[b]
    top = float(np.sqrt(dot_last(controls, controls).max()))
    bound = keep + 2.0 * top * dt
    return bool(dot_last(r, r).min() >= bound * bound * (1.0 + 1e-12))


def _candidate_pairs(
    points: FloatArray, reach: FloatArray, keep: float, upper: FloatArray, n_moving: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """Pairs that could come closer than ``keep``: ``|r| < keep + reach_a + reach_b``.

    Only pairs with a moving member (index ``< n_moving``) are returned, with their relative
    positions ``r = points[a] - points[b]``. Up to :data:`_DENSE` points every pair is
    tested; above, the cell grid of :func:`~ergocover.control.avoidance.agent_pairs` finds
    the candidates in linear time and memory.
    """
    n_points = points.shape[0]
    if n_points <= _DENSE:
        a, b = _all_pairs(n_points)
        r = points[a] - points[b]
    else:
        a, b, r, _ = agent_pairs(points, keep + 2.0 * float(reach.max()), upper)
    bound = keep + reach[a] + reach[b]
    keep_pair = (dot_last(r, r) < bound * bound) & ((a < n_moving) | (b < n_moving))
    if keep_pair.all():
        return a, b, r
    return a[keep_pair], b[keep_pair], r[keep_pair]


def first_order_team_filter(
    positions: FloatArray,
    controls: FloatArray,
    dt: float,
    keepout: float,
    upper: FloatArray,
    parked: FloatArray | None = None,
    locked: BoolArray | None = None,
) -> TeamFilterResult:
    """Shorten first-order steps until no pair of agents comes closer than ``keepout``.

    Parameters
    ----------
    positions
        Agent positions ``(N, n)``, pairwise at least ``keepout`` apart.
    controls
        Obstacle-safe velocities ``(N, n)`` for a step of ``dt``.
    dt
        Step length.
    keepout
        Keep-out distance ``D`` between agent centres.
    upper
        Upper corner of the domain (for the cell grid).
    parked
        Positions ``(P, n)`` of agents at rest that must be avoided (failed agents).
    locked
        Agents ``(N,)`` whose step may not be shortened (among moving obstacles, a shortened
        step can end where an obstacle will be); their partners give way alone.

    Returns
    -------
    TeamFilterResult
        Controls ``alpha_j u_j`` with ``alpha_j in [0, 1]``; ``conflicts`` counts the pairs
        still closer than ``D`` (possible only with ``locked`` agents).
    """
    n_agents = positions.shape[0]
    none = np.zeros(n_agents, dtype=bool)
    n_parked = 0 if parked is None else parked.shape[0]
    if keepout <= 0.0 or n_agents + n_parked < 2 or n_agents == 0:
        return TeamFilterResult(controls, none, none)
    steps = controls * dt
    keep = keepout * _INFLATE
    points = positions if parked is None else np.concatenate([positions, parked])
    reach = np.sqrt(dot_last(steps, steps))
    if n_parked:
        reach = np.concatenate([reach, np.zeros(n_parked)])
    a, b, r = _candidate_pairs(points, reach, keep, upper, n_agents)
    if a.size == 0:
        return TeamFilterResult(controls, none, none)
    # parked agents have no step and keep their scale at 0 (index n_agents.. in `scale`)
    full = np.concatenate([steps, np.zeros((n_parked, steps.shape[1]))])
    scale = np.concatenate([np.ones(n_agents), np.zeros(n_parked)])
    fixed = np.zeros(n_agents + n_parked, dtype=bool)
    if locked is not None:
        fixed[:n_agents] = locked
    bad = np.zeros(a.size, dtype=bool)
    both_fixed = fixed[a] & fixed[b]
    for round_ in range(_ROUNDS + n_agents + 1):
        w = scale[a, None] * full[a] - scale[b, None] * full[b]
        gamma = contact_fraction(r, w, keep)
        if both_fixed.any():
            # two locked agents cannot give way: only where they end matters (discrete time)
            end = r[both_fixed] + w[both_fixed]
            gamma[both_fixed] = np.where(dot_last(end, end) >= keepout * keepout, 1.0, 0.0)
        bad = gamma < 1.0
        if not bad.any():
            break
        if round_ < _ROUNDS:
            # reciprocal: both members of a violated pair scale by its contact fraction
            factor = np.ones_like(scale)
            np.minimum.at(factor, a[bad], gamma[bad])
            np.minimum.at(factor, b[bad], gamma[bad])
            factor[fixed] = 1.0
            scale *= factor
        else:
            # slow convergence (chains of agents): hold whoever is still in a violated pair
            hold = np.zeros_like(fixed)
            hold[a[bad]] = True
            hold[b[bad]] = True
            scale[hold & ~fixed] = 0.0
        scale[n_agents:] = 0.0
    s = scale[:n_agents]
    acted = s < 1.0
    conflicts = int(bad.sum())
    if not acted.any():
        return TeamFilterResult(controls, none, none, conflicts)
    return TeamFilterResult(controls * s[:, None], acted, s == 0.0, conflicts)


def braking_path(
    positions: FloatArray, velocities: FloatArray, f_max: float, dt: float, steps: int
) -> FloatArray:
    """Positions ``(steps + 1, N, n)`` of agents braking at full force from their state.

    Parameters
    ----------
    positions, velocities
        The state ``(N, n)`` after the current step.
    f_max
        Force bound.
    dt
        Step length.
    steps
        Braking steps to follow (at least the steps to stop, then the agents are at rest).

    Returns
    -------
    numpy.ndarray
        ``path[0] = positions``, ``path[k+1] = path[k] + v_k dt`` with ``v_{k+1}`` the braked
        ``v_k``: the Euler steps of the authors' order.
    """
    path = np.empty((steps + 1, *positions.shape))
    path[0] = positions
    v = velocities
    for k in range(steps):  # a handful of braking steps, each over all agents at once
        path[k + 1] = path[k] + v * dt
        v = brake_velocity(v, f_max, dt)
    return path


def _braking_reach(
    speed_now: FloatArray, vp: FloatArray | None, n_parked: int, f_max: float, dt: float
) -> FloatArray:
    """The farthest each agent, then each parked agent, gets: this step, then braking.

    An agent's reach is its step, then braking to rest from *any* next velocity within the
    force bound, not only the proposal's: a slide turns the proposal and can speed the agent
    up, towards a partner that the proposal's reach left out (hypothesis found such a pair, 63
    agents, ending 0.004 apart at keep-out 0.005). A parked agent at velocity ``v`` (``vp``,
    ``None``: at rest) moves ``|v| dt``, then brakes from ``brake(v)``:
    ``braking_distance(|v|)``.
    """
    reach = speed_now * dt + braking_distance(speed_now + f_max * dt, f_max, dt)
    if not n_parked:
        return reach
    sp = np.zeros(n_parked) if vp is None else np.sqrt(dot_last(vp, vp))
    return np.concatenate([reach, braking_distance(sp, f_max, dt)])


def _parked_path(
    pp: FloatArray, pv: FloatArray | None, f_max: float, dt: float, k_stop: int
) -> FloatArray:
    """The ``(k_stop + 2, P, n)`` path of parked agents at ``pp``: still (``pv`` ``None``), or
    at full braking from their velocities ``pv``, like the braking rows of the team."""
    if pv is None:
        return np.broadcast_to(pp, (k_stop + 2, *pp.shape))
    return braking_path(pp, pv, f_max, dt, k_stop + 1)


def _closest_approach(
    path: FloatArray, la: IntArray, lb: IntArray
) -> tuple[FloatArray, FloatArray]:
    """The closest approach of the pairs ``(la, lb)`` of rows of ``path`` ``(K + 2, ., n)``
    over its segments, and their distance now (the first row)."""
    n = path.shape[2]
    rel = path[:, la] - path[:, lb]  # (K + 2, P, n)
    start, seg = rel[:-1].reshape(-1, n), (rel[1:] - rel[:-1]).reshape(-1, n)
    dist = segment_distance(start, seg).reshape(rel.shape[0] - 1, -1).min(axis=0)
    return dist, np.sqrt(dot_last(rel[0], rel[0]))


def _accept_slides(
    slide: BoolArray,
    slide_ok: SlideCheck,
    points: FloatArray,
    pairs: tuple[IntArray, IntArray],
    controls: FloatArray,
    velocities: FloatArray,
    dt: float,
    u_slide: FloatArray,
    v_slide: FloatArray,
) -> BoolArray:
    """The agents of ``slide`` whose slide (:func:`_slides`, away from their partners in the
    unsafe ``pairs``) ``slide_ok`` accepts; their slid controls and next velocities are
    written into ``u_slide`` and ``v_slide``."""
    idx, u_s, v_s = _slides(slide, points, pairs[0], pairs[1], controls, velocities, dt)
    ok = slide_ok(idx, v_s)
    accepted = np.zeros_like(slide)
    accepted[idx[ok]] = True
    u_slide[idx[ok]] = u_s[ok]
    v_slide[idx[ok]] = v_s[ok]
    return accepted


def second_order_team_filter(
    positions: FloatArray,
    velocities: FloatArray,
    controls: FloatArray,
    f_max: float,
    dt: float,
    keepout: float,
    upper: FloatArray,
    parked: FloatArray | None = None,
    parked_velocities: FloatArray | None = None,
    locked: BoolArray | None = None,
    slide_ok: SlideCheck | None = None,
) -> TeamFilterResult:
    """Keep the pairwise braking invariant: switch agents of unsafe pairs to full braking.

    Parameters
    ----------
    positions, velocities
        The state ``(N, n)``; it must satisfy the pairwise invariant.
    controls
        Proposed accelerations ``(N, n)``, ``|u| <= f_max``, already obstacle-safe.
    f_max
        Force bound.
    dt
        Step length.
    keepout
        Keep-out distance ``D`` between agent centres.
    upper
        Upper corner of the domain (for the cell grid).
    parked
        Positions ``(P, n)`` of uncontrolled (failed) agents that must be avoided.
    parked_velocities
        Their velocities ``(P, n)`` (``None``: at rest); they brake at full force until at
        rest, so their paths are :func:`braking_path` from ``(parked, parked_velocities)``.
    locked
        Agents ``(N,)`` that may not be made to brake: among moving obstacles, braking is not
        always obstacle-safe, and an agent the obstacle filter found cornered keeps its escape;
        its partners brake alone.
    slide_ok
        With it, an agent of an unsafe pair first tries to *slide*: its proposal without the
        part towards its partners, at the proposal's magnitude, accepted where ``slide_ok``
        says it keeps the obstacle invariant; only if the pair is still unsafe does it brake.
        Two agents that want the same place then pass each other instead of braking in front
        of each other for ever (a deadlock the stuck count would show).

    Returns
    -------
    TeamFilterResult
        Controls where the agents of unsafe pairs brake, ``u = (brake(v) - v) / dt``;
        ``conflicts`` counts the pairs still violating the invariant (possible only with
        ``locked`` agents, or from a state that did not satisfy it).
    """
    n_agents = positions.shape[0]
    none = np.zeros(n_agents, dtype=bool)
    n_parked = 0 if parked is None else parked.shape[0]
    if keepout <= 0.0 or n_agents + n_parked < 2 or n_agents == 0:
        return TeamFilterResult(controls, none, none)
    keep = keepout * _INFLATE
    v_brake = brake_velocity(velocities, f_max, dt)
    u_brake = clip_to_bound((v_brake - velocities) / dt, f_max)  # rounding can exceed f_max
    v_prop = velocities + controls * dt
    speed_now = np.sqrt(dot_last(velocities, velocities))
    vp = None
    if n_parked and parked_velocities is not None and np.any(parked_velocities != 0.0):
        vp = parked_velocities
    reach = _braking_reach(speed_now, vp, n_parked, f_max, dt)
    points = positions if parked is None else np.concatenate([positions, parked])
    a, b, _ = _candidate_pairs(points, reach, keep, upper, n_agents)
    if a.size == 0:
        return TeamFilterResult(controls, none, none)
    # only the agents of candidate pairs are followed, as rows `local` of the paths
    involved = np.unique(np.concatenate([a, b]))
    local = np.full(n_agents + n_parked, -1, dtype=np.intp)
    local[involved] = np.arange(involved.size)
    mov = involved[involved < n_agents]
    par = involved[involved >= n_agents]
    la, lb = local[a], local[b]
    # braking steps to follow: enough for any next velocity within the bound (slides too)
    speed = float((speed_now[mov] + f_max * dt).max(initial=0.0))
    if vp is not None and par.size:
        speed = max(speed, float(np.sqrt(dot_last(vp[par - n_agents], vp[par - n_agents])).max()))
    k_stop = int(np.floor(speed / (f_max * dt))) + 2
    x0 = positions[mov]
    x_next = x0 + velocities[mov] * dt
    parked_path = None
    if par.size:
        assert parked is not None
        pv = None if vp is None else vp[par - n_agents]
        parked_path = _parked_path(parked[par - n_agents], pv, f_max, dt, k_stop)
    braking = np.zeros(n_agents, dtype=bool)
    sliding = np.zeros(n_agents, dtype=bool)
    u_slide = controls.copy()
    v_slide = v_prop.copy()
    free = np.ones(n_agents, dtype=bool) if locked is None else ~locked
    bad = np.zeros(a.size, dtype=bool)
    closest = np.full(a.size, np.inf)
    sel = np.ones(a.size, dtype=bool)  # pairs to (re)evaluate: those with a changed member
    for round_ in range(_ROUNDS + 1):
        if round_ == _ROUNDS:
            # slow to settle (a dense crowd): every free agent of a candidate pair brakes,
            # which is safe for each pair by the invariant of the current state; the pairs
            # are evaluated once more only to count what locked agents leave
            braking[mov] = free[mov]
            sel[:] = locked is not None
        v_next = np.where(
            braking[mov, None],
            v_brake[mov],
            np.where(sliding[mov, None], v_slide[mov], v_prop[mov]),
        )
        # the step itself (x -> x_next), then braking from (x_next, v_next)
        path = np.concatenate([x0[None], braking_path(x_next, v_next, f_max, dt, k_stop)])
        if parked_path is not None:
            path = np.concatenate([path, parked_path], axis=1)
        dist, now = _closest_approach(path, la[sel], lb[sel])
        closest[sel] = dist
        # a pair measured closer than the keep-out may not come closer, but may separate:
        # "bad" for it is any approach (else both brake for good and never part)
        bad[sel] = dist < np.minimum(keep, now)
        if round_ == _ROUNDS:
            break
        newly = np.zeros(n_agents + n_parked, dtype=bool)
        newly[a[bad]] = True
        newly[b[bad]] = True
        newly = newly[:n_agents] & ~braking & free
        if not newly.any():
            break
        slide = newly & ~sliding
        if slide_ok is not None and slide.any():
            pairs = (a[bad], b[bad])
            slide = _accept_slides(
                slide, slide_ok, points, pairs, controls, velocities, dt, u_slide, v_slide
            )
        else:
            slide[:] = False
        brake = newly & ~slide
        sliding = (sliding | slide) & ~brake
        braking |= brake
        changed = np.concatenate([slide | brake, np.zeros(n_parked, dtype=bool)])
        sel = changed[a] | changed[b]
    held = braking
    # a pair left below the inflated keep but at D or more (e.g. at rest exactly at contact)
    # is safe; only pairs whose paths come closer than D are conflicts
    conflicts = int((bad & (closest < keepout)).sum())
    acted = held | sliding
    if not acted.any():
        return TeamFilterResult(controls, none, none, conflicts)
    out = np.where(held[:, None], u_brake, np.where(sliding[:, None], u_slide, controls))
    return TeamFilterResult(out, acted, held, conflicts)


def _slides(
    want: BoolArray,
    points: FloatArray,
    a: IntArray,
    b: IntArray,
    controls: FloatArray,
    velocities: FloatArray,
    dt: float,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Sliding controls of the agents ``want`` in the unsafe pairs ``(a, b)``.

    The proposal loses its part towards the partners (the mean direction away from them) and
    keeps its magnitude, so that it passes them. Returns the agents that have a slide (a
    proposal straight at the partners has none), their controls and next velocities.
    """
    away = np.zeros_like(points)
    r = points[a] - points[b]
    r /= np.maximum(np.sqrt(dot_last(r, r)), 1e-300)[:, None]
    np.add.at(away, a, r)
    np.add.at(away, b, -r)
    idx = np.flatnonzero(want)
    d = away[idx]
    d /= np.maximum(np.sqrt(dot_last(d, d)), 1e-300)[:, None]
    u = controls[idx]
    inward = np.minimum(dot_last(u, d), 0.0)
    u_s = u - inward[:, None] * d
    norm_s = np.sqrt(dot_last(u_s, u_s))
    norm_u = np.sqrt(dot_last(u, u))
    has = norm_s > 1e-9 * np.maximum(norm_u, 1e-300)
    u_s = u_s[has] * (norm_u[has] / norm_s[has])[:, None]
    idx = idx[has]
    return idx, u_s, velocities[idx] + u_s * dt


def close_pairs(
    positions: FloatArray, keepout: float, upper: FloatArray, parked: FloatArray | None = None
) -> tuple[IntArray, IntArray, FloatArray]:
    """Measured pairs of agents (active, or active and parked) closer than ``keepout``.

    Parameters
    ----------
    positions
        Active agents ``(N, n)``.
    keepout
        The distance no pair may be below.
    upper
        Upper corner of the domain (for the cell grid of large teams).
    parked
        Parked (failed) agents ``(P, n)``; their indices follow the active ones.

    Returns
    -------
    tuple
        Indices ``a < b`` (``a`` active) and distances of the pairs closer than ``keepout``.
    """
    n_agents = positions.shape[0]
    points = positions if parked is None or not parked.size else np.concatenate([positions, parked])
    if points.shape[0] < 2 or keepout <= 0.0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros(0)
    a, b, r = _candidate_pairs(points, np.zeros(points.shape[0]), keepout, upper, n_agents)
    d = np.sqrt(dot_last(r, r))
    close = d < keepout
    return a[close], b[close], d[close]


def describe_close_pairs(a: IntArray, b: IntArray, d: FloatArray, n_agents: int) -> str:
    """The pairs of :func:`close_pairs` in words, the first five and how many more.

    Parameters
    ----------
    a, b, d
        The pairs' indices and distances (``b >= n_agents``: a failed agent).
    n_agents
        The number of active agents.

    Returns
    -------
    str
        E.g. ``"0 and 1 (0.015 apart), 2 and failed agent 0 (0.01 apart)"``.
    """
    shown = ", ".join(
        f"{i} and {'failed agent ' + str(j - n_agents) if j >= n_agents else j} ({dist:.3g} apart)"
        for i, j, dist in zip(a[:5].tolist(), b[:5].tolist(), d[:5].tolist(), strict=True)
    )
    return shown + (f" and {a.size - 5} more pairs" if a.size > 5 else "")


def away_directions(
    positions: FloatArray,
    agents: IntArray,
    radius: float,
    parked: FloatArray | None = None,
) -> FloatArray:
    """Unit directions leading ``agents`` away from every other agent within ``radius``.

    Parameters
    ----------
    positions
        All agent positions ``(N, n)``.
    agents
        Indices ``(H,)`` of the agents that need a way out (few: those the pair filter stopped).
    radius
        Neighbours farther than this are ignored.
    parked
        Positions ``(P, n)`` of parked agents, also to move away from.

    Returns
    -------
    numpy.ndarray
        ``(H, n)``: the normalised sum of the unit vectors from each neighbour, weighted by
        closeness; zero rows for an agent without neighbours (or perfectly surrounded).
    """
    others = positions if parked is None else np.concatenate([positions, parked])
    r = positions[agents][:, None, :] - others[None, :, :]  # (H, N + P, n), H is small
    d = np.sqrt(dot_last(r, r))
    near = (d > 0.0) & (d < radius)
    weight = np.where(near, (radius - d) / np.where(d > 0.0, d * d, 1.0), 0.0)
    total = (weight[:, :, None] * r).sum(axis=1)
    norm = np.sqrt(dot_last(total, total))
    return np.where((norm > 0.0)[:, None], total / np.where(norm > 0.0, norm, 1.0)[:, None], 0.0)


def nearest_distances(points: FloatArray) -> FloatArray:
    """Distance from each point to its nearest other point, ``(N,)`` (inf for fewer than 2).

    Parameters
    ----------
    points
        ``(N, n)``.

    Returns
    -------
    numpy.ndarray
        Exact nearest-neighbour distances, by a k-d tree (``O(N log N)`` time, ``O(N)`` memory).
    """
    from scipy.spatial import cKDTree  # scipy.spatial is heavy; only runs that check pairs load it

    if points.shape[0] < 2:
        return np.full(points.shape[0], np.inf)
    d, _ = cKDTree(points).query(points, k=2)
    return np.asarray(d[:, 1])
